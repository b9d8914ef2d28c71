"""The baseline a user tries first (method ``canny``): ``cv2.Canny`` on the whole image and
``cv2.fitEllipse`` on every edge pixel — no segmentation, no pseudo-edge removal, pixel-level points."""

from __future__ import annotations

import time

import cv2
import numpy as np
from numpy.typing import NDArray

from opnav.bodies import Body
from opnav.camera import Camera
from opnav.failure import Failure, FailureCode
from opnav.geometry import Ellipse, ellipse_to_conic
from opnav.image.noise import background_stats
from opnav.limb.conic_los import measure_from_conic
from opnav.limb.ellipse_fit import LimbFit, sampson_distance
from opnav.limb.points import limb_points, outward_normals
from opnav.limb.result import ExtractionResult
from opnav.limb.types import ExtractionConfig

F64 = NDArray[np.float64]

MAX_RMS_PX = 2.0
"""Largest RMS Sampson distance of the fit (px) that ``canny`` reports as ``ok``.  Its points are Canny's
edge pixels (integer positions ±0.5 px, ≈ 0.3 px RMS on a clean limb; ~1 px where the terminator is in the
fit); beyond 2 px the ellipse was fitted to more than the limb (stars, texture, noise edges — 220–590 px
on the real JPEGs of issue 13) and its centre and size mean nothing."""


def extract_canny(img: F64, camera: Camera, config: ExtractionConfig, body: Body | None, R_cam_from_body,
                  timings: dict[str, float], *, integer_dn: bool = False) -> ExtractionResult:
    """Gaussian 5×5 + Canny (Otsu-derived thresholds, ``config.canny_low``/``canny_high``) on the 8-bit-scaled
    validated image ``img``, then ``cv2.fitEllipse`` on every edge pixel and the conic's LOS/position.

    A fit with an RMS residual above :data:`MAX_RMS_PX` fails (``inconsistent``) with its points and fit.
    ``noise_dn`` is the background σ (at least the rounding noise 1/√12 DN when ``integer_dn``: a zero-floor
    or flat quantised sky has a MAD of 0)."""
    t0 = time.perf_counter()
    bg, sigma, bright = background_stats(img, quantum=1.0 if integer_dn else None)  # integer DN: exact level counts
    noise = max(sigma, 1.0 / np.sqrt(12.0)) if integer_dn else sigma
    if bright - bg <= config.threshold_k * sigma:
        return ExtractionResult.failed("canny", Failure(
            FailureCode.NO_BODY, f"no contrast above the background (background {bg:.6g} DN, noise {sigma:.3g} DN)"), timings)
    lo, hi = float(img.min()), float(img.max())
    u8 = np.clip((img - lo) * (255.0 / (hi - lo)), 0, 255).astype(np.uint8)
    u8 = cv2.GaussianBlur(u8, (5, 5), 1.0)
    otsu, _ = cv2.threshold(u8, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    edges = cv2.Canny(u8, config.canny_low * otsu, config.canny_high * otsu, L2gradient=True)
    v, u = np.nonzero(edges)
    uv = np.stack([u, v], axis=1).astype(np.float64)
    timings["edges"] = 1e3 * (time.perf_counter() - t0)
    if uv.shape[0] < 5:
        return ExtractionResult.failed("canny", Failure(
            FailureCode.TOO_FEW_POINTS, f"Canny found {uv.shape[0]} edge pixels, an ellipse needs 5"), timings)
    t0 = time.perf_counter()
    points = limb_points(camera, img, uv, outward_normals(img, uv), blur_px=np.nan, method="canny",
                         probe_px=config.dark_probe_px)
    timings["subpixel"] = 1e3 * (time.perf_counter() - t0)
    t0 = time.perf_counter()
    (cx, cy), (w, h), ang = cv2.fitEllipse(points.uv_ideal_px.astype(np.float32))
    timings["fit"] = 1e3 * (time.perf_counter() - t0)
    if not (np.isfinite([cx, cy, w, h]).all() and w > 0 and h > 0):
        return ExtractionResult.failed("canny", Failure(
            FailureCode.NOT_AN_ELLIPSE, "cv2.fitEllipse returned a degenerate ellipse"), timings, limb_points=points)
    a, b, theta = (w / 2, h / 2, np.radians(ang)) if w >= h else (h / 2, w / 2, np.radians(ang) + np.pi / 2)
    ell = Ellipse(np.array([cx, cy], dtype=np.float64), np.array([a, b], dtype=np.float64), float(np.mod(theta, np.pi)))
    conic = ellipse_to_conic(ell)
    r = sampson_distance(conic, points.uv_ideal_px)
    fit = LimbFit(conic, ell, np.ones(uv.shape[0], dtype=bool), float(np.sqrt(np.mean(r * r))), 0)
    if not fit.rms_residual_px <= MAX_RMS_PX:
        return ExtractionResult.failed("canny", Failure(
            FailureCode.INCONSISTENT, f"the ellipse fits the {uv.shape[0]} edge pixels with an RMS of {fit.rms_residual_px:.3g} px "
            f"(a limb gives ≲ 1 px, the limit is {MAX_RMS_PX:g} px): it was fitted to more than the limb"), timings,
            limb_points=points, fit=fit, noise_dn=noise)  # fmt: skip
    t0 = time.perf_counter()
    meas = measure_from_conic(conic, camera, radii_m=None if body is None else body.radii_m, R_cam_from_body=R_cam_from_body)
    timings["measure"] = 1e3 * (time.perf_counter() - t0)
    return ExtractionResult(method="canny", status="ok", reason="", limb_points=points, fit=fit, measurement=meas, timings_ms=timings,
                            noise_dn=noise)


__all__ = ["extract_canny"]
