"""The fit every method ends with: limb points → ellipse → (with a known body) the body's exact limb → LOS.

    MSAC ellipse (Du et al. 2016, eq. 26–36; ``opnav.limb.ellipse_fit``; with a body its Levenberg–Marquardt
       refinement only to 1e-5 relative: it seeds the body-constrained refit's inliers and start, the refit replaces it)
    →  with a body: refit of the inliers as the exact limb conic of the known ellipsoid at an unknown
       position (3 unknowns instead of 5; ``opnav.limb.conic_los.fit_position``)
    →  when a short arc's general conic is not an ellipse: the same refit seeded from a RANSAC circle
       (``opnav.limb.circle_fit``; centre → line of sight, radius → range)
    →  perspective-exact LOS / position from the conic (``opnav.limb.conic_los.measure_from_conic``).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from opnav.bodies import Body
from opnav.camera import Camera
from opnav.failure import Failure, FailureCode
from opnav.geometry import conic_to_ellipse, limb_conic
from opnav.limb.circle_fit import ransac_circle
from opnav.limb.conic_los import ConicMeasurement, fit_position, measure_from_conic
from opnav.limb.ellipse_fit import MIN_FIT_POINTS, LimbFit, msac_ellipse, sampson_distance
from opnav.limb.points import LimbPoints
from opnav.limb.result import ExtractionResult
from opnav.limb.types import ExtractionConfig

SEED_REFINE_TOL = 1e-5
"""Relative tolerance of the free ellipse's Levenberg–Marquardt refinement where the body-constrained refit follows
(1e-8 otherwise): it only picks that refit's inliers and start; 16 instead of 22 evaluations on a textured limb,
the same centres to 1e-4 px (docs/results/extraction.md, session 9 fit stage)."""


def fit_limb(method: str, camera: Camera, config: ExtractionConfig, body: Body | None, R_cam_from_body,
             points: LimbPoints, timings: dict[str, float], stages: dict) -> ExtractionResult:
    """Fit the limb ``points`` and measure the body: the last stages of every method.

    ``stages`` are the earlier stage records (keyword arguments of :class:`ExtractionResult`);
    ``timings`` gains ``fit`` and ``measure``, ms.  Returns the finished result or a failed one.
    """
    t0 = time.perf_counter()
    constrained = body is not None and config.shape_constrained_fit
    fit = msac_ellipse(points.uv_ideal_px, iterations=config.msac_iterations, threshold_px=config.msac_threshold_px,
                       seed=config.seed, refine_tol=SEED_REFINE_TOL if constrained else 1e-8)
    timings["fit"] = 1e3 * (time.perf_counter() - t0)
    if not fit and fit.code is FailureCode.NOT_AN_ELLIPSE and constrained:
        return _constrained_from_circle(method, camera, config, body, R_cam_from_body, points, fit, timings, stages)
    if not fit:
        return ExtractionResult.failed(method, fit, timings, limb_points=points, **stages)
    t0 = time.perf_counter()
    meas = measure_from_conic(
        fit.conic,
        camera,
        radii_m=None if body is None else body.radii_m,
        R_cam_from_body=R_cam_from_body,
    )
    if constrained:
        refit = _shape_constrained(camera, config, body, R_cam_from_body, points, fit.inliers, meas.position_cam_m, fit.n_iterations)
        if refit is not None:
            fit, meas = refit
    timings["measure"] = 1e3 * (time.perf_counter() - t0)
    return ExtractionResult(
        method=method, status="ok", reason="", limb_points=points, fit=fit, measurement=meas, timings_ms=timings, **stages
    )


def refit_limb(result: ExtractionResult, camera: Camera, config: ExtractionConfig, body: Body | None, R_cam_from_body,
               points: LimbPoints, timings: dict[str, float]) -> ExtractionResult:
    """The limb of ``points`` — ``result``'s points moved by a fraction of a pixel (the photometric correction) —
    fitted again from ``result``'s inliers and position (its ``saturation`` kept): with a body, the body-constrained refit alone (no new
    MSAC draw: the moved points keep their consensus); otherwise, or when that gives no limb, :func:`fit_limb`."""
    stages = {"segmentation": result.segmentation, "edges": result.edges, "pseudo_edges": result.pseudo_edges,
              "noise_dn": result.noise_dn}
    r0 = None if result.measurement is None else result.measurement.position_cam_m
    if body is None or not config.shape_constrained_fit or r0 is None or result.fit is None:
        return replace(fit_limb(result.method, camera, config, body, R_cam_from_body, points, timings, stages), saturation=result.saturation)
    t0 = time.perf_counter()
    refit = _shape_constrained(camera, config, body, R_cam_from_body, points, result.fit.inliers, r0, result.fit.n_iterations)
    timings["refit"] = 1e3 * (time.perf_counter() - t0)
    if refit is None:
        return replace(fit_limb(result.method, camera, config, body, R_cam_from_body, points, timings, stages), saturation=result.saturation)
    fit, meas = refit
    return ExtractionResult(method=result.method, status="ok", reason="", limb_points=points, fit=fit, measurement=meas,
                            timings_ms=timings, saturation=result.saturation, **stages)


def _constrained_from_circle(method, camera, config, body, R_cam_from_body, points, failure: Failure, timings,
                             stages) -> ExtractionResult:
    """The general conic of a short arc is not an ellipse: seed the body-constrained limb fit from a
    RANSAC circle of the points instead (centre → line of sight, radius → range), then refit as
    :func:`_shape_constrained` does; fails with the conic's ``failure`` when that gives no limb."""
    t0 = time.perf_counter()
    rc = ransac_circle(points.uv_ideal_px, n_tests=config.msac_iterations, d_min_px=config.circle_threshold_px)
    if not rc or rc.inliers.sum() < MIN_FIT_POINTS:
        return ExtractionResult.failed(method, failure, timings, limb_points=points, **stages)
    c = rc.circle
    los = camera.K_inv @ np.array([c.center_px[0], c.center_px[1], 1.0])
    r0 = los / np.linalg.norm(los) * body.mean_radius_m / np.sin(np.arctan(c.radius_px / camera.fx))
    refit = _shape_constrained(camera, config, body, R_cam_from_body, points, rc.inliers, r0, rc.n_tests)
    timings["fit"] += 1e3 * (time.perf_counter() - t0)
    if refit is None:
        return ExtractionResult.failed(method, failure, timings, limb_points=points, **stages)
    fit, meas = refit
    return ExtractionResult(
        method=method, status="ok", reason="", limb_points=points, fit=fit, measurement=meas, timings_ms=timings, **stages
    )


