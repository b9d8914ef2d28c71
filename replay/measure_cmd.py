"""``opnav measure IMAGE``: extract the limb from one image and print the measurement.

Camera: ``--camera CAMERA.json`` (keys of ``opnav.camera.Camera.to_dict``) or ``--fx --fy --cx --cy``
(image size from the file).  ``--sun-dir X Y Z``: direction from the body towards the Sun, camera
frame (enables sun-side pseudo-edge removal).  ``--body NAME`` or ``--body-radii A B C`` (m) gives
range and position; ``--body-rotation`` the 9 row-major entries of R_cam_from_body (identity).

Exit codes: 0 measured, 1 the extraction failed (status and reason printed), 2 bad flags or an
unreadable file.  With ``--json`` one JSON object is printed on stdout; ``measurement_fields``
builds it, so other fields can be added in one place.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from opnav.bodies import Body, body_from_radii, get_body
from opnav.camera import Camera
from opnav.extraction import METHODS, ExtractionConfig, ExtractionResult, extract
from opnav.imageio import ImageReadError, read_image


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("image", type=Path, help="PNG/TIFF (8/16-bit), FITS or JPEG image")
    cam = parser.add_argument_group("camera (either --camera or all of --fx --fy --cx --cy)")
    cam.add_argument("--camera", type=Path, help="camera JSON (fx, fy, cx, cy, width, height, dist)")
    for name in ("fx", "fy", "cx", "cy"):
        cam.add_argument(f"--{name}", type=float, help=f"{name}, px")
    parser.add_argument("--sun-dir", type=float, nargs=3, metavar=("X", "Y", "Z"),
                        help="unit vector from the body towards the Sun, camera frame")
    body = parser.add_mutually_exclusive_group()
    body.add_argument("--body", help="catalogue body name (e.g. Moon, Mars)")
    body.add_argument("--body-radii", type=float, nargs=3, metavar=("A", "B", "C"), help="body semi-axes, m")
    parser.add_argument("--body-rotation", type=float, nargs=9, metavar="R",
                        help="R_cam_from_body, 9 numbers row-major (default identity)")
    parser.add_argument("--method", default="du", choices=METHODS, help="extraction method (default du)")
    parser.add_argument("--zernike-size", type=int, default=5, choices=(5, 7), help="Zernike mask size")
    parser.add_argument("--edge-blur", type=float, default=None, help="edge width σ, px (default: estimated)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _error(message: str) -> int:
    print(f"opnav measure: error: {message}", file=sys.stderr)
    return 2


def _camera(args: argparse.Namespace, shape: tuple[int, int]) -> Camera:
    given = [getattr(args, n) is not None for n in ("fx", "fy", "cx", "cy")]
    if args.camera is not None:
        if any(given):
            raise ValueError("give either --camera or --fx/--fy/--cx/--cy, not both")
        try:
            d = json.loads(Path(args.camera).read_text())
        except FileNotFoundError:
            raise ValueError(f"{args.camera}: no such camera file") from None
        except json.JSONDecodeError as exc:
            raise ValueError(f"{args.camera}: not valid JSON ({exc})") from None
        if not isinstance(d, dict):
            raise ValueError(f"{args.camera}: expected a JSON object with fx, fy, cx, cy, width, height")
        d.setdefault("width", shape[1])
        d.setdefault("height", shape[0])
        return Camera.from_dict(d)
    if not all(given):
        raise ValueError("a camera is needed: --camera CAMERA.json or all of --fx --fy --cx --cy")
    return Camera(args.fx, args.fy, args.cx, args.cy, shape[1], shape[0])


def _body(args: argparse.Namespace) -> Body | None:
    if args.body is not None:
        return get_body(args.body)
    if args.body_radii is not None:
        return body_from_radii(args.body_radii)
    return None


def measurement_fields(result: ExtractionResult) -> dict:
    """The JSON object of ``opnav measure`` (NaN-free: missing values are null)."""
    def arr(x):
        return None if x is None else np.asarray(x, dtype=float).tolist()

    out = {"method": result.method, "status": result.status, "reason": result.reason}
    m, fit, pts = result.measurement, result.fit, result.limb_points
    out["center_px"] = arr(m.center_px) if m else None
    out["ellipse_center_px"] = arr(fit.ellipse.center_px) if fit else None
    out["semi_axes_px"] = arr(fit.ellipse.semi_axes_px) if fit else None
    out["angle_rad"] = float(fit.ellipse.angle_rad) if fit else None
    out["conic"] = arr(fit.conic) if fit else None
    out["los_cam"] = arr(m.los_cam) if m else None
    out["apparent_radius_rad"] = float(m.apparent_radius_rad) if m else None
    out["n_edge_points"] = int(pts.uv_px.shape[0]) if pts else 0
    out["n_inliers"] = int(fit.inliers.sum()) if fit else 0
    out["fit_rms_px"] = float(fit.rms_residual_px) if fit else None
    out["edge_blur_px"] = float(pts.blur_px[0]) if pts is not None and pts.blur_px.size and np.isfinite(pts.blur_px[0]) else None
    if m is not None and m.position_cam_m is not None:
        out["range_m"] = float(m.range_m)
        out["position_cam_m"] = arr(m.position_cam_m)
    out["timings_ms"] = {k: round(float(v), 3) for k, v in result.timings_ms.items()}
    return out


def run(args: argparse.Namespace) -> int:
    try:
        image = read_image(args.image)
    except ImageReadError as exc:
        return _error(str(exc))
    try:
        camera = _camera(args, image.shape)
        body = _body(args)
        R = None if args.body_rotation is None else np.asarray(args.body_rotation, dtype=float).reshape(3, 3)
        if R is not None and not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
            raise ValueError("--body-rotation is not a rotation matrix (R Rᵀ ≠ I)")
        sun = None if args.sun_dir is None else np.asarray(args.sun_dir, dtype=float)
        if sun is not None and not (np.all(np.isfinite(sun)) and np.linalg.norm(sun) > 0):
            raise ValueError(f"--sun-dir must be a finite non-zero vector, got {args.sun_dir}")
        config = ExtractionConfig(method=args.method, zernike_size=args.zernike_size, edge_blur_px=args.edge_blur)
    except ValueError as exc:
        return _error(str(exc))
    result = extract(image, camera, config, sun_dir_cam=sun, body=body, R_cam_from_body=R)
    fields = measurement_fields(result)
    if args.json:
        print(json.dumps(fields))
    else:
        for key, value in fields.items():
            print(f"{key}: {value}")
    if not result:
        print(f"opnav measure: extraction failed: {result.status}: {result.reason}", file=sys.stderr)
        return 1
    return 0
