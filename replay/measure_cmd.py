"""``opnav measure IMAGE``: extract the limb from one image and print the measurement.

Camera: ``--camera CAMERA.json`` (keys of ``opnav.camera.Camera.to_dict``) or ``--fx --fy --cx --cy``
(image size from the file).  ``--sun-dir X Y Z``: direction from the body towards the Sun, camera
frame (enables sun-side pseudo-edge removal).  ``--body NAME`` or ``--body-radii A B C`` (m) gives
range and position; the body orientation R_cam_from_body (v_camera = R v_body, identity when
omitted) is ``--body-quat X Y Z W`` (scipy's ``Rotation.from_quat([x, y, z, w])``) or
``--body-rotation`` with its 9 row-major entries.  With a body, the horizon solve
(``opnav.measure.measurement.measure_extraction``) gives ``position_cam_m``, ``range_m`` and the
covariances ``position_cov_cam_m2``, ``los_cov``, ``apparent_radius_sigma_rad``; the conic-based
position of the extraction stays as ``conic_position_cam_m``/``conic_range_m``.

The photometric limb-offset correction is on by default (``--no-photometric`` turns it off): with
``--sun-dir`` and a body, the fast offset model (``opnav.limb.offset_model``) moves the limb points by
the offset the edge operator makes on a limb of the body's reflectance law — ``--reflectance LAW``
with its parameter (``--lunar-lambert-l``, ``--minnaert-k``), or by default ``estimate``: fitted to the
lit disk (``opnav.measure.reflectance_fit``) — and PSF σ (``--psf-sigma``; default solved from the
edge width the image shows).  The measurement's consider σs of the limb offsets are then this frame's
(``offset_sigma_px``: model floor, law and PSF uncertainty).  This is the function replay calls
(``opnav.measure.pipeline.measure_image``): the two give the same numbers on the same frame.

``opnav measure DATASET.mcap --frame N`` measures frame N of a dataset the way ``opnav replay`` does
(its extraction and measurement stages, ``replay.stages.build_pipeline``): camera, attitude, Sun
direction, body and its orientation, sensor gain, saturation level and the stated reflectance law all come from the
dataset (giving any of them as a flag is refused), and the frame's truth scores the result
(``truth``: centre, apparent-radius, LOS and horizon-position errors, the measurement's NEES).

Saturation: ``--saturation-dn`` (a dataset: its ``saturation_dn`` metadata) gives the sensor's clip level, else it is
detected from the image; ``saturation`` in the output says which, and how many limb points saw saturated pixels.

Exit codes: 0 measured, 1 the extraction or the horizon solve failed (``status`` and ``reason`` say which
and why), 2 bad flags or an unreadable file.  With ``--json`` one JSON object is printed on stdout; ``measurement_fields``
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
from opnav.frame import rotation_from_quat
from opnav.limb import METHODS, ExtractionConfig, ExtractionResult, extract
from opnav.measure.measurement import Measurement
from opnav.measure.pipeline import PROFILE_FIT_DEFAULT, Photometry, measure_image
from opnav.photometry import LAWS, ReflectanceLaw
from replay.imageio import ImageReadError, read_image


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("image", type=Path, help="PNG/TIFF (8/16-bit), FITS or JPEG image, or a dataset MCAP with --frame N")
    parser.add_argument("--frame", type=int, metavar="N",
                        help="with a dataset: the frame index to measure (camera, attitude, Sun and body from the dataset)")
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
    parser.add_argument("--body-quat", type=float, nargs=4, metavar=("X", "Y", "Z", "W"),
                        help="body orientation quaternion (x, y, z, w): v_camera = R v_body (default identity)")
    parser.add_argument("--gain", type=float, default=None,
                        help="sensor gain, e-/DN, for the limb-point shot noise (default: estimated from the image)")
    parser.add_argument("--saturation-dn", type=float, default=None, metavar="DN",
                        help="sensor saturation level, DN: min(full well/gain + bias, 2^bits - 1) (default: detected from "
                             "the image, a plateau at the body's brightest value)")
    parser.add_argument("--method", default="du", choices=METHODS, help="extraction method (default du)")
    parser.add_argument("--zernike-size", type=int, default=5, choices=(5, 7), help="Zernike mask size")
    parser.add_argument("--edge-blur", type=float, default=None, help="edge width σ, px (default: estimated)")
    phot = parser.add_argument_group("photometric limb-offset correction (on by default; needs --sun-dir and a body)")
    phot.add_argument("--no-photometric", action="store_true", help="measure the raw limb (no offset correction)")
    phot.add_argument("--reflectance", default=None, choices=("dataset", "estimate", *LAWS),
                      help="reflectance law of the body (default: estimated from the lit disk; for a dataset frame "
                           "the dataset's stated law, as replay)")
    phot.add_argument("--lunar-lambert-l", type=float, default=None, metavar="L",
                      help="fixed lunar-Lambert limb parameter L in [0, 1] (default: McEwen's L(phase))")
    phot.add_argument("--minnaert-k", type=float, default=None, metavar="K", help="Minnaert exponent k in [0, 1]")
    phot.add_argument("--psf-sigma", type=float, default=None,
                      help="Gaussian PSF σ, px (default: solved from the edge width the image shows)")
    phot.add_argument("--profile-fit", action=argparse.BooleanOptionalAction, default=PROFILE_FIT_DEFAULT,
                      help="place the limb by the maximum-likelihood fit of the modelled limb profile to the pixels "
                           "(opnav.limb.profile_fit) rather than by moving the operator's points by the offset model "
                           f"(default {'on' if PROFILE_FIT_DEFAULT else 'off'})")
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
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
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


def measurement_fields(result: ExtractionResult, horizon: Measurement | None = None, *, saturation_from: str = "given") -> dict:
    """The JSON object of ``opnav measure`` (NaN-free: missing values are null).

    ``horizon`` is the horizon-solve measurement (with a body): it supplies ``position_cam_m``,
    ``range_m`` and the covariances; the conic-based position is kept as ``conic_*``.  ``status`` is
    ``ok`` only when everything asked for was measured: a failed horizon solve after a good extraction
    gives its status and reason.  ``saturation``: the image's saturation level and its ``source`` — where a given
    level came from (``saturation_from``), ``detected`` or ``none`` — and how many pixels and limb points it touched
    (``opnav.image.saturation.Saturation``).
    """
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
    if horizon is not None:
        out["conic_range_m"] = out.pop("range_m", None)
        out["conic_position_cam_m"] = out.pop("position_cam_m", None)
        out.update(_horizon_fields(horizon))
        if result and not horizon:  # the range and position it promises are missing: the status says so, never "ok"
            out["status"], out["reason"] = horizon.status, f"horizon solve: {horizon.reason}"
    prof = result.limb_offsets
    for name in ("psf_sigma_px", "albedo_contrast", "albedo_correlation_px"):
        value = np.nan if prof is None else getattr(prof, name)
        out[name] = float(value) if np.isfinite(value) else None
    sat = result.saturation
    out["saturation"] = None if sat is None else {**sat.as_dict(), "source": saturation_from if sat.source == "given" else sat.source}
    out["timings_ms"] = {k: round(float(v), 3) for k, v in result.timings_ms.items()}
    return out


def _horizon_fields(h: Measurement) -> dict:
    """Horizon-solve fields of the JSON object; the conic-based range/position move to ``conic_*``."""
    def val(x):
        a = np.asarray(x, dtype=float)
        return None if not np.all(np.isfinite(a)) else (a.tolist() if a.ndim else float(a))

    out = {"horizon_status": h.status, "horizon_reason": h.reason, "horizon_center_px": val(h.center_px) if h else None}
    for key in ("position_cam_m", "position_cov_cam_m2", "range_m", "range_sigma_m", "los_cov",
                "apparent_radius_sigma_rad", "center_cov_px2"):
        out[key] = val(getattr(h, key)) if h else None
    out["horizon_n_rejected"] = int(h.n_rejected)
    out["horizon_nis"] = val(h.nis) if h else None
    out["offset_sigma_px"] = val(h.offset_sigma_px) if h else None
    return out


def _photometry(args: argparse.Namespace) -> Photometry:
    """The correction the flags ask for; ValueError naming the flag that does not apply."""
    if args.no_photometric:
        extra = [f for f, v in (("--reflectance", None if args.reflectance in (None, "estimate") else args.reflectance),
                                ("--lunar-lambert-l", args.lunar_lambert_l), ("--minnaert-k", args.minnaert_k),
                                ("--psf-sigma", args.psf_sigma)) if v is not None]
        if extra:
            raise ValueError(f"{', '.join(extra)} do not apply with --no-photometric")
        return Photometry(enabled=False)
    if args.lunar_lambert_l is not None and args.reflectance != "lunar_lambert":
        raise ValueError(f"--lunar-lambert-l applies to --reflectance lunar_lambert, not {args.reflectance}")
    if args.minnaert_k is not None and args.reflectance != "minnaert":
        raise ValueError(f"--minnaert-k applies to --reflectance minnaert, not {args.reflectance}")
    if args.psf_sigma is not None and not (np.isfinite(args.psf_sigma) and 0 < args.psf_sigma <= 50):
        raise ValueError(f"--psf-sigma must be a number of px in (0, 50], got {args.psf_sigma}")
    if args.reflectance == "dataset":
        raise ValueError("--reflectance dataset applies to a dataset frame (DATASET.mcap --frame N)")
    law = None
    if args.reflectance not in (None, "estimate"):
        params = {"lunar_lambert_L": args.lunar_lambert_l} if args.reflectance == "lunar_lambert" else {}
        if args.minnaert_k is not None:
            params["minnaert_k"] = args.minnaert_k
        try:
            law = ReflectanceLaw(args.reflectance, **params)
        except ValueError as exc:
            raise ValueError(f"--reflectance {args.reflectance}: {exc}") from None
    return Photometry(law=law, psf_sigma_px=args.psf_sigma, profile_fit=args.profile_fit)


def _rotation(args: argparse.Namespace) -> np.ndarray | None:
    if args.body_rotation is not None and args.body_quat is not None:
        raise ValueError("give --body-rotation or --body-quat, not both")
    if args.body_quat is not None:
        return rotation_from_quat(np.asarray(args.body_quat, dtype=float), what="--body-quat").as_matrix()
    if args.body_rotation is None:
        return None
    R = np.asarray(args.body_rotation, dtype=float).reshape(3, 3)
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise ValueError("--body-rotation is not a rotation matrix (R Rᵀ ≠ I)")
    if np.linalg.det(R) < 0:
        raise ValueError("--body-rotation is a reflection (det R = −1), not a rotation")
    return R


IMAGE_ONLY = ("camera", "fx", "fy", "cx", "cy", "sun_dir", "body", "body_radii", "body_rotation", "body_quat", "gain", "saturation_dn",
              "zernike_size", "edge_blur", "lunar_lambert_l", "minnaert_k", "psf_sigma")
"""Flags that describe an image's geometry or the extraction's tuning: a dataset frame takes them from the
dataset and replay's stages, so they are refused with ``--frame``."""


