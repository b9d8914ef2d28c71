"""Limb points that see saturated pixels: flagged, counted, and with ``saturated_points="drop"`` left out of the fit.

A clipped limb is not the blurred edge the sub-pixel operators assume: the profile is cut at the saturation level, so
the edge looks sharper than the PSF and sits where the blurred radiance crosses a fraction of the clip level, outward
of the geometric limb (16× over full well, PSF σ 0.8 px: +1.6 px; ``scripts/bench_saturation.py``).  A point is
affected when a saturated pixel (``opnav.image.saturation`` eq. S1) lies in its operator's window: the
``zernike_size`` mask of ``du`` (and its profile refinement), the 5×5 patches of ``mortari``, zhang's 9-sample lines.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from opnav.bodies import Body
from opnav.camera import Camera
from opnav.image.saturation import near_saturation, saturation_of
from opnav.limb.ellipse_fit import MIN_FIT_POINTS
from opnav.limb.fit import fit_limb
from opnav.limb.points import LimbPoints
from opnav.limb.result import ExtractionResult
from opnav.limb.types import ExtractionConfig

ZHANG_HALF_PX = 4
"""Reach of zhang's 9-sample energy-deviation lines (``opnav.limb.zhang.edges.subpixel_edges``), px."""
DROP_MIN_FRACTION = 0.3
"""With ``saturated_points="drop"``, the affected points are dropped only when at least this fraction of the points
(and ``MIN_FIT_POINTS``) remains; otherwise all are kept, flagged (a short unclipped arc fits worse than the whole
clipped limb the photometric correction models)."""


def window_half_px(config: ExtractionConfig) -> int:
    """Half-size (px) of the square a limb point's operator reads around its pixel."""
    if config.method == "zhang":
        return ZHANG_HALF_PX
    if config.method in ("mortari", "canny"):
        return 2
    return config.zernike_size // 2


def touches_saturation(image: NDArray, uv_px: NDArray, threshold_dn: float, half_px: int) -> NDArray[np.bool_]:
    """(N,) whether the (2h+1)² window around each point's pixel ``rint(uv_px)`` holds a pixel ≥ ``threshold_dn``."""
    n = uv_px.shape[0]
    if n == 0 or not np.isfinite(threshold_dn):
        return np.zeros(n, dtype=bool)
    h, w = image.shape
    ij = np.rint(uv_px).astype(np.intp)
    u0, v0 = max(int(ij[:, 0].min()) - half_px, 0), max(int(ij[:, 1].min()) - half_px, 0)
    u1, v1 = min(int(ij[:, 0].max()) + half_px + 1, w), min(int(ij[:, 1].max()) + half_px + 1, h)
    near = near_saturation(image[v0:v1, u0:u1], threshold_dn, grow_px=half_px)
    cu, cv = np.clip(ij[:, 0], u0, u1 - 1) - u0, np.clip(ij[:, 1], v0, v1 - 1) - v0
    return near[cv, cu]


def _subset(points: LimbPoints, keep: NDArray[np.bool_]) -> LimbPoints:
    return LimbPoints(points.uv_px[keep], points.uv_ideal_px[keep], points.normal[keep], points.step_dn[keep],
                      points.blur_px[keep], points.method, None if points.saturated is None else points.saturated[keep])


def assess_saturation(result: ExtractionResult, image: NDArray, camera: Camera, config: ExtractionConfig, *,
                      body: Body | None, R_cam_from_body, integer_dn: bool) -> ExtractionResult:
    """``result`` with its :class:`~opnav.image.saturation.Saturation` (level given by ``config.saturation_dn`` or
    detected on the segmented body) and its limb points flagged (``LimbPoints.saturated``); with
    ``config.saturated_points == "drop"`` and enough unaffected points (:data:`DROP_MIN_FRACTION`), the limb fitted
    again without the affected ones; with ``"ignore"`` ``result`` as it is."""
    seg, pts = result.segmentation, result.limb_points
    if config.saturated_points == "ignore" or (seg is None and pts is None):
        return result
    img = np.asarray(image)
    if seg is not None:
        u0, v0, u1, v1 = seg.bbox
        region, mask = (slice(v0, v1), slice(u0, u1)), seg.mask
    else:
        region, mask = None, None
    sat = saturation_of(img, region, mask, level_dn=config.saturation_dn, noise_dn=result.noise_dn, integer_dn=integer_dn)
    if pts is None:
        return replace(result, saturation=sat)
    flags = touches_saturation(img, pts.uv_px, sat.threshold_dn, window_half_px(config))
    pts = replace(pts, saturated=flags)
    n = int(flags.sum())
    sat = replace(sat, n_points=n)
    keep = ~flags
    if config.saturated_points == "drop" and result and n and keep.sum() >= max(MIN_FIT_POINTS, DROP_MIN_FRACTION * flags.size):
        stages = {"segmentation": seg, "edges": result.edges, "pseudo_edges": result.pseudo_edges, "noise_dn": result.noise_dn}
        refit = fit_limb(result.method, camera, config, body, R_cam_from_body, _subset(pts, keep), dict(result.timings_ms), stages)
        if refit:
            return replace(refit, saturation=replace(sat, n_dropped=n))
    return replace(result, limb_points=pts, saturation=sat)


__all__ = ["DROP_MIN_FRACTION", "assess_saturation", "touches_saturation", "window_half_px"]
