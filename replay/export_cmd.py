"""``opnav export DATASET.mcap -o DIR``: frames of a dataset as files that ``opnav measure`` and other tools read.

Per selected frame (``--frames A:B``, half-open, default all; ``--every N``), named by its index::

    frame_000012.png          the raw image, 16-bit lossless (``--format tiff``: frame_000012.tif)
    frame_000012.camera.json  the camera (``opnav.camera.Camera.to_dict``: fx, fy, cx, cy, width, height, dist) —
                              what ``opnav measure --camera`` reads
    frame_000012.json         the geometry: time, stored attitude, body orientation and R_cam_from_body, Sun direction
                              (inertial and camera frame), body name and radii, the truth when the dataset has it,
                              and ``measure_args``, the ``opnav measure`` flags that measure this file with it

Every file is written to a temporary name in ``DIR`` and renamed when complete.  Exit codes: 0 at least
one frame written, 1 none selected or readable (nothing written), 2 bad arguments or an unreadable file.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import warnings
from collections.abc import Callable
from functools import partial
from pathlib import Path

import cv2
import numpy as np
import tifffile

from opnav.frame import DatasetInfo, Frame
from opnav.mcap_format import DatasetError, DatasetReader
from replay.harness import Selection
from replay.replay_cmd import parse_frames

FORMATS = {"png": ".png", "tiff": ".tif"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset MCAP file (see datasets/README.md)")
    parser.add_argument("-o", "--out", type=Path, required=True, help="output directory (created if needed)")
    parser.add_argument("--frames", type=parse_frames, help="frame index range A:B (half-open; default every frame)")
    parser.add_argument("--every", type=int, default=1, help="export every N-th frame of the range (default 1)")
    parser.add_argument("--format", choices=tuple(FORMATS), default="png", help="image format, 16-bit lossless (default png)")


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """``write(tmp)`` to a temporary file beside ``path``, then rename it to ``path`` (removed on failure)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _write_image(path: Path, image: np.ndarray) -> None:
    if path.suffix == ".png":
        if not cv2.imwrite(str(path), np.ascontiguousarray(image, dtype=np.uint16)):
            raise OSError(f"{path}: OpenCV could not write the PNG")
    else:
        tifffile.imwrite(path, np.ascontiguousarray(image, dtype=np.uint16))


def _write_json(path: Path, obj: dict) -> None:
    path.write_text(json.dumps(obj, indent=2) + "\n")


def _numbers(values) -> list[str]:
    return [repr(float(v)) for v in np.ravel(values)]


def geometry(frame: Frame, info: DatasetInfo, image_name: str, camera_name: str) -> dict:
    """The geometry JSON of one exported frame (SI units, quaternions x, y, z, w; see the module note)."""
    truth = frame.truth
    out = {
        "index": frame.index,
        "t_ns": frame.t_ns,
        "utc": str(np.datetime64(frame.t_ns, "ns")),
        "exposure_s": frame.exposure_s,
        "image": image_name,
        "camera": camera_name,
        "body": {"name": info.body, "radii_m": list(map(float, info.radii_m))},
        "q_inertial_from_cam": np.asarray(frame.q_inertial_from_cam, dtype=float).tolist(),
        "q_inertial_from_body": np.asarray(frame.q_inertial_from_body, dtype=float).tolist(),
        "R_cam_from_body": frame.R_cam_from_body.tolist(),
        "sun_dir_inertial": np.asarray(frame.sun_dir_inertial, dtype=float).tolist(),
        "sun_dir_cam": np.asarray(frame.sun_dir_cam, dtype=float).tolist(),
        "truth": None,
        "measure_args": ["--camera", camera_name, "--sun-dir", *_numbers(frame.sun_dir_cam),
                         "--body-radii", *_numbers(info.radii_m), "--body-rotation", *_numbers(frame.R_cam_from_body)],
    }  # fmt: skip
    if truth is not None:
        out["truth"] = {
            "position_m": np.asarray(truth.position_m, dtype=float).tolist(),
            "velocity_mps": np.asarray(truth.velocity_mps, dtype=float).tolist(),
            "q_inertial_from_cam": np.asarray(truth.q_inertial_from_cam, dtype=float).tolist(),
            "body_center_cam_m": np.asarray(truth.body_center_cam_m, dtype=float).tolist(),
            "center_px": np.asarray(truth.center_px, dtype=float).tolist(),
            "limb_conic": np.asarray(truth.limb_conic, dtype=float).tolist(),
            "apparent_radius_rad": float(truth.apparent_radius_rad),
        }
    return out


def export_frames(dataset: Path, out: Path, selection: Selection, fmt: str = "png") -> list[Path]:
    """Write the selected frames of ``dataset`` into ``out``; returns the image paths written.

    ValueError (naming the file) when the dataset cannot be opened.
    """
    try:
        reader = DatasetReader(dataset)
    except DatasetError as exc:
        raise ValueError(str(exc)) from None
    written = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # damaged frames are skipped and counted by the reader
        for frame in reader:
            if not selection.contains(frame.index, frame.t_ns):
                continue
            out.mkdir(parents=True, exist_ok=True)
            stem = f"frame_{frame.index:06d}"
            image_path, camera_path = out / f"{stem}{FORMATS[fmt]}", out / f"{stem}.camera.json"
            geo = geometry(frame, reader.info, image_path.name, camera_path.name)
            _atomic_write(image_path, partial(_write_image, image=frame.image))
            _atomic_write(camera_path, partial(_write_json, obj=frame.camera.to_dict()))
            _atomic_write(out / f"{stem}.json", partial(_write_json, obj=geo))
            written.append(image_path)
    return written


def run(args: argparse.Namespace) -> int:
    a, b = args.frames if args.frames else (None, None)
    try:
        selection = Selection(frame_start=a, frame_end=b, every=args.every)
        written = export_frames(args.dataset, args.out, selection, args.format)
    except ValueError as exc:
        print(f"opnav export: error: {exc}", file=sys.stderr)
        return 2
    if not written:
        print(f"opnav export: error: {args.dataset}: no readable frame in the selection; nothing was written", file=sys.stderr)
        return 1
    print(f"{len(written)} frames written to {args.out} ({written[0].name} … {written[-1].name}, with .camera.json and .json)")
    return 0