def _dataset_frame(path: Path, index: int):
    """(reader, frame ``index``) of a dataset; ValueError naming the file and the frame when absent or unreadable."""
    import warnings

    from opnav.mcap_format import DatasetError, DatasetReader

    try:
        reader = DatasetReader(path)
    except DatasetError as exc:
        raise ValueError(str(exc)) from None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        last = -1
        for frame in reader:
            if frame.index == index:
                return reader, frame
            last = max(last, frame.index)
        bad = [sk for sk in reader.skipped if sk.index == index]
    if bad:
        raise ValueError(f"{path}: frame {index} is unreadable: {bad[0].reason}")
    raise ValueError(f"{path}: no frame {index} (its frames are 0–{last})" if last >= 0 else f"{path}: no readable frame")


def truth_fields(row) -> dict:
    """The ``truth`` object of a dataset frame's JSON: the measurement's errors against the frame's truth
    (``replay.harness.score_frame``'s row; null where a quantity does not exist)."""
    def val(x):
        a = np.asarray(x, dtype=float)
        return None if not np.all(np.isfinite(a)) else (a.tolist() if a.ndim else float(a))

    err = np.asarray(row.center_error_px, dtype=float)
    return {
        "center_px": val(row.center_true_px),
        "center_error_px": val(err),
        "center_error_norm_px": val(np.linalg.norm(err)),
        "apparent_radius_error_rad": val(row.radius_error_rad),
        "los_error_rad": val(row.los_error_rad),
        "range_m": val(row.range_true_m),
        "horizon_position_error_m": val(row.meas_position_error_m),
        "horizon_position_error_frac_range": val(np.linalg.norm(row.meas_position_error_m) / row.range_true_m),
        "horizon_position_error_rtn_m": val(row.meas_position_error_rtn_m),
        "horizon_position_sigma_rtn_m": val(row.meas_position_sigma_rtn_m),
        "center_nees": val(row.center_nees),
        "position_nees": val(row.meas_position_nees),
    }


