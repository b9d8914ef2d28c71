"""``opnav ingest table|spice|fits|pds … -o OUT.mcap``: real image sets (and their geometry) into a dataset.

- ``table TABLE``: a per-frame CSV/JSON geometry table plus its images (``opnav.ingest.table``);
- ``spice FRAMES --kernels META.tm --observer --target --camera-frame``: geometry from SPICE kernels
  at the times a frame list gives (``opnav.ingest.spice``);
- ``fits FILE…``: full-disk solar FITS images, geometry from their WCS headers (``opnav.ingest.fits``);
- ``pds LABEL…``: PDS3/PDS4 images read with ``pdr``, geometry from each label where it has it, else from
  SPICE kernels (``--kernels``; ``opnav.ingest.pds``, ``opnav.ingest.pds_label_geometry``).

The frames are streamed (one image in memory at a time) into ``write_dataset``, which writes a temporary
file beside OUT and renames it only when every frame was written, so a bad input leaves nothing at OUT.
The geometry becomes the frames' truth, recorded as a *reconstructed reference* with the stated
``--position-sigma``/``--attitude-sigma`` (``datasets/README.md``, "Truth provenance").

Exit codes: 0 written; 2 bad input (the message names the file, the frame and what is missing or wrong).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from pathlib import Path

from tqdm import tqdm

from opnav import ingest
from opnav.bodies import Body, body_from_radii, get_body
from opnav.camera import Camera
from opnav.frame import DatasetInfo, Frame
from opnav.ingest import IngestError
from opnav.mcap_format import write_dataset
from opnav.photometry import LAWS, ReflectanceLaw
from replay.imageio import read_image


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--output", type=Path, required=True, help="output dataset (.mcap); replaced only on success")
    p.add_argument("--position-sigma", type=float, help="stated 1σ uncertainty of the reference position, m")
    p.add_argument("--attitude-sigma", type=float, help="stated 1σ uncertainty of the reference attitude, rad")
    p.add_argument("--gain", type=float, help="sensor gain, e-/DN (stored for replay's noise model; default: estimated)")
    p.add_argument("--bias", type=float, help="sensor bias, DN (with --gain)")
    p.add_argument("--saturation-dn", type=float, metavar="DN",
                   help="sensor saturation level, DN: min(full well/gain + bias, 2^bits - 1) (default: none stated; "
                        "the extraction detects it from each image)")
    p.add_argument("--reflectance", choices=LAWS, help="body reflectance law to state (default: none; replay estimates it)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _body_args(p: argparse.ArgumentParser, *, required: bool) -> None:
    g = p.add_mutually_exclusive_group(required=required)
    g.add_argument("--body", help="catalogue body name (e.g. Moon, Mars)")
    g.add_argument("--body-radii", type=float, nargs=3, metavar=("A", "B", "C"), help="body semi-axes, m")


def _camera_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--camera", type=Path, help="camera JSON (fx, fy, cx, cy, width, height, dist)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="source", required=True)
    t = sub.add_parser("table", help="per-frame CSV/JSON geometry table + images")
    t.add_argument("table", type=Path, help="the table (.csv, .json or .jsonl); columns in datasets/README.md")
    t.add_argument("--images", type=Path, help="folder of the images (default: the table's folder)")
    t.add_argument("--exposure", type=float, help="exposure time, s, for rows without exposure_s")
    _camera_arg(t)
    _body_args(t, required=True)
    _common(t)
    s = sub.add_parser("spice", help="frame list (image, time) + SPICE kernels")
    s.add_argument("frames", type=Path, help="frame list table: image, time_utc (or t_ns), optional exposure_s")
    _spice_args(s)
    _common(s)
    f = sub.add_parser("fits", help="full-disk solar FITS images with WCS header geometry")
    f.add_argument("files", type=Path, nargs="+", help="FITS files, in time order")
    f.add_argument("--exposure", type=float, help="exposure time, s, for headers without EXPTIME")
    f.add_argument("--binning", type=float, default=1.0,
                   help="the image was resampled by this factor after CDELT was set (plate scale = CDELT x binning)")
    _common(f)
    d = sub.add_parser("pds", help="PDS3/PDS4 images (pdr), geometry from the labels or SPICE kernels")
    d.add_argument("labels", type=Path, nargs="+", help="PDS labels (.lbl/.xml) or attached-label images, in time order")
    _spice_args(d, required=False)
    _body_args(d, required=False)
    _common(d)


def _spice_args(p: argparse.ArgumentParser, *, required: bool = True) -> None:
    when = "" if required else " (with --kernels)"
    p.add_argument("--kernels", type=Path, required=required,
                   help="SPICE meta-kernel (.tm) or a single kernel" + ("" if required else
                        "; optional when every label carries its geometry (then --camera and --body are needed)"))
    p.add_argument("--observer", required=required, help="SPICE name or ID of the spacecraft" + when)
    p.add_argument("--target", required=required, help="SPICE name of the target body (its radii come from the PCK)" + when)
    p.add_argument("--camera-frame", required=required, help="SPICE frame of the camera (+z boresight, +x columns, +y rows)" + when)
    p.add_argument("--body-frame", help="body-fixed SPICE frame (default IAU_<TARGET>)")
    p.add_argument("--abcorr", default="LT+S", choices=("NONE", "LT", "LT+S", "CN", "CN+S"),
                   help="aberration correction of the target's position and orientation (default LT+S)")
    p.add_argument("--exposure", type=float, help="exposure time, s, for frames without one")
    p.add_argument("--body-name", help="catalogue name to record for the target (default: the target's name)")
    _camera_arg(p)


def _body(args: argparse.Namespace) -> Body:
    if getattr(args, "body_radii", None):
        return body_from_radii(args.body_radii)
    return get_body(args.body)


def _camera(args: argparse.Namespace) -> Camera | None:
    if getattr(args, "camera", None) is None:
        return None
    try:
        return Camera.from_dict(json.loads(args.camera.read_text(encoding="utf-8")))
    except (OSError, ValueError, TypeError, AttributeError) as exc:
        raise IngestError(f"{args.camera}: not a camera JSON ({exc})") from None


def _meta(args: argparse.Namespace) -> dict:
    """The ``ingest_info`` keywords the common options give."""
    return {"position_sigma_m": args.position_sigma, "attitude_sigma_rad": args.attitude_sigma, "gain_e_per_dn": args.gain,
            "bias_dn": args.bias, "saturation_dn": args.saturation_dn, "law": None if args.reflectance is None else ReflectanceLaw(args.reflectance)}


def _source(args: argparse.Namespace) -> tuple[DatasetInfo, Iterator[Frame], int]:
    """Metadata, lazy frames and their count for the chosen source."""
    if args.source == "table":
        body = _body(args)
        info = ingest.ingest_info(body, source="table", name=args.table.stem, truth_source=f"geometry table {args.table.name}",
                                  **_meta(args))
        frames = ingest.table_frames(args.table, body, read_image, camera=_camera(args), images_dir=args.images,
                                     exposure_s=args.exposure)
        return info, frames, ingest.count_rows(args.table)
    if args.source == "spice":
        options = _spice_options(args)
        info, frames = ingest.spice_frames(args.frames, options, read_image, camera=_camera(args), exposure_s=args.exposure,
                                           **_meta(args))
        return info, frames, ingest.count_rows(args.frames)
    if args.source == "fits":
        info, frames = ingest.fits_frames(args.files, exposure_s=args.exposure, binning=args.binning, **_meta(args))
        return info, frames, len(args.files)
    options = None
    if args.kernels is not None:
        missing = [f"--{k.replace('_', '-')}" for k in ("observer", "target", "camera_frame") if getattr(args, k) is None]
        if missing:
            raise IngestError(f"--kernels {args.kernels} needs {', '.join(missing)}")
        options = _spice_options(args)
    body = None if args.body is None and args.body_radii is None else _body(args)
    info, frames = ingest.pds_frames(args.labels, options, camera=_camera(args), body=body, exposure_s=args.exposure,
                                     **_meta(args))
    return info, frames, len(args.labels)


def _spice_options(args: argparse.Namespace) -> ingest.SpiceOptions:
    return ingest.SpiceOptions(kernels=args.kernels, observer=args.observer, target=args.target, camera_frame=args.camera_frame,
                        body_frame=args.body_frame, abcorr=args.abcorr, body_name=args.body_name)


def _error(message: str) -> int:
    print(f"opnav ingest: error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    try:
        info, frames, total = _source(args)
        with tqdm(frames, total=total, unit="frame", disable=args.no_progress, desc="ingest", file=sys.stderr) as bar:
            n = write_dataset(args.output, info, bar)
    except (IngestError, ValueError, FileNotFoundError) as exc:
        return _error(str(exc))
    print(f"wrote {args.output} ({n} frames, body {info.body}, truth: {info.extra.get('truth.kind', '')})")
    return 0