def _shape_constrained(camera, config, body, R_cam_from_body, points, inliers, r,
                       n_iterations) -> tuple[LimbFit, ConicMeasurement] | None:
    """Refit the ``inliers`` as the exact limb of the known ellipsoid from the position ``r`` (m; 3 unknowns,
    ``conic_los.fit_position``), re-select inliers at the MSAC threshold once, and return the new fit and
    measurement, or None when fewer than ``MIN_FIT_POINTS`` inliers are left or the fitted limb is not an ellipse."""
    R = np.eye(3) if R_cam_from_body is None else np.asarray(R_cam_from_body, dtype=np.float64)
    A = body.shape_matrix(R)
    uv = points.uv_ideal_px
    for _ in range(2):
        r = fit_position(uv[inliers], camera, body.radii_m, R, r)
        conic = limb_conic(camera, A, r)
        d = sampson_distance(conic, uv)
        selected = np.abs(d) < config.msac_threshold_px
        unchanged = np.array_equal(selected, inliers)
        inliers = selected
        if inliers.sum() < MIN_FIT_POINTS:
            return None
        if unchanged:  # refitting the same points from their optimum would not move it
            break
    try:
        ellipse = conic_to_ellipse(conic)
    except ValueError:  # the fit converged to a position whose limb is not an ellipse: no limb
        return None
    rms = float(np.sqrt(np.mean(d[inliers] ** 2)))
    new_fit = LimbFit(conic=conic, ellipse=ellipse, inliers=inliers, rms_residual_px=rms, n_iterations=n_iterations)
    return new_fit, measure_from_conic(conic, camera, radii_m=body.radii_m, R_cam_from_body=R)


__all__ = ["fit_limb", "refit_limb"]
