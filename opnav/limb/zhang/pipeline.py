"""Synchronous star-centroid and limb extraction of Zhang, Jiang, Zhang & Lu (2019), IEEE Access 7.

One image, stars and limb from the same ring-filtered image (eq. 6–7):

- stars — :func:`detect_stars` (``opnav.stars.detect``): point-like features by the SDD (eq. 8–10)
  and the specific area T_s, centroids by the 1-D energy deviation (eq. 11–24), with covariance;
- limb — method ``zhang`` of :func:`opnav.limb.extraction.extract` (:func:`extract_zhang`): line-like
  features by the SDD and T_c, the lit arc by P9/P10, sub-pixel edges by the energy deviation of
  the differences with the quadratic correction (eq. 25–34, ``opnav.limb.zhang.edges``), then the same
  MSAC / shape-constrained fit / LOS path as ``du``; its edge-noise model is ``opnav.measure.noise_models.ZHANG_NOISE``.

Stars and limb are kept apart by the classification itself (P1 of a limb candidate must be
line-like, a star's peak is point-like; a star's window must be flat sky) and by dropping limb
candidates next to the stars detected in the body's block.  Measured: ``docs/results/zhang.md``.
"""

from __future__ import annotations

import time

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from opnav.failure import Failure, FailureCode
from opnav.image.gradient import EdgeCandidates
from opnav.limb.ellipse_fit import MIN_FIT_POINTS
from opnav.limb.fit import fit_limb
from opnav.limb.points import limb_points, outward_normals
from opnav.limb.pseudo_edge import hull_band, remove_pseudo_edges
from opnav.limb.result import ExtractionResult
from opnav.limb.segmentation import segment
from opnav.limb.zhang.edges import limb_edge_pixels, subpixel_edges
from opnav.stars.detect import StarOptions, detect_stars, repair_hot_pixels

__all__ = ["extract_zhang"]

F64 = NDArray[np.float64]


def _far_from(uv: F64, shape: tuple[int, int], clearance_px: float) -> NDArray[np.bool_]:
    """Pixels where no star peak can matter to the limb candidates ``uv``: a star is measured ≤ √2·max_offset
    from its peak and dropped by a brighter one within merge_px, so only peaks within clearance + merge_px +
    2√2·max_offset of a candidate decide which stars lie within ``clearance_px`` of one (square, a superset)."""
    o = StarOptions()
    r = int(np.ceil(clearance_px + o.merge_px + 2.0 * np.sqrt(2.0) * o.max_offset_px)) + 1
    near = np.zeros(shape, dtype=np.uint8)
    near[uv[:, 1].astype(np.intp), uv[:, 0].astype(np.intp)] = 1
    return cv2.dilate(near, np.ones((2 * r + 1, 2 * r + 1), np.uint8)) == 0


def extract_zhang(img: F64, camera, config, *, sun_dir_cam=None, body=None, R_cam_from_body=None, expected=None,
                  integer_dn: bool = False, timings: dict[str, float] | None = None) -> ExtractionResult:
    """Method ``zhang`` of :func:`opnav.limb.extraction.extract` (options ``config.zhang``): Zhang et al.'s edge classification and
    1-D energy-deviation sub-pixel limb, then the same fit and measurement path as ``du``.

    Stages: segmentation (``opnav.limb.segmentation``, picks the target body and its block) → hot-pixel
    repair → ring filter + SDD limb classification (:func:`limb_edge_pixels`) → stars in the block
    (:func:`detect_stars`) and the candidates near them dropped → Du's pseudo-edge tests
    (``opnav.limb.pseudo_edge``: Sun side, hull band, border) → :func:`subpixel_edges` → MSAC ellipse,
    shape-constrained refit with a body, LOS/position (``opnav.limb.fit.fit_limb``).

    ``img`` is the validated image in its own dtype (segmentation counts an integer image's exact levels); the
    later stages work on a float64 copy of it, into which the hot pixels repaired in the body's block are
    written (the caller's image is never touched).  ``integer_dn``: the input was integer (noise floor 1/√12 DN).
    Returns an ``ExtractionResult`` (failures as values, like every method).
    """
    options = config.zhang
    timings = {} if timings is None else timings
    method = "zhang"
    t0 = time.perf_counter()
    seg = segment(img, config, expected=expected)
    timings["segmentation"] = 1e3 * (time.perf_counter() - t0)
    if not seg:
        return ExtractionResult.failed(method, seg, timings)
    img = img.astype(np.float64)  # our own copy: the repaired hot pixels go into it
    noise = max(seg.noise_dn, 1.0 / np.sqrt(12.0)) if integer_dn else seg.noise_dn
    if not noise > 0:
        return ExtractionResult.failed(method, Failure(
            FailureCode.NO_BODY, "the background has no measurable noise (synthetic image without noise?)"), timings,
            segmentation=seg)
    u0, v0, u1, v1 = seg.bbox
    t0 = time.perf_counter()
    block, repaired = repair_hot_pixels(img[v0:v1, u0:u1], noise)
    band = hull_band(seg, 3 + seg.scale)  # pseudo_edge's band, 1 px wider
    uv_b, theta, strength, thr = limb_edge_pixels(
        block, noise_dn=noise, sky_dn=seg.background_dn, frac=config.gradient_threshold, noise_k=config.gradient_noise_k,
        search_mask=band, options=options)
    stars = detect_stars(block, noise_dn=noise, exclude_mask=_far_from(uv_b, block.shape, options.star_clearance_px))
    if len(stars) and uv_b.shape[0]:
        near, _ = cKDTree(stars.uv_px).query(uv_b, distance_upper_bound=options.star_clearance_px)
        keep = ~np.isfinite(near)
        uv_b, theta, strength = uv_b[keep], theta[keep], strength[keep]
    edges = EdgeCandidates(uv_px=uv_b + np.array([u0, v0], dtype=np.float64), magnitude=strength, direction_rad=theta,
                           threshold=thr)
    timings["edges"] = 1e3 * (time.perf_counter() - t0)
    t0 = time.perf_counter()
    full = img  # the float64 copy: the repaired block goes into it, no second full-image copy
    full[v0:v1, u0:u1][repaired] = block[repaired]
    pseudo = remove_pseudo_edges(
        full, camera, seg, edges, sun_dir_cam=sun_dir_cam, cos_min=config.sun_cos_min, probe_px=config.dark_probe_px,
        band_px=2 + seg.scale, border_px=6,
    )
    timings["pseudo_edges"] = 1e3 * (time.perf_counter() - t0)
    stages = {"segmentation": seg, "edges": edges, "pseudo_edges": pseudo, "noise_dn": noise}
    uv_int = edges.uv_px[pseudo.kept]
    if uv_int.shape[0] < MIN_FIT_POINTS:
        return ExtractionResult.failed(method, Failure(
            FailureCode.TOO_FEW_POINTS,
            f"{uv_int.shape[0]} limb edge points after pseudo-edge removal, the fit needs {MIN_FIT_POINTS}"), timings, **stages)
    t0 = time.perf_counter()
    uv, blur, valid = subpixel_edges(full, uv_int, edges.direction_rad[pseudo.kept], max_offset_px=config.max_offset_px)
    uv, uv_int = uv[valid], uv_int[valid]
    normal = outward_normals(full, uv_int)
    sigma = float(np.median(blur[valid])) if valid.any() else 0.0
    points = limb_points(camera, full, uv, normal, blur_px=sigma, method=method, probe_px=config.dark_probe_px)
    timings["subpixel"] = 1e3 * (time.perf_counter() - t0)
    return fit_limb(method, camera, config, body, R_cam_from_body, points, timings, stages)