def run_dataset_frame(args: argparse.Namespace) -> int:
    """``opnav measure DATASET.mcap --frame N``: replay's extraction and measurement of one frame, scored against its truth."""
    from replay.harness import score_frame
    from replay.replay_cmd import ReplayOptions, dataset_psf
    from replay.stages import build_pipeline

    given = [f"--{n.replace('_', '-')}" for n in IMAGE_ONLY if getattr(args, n) != (5 if n == "zernike_size" else None)]
    if given:
        return _error(f"{', '.join(given)} do not apply to a dataset frame: the dataset and replay's stages give them")
    if args.frame is None:
        return _error(f"{args.image} is a dataset: name the frame to measure with --frame N")
    if args.no_photometric and args.reflectance is not None:
        return _error("--reflectance does not apply with --no-photometric")
    try:
        reader, frame = _dataset_frame(args.image, args.frame)
        options = ReplayOptions(method=args.method, photometric=not args.no_photometric, reflectance=args.reflectance or "dataset",
                                profile_fit=args.profile_fit)
        pipeline, _ = build_pipeline(reader.info, options, psf=dataset_psf(reader, options))
    except ValueError as exc:
        return _error(str(exc))
    extraction = pipeline.extract(frame)
    measurement = pipeline.measure(frame, extraction, None)
    fields = {"dataset": str(args.image), "frame": frame.index, "t_ns": frame.t_ns,
              **measurement_fields(extraction, measurement, saturation_from="dataset metadata")}
    fields["photometric"] = extraction.limb_offsets is not None
    fields["truth"] = None
    if frame.truth is not None:
        fields["truth"] = truth_fields(score_frame(frame, measurement, None, status="", reason="", timings_ms={}))
    return _print(args, fields, extraction)


