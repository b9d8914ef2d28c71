"""Sun-side pseudo-edge removal (Du et al. 2016, eq. 10–11) plus the tests a real limb must pass.

A limb point's outward normal n̂ = −∇I/|∇I| (bright → dark) faces the Sun: the lit limb satisfies
n̂ · ŝ_img > 0 (eq. 10–11, with the paper's gradient taken bright → dark), where ŝ_img is the Sun
direction projected into the image *at that point*: for a ray p = (x, y, 1) and the camera-frame
Sun direction s, d/dε π(p + εs) ∝ (f_x (s_x − x s_z), f_y (s_y − y s_z)).  The terminator's
outward (dark-ward) normal points away from the Sun and fails the test; a margin ``cos_min``
drops the cusps where limb and terminator meet.

Eq. 11 alone lets texture edges and star edges through, so a candidate must also

- lie on the boundary band of the chosen blob's convex hull (within ``band_px`` of its outline;
  drops stars, interior texture, dark notches at the limb and a crescent's concave terminator),
- see background (below τ) at ``probe_px`` along its outward normal and lit body (above τ) at
  ``probe_px`` along the inward normal (drops texture edges whose dark side is still body or
  whose bright side is a small spot), and
- be farther than ``border_px`` from the image border (drops the straight cut of a body that
  leaves the field).

At small phase eq. 11 needs no special case.  For a Sun behind the camera (s_z < 0) ŝ_img points away
from v = (s_x/s_z, s_y/s_z), the image of the antisolar direction −s, which lies α from the body centre
(α: phase angle).  So v is inside the disk iff α < θ = asin(R/d), the apparent angular radius; then
every outward limb normal points away from v and the whole limb passes, with
min over the limb of n̂ · ŝ_img = √(1 − (α/θ)²) (narrow field; checked on the analytic limb conic).
That is the exact "whole limb lit" condition: a limb point lies 90° − θ from the body → camera
direction, so min p̂ · ŝ = cos(90° − θ + α) > 0 iff α < θ.  For α > θ the anti-Sun side of the outline
is terminator, r (1 − cos(α − θ)) px inside the limb (r: limb radius, px), and eq. 11 removes it (a
fixed "full below 10°" skip of eq. 11 kept it: docs/results/extraction.md).  ``cos_min`` also drops
the grazing, dim limb for α > θ √(1 − cos_min²) (0.98 θ at cos_min = 0.2).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from opnav.camera import Camera
from opnav.image.gradient import EdgeCandidates, bilinear
from opnav.limb.segmentation import Segmentation

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class PseudoEdgeRemoval:
    """Eq. 10–11: edge candidates kept (limb) and removed (terminator, texture, border cut).

    ``kept``/``removed``: (N,) bool masks over the candidates. ``sun_dir_px``: unit Sun direction
    projected into the image at the body (None when no Sun direction was given: then only the
    background/border tests apply). ``reason_counts``: removed points per cause.
    """

    kept: NDArray[np.bool_]
    removed: NDArray[np.bool_]
    sun_dir_px: F64 | None
    reason_counts: dict[str, int]


def sun_direction_px(camera: Camera, uv: F64, sun_dir_cam: F64) -> F64:
    """Unit image direction (N, 2) of the camera-frame Sun direction at pixels (N, 2) (ideal pinhole)."""
    s = np.asarray(sun_dir_cam, dtype=np.float64)
    x = (uv[:, 0] - camera.cx) / camera.fx
    y = (uv[:, 1] - camera.cy) / camera.fy
    d = np.stack([camera.fx * (s[0] - x * s[2]), camera.fy * (s[1] - y * s[2])], axis=1)
    return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)


def hull_band(seg: Segmentation, band_px: int) -> NDArray[np.bool_]:
    """Pixels of the image block ``seg.bbox`` within ``band_px`` (Chebyshev) of the outline of the blob's convex
    hull: dilated and not eroded by a (2 band_px + 1)² square (the band test of :func:`remove_pseudo_edges`), in one
    pass as the morphological gradient (dilation − erosion of the 0/1 hull: 1 exactly there)."""
    u0, v0, u1, v1 = seg.bbox
    mask8 = seg.hull[v0:v1, u0:u1].view(np.uint8)
    k = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * band_px + 1, 2 * band_px + 1))
    return cv2.morphologyEx(mask8, cv2.MORPH_GRADIENT, k).view(bool)


def remove_pseudo_edges(
    image: F64,
    camera: Camera,
    seg: Segmentation,
    edges: EdgeCandidates,
    *,
    sun_dir_cam: F64 | None,
    cos_min: float = 0.05,
    probe_px: float = 4.0,
    band_px: int = 3,
    border_px: int = 4,
    band: NDArray[np.bool_] | None = None,
) -> PseudoEdgeRemoval:
    """Classify edge candidates into limb (kept) and pseudo-edges (removed).

    Parameters
    ----------
    image : ndarray (H, W) float64, DN
    camera : Camera
    seg : Segmentation
    edges : EdgeCandidates
    sun_dir_cam : ndarray (3,) or None
        Direction from the body towards the Sun, camera frame. None: skip eq. 11.
    cos_min, probe_px, band_px, border_px
        See the module note.
    band : ndarray (block) bool, optional
        ``hull_band(seg, band_px)`` when the caller has it already (e.g. to find candidates only there).

    Returns
    -------
    PseudoEdgeRemoval with per-cause counts (``border``, ``off_blob``, ``sun_side``, ``texture``).
    """
    uv = edges.uv_px
    n = uv.shape[0]
    h, w = image.shape
    ui, vi = uv[:, 0].astype(np.intp), uv[:, 1].astype(np.intp)

    border = (ui < border_px) | (vi < border_px) | (ui >= w - border_px) | (vi >= h - border_px)

    u0, v0, u1, v1 = seg.bbox  # the band only matters inside the image block
    band = hull_band(seg, band_px) if band is None else band
    inside_block = (ui >= u0) & (ui < u1) & (vi >= v0) & (vi < v1)
    off_blob = ~inside_block
    off_blob[inside_block] = ~band[vi[inside_block] - v0, ui[inside_block] - u0]

    # the per-point tests below only on the candidates still in play (most candidates of a large,
    # textured body are interior texture, already off the band): the same masks and counts
    live = np.flatnonzero(~border & ~off_blob)
    uv_l = uv[live]
    outward = -np.stack([np.cos(edges.direction_rad[live]), np.sin(edges.direction_rad[live])], axis=1)
    sun_px = None
    sun_side = np.zeros(n, dtype=bool)
    if sun_dir_cam is not None:
        s_img = sun_direction_px(camera, uv_l, sun_dir_cam) if live.size else np.zeros((0, 2))
        sun_side[live] = np.einsum("ij,ij->i", outward, s_img) <= cos_min  # eq. 11 with a margin
        sun_px = sun_direction_px(camera, seg.blob_centroid_px[None], sun_dir_cam)[0]
    lit = live[~sun_side[live]]
    out_l = outward[~sun_side[live]]
    uv_l = uv[lit]
    outside = bilinear(image, uv_l[:, 0] + probe_px * out_l[:, 0], uv_l[:, 1] + probe_px * out_l[:, 1])
    inside = bilinear(image, uv_l[:, 0] - probe_px * out_l[:, 0], uv_l[:, 1] - probe_px * out_l[:, 1])
    texture = np.zeros(n, dtype=bool)
    texture[lit] = (outside >= seg.threshold_dn) | (inside < seg.threshold_dn)

    removed = border | off_blob | sun_side | texture
    counts = {
        "border": int(border.sum()),
        "off_blob": int((off_blob & ~border).sum()),
        "sun_side": int(sun_side.sum()),
        "texture": int(texture.sum()),
    }
    return PseudoEdgeRemoval(kept=~removed, removed=removed, sun_dir_px=sun_px, reason_counts=counts)
