"""Fast photometric limb-offset model: where each method's edge operator puts a blurred, limb-darkened
(or limb-brightened) edge relative to the geometric limb, from 1-D limb profiles.

The intensity edge is not the geometric limb.  Inside the limb of a body of apparent curvature radius
R (px), a point x px inward has, to first order in the body's angular size (orthographic osculating
sphere at the limb point),

    ρ = 1 − x/R,   μ = cos e = √(1 − ρ²),   μ₀ = cos i = ρ (N·s) + μ (ℓ·s),   cos α = ℓ·s           (P1)

with N the 3-D surface normal at the limb (⊥ the line of sight, along the image normal n̂), ℓ the
unit vector towards the camera and s towards the Sun.  The radiance across the limb is then the 1-D
profile I(x) = f(μ₀(x), μ(x), α) of the reflectance law f (``opnav.photometry``): a bright rim narrower
than the PSF for Lommel–Seeliger-like laws (f → 2μ₀/μ₀ as μ → 0), a soft shoulder for Lambert.
The PSF spreads it: B(t) = (I ⊗ g_σ)(t) along the normal (t = signed distance outside the limb, px),
evaluated at t + σ²/(2R), the first-order shift of a blurred arc's level curves towards its centre.

Prediction (per frame, ``K`` limb azimuths, no 2-D render of the frame): for each azimuth φ_k of the
extracted arc the local geometry (N·s, ℓ·s, R) comes from the fitted limb conic, the camera and the
Sun direction; a small tile with an arc of radius R through its centre (at the sub-pixel phase the limb has there,
"Pixel phases" below) is integrated over its pixels (S×S midpoint rule on the smooth B), the
tiles are laid side by side, and the method's *own* sub-pixel stage (e.g.
``opnav.limb.du.pipeline.subpixel_points``: Zernike eq. 12–25 + the blurred-step fit) runs on the
method's own candidate pixels of that mosaic.  The offsets of the tiles' refined points from their known
arcs, each point at its own azimuth on its arc (a tile's ≈ 7–12 points span the pixel phases), give δ(φ) through a
smoothing polynomial (:func:`_smooth`);
the real points are moved inward by δ(φᵢ) n̂ᵢ (``opnav.limb.points.correct_limb_points``), φᵢ and n̂ᵢ the fitted
limb's normal at each point (the tiles' offsets are measured along their arcs' normals), not the operator's own.

Pixel phases.  The operators' sub-pixel estimates err by 0.005–0.02 px with where the edge lies in its pixel (the
first harmonic of that error in the edge's pixel phase, measured on this project's renderer).  Over a whole limb this
cancels, but where a large limb's normal runs along a pixel axis the phase hardly moves along the arc, and a stretch of
real points keeps one sign.  The tiles therefore take the real limb's sub-pixel phases (:func:`_limb_phases`): a first,
coarse correction (``MIN_TILES`` tiles at golden-ratio phases) gives the geometric limb (:func:`_corrected_limb`); each
tile's arc is then placed at the pixel phase that limb has at an azimuth drawn, by a golden-ratio sequence, from the
tile's own share of the arc, so that the tiles sample the phases of the real points they stand for (a tile at the phase
of its centre alone stands for a stationary stretch of arc by one phase, and took a 300 px border-cut disk 0.0018 →
0.0049 px off).
Saturation.  A sensor clips each pixel at its saturation level L (DN); with the body's brightness scale A (DN per
unit radiance factor, from the unsaturated lit disk) and the sky b, a tile pixel's value is min(B̄, (L − b)/A),
B̄ the pixel-averaged profile (eq. P2): the clipped edge looks sharper than the PSF and lies outward of where the
unclipped one would, and the same operators on the clipped tiles see that.  When no lit pixel is left unsaturated
to give A, c is fitted to the edge's profile across the limb with the PSF known (eq. P3, :func:`estimate_clip`); with
c known and the PSF not, the PSF is fitted to that profile the same way (:func:`estimate_clipped_psf`: the clipped
edge's width no longer tells it).

What the model leaves out, and the covariance must carry: albedo variation within the PSF of the
limb, the law's parameter error, the PSF's shape beyond a Gaussian, the osculating-sphere
approximation on strongly triaxial bodies (all measured in ``docs/results/photometric.md``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.fft import irfft, next_fast_len, rfft
from scipy.optimize import minimize_scalar

from opnav.bodies import Body
from opnav.camera import Camera
from opnav.failure import Failure, FailureCode
from opnav.geometry import Ellipse
from opnav.image.gradient import bilinear, edge_candidates
from opnav.image.patches import gather_patches
from opnav.limb.du.pipeline import subpixel_points
from opnav.limb.du.zernike import SIGMA_GRID_PX, estimate_blur_px, step_model
from opnav.limb.edge_profile import refine_edges
from opnav.limb.fit import refit_limb
from opnav.limb.points import (
    LimbOffsetProfile,
    LimbPoints,
    correct_limb_points,
    distorted_pixels,
    ellipse_normals,
    unwrap_arc,
)
from opnav.limb.result import ExtractionResult
from opnav.limb.types import ExtractionConfig
from opnav.limb.zhang.edges import limb_edge_pixels, subpixel_edges
from opnav.photometry import ReflectanceLaw

F64 = NDArray[np.float64]
Radiance = Callable[[F64, F64, F64], F64]
"""A reflectance law as f(μ₀, μ, α) → radiance factor (vectorised; 0 where unlit)."""

MODEL_METHODS = ("du", "du-poly", "du-gauss", "mortari", "zhang")
"""Methods whose sub-pixel stage the model runs on its tiles (``canny`` gives pixel-level points: no model)."""
PHASE_MATCHED_METHODS = ("du", "zhang")
"""Methods whose tiles take the limb's own pixel phases by default (:func:`correct`, module note "Pixel phases"): on the
independent renderer (``scripts/bench_transfer.py --seeds 4``) ``zhang``'s median centre error went 12.6 → 10.2× the
CRLB with them, while ``mortari``'s, whose points are samples of its fitted sigmoid curve rather than one estimate per
pixel, went 4.3 → 5.6× (its 12 px Lambert disk 0.08 → 0.23 px); ``du-poly`` and ``du-gauss`` are not measured."""

TILE_PX = 21
"""Side of one tile, px: the arc's central ±5 px plus the widest operator's reach (zhang's 9-sample lines, ±4 px)."""
CORE_PX = 5.0
"""Refined points farther than this from a tile's centre are not used (they see the tile's border)."""
EXTENT_PX = 10.0
"""Depth of the profile inside the limb, px: every pixel the operators read (core ± mask ± box) lies within it;
deeper pixels take the value at this depth."""
MAX_TILE_CONTRAST = 2.0
"""A tile's brightest pixel is at most this many times the scale it is divided by (:func:`_tiles`): the limb tiles of
disks and gibbous bodies peak at 1.2–1.6 times their centre's brightness σ + 2 px inside and keep that scale."""
PROFILE_STEP_PX = 0.04
"""Grid step of the blurred 1-D profile B(t), px (B is smooth: linear interpolation errs < 1e-4 of the step)."""
SMOOTH_DEGREE = 6
"""Largest degree of the polynomial in φ the tiles' points are smoothed with (:func:`_smooth`)."""
ZHANG_NOISE_FRACTION = 1e-2
"""Noise level, as a fraction of the noise-free tiles' peak, given to Zhang's edge classification on them (its
sky test τ_bg = k·noise needs a non-zero noise; 1e-2 is an image with SNR 100 at the lit limb; the simulator's
scenes give the same offsets over 1e-3–3e-2, docs/results/photometric.md)."""
TILE_OUTLIER_PX = 0.2
"""A tile's offset farther than this from the median of it and its neighbours is dropped, px."""
EDGE_PIXEL_REACH_PX = 1.0
"""A tile's candidate pixel is kept within ``max_offset_px`` plus this of the tile's arc, px (the pixel grid's half
diagonal, rounded up): farther ones are another edge (a crescent's terminator), not the limb."""
POINT_OUTLIER_PX = 0.2
"""A tile's point farther than this from the median of its tile's points is left out of the tile's mean, px (a point
whose operator window reached the tile's seam)."""
MIN_TILES, POINTS_PER_TILE = 8, 3
"""Tiles along an arc: one per this many points, at least this many (up to ``n_azimuths``).  A short arc (a small
disk) needs them: the offset rises steeply towards the cusps and the smoothing degree is a third of the tiles.  On 72
small disks of this project's renderer (radius 12–25 px, PSF 0.8–1.5 px, Lambert, Lommel–Seeliger, lunar-Lambert,
phase 30–60°, noise-free) the corrected centre error's RMS fell 0.31 → 0.13 px and its 90th percentile 0.55 → 0.18 px
against one tile per 6 points, at least 4 (docs/results/photometric.md)."""
PSF_AZIMUTHS = 16
"""Tiles of the PSF search (:func:`estimate_psf`).  The edge width varies little along the limb, but each tile's pixel
phases move the mosaic's width estimate: with 8 tiles a Lambert disk at zero phase (true σ 1 px, whose solve is the
most sensitive) solved 0.96–1.05 px as the tiles moved by a fraction of a degree, with 16 1.00–1.02 px."""
SATURATED_STARTS = 3
"""Times :func:`estimate_psf` shrinks its first σ by 0.7 while the model's edge width is at the end of the width
estimate's table (the secant needs a slope)."""
CLIPPED_REACH_PX = 1.5
"""A clipped edge lies this much farther outward than ``ExtractionConfig.max_offset_px`` allows a tile's offset
(eq. P2: ≈ σ Φ⁻¹(1 − 1/2r) at r× over the level, 1.6 px at 16× for σ = 0.8 px)."""
CLIP_PROFILE_PX = np.arange(-3.0, 4.01, 0.25)
CLIP_PROFILE_PX.setflags(write=False)
"""Samples along the normal (px from a limb point, + outward) of the edge profile :func:`estimate_clip` matches."""
CLIPPED_PSF_SEARCH_PX = (0.2, 3.0)
"""Range of the PSF σ searched by :func:`estimate_clipped_psf`, px."""
CLIP_SEARCH = (0.01, 3.0)
"""Range of the clip c searched by :func:`estimate_clip`, radiance-factor units at unit albedo (a limb of radiance
factor ≈ 1 up to 100× over its saturation level)."""
PROFILE_NODES = 200
"""Quadrature nodes of the blur integral over the depth x (midpoint rule in u, x = X u²)."""
GOLDEN = 0.6180339887498949
"""The golden ratio's fractional part: the low-discrepancy sequence of the tiles' default phases and of the azimuths
:func:`_limb_phases` draws."""


@dataclass(frozen=True)
class LimbGeometry:
    """Local photometric geometry of K limb azimuths (arrays of shape (K,)).

    ``phi_rad``: outward image-normal angle atan2(n_v, n_u).  ``cos_limb_sun``: N·s, the incidence cosine
    at the limb itself.  ``cos_phase``: ℓ·s = cos α.  ``radius_px``: the limb's curvature radius there.
    ``section_radius_px``: the curvature radius of the body's section through the line of sight and the image normal,
    px, the R of eq. P1's ρ = 1 − x/R (``radius_px`` on a sphere; :func:`limb_geometry` with a :class:`BodyView`).
    """

    phi_rad: F64
    cos_limb_sun: F64
    cos_phase: F64
    radius_px: F64
    section_radius_px: F64


@dataclass(frozen=True)
class BodyView:
    """A triaxial body as the camera sees it: its quadric ``A`` (3, 3), (x − r)ᵀ A (x − r) = 1, and centre ``r_m`` (3,),
    camera frame, m (:func:`body_view`)."""

    A: F64
    r_m: F64


def body_view(result: ExtractionResult, body: Body | None, R_cam_from_body) -> BodyView | None:
    """The :class:`BodyView` of a non-spherical ``body`` at ``result``'s fitted position (``measurement.position_cam_m``,
    with the body-to-camera rotation ``R_cam_from_body``); None for a sphere (eq. P1 then holds as it is) or without
    them."""
    if body is None or R_cam_from_body is None or result.measurement is None or result.measurement.position_cam_m is None:
        return None
    radii = np.asarray(body.radii_m, dtype=np.float64)
    if np.ptp(radii) <= 1e-9 * radii.max():
        return None
    R = np.asarray(R_cam_from_body, dtype=np.float64)
    return BodyView(R @ np.diag(radii**-2.0) @ R.T, np.asarray(result.measurement.position_cam_m, dtype=np.float64))


def section_radius_ratio(los: F64, view: BodyView) -> F64:
    """R_s / R (K,): the curvature radius of the body's section along each line of sight ``los`` (K, 3, unit) at its limb
    point over that of the apparent contour there.

    Koenderink's theorem (Koenderink 1984, "What does the occluding contour tell us about solid shape?", Perception
    13, 321–330): the Gaussian curvature K at a contour point is the product of the contour's apparent curvature and the
    normal curvature κ_l of the surface along the line of sight, so R_s / R = κ_app / κ_l = K / κ_l².  On the quadric
    with q = x − r at the limb point (qᵀAq = 1), K = det A / |Aq|⁴ and κ_l = lᵀAl / |Aq|, so R_s / R =
    det A / (|Aq|² (lᵀAl)²): 1 on a sphere.  The limb point is the ray's point closest to tangency, t = lᵀAr / lᵀAl,
    scaled onto the surface from the centre."""
    A, r = view.A, view.r_m
    lAl = np.einsum("ij,jk,ik->i", los, A, los)
    q = (los @ (A @ r) / lAl)[:, None] * los - r[None, :]
    q /= np.sqrt(np.einsum("ij,jk,ik->i", q, A, q))[:, None]  # onto the surface: the fitted limb's rays graze it only nearly
    Aq = q @ A
    return np.linalg.det(A) / (np.einsum("ij,ij->i", Aq, Aq) * lAl**2)


def limb_geometry(phi_rad: F64, ellipse: Ellipse, camera: Camera, sun_dir_cam: F64,
                  view: BodyView | None = None) -> LimbGeometry:
    """The geometry of eq. P1 at the limb points of ``ellipse`` (ideal pixels) whose outward normal angle is
    ``phi_rad`` (K,): the point on the ellipse with that normal, its curvature radius, the line of sight
    through it and the surface normal ⊥ to it along the image normal; with ``view`` (a triaxial body) the section
    radius of :func:`section_radius_ratio`."""
    phi = np.asarray(phi_rad, dtype=np.float64)
    p, radius = _ellipse_points(phi, ellipse)
    n_img = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    rays = camera.K_inv @ np.vstack([p.T, np.ones(len(phi))])
    los = (rays / np.linalg.norm(rays, axis=0)).T  # camera → limb point
    e = np.column_stack([n_img[:, 0] / camera.fx, n_img[:, 1] / camera.fy, np.zeros(len(phi))])
    N = e - np.einsum("ij,ij->i", e, los)[:, None] * los
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    s = np.asarray(sun_dir_cam, dtype=np.float64) / np.linalg.norm(sun_dir_cam)
    section = radius if view is None else radius * section_radius_ratio(los, view)
    return LimbGeometry(phi, N @ s, -(los @ s), radius, section)


def _ellipse_points(phi: F64, ellipse: Ellipse) -> tuple[F64, F64]:
    """The points (K, 2) of ``ellipse`` whose outward normal angle is ``phi`` (K,) and the curvature radius (K,) there."""
    a, b = float(ellipse.semi_axes_px[0]), float(ellipse.semi_axes_px[1])
    th = float(ellipse.angle_rad)
    local = phi - th
    t = np.arctan2(b * np.sin(local), a * np.cos(local))  # parameter of the point whose normal is at phi
    ct, st = np.cos(t), np.sin(t)
    R2 = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    p = ellipse.center_px[None, :] + (R2 @ np.stack([a * ct, b * st])).T
    return p, (a * a * st * st + b * b * ct * ct) ** 1.5 / (a * b)


def _limb_phases(phi: F64, limb: Ellipse, camera: Camera) -> F64:
    """Sub-pixel phases (K, 2), px in [−½, ½), of the geometric ``limb`` (ideal pixels) in the image's own (distorted)
    pixels, for the tiles at azimuths ``phi`` (K,, sorted along the arc): tile k takes the phase at φ_k + u_k s_k, s_k its
    share of the arc (the spacing of its neighbours) and u_k ∈ [−½, ½) the golden-ratio sequence, so that the tiles
    sample the phases of the stretches of real limb they stand for (module note, "Pixel phases")."""
    u = np.mod(np.arange(len(phi)) * GOLDEN, 1.0) - 0.5
    p, _ = _ellipse_points(np.clip(phi + u * np.gradient(phi), phi[0], phi[-1]), limb)
    p = distorted_pixels(camera, p)  # the ideal pixel's ray, projected through the lens
    return p - np.round(p)


def tile_geometry(phi_rad: F64, ellipse: Ellipse, camera: Camera, sun_dir_cam: F64,
                  view: BodyView | None = None) -> LimbGeometry:
    """:func:`limb_geometry` of the K tiles centred at ``phi_rad`` (K,) and of the arc ``CORE_PX`` to either side of
    each (3K azimuths: the centres, then φ_k − Δ_k, then φ_k + Δ_k with Δ_k = ``CORE_PX``/R_k), as :func:`_tiles` takes."""
    delta = CORE_PX / limb_geometry(phi_rad, ellipse, camera, sun_dir_cam, view).radius_px
    return limb_geometry(np.concatenate([phi_rad, phi_rad - delta, phi_rad + delta]), ellipse, camera, sun_dir_cam, view)


def blurred_profiles(geom: LimbGeometry, radiance: Radiance, psf_sigma_px: float, *,
                     extent_px: float, times_mu: bool = False) -> tuple[F64, F64]:
    """B_k(t) of the module note on a common grid t (M,) px, −``extent_px`` ≤ t ≤ 6σ + 2: (t, B (K, M)), in
    units of the law's radiance factor at unit albedo; with ``times_mu`` also the profiles of the radiance times the
    emission cosine μ below them (B (2K, M); the law evaluated once for both).

    B(t) = ∫₀^∞ I(x) g_σ(t + x) dx by the midpoint rule in u with x = X u² (the √x rim of eq. P1 becomes
    a smooth integrand), one matrix product for all K profiles.
    """
    t, B = blurred_profile_nodes(geom, radiance, (psf_sigma_px,), extent_px=extent_px, times_mu=times_mu)
    return t, B[0]


def blurred_profile_nodes(geom: LimbGeometry, radiance: Radiance, psf_sigmas_px: tuple[float, ...], *,
                          extent_px: float, times_mu: bool = False) -> tuple[F64, F64]:
    """:func:`blurred_profiles` at several PSF σ at once: (t (M,), B (n, rows, M)) on the widest σ's grid, the
    narrower ones' rows extended by their end values (where B is flat), with the law evaluated once at the depth nodes
    of the widest σ (X = ``extent_px`` + 6 σ_max)."""
    sigmas = [max(round(float(s), 3), 0.05) for s in psf_sigmas_px]
    X = float(extent_px) + 6.0 * max(sigmas)
    x = _depth_nodes(X)[0]
    R = geom.section_radius_px[:, None]
    rho = np.clip(1.0 - x[None, :] / R, -1.0, 1.0)
    mu = np.sqrt(np.clip(1.0 - rho * rho, 0.0, 1.0))
    mu0 = rho * geom.cos_limb_sun[:, None] + mu * geom.cos_phase[:, None]
    alpha = np.broadcast_to(np.arccos(np.clip(geom.cos_phase, -1.0, 1.0))[:, None], mu.shape)
    I = np.where(mu0 > 0, radiance(np.maximum(mu0, 0.0), mu, alpha), 0.0)
    if times_mu:
        I = np.concatenate([I, I * mu])
    kernels = [_blur_kernel(s, float(extent_px), X) for s in sigmas]
    t = max((k[0] for k in kernels), key=len)  # the grids share their start and step
    B = np.empty((len(sigmas), I.shape[0], len(t)))
    for out, (tj, G) in zip(B, kernels):
        np.matmul(I, G.T, out=out[:, :len(tj)])
        out[:, len(tj):] = out[:, len(tj) - 1:len(tj)]
    return t, B


@lru_cache(maxsize=16)
def _depth_nodes(X: float) -> tuple[F64, F64]:
    """Depth nodes x (N,) and their weights of the midpoint rule in u over [0, X], x = X u² (dx = 2X u du)."""
    u = (np.arange(PROFILE_NODES) + 0.5) / PROFILE_NODES
    x, w = X * u * u, 2.0 * X * u / PROFILE_NODES
    for a in (x, w):
        a.setflags(write=False)
    return x, w


@lru_cache(maxsize=64)
def _blur_kernel(sigma: float, extent_px: float, X: float) -> tuple[F64, F64]:
    """Grid t (M,) and the weighted Gaussian G (M, N) with B = I(x) Gᵀ at the depth nodes of ``X``
    (:func:`_depth_nodes`), cached per σ: a sequence's frames share a few σ values at the 1e-3 px rounding, which
    moves δ by < 1e-4 px, and the profile fit's σ nodes are multiples of its node spacing."""
    x, w = _depth_nodes(X)
    t = np.arange(-extent_px, 6.0 * sigma + 2.0, PROFILE_STEP_PX)
    z = (t[:, None] + x[None, :]) / sigma
    G = np.exp(-0.5 * z * z) * (w / (sigma * np.sqrt(2.0 * np.pi)))[None, :]
    for a in (t, G):
        a.setflags(write=False)
    return t, G


def _box_average_exact(B: F64, h: float, a: F64, c: F64) -> F64:
    """E_j = E[B_j(t + U)] at the nodes of B's uniform grid (step ``h``), U = a_j u₁ + c_j u₂ with u₁, u₂ ~ U(−½, ½)
    (a pixel box whose normal is (±a_j, ±c_j), projected on the normal), for the rows j of the piecewise-linear B
    (J, M), from B's exact first and second running integrals C₁, C₂:

        E = [C₂(t + (a+c)/2) − C₂(t + (a−c)/2) − C₂(t − (a−c)/2) + C₂(t − (a+c)/2)] / (a c),

    or [C₁(t + a/2) − C₁(t − a/2)] / a when c < 1e-3 (a ≥ c by symmetry; a² + c² = 1).  B is extended by its
    end values beyond the grid."""
    a, c = np.maximum(a, c), np.minimum(a, c)
    pad = int(np.ceil(1.0 / h)) + 1  # > the box's half-width √2/2
    Bp = np.pad(B, ((0, 0), (pad, pad)), mode="edge")
    dB = np.diff(Bp, axis=1)
    zero = np.zeros((B.shape[0], 1))
    c1 = np.concatenate([zero, np.cumsum(h * Bp[:, :-1] + 0.5 * h * dB, axis=1)], axis=1)
    c2 = np.concatenate([zero, np.cumsum(h * c1[:, :-1] + h * h * (Bp[:, :-1] / 2.0 + dB / 6.0), axis=1)], axis=1)
    rows = np.arange(B.shape[0])[:, None]
    grid = np.arange(B.shape[1])[None, :] + pad  # B's nodes in the padded tables

    def at(second: bool, shift_px: F64) -> F64:  # C₁ or C₂ at the nodes + shift (one shift per row), exactly
        f = grid + (shift_px / h)[:, None]
        i = np.clip(np.floor(f).astype(np.intp), 0, Bp.shape[1] - 2)
        f -= i
        b, db, i1 = Bp[rows, i], dB[rows, i], c1[rows, i]
        if not second:
            return i1 + h * f * (b + 0.5 * f * db)
        return c2[rows, i] + h * f * (i1 + h * f * (b / 2.0 + f * db / 6.0))

    wide = c > 1e-3  # the exact C₂ keeps the difference quotient accurate far below this
    cw = np.where(wide, c, 1.0)
    narrow = (at(False, 0.5 * a) - at(False, -0.5 * a)) / a[:, None]
    trap = (at(True, 0.5 * (a + cw)) - at(True, 0.5 * (a - cw)) - at(True, -0.5 * (a - cw)) + at(True, -0.5 * (a + cw))) / (a * cw)[:, None]
    return np.where(wide[:, None], trap, narrow)


def _box_kernels(h: float, a: F64, c: F64) -> F64:
    """The kernels (J, L) whose convolution with a profile on a grid of step ``h`` is :func:`_box_average_exact`
    of it (the operator is linear and shift-invariant: its response to a unit node), L = 2·⌈1/h⌉ + 3: linear
    interpolation in the box's angle atan(c/a) ∈ [0, π/4] of :func:`_box_kernel_table` (its 0.05° step errs
    < 1e-6 of a kernel's sum)."""
    angles, table = _box_kernel_table(round(float(h), 9))
    x = np.arctan2(np.minimum(a, c), np.maximum(a, c)) / (angles[1] - angles[0])
    i = np.minimum(x.astype(np.intp), len(angles) - 2)
    f = (x - i)[:, None]
    return table[i] * (1.0 - f) + table[i + 1] * f


@lru_cache(maxsize=4)
def _box_kernel_table(h: float) -> tuple[F64, F64]:
    """Box kernels of :func:`_box_kernels` at box angles 0, 0.05°, …, 45° (a = cos, c = sin)."""
    angles = np.radians(np.arange(0.0, 45.0 + 1e-9, 0.05))
    half = int(np.ceil(1.0 / h)) + 1
    unit = np.zeros((len(angles), 2 * half + 1))
    unit[:, half] = 1.0
    table = _box_average_exact(unit, h, np.cos(angles), np.sin(angles))
    for arr in (angles, table):
        arr.setflags(write=False)
    return angles, table


def _box_profiles(B: F64, kernels: F64, spectra: dict[int, NDArray[np.complex128]] | None = None) -> F64:
    """The profiles B (J·n, M) averaged over their pixel boxes: row i convolved with kernel i mod J of ``kernels``
    (J, L; :func:`_box_kernels`), B extended by its end values, in B's precision (float32: a third of float64's time,
    errors ~1e-7 of B); ``spectra`` keeps the kernels' transforms by length for the next call with the same kernels
    (half the work)."""
    width = kernels.shape[1]
    padded = np.pad(B, ((0, 0), (width // 2, width // 2)), mode="edge")
    n = next_fast_len(padded.shape[1] + width - 1, real=True)  # fftconvolve's "valid" part without its checks
    spectrum = None if spectra is None else spectra.get(n)
    if spectrum is None:
        spectrum = np.tile(rfft(kernels.astype(B.dtype), n, axis=1), (B.shape[0] // kernels.shape[0], 1))
        if spectra is not None:
            spectra[n] = spectrum
    return irfft(rfft(padded, n, axis=1) * spectrum, n, axis=1)[:, width - 1:padded.shape[1]]


def _interp_rows(t: F64, E: F64, rows: tuple[NDArray[np.intp], ...], d: F64) -> tuple[F64, ...]:
    """E[row](d) for each of ``rows`` by linear interpolation on the uniform grid t, d clipped to the grid (E is flat
    beyond it); the weights are found once for all of them."""
    f = (np.clip(d, t[0], t[-1]) - t[0]) / (t[1] - t[0])
    i = np.minimum(f.astype(np.intp), E.shape[1] - 2)
    f -= i
    g = 1.0 - f
    flat = E.ravel()
    out = []
    for row in rows:
        j = row * E.shape[1] + i
        out.append(flat[j] * g + flat[j + 1] * f)
    return tuple(out)


@lru_cache(maxsize=8)
def _mosaic_grid(K: int) -> tuple[F64, F64, NDArray[np.intp]]:
    """The pixel rows v, columns u (TILE_PX, K·TILE_PX) of a mosaic of K tiles and the tile of each pixel (read-only)."""
    pv, pu = np.meshgrid(np.arange(TILE_PX, dtype=np.float64), np.arange(K * TILE_PX, dtype=np.float64), indexing="ij")
    k = (pu // TILE_PX).astype(np.intp)
    for a in (pv, pu, k):
        a.setflags(write=False)
    return pv, pu, k


def _tiles(geom: LimbGeometry, t: F64, B: F64, psf_sigma_px: float, clip: float | None = None,
           phase: F64 | None = None) -> tuple[F64, F64, F64]:
    """The mosaic (TILE_PX, K·TILE_PX) of the K arcs, each arc's centre (K, 2) and radius (K,) in mosaic px.

    ``geom`` and ``B`` hold 3K azimuths: the K tile centres φ_k, then φ_k − Δ_k and φ_k + Δ_k with
    Δ_k = ``CORE_PX``/R_k, so the brightness varies along each arc as it does along the limb (linear in
    the pixel's azimuth on either side).  A pixel's value is B at its centre's signed distance, averaged
    over the pixel box projected on the normal (the trapezoid of two boxes of widths |n_u|, |n_v|, as in
    ``opnav.limb.edge_profile`` eq. 2), cut at ``clip`` (the sensor's saturation level in the same units, eq. P2 of
    the module note; None: no clip); each tile is scaled by its centre's brightness σ + 2 px inside, clipped alike,
    or by 1/``MAX_TILE_CONTRAST`` of its brightest pixel where that is more (the operators do not depend on the scale;
    the candidates' threshold, a fraction of the mosaic's largest gradient, does).  Each arc passes through its tile's
    centre pixel offset by ``phase`` (K, 2), px in [−½, ½) (:func:`_limb_phases`; None: golden-ratio phases).
    """
    K = len(geom.phi_rad) // 3
    T = TILE_PX
    phi = geom.phi_rad[:K]
    n = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    if phase is None:
        phase = np.stack([np.mod(np.arange(K) * GOLDEN, 1.0), np.mod(np.arange(K) * GOLDEN * GOLDEN + 0.37, 1.0)], axis=1) - 0.5
    origin = np.stack([np.arange(K) * T + T // 2, np.full(K, T // 2)], axis=1).astype(np.float64)
    R = geom.radius_px[:K]
    delta = geom.phi_rad[2 * K:] - phi
    centre = origin + phase - R[:, None] * n  # the arc passes through origin + phase
    shift = psf_sigma_px * psf_sigma_px / (2.0 * R)  # blurred arc: level curves move inward by σ²/2R
    ref = int(np.argmin(np.abs(t + psf_sigma_px + 2.0)))
    pv, pu, k = _mosaic_grid(K)
    du, dv = pu - centre[k, 0], pv - centre[k, 1]
    dist = np.hypot(du, dv) - R[k] + shift[k]
    w = np.clip(((np.arctan2(dv, du) - phi[k] + np.pi) % (2.0 * np.pi) - np.pi) / delta[k], -1.0, 1.0)
    E = _box_profiles(B, _box_kernels(float(t[1] - t[0]), np.abs(n[:, 0]), np.abs(n[:, 1])))
    mid, before, after = _interp_rows(t, E, (k, K + k, 2 * K + k), dist)
    value = (1.0 - np.abs(w)) * mid + np.maximum(-w, 0.0) * before + np.maximum(w, 0.0) * after
    if clip is not None:  # eq. P2: the pixels saturate, after the optics and the pixel's own integration
        value = np.minimum(value, clip)
    # near a crescent's cusp the limb is dim and the disk brightens far inside: the centre's scale alone made that tile
    # tens of times brighter than the rest, and the gradient threshold then dropped every other tile
    centre_scale = B[:K, ref] if clip is None else np.minimum(B[:K, ref], clip)
    scale = np.maximum(centre_scale, value.reshape(T, K, T).max(axis=(0, 2)) / MAX_TILE_CONTRAST)
    mosaic = value / np.where(scale > 0, scale, 1.0)[k]
    return mosaic, centre, R


def limb_azimuths(points: LimbPoints, ellipse: Ellipse) -> F64:
    """The outward normal angles φ (rad, sorted, contiguous along the arc: ``unwrap_arc``) of ``ellipse`` at
    ``points``: the azimuths a profile of :func:`predict_offsets` is tabulated and read at
    (``LimbOffsetProfile.normals``)."""
    normal = ellipse_normals(ellipse, points.uv_ideal_px)
    return np.sort(unwrap_arc(np.arctan2(normal[:, 1], normal[:, 0])))


def estimate_psf(image: F64, points: LimbPoints, ellipse: Ellipse, camera: Camera, config: ExtractionConfig, *,
                 sun_dir_cam, radiance: Radiance, n_azimuths: int = PSF_AZIMUTHS, view: BodyView | None = None) -> float:
    """The Gaussian PSF σ (px) whose modelled limb gives the edge width the image shows.

    The Zernike edge-width estimate (``opnav.limb.du.zernike.estimate_blur_px``) of a limb is not the
    PSF: a limb-darkened profile looks wider than a step (Lambert at zero phase: 1.56 px for a 1.0 px
    PSF), a bright rim narrower.  The same estimator runs on the image at the limb points' pixels and on the
    model's tiles (K = ``n_azimuths``) at the pixels of the method's own points on them (at the tiles' candidate pixels
    instead, a Lambert disk at zero phase solved 1.04–1.05 px for 1.0), and σ is solved from model(σ) = image by
    secant steps from σ = the observed width and 0.8 of it (model(σ) is close to linear in σ; a single unit-slope step
    left 0.10 px of error on a Lambert full disk).  A clipped limb's edge width hardly depends on the PSF (at 4× over the level
    the clipped edge's Zernike width is 0.3 px for σ = 0.8 px and 0 for σ ≤ 0.6 px): :func:`estimate_clipped_psf`.
    """
    size = config.zernike_size
    uv_int = np.rint(points.uv_px)
    observed = estimate_blur_px(step_model(gather_patches(np.asarray(image, dtype=np.float64), uv_int, size)[0], size), size)
    phi_sorted = limb_azimuths(points, ellipse)
    phi = np.quantile(phi_sorted, (np.arange(n_azimuths) + 0.5) / n_azimuths)
    geom = tile_geometry(phi, ellipse, camera, sun_dir_cam, view)
    blur, fit_radius = float(np.median(points.blur_px)), float(np.sqrt(np.prod(ellipse.semi_axes_px)))

    def modelled(sigma: float) -> float:
        t, B = blurred_profiles(geom, radiance, sigma, extent_px=EXTENT_PX)
        mosaic, centre, R = _tiles(geom, t, B, sigma)
        uv, _ = _refined(mosaic, centre, R, config, blur, fit_radius, config.max_offset_px)
        return estimate_blur_px(step_model(gather_patches(mosaic, np.rint(uv), size)[0], size), size)

    # the width estimate's table ends at SIGMA_GRID_PX[-1]: a model there says only "wider" (a Lambert disk at zero phase
    # shows 1.68 px for a 1.0 px PSF, and both starts at 1.68 and 1.34 px gave 2.0: the secant stopped at 1.34 px)
    s0, m0 = observed, modelled(observed)
    for _ in range(SATURATED_STARTS):
        if m0 < SIGMA_GRID_PX[-1]:
            break
        s0 *= 0.7
        m0 = modelled(s0)
    s1 = 0.8 * s0
    m1 = modelled(s1)
    for step in range(2):
        if m1 == m0:
            break
        s0, s1 = s1, float(np.clip(s1 + (observed - m1) * (s1 - s0) / (m1 - m0), 0.3 * observed, 1.5 * observed))
        if step == 0:  # the last step's σ is the answer: its model is not needed
            m0, m1 = m1, modelled(s1)
    return float(s1)


def _normal_profile(img: F64, uv: F64, normal: F64) -> F64:
    """The median over points of ``img`` sampled (bilinear) along each point's normal at :data:`CLIP_PROFILE_PX`."""
    u = uv[:, 0, None] + CLIP_PROFILE_PX[None, :] * normal[:, 0, None]
    v = uv[:, 1, None] + CLIP_PROFILE_PX[None, :] * normal[:, 1, None]
    return np.median(bilinear(img, u.ravel(), v.ravel()).reshape(u.shape), axis=0)


def _clipped_profile_cost(image: F64, points: LimbPoints, ellipse: Ellipse, camera: Camera, config: ExtractionConfig, *,
                          sun_dir_cam, radiance: Radiance, background_dn: float, level_dn: float, radius_px: float | None,
                          n_azimuths: int, view: BodyView | None = None) -> Callable[[float, float], float]:
    """cost(σ, c) of eq. P3: the squared misfit between the image's profile across the limb, (y − b)/(L − b) sampled
    along each point's normal at :data:`CLIP_PROFILE_PX` from the point (median over the points), and the clipped model
    tiles' profile (in units of the clip) sampled the same way around the method's own points on them."""
    img = np.asarray(image, dtype=np.float64)
    observed = (_normal_profile(img, points.uv_px, points.normal) - background_dn) / (level_dn - background_dn)
    phi_sorted = limb_azimuths(points, ellipse)
    phi = np.quantile(phi_sorted, (np.arange(n_azimuths) + 0.5) / n_azimuths)
    geom = tile_geometry(phi, ellipse, camera, sun_dir_cam, view)
    fit_radius = float(np.sqrt(np.prod(ellipse.semi_axes_px))) if radius_px is None else float(radius_px)

    def cost(sigma: float, clip: float) -> float:
        t, B = blurred_profiles(geom, radiance, sigma, extent_px=EXTENT_PX)
        mosaic, centre, R = _tiles(geom, t, B, sigma, clip)
        uv, tile = _refined(mosaic, centre, R, config, sigma, fit_radius, config.max_offset_px + CLIPPED_REACH_PX)
        if uv.shape[0] < 3:
            return float("inf")
        normal = uv - centre[tile]
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        scale = np.minimum(B[:n_azimuths, int(np.argmin(np.abs(t + sigma + 2.0)))], clip)  # _tiles' scale: back to clip units
        in_clip = np.median(scale) / clip
        return float(np.sum((_normal_profile(mosaic, uv, normal) * in_clip - observed) ** 2))

    return cost


def estimate_clip(image: F64, points: LimbPoints, ellipse: Ellipse, camera: Camera, config: ExtractionConfig, *,
                  sun_dir_cam, radiance: Radiance, psf_sigma_px: float, background_dn: float, level_dn: float,
                  radius_px: float | None = None, n_azimuths: int = PSF_AZIMUTHS, view: BodyView | None = None) -> float:
    """The clip c of eq. P2 (the saturation level in the law's radiance units) of a limb whose lit disk is saturated
    throughout, from the shape of its clipped edge, with the PSF σ known: eq. P3 least squares in ln c.

    How far the PSF's tail reaches outward of the edge, relative to the clip level, tells how far over the level the
    limb is.  With σ unknown too the two trade off against each other (a wide PSF clipped low looks like a narrow one
    clipped high), so one of them must be known.
    """
    cost = _clipped_profile_cost(image, points, ellipse, camera, config, sun_dir_cam=sun_dir_cam, radiance=radiance,
                                 background_dn=background_dn, level_dn=level_dn, radius_px=radius_px, n_azimuths=n_azimuths,
                                 view=view)
    lo, hi = CLIP_SEARCH
    return float(np.exp(minimize_scalar(lambda x: cost(psf_sigma_px, float(np.exp(x))), bounds=(np.log(lo), np.log(hi)),
                                        method="bounded", options={"xatol": 1e-3}).x))


def estimate_clipped_psf(image: F64, points: LimbPoints, ellipse: Ellipse, camera: Camera, config: ExtractionConfig, *,
                         sun_dir_cam, radiance: Radiance, clip: float, background_dn: float, level_dn: float,
                         radius_px: float | None = None, n_azimuths: int = PSF_AZIMUTHS, view: BodyView | None = None) -> float:
    """The Gaussian PSF σ (px) of a clipped limb whose clip c (eq. P2) is known (from the unsaturated lit disk): eq. P3
    least squares in σ over :data:`CLIPPED_PSF_SEARCH_PX` (0.78–0.84 px for 0.8 px from 1.5× to 4× over the level,
    ``scripts/bench_saturation.py``; the edge width :func:`estimate_psf` reads gives 0.18 px at 4×)."""
    cost = _clipped_profile_cost(image, points, ellipse, camera, config, sun_dir_cam=sun_dir_cam, radiance=radiance,
                                 background_dn=background_dn, level_dn=level_dn, radius_px=radius_px, n_azimuths=n_azimuths,
                                 view=view)
    lo, hi = CLIPPED_PSF_SEARCH_PX
    return float(minimize_scalar(lambda s: cost(s, clip), bounds=(lo, hi), method="bounded", options={"xatol": 1e-3}).x)


def predict_offsets(points: LimbPoints, ellipse: Ellipse, camera: Camera, config: ExtractionConfig, *,
                    sun_dir_cam, radiance: Radiance, psf_sigma_px: float | None = None, radius_px: float | None = None,
                    n_azimuths: int = 24, clip: float | None = None, view: BodyView | None = None,
                    phase_from: Ellipse | None = None) -> LimbOffsetProfile | Failure:
    """The offset profile δ(φ) (px, + outward) of ``config.method``'s points from the geometric limb.

    Parameters
    ----------
    points : LimbPoints — the extracted points (their normals set the azimuths; their blur the PSF).
    ellipse : Ellipse — the fitted limb (ideal pixels), for the local geometry.
    camera : Camera; config : ExtractionConfig — the extraction that made ``points``.
    sun_dir_cam : (3,) — unit vector body → Sun, camera frame.
    radiance : f(μ₀, μ, α) — the believed reflectance law.
    psf_sigma_px : float, optional — Gaussian PSF σ, px; default the points' median edge width.
    radius_px : float, optional — the curvature radius the method's step fit assumes (the real run's);
        default the ellipse's geometric-mean semi-axis.
    n_azimuths : int — K, the number of tiles along the arc (quantiles of the points' azimuths).
    clip : float, optional — the sensor's saturation level in the law's radiance units at unit albedo,
        (L − b)/A (eq. P2): the modelled pixels are cut there, as the image's are.
    phase_from : Ellipse, optional — the geometric limb (ideal pixels; a first correction's refit) whose sub-pixel
        phases the tiles take (:func:`_limb_phases`); None: golden-ratio phases.
    """
    if config.method not in MODEL_METHODS:
        raise ValueError(f"the fast offset model covers methods {', '.join(MODEL_METHODS)}, not {config.method!r}")
    if points.uv_px.shape[0] < 2:
        return Failure(FailureCode.TOO_FEW_POINTS, f"{points.uv_px.shape[0]} limb points: no arc to model")
    blur = float(np.median(points.blur_px))
    sigma = blur if psf_sigma_px is None else float(psf_sigma_px)
    phi_sorted = limb_azimuths(points, ellipse)
    K = int(min(n_azimuths, max(MIN_TILES, phi_sorted.size // POINTS_PER_TILE)))
    phi = np.quantile(phi_sorted, np.r_[0.0, (np.arange(K) + 0.5) / K, 1.0])
    K += 2
    geom = tile_geometry(phi, ellipse, camera, sun_dir_cam, view)
    t, B = blurred_profiles(geom, radiance, sigma, extent_px=EXTENT_PX)
    phase = None if phase_from is None else _limb_phases(phi, phase_from, camera)
    mosaic, centre, R = _tiles(geom, t, B, sigma, clip, phase)
    fit_radius = float(np.sqrt(np.prod(ellipse.semi_axes_px))) if radius_px is None else float(radius_px)
    max_offset = config.max_offset_px if clip is None else config.max_offset_px + CLIPPED_REACH_PX
    uv, tile = _refined(mosaic, centre, R, config, blur, fit_radius, max_offset)
    offset = np.hypot(uv[:, 0] - centre[tile, 0], uv[:, 1] - centre[tile, 1]) - R[tile]
    med, kept = _tile_means(offset, tile, K)
    have = np.bincount(tile, minlength=K) >= 3
    med[~have] = np.nan
    have &= _consistent(med, max_offset)
    inner = have.copy()
    inner[[0, -1]] = False  # the end tiles give the profile's end values, not its smoothed interior
    if inner.sum() < 2:
        return Failure(FailureCode.TOO_FEW_POINTS, "the model's tiles gave fewer than two usable azimuths")
    # each point at its own azimuth on its tile's arc: a tile spans ±CORE_PX/R of the limb, over which the offset curves
    along = np.arctan2(uv[:, 1] - centre[tile, 1], uv[:, 0] - centre[tile, 0]) - phi[tile]
    azimuth = phi[tile] + (along + np.pi) % (2 * np.pi) - np.pi
    phi_k = phi[inner]
    use = kept & inner[tile]
    off_k = _smooth(phi_k, med[inner], azimuth[use], offset[use])
    ends = list(_arc_ends(phi_sorted, phi_k, off_k, max_offset))
    for i, e in enumerate((0, K - 1)):
        if have[e]:
            end = kept & (tile == e)
            ends[i] = _end_value(azimuth[end] - phi[e], offset[end], med[e])
    return LimbOffsetProfile(np.concatenate([[phi_sorted[0]], phi_k, [phi_sorted[-1]]]),
                             np.concatenate([[ends[0]], off_k, [ends[1]]]), psf_sigma_px=sigma, ellipse=ellipse)


def _arc_ends(phi_sorted: F64, phi_k: F64, off_k: F64, max_offset_px: float) -> tuple[float, float]:
    """The profile's values at the arc's two end points ``phi_sorted[0]``, ``phi_sorted[-1]``: each end tile's offset
    continued along the line through it and its neighbour, over at most one tile spacing and within ``max_offset_px``
    (no interpolation across the unlit gap of the circle).

    Towards a crescent's cusps the offset rises steeply (0.03 px per degree on a 150 px Lommel–Seeliger crescent at
    125°) and the last tile's centre lies half a spacing or more inside the arc's end: held flat, the profile fell
    0.09–0.13 px short of the points beyond it on the independent renderer's crescent (docs/results/photometric.md,
    session 12)."""
    if len(phi_k) < 2:
        return float(off_k[0]), float(off_k[-1])
    spacing = float(np.median(np.diff(phi_k)))
    out = []
    for end, (a, b) in ((phi_sorted[0], (0, 1)), (phi_sorted[-1], (-1, -2))):
        slope = (off_k[a] - off_k[b]) / (phi_k[a] - phi_k[b])
        reach = float(np.clip(end - phi_k[a], -spacing, spacing))
        out.append(float(np.clip(off_k[a] + slope * reach, -max_offset_px, max_offset_px)))
    return out[0], out[1]


def _smooth(phi_k: F64, tile_offset: F64, point_phi: F64, point_offset: F64) -> F64:
    """The profile at the tiles' azimuths ``phi_k``: the least-squares polynomial in φ of degree ≤ ``SMOOTH_DEGREE`` (at
    most a third of the tiles) through the tiles' points at their own azimuths ``point_phi`` (each tile carries its own
    pixel-phase error, ≈ 0.005 px over its ≈ 10 points; the photometric offset varies smoothly along the limb); the
    tiles' own offsets ``tile_offset`` when there are too few tiles for one.

    Fitted to the points, not to the tiles' means at their centres: a tile's points span ±``CORE_PX``/R of the limb, and
    where the offset curves along it (towards a limb-darkened limb's faint ends) their mean is not the offset at the
    centre.  On noise-free 30 / 60 px Lambert disks at 30° of phase (law and PSF known, with :func:`_end_value`) the
    corrected centre's error fell 0.042 / 0.019 → 0.031 / 0.015 px; over the 300 frames of the development set
    (``scripts/calibrate_offset_model.py --floor-only --floor-laws all --scenes 300 --seed 5``, with :func:`_end_value`)
    σ₀ / σ₁ 0.0207 / 0.0161 → 0.0203 / 0.0155 px."""
    degree = int(min(SMOOTH_DEGREE, len(phi_k) // 3))
    if degree < 1:
        return tile_offset
    centre, span = phi_k.mean(), max(float(np.ptp(phi_k)), 1e-9)
    coef = np.polynomial.polynomial.polyfit((point_phi - centre) / span, point_offset, degree)
    return np.polynomial.polynomial.polyval((phi_k - centre) / span, coef)


def _end_value(dphi: F64, offset: F64, mean: float) -> float:
    """An end tile's offset at its centre: the intercept of a parabola in the points' azimuth ``dphi`` from the centre
    (the offset curves most at the arc's ends), its trimmed ``mean`` with fewer than 5 points or fewer than 2 on
    either side of the centre (the parabola would extrapolate: on the independent renderer's 12 px Lambert disk
    ``zhang``'s end tiles took the centre 0.36 → 0.86 px off)."""
    if len(dphi) < 5 or min(int(np.sum(dphi < 0.0)), int(np.sum(dphi > 0.0))) < 2:
        return float(mean)
    return float(np.linalg.lstsq(np.column_stack([np.ones(len(dphi)), dphi, dphi * dphi]), offset, rcond=None)[0][0])


def _consistent(offset: F64, max_offset_px: float) -> NDArray[np.bool_]:
    """Tiles whose offset is finite, within ``max_offset_px`` and within ``TILE_OUTLIER_PX`` of the median of
    itself and its two neighbours on either side along the arc (a tile whose operator locked onto its border is
    an outlier)."""
    ok = np.isfinite(offset) & (np.abs(offset) <= max_offset_px)
    if not ok.any():
        return ok
    padded = np.pad(np.where(ok, offset, np.inf), 2, constant_values=np.inf)
    near = np.sort(np.lib.stride_tricks.sliding_window_view(padded, 5), axis=1)  # (K, 5): each tile, two either side
    count = np.isfinite(near).sum(axis=1)  # ≥ 1 where ok: the tile itself; the missing ones sort last
    rows = np.arange(len(offset))
    median = 0.5 * (near[rows, (count - 1) // 2] + near[rows, count // 2])
    return ok & (np.abs(offset - median) <= TILE_OUTLIER_PX)


def _tile_means(values: F64, tile: NDArray[np.intp], K: int) -> tuple[F64, NDArray[np.bool_]]:
    """The mean of ``values`` in each of the ``K`` tiles over the points within :data:`POINT_OUTLIER_PX` of the tile's
    median (NaN for an empty tile), and which points those are.

    Not the median itself: where the limb profile is far from a blurred step (a bright rim towards a crescent's cusps)
    the operator's pixel-phase error is bimodal, modes ≈ 0.1 px apart on neighbouring points, and a tile's ≈ 8 points give a
    median anywhere between the two modes, while the fit of the real arc averages both.  On the independent renderer's
    noise-free Lommel–Seeliger crescent (125°) the tiles' medians fell 0.02–0.11 px short of the real points' offsets
    beyond 55° from the subsolar point; their trimmed means (with :func:`_tile_core`'s arc filter) follow them within
    0.03 px but in the last 12° before one cusp, 0.07 px short (docs/results/photometric.md)."""
    med = _tile_medians(values, tile, K)
    ok = np.abs(values - med[tile]) <= POINT_OUTLIER_PX
    total = np.bincount(tile[ok], weights=values[ok], minlength=K)
    count = np.bincount(tile[ok], minlength=K)
    out = np.full(K, np.nan)
    out[count > 0] = total[count > 0] / count[count > 0]
    return out, ok


def _tile_medians(values: F64, tile: NDArray[np.intp], K: int) -> F64:
    """The median of ``values`` in each of the ``K`` tiles (NaN for an empty tile), as ``np.median`` per tile."""
    order = np.lexsort((values, tile))
    v, counts = values[order], np.bincount(tile, minlength=K)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    lo, hi = start + (counts - 1) // 2, start + counts // 2
    out = np.full(K, np.nan)
    have = counts > 0
    out[have] = 0.5 * (v[lo[have]] + v[hi[have]])
    return out


def _tile_core(uv: F64, centre: F64, R: F64, max_offset_px: float) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
    """The tile (of the ``len(R)`` tiles) of each mosaic pixel ``uv`` (N, 2) and whether it lies within ``CORE_PX`` of
    that tile's centre (farther pixels see the tile's border) and within ``max_offset_px`` + :data:`EDGE_PIXEL_REACH_PX`
    of its arc (centre, radius R): the farthest a limb point may lie from the limb, plus the pixel's rounding.

    Only the limb's own edge is kept: a crescent's cusp tile also shows the terminator a few px inside, whose
    candidates the image's extraction drops as pseudo-edges; there they were a third to a half of a cusp tile's points,
    and their wider edge widened the mosaic's edge-width estimate (σ 0.997 against the image's 0.969 px on the
    independent renderer's lunar-Lambert crescent)."""
    K = len(R)
    tile = np.clip((uv[:, 0] // TILE_PX).astype(np.intp), 0, K - 1)
    near = np.hypot(uv[:, 0] - (tile * TILE_PX + TILE_PX // 2), uv[:, 1] - TILE_PX // 2) <= CORE_PX
    reach = max_offset_px + EDGE_PIXEL_REACH_PX
    near &= np.abs(np.hypot(uv[:, 0] - centre[tile, 0], uv[:, 1] - centre[tile, 1]) - R[tile]) <= reach
    return tile, near


def _mortari_refined(mosaic: F64, centre: F64, R: F64, config: ExtractionConfig, blur_px: float,
                     fit_radius: float) -> tuple[F64, NDArray[np.intp]]:
    """Mortari's points on the mosaic: samples every ``point_spacing_px`` on a circle, refined by eq. 1 of
    ``edge_profile``.  In an image the samples lie on the fitted curve, already at the edge; here a first pass
    from the true limb (shift up to ``max_offset_px``) finds each tile's edge radius, the second samples there
    with Mortari's own ``max_shift_px``, as the image's points are."""
    K = len(R)
    opts = config.mortari
    n_side = int(CORE_PX // opts.point_spacing_px)
    s = np.arange(-n_side, n_side + 1) * opts.point_spacing_px
    through = np.stack([np.arange(K) * TILE_PX + TILE_PX // 2, np.full(K, TILE_PX // 2)], axis=1) - centre
    ang = np.arctan2(through[:, 1], through[:, 0])[:, None] + s[None, :] / R[:, None]
    nrm = np.stack([np.cos(ang), np.sin(ang)], axis=-1).reshape(-1, 2)
    tile = np.repeat(np.arange(K), s.size)

    def refine(radius: F64, max_shift_px: float) -> tuple[F64, NDArray[np.bool_]]:
        q = np.repeat(centre, s.size, axis=0) + np.repeat(radius, s.size)[:, None] * nrm
        q_int = np.rint(q)
        d0 = np.einsum("ij,ij->i", q - q_int, nrm)
        patches, inside = gather_patches(mosaic, q_int, 5)
        d, _, _, ok = refine_edges(patches, q_int, nrm, d0, sigma_px=blur_px, radius_px=fit_radius,
                                   max_shift_px=max_shift_px)
        return q_int + d[:, None] * nrm, ok & inside

    uv, ok = refine(R, max(opts.max_shift_px, config.max_offset_px))
    r = np.hypot(uv[:, 0] - centre[tile, 0], uv[:, 1] - centre[tile, 1])
    edge = np.array([np.median(r[ok & (tile == k)]) if np.any(ok & (tile == k)) else R[k] for k in range(K)])
    uv, ok = refine(edge, opts.max_shift_px)
    return uv[ok], tile[ok]


def _refined(mosaic: F64, centre: F64, R: F64, config: ExtractionConfig, blur_px: float,
             fit_radius: float, max_offset_px: float) -> tuple[F64, NDArray[np.intp]]:
    """The method's sub-pixel points on the mosaic's central arcs and the tile of each: candidate pixels as
    the method finds them (Prewitt + NMS for ``du``; the SDD classification for ``zhang``; samples of the arc
    for ``mortari``, whose points come from the fitted curve), near their tile's arc (:func:`_tile_core` with
    ``max_offset_px``), then its own sub-pixel stage."""
    if config.method == "mortari":
        return _mortari_refined(mosaic, centre, R, config, blur_px, fit_radius)
    if config.method == "zhang":  # its own candidate pixels (SDD classification): the 9-sample lines centre on them
        # searched away from the tiles' seams, as the image's search is confined to the limb band: the seams'
        # false edges would otherwise set the lit-limb level τ_edge and reject a soft (limb-darkened) limb
        cols = np.abs(np.arange(mosaic.shape[1]) % TILE_PX - TILE_PX // 2) <= CORE_PX + config.zhang.probe_px
        search = np.broadcast_to(cols[None, :], mosaic.shape)
        # and with a noise level of ZHANG_NOISE_FRACTION of the lit level, whose τ_bg (eq. P10 < sky + k·noise)
        # lets the PSF tail 3 px outside a soft limb pass as sky, as the image's noise does
        uv_int, direction, _, _ = limb_edge_pixels(mosaic, noise_dn=ZHANG_NOISE_FRACTION * float(mosaic.max()), sky_dn=0.0,
                                                   frac=config.gradient_threshold,
                                                   noise_k=config.gradient_noise_k, search_mask=search,
                                                   options=config.zhang)
    else:
        cand, _, _ = edge_candidates(mosaic, noise_dn=0.0, frac=config.gradient_threshold, noise_k=config.gradient_noise_k)
        uv_int, direction = cand.uv_px, cand.direction_rad
    tile, near = _tile_core(uv_int, centre, R, max_offset_px)
    uv_int, tile, direction = uv_int[near], tile[near], direction[near]
    if config.method == "zhang":
        uv, _, valid = subpixel_edges(mosaic, uv_int, direction, max_offset_px=config.max_offset_px)
    else:
        uv, _, _, valid = subpixel_points(mosaic, uv_int, config, radius_px=fit_radius)
    return uv[valid], tile[valid]


def step_fit_radius(result: ExtractionResult, config: ExtractionConfig) -> float | None:
    """The curvature radius ``du``'s step fit assumed on ``result``'s image (the segmented blob's equivalent radius,
    ``opnav.limb.du.pipeline``), px; None for the other methods (the fitted ellipse's is used then)."""
    seg = result.segmentation
    return float(np.sqrt(seg.blob_area_px / np.pi)) if seg is not None and config.method == "du" else None


def correct(result: ExtractionResult, image: F64, camera: Camera, config: ExtractionConfig, law: ReflectanceLaw, *,
            sun_dir_cam, body: Body | None, R_cam_from_body=None, psf_sigma_px: float | None = None,
            n_azimuths: int = 24, clip: float | None = None, match_phases: bool | None = None) -> ExtractionResult:
    """``result`` with its limb points moved inward by the offsets :func:`predict_offsets` gives for ``law``
    and fitted again (``opnav.limb.fit.refit_limb``); the profile is kept as ``limb_offsets`` and the time
    as ``timings_ms["photometric"]``.  Without ``psf_sigma_px`` the PSF is :func:`estimate_psf` of ``image``;
    ``n_azimuths`` tiles model the profile (:func:`predict_offsets`), cut at ``clip`` (eq. P2; a clipped limb needs
    ``psf_sigma_px``: :func:`estimate_clipped_psf`).  A triaxial ``body`` with ``R_cam_from_body`` gives each azimuth its
    section radius (:func:`body_view`).  A failed ``result``, or one the model cannot cover (no arc, too few usable
    tiles), is returned as it is (``limb_offsets`` None): the caller then measures it raw.  With ``match_phases`` (None:
    for :data:`PHASE_MATCHED_METHODS`) the correction is made twice: with ``MIN_TILES`` tiles at golden-ratio phases,
    then with ``n_azimuths`` tiles at the pixel phases of the limb the first would give (:func:`_corrected_limb`; module
    note, "Pixel phases"; the first one's when the second gives no profile or no refit); without, once at golden-ratio
    phases.
    """
    if not result or result.fit is None or config.method not in MODEL_METHODS:
        return result
    if clip is not None and psf_sigma_px is None:
        raise ValueError("a clipped limb's PSF is not its edge width: give psf_sigma_px (estimate_clipped_psf) with clip")
    t0 = time.perf_counter()
    match_phases = config.method in PHASE_MATCHED_METHODS if match_phases is None else match_phases
    radius = step_fit_radius(result, config)
    view = body_view(result, body, R_cam_from_body)
    if psf_sigma_px is None:
        psf_sigma_px = estimate_psf(image, result.limb_points, result.fit.ellipse, camera, config, sun_dir_cam=sun_dir_cam,
                                    radiance=law.radiance_factor, view=view)

    def predicted(tiles: int, phase_from: Ellipse | None) -> LimbOffsetProfile | Failure:
        return predict_offsets(result.limb_points, result.fit.ellipse, camera, config, sun_dir_cam=sun_dir_cam,
                               radiance=law.radiance_factor, psf_sigma_px=psf_sigma_px, radius_px=radius, n_azimuths=tiles,
                               clip=clip, view=view, phase_from=phase_from)

    def refit(profile: LimbOffsetProfile) -> ExtractionResult:
        timings = {**result.timings_ms, "photometric": 1e3 * (time.perf_counter() - t0)}
        return refit_limb(result, camera, config, body, R_cam_from_body, correct_limb_points(result.limb_points, profile), timings)

    profile = predicted(min(MIN_TILES, n_azimuths) if match_phases else n_azimuths, None)
    if not profile:
        return replace(result, timings_ms={**result.timings_ms, "photometric": 1e3 * (time.perf_counter() - t0)})
    if match_phases:
        matched = predicted(n_azimuths, _corrected_limb(result.fit.ellipse, profile, result.limb_points))
        out = refit(matched) if matched else None
        if out:
            return replace(out, limb_offsets=replace(matched, law=law))
    out = refit(profile)
    return replace(out, limb_offsets=replace(profile, law=law)) if out else replace(result, timings_ms=out.timings_ms)


def _corrected_limb(ellipse: Ellipse, profile: LimbOffsetProfile, points: LimbPoints) -> Ellipse:
    """The limb a correction by ``profile`` would refit, to first order: ``ellipse`` with its centre moved by −(b₁, b₂) and
    its semi-axes by −b₀, the least-squares mean and first harmonic b₀ + b₁ n_u + b₂ n_v of the offsets at ``points``
    (the phases of :func:`_limb_phases` need it to a few hundredths of a pixel; on the development set it gives what the
    refit gave, σ₀ / σ₁ within 0.0002 px in every phase bin, a refit cheaper)."""
    n = profile.normals(points)
    b = np.linalg.lstsq(np.column_stack([np.ones(len(n)), n]), profile.at(n), rcond=None)[0]
    return Ellipse(ellipse.center_px - b[1:], ellipse.semi_axes_px - b[0], ellipse.angle_rad)


__all__ = ["MODEL_METHODS", "PHASE_MATCHED_METHODS", "BodyView", "LimbGeometry", "blurred_profile_nodes", "blurred_profiles", "body_view", "correct", "estimate_clip", "estimate_clipped_psf", "estimate_psf", "limb_azimuths", "limb_geometry", "predict_offsets", "section_radius_ratio", "step_fit_radius"]