def _print(args: argparse.Namespace, fields: dict, result: ExtractionResult) -> int:
    if args.json:
        print(json.dumps(fields))
    else:
        for key, value in fields.items():
            print(f"{key}: {value}")
    if fields["status"] != "ok":
        print(f"opnav measure: {'extraction' if not result else 'measurement'} failed: {fields['status']}: {fields['reason']}", file=sys.stderr)
        return 1
    return 0


def run(args: argparse.Namespace) -> int:
    if args.image.suffix.lower() == ".mcap":
        return run_dataset_frame(args)
    if args.frame is not None:
        return _error(f"--frame applies to a dataset MCAP, not {args.image}")
    try:
        image = read_image(args.image)
    except ImageReadError as exc:
        return _error(str(exc))
    try:
        camera = _camera(args, image.shape)
        body = _body(args)
        R = _rotation(args)
        if args.gain is not None and not (np.isfinite(args.gain) and 0 < args.gain <= 1e6):
            raise ValueError(f"--gain must be a number of e-/DN in (0, 1e6], got {args.gain}")
        if args.saturation_dn is not None and not (np.isfinite(args.saturation_dn) and args.saturation_dn > 0):
            raise ValueError(f"--saturation-dn must be a finite positive number of DN, got {args.saturation_dn}")
        sun = None if args.sun_dir is None else np.asarray(args.sun_dir, dtype=float)
        if sun is not None:
            scale = np.max(np.abs(sun)) if np.all(np.isfinite(sun)) else np.nan
            if not scale > 0:
                raise ValueError(f"--sun-dir must be a finite non-zero vector, got {args.sun_dir}")
            sun = sun / scale / np.linalg.norm(sun / scale)  # a unit vector, whatever its given length
        photometry = _photometry(args)
        config = ExtractionConfig(method=args.method, zernike_size=args.zernike_size, edge_blur_px=args.edge_blur,
                                  saturation_dn=args.saturation_dn)
        if body is not None and R is None and len(set(body.radii_m)) > 1:
            raise ValueError(f"{body.name} is not a sphere (radii {', '.join(f'{r:g}' for r in body.radii_m)} m): give its "
                             "orientation with --body-quat X Y Z W or --body-rotation (R_cam_from_body)")
    except ValueError as exc:
        return _error(str(exc))
    horizon, note, law = None, "needs the body and the Sun direction", None
    if body is None:
        result = extract(image, camera, config, sun_dir_cam=sun, R_cam_from_body=R)
    else:
        fm = measure_image(0, image, camera, config, body=body, R_cam_from_body=R, sun_dir_cam=sun, photometry=photometry,
                           gain_e_per_dn=args.gain)
        result, horizon, note, law = fm.extraction, fm.measurement, fm.photometry, fm.law
    fields = measurement_fields(result, horizon, saturation_from="--saturation-dn")
    fields["photometric"] = result.limb_offsets is not None
    fields["photometric_note"] = note
    fields["reflectance"] = None if law is None else {"law": law.name, **law.parameters(),
                                                      **({"h_function": law.h_function} if law.h_function else {})}
    return _print(args, fields, result)
