"""The body's reflectance law, estimated from the image itself: the brightness across the lit disk.

With the limb fitted, the body's shape, orientation and a position estimate give each pixel inside
the lit disk its incidence and emission cosines (μ₀, μ) and the phase α by ray–ellipsoid
intersection.  The pixel values then follow

    y_i = b + A·f(μ₀ᵢ, μᵢ, α; p) + εᵢ                                                          (F1)

with the background b known from the segmentation, the albedo A linear and the law's free parameter
p (lunar-Lambert L, Minnaert k, Hapke's w) nonlinear.  For each candidate law, A is solved in closed
form at every p of a grid across p's range and the residual's minimum is refined by a parabola; the
law with the smallest residual wins, and the candidates whose residual it does not beat by a clear margin are kept
as alternatives (eq. F2, :data:`ALTERNATIVE_CHI2`), whose limb offsets the covariance then spans.  Pixels within
3σ_PSF + 1.5 px of the limb or the terminator are left out (the PSF mixes them with the sky and the night side), and so
are saturated pixels and their neighbours (their value is the clip level, not the law's; the neighbours are the pixels
whose noise the clip truncates).

The residuals are not white (albedo texture is spatially correlated), so the formal least-squares
σ_p would be far too small.  σ_p is the jackknife over ``SECTORS`` angular sectors of the disk:
each sector left out in turn, σ_p² = (S − 1)/S Σ (p₍ⱼ₎ − p̄)², which sees the texture's
large-scale share.  What the limb-offset model needs from this is the law near the limb (μ → 0);
the fit constrains it through the family's shape — the remaining ambiguity is the covariance's job.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from opnav.camera import Camera
from opnav.failure import Failure, FailureCode
from opnav.image.saturation import near_saturation
from opnav.photometry import PARAMETER_RANGES, ReflectanceLaw

F64 = NDArray[np.float64]

CANDIDATES = (ReflectanceLaw("lunar_lambert", lunar_lambert_L=0.5), ReflectanceLaw("minnaert", minnaert_k=0.7),
              ReflectanceLaw("hapke"))
"""Laws fitted when none is given, one free parameter each: lunar-Lambert spans Lambert (L = 0) to
Lommel–Seeliger (L = 1), Minnaert darkens or brightens the limb with k, Hapke's w weighs multiple
scattering (its other parameters at the module's defaults)."""
MAX_PIXELS = 2500
"""Pixels used (a regular subsample of the lit disk): enough for σ_p, cheap next to the extraction."""
GRID_POINTS = 21
"""Values of the free parameter the residual is evaluated at across its range (then refined by a parabola)."""
SECTORS = 8
"""Angular sectors of the jackknife."""
MIN_PIXELS = 200
"""Fewer usable pixels than this: no estimate."""
ALTERNATIVE_CHI2 = 9.0
"""A candidate whose residual sum of squares exceeds the best's by at most this many times the best's mean square
residual is one the disk does not tell from the best (eq. F2: (RSS_alt − RSS_best) / (RSS_best / N) ≤ 9, a 3σ rule
that the texture's correlated residuals only make more lenient).  Near zero phase, where μ₀ ≈ μ over the disk,
Lommel–Seeliger (lunar-Lambert at L = 1) and Minnaert at k = 0.5 both give a flat disk (Δχ² 2 on a noisy 150 px disk of
this renderer at 0°, 17 at 5°, ≥ 1700 from 20° on) but part at the limb itself, whose own phase is the body's angular
radius: the independent renderer's 150 px Lommel–Seeliger full disk, fitted as Minnaert in 3 of 4 frames, kept a
−0.0105 px radius bias (0.0096 % of range, NEES 7.3) that the parameter's σ (0 for an exactly flat disk) left out."""


@dataclass(frozen=True)
class LawEstimate:
    """The law fitted to the lit disk (eq. F1).

    ``law``: the best law at its fitted parameter.  ``parameter``: the name of its free parameter (None
    for a law without one).  ``sigma``: jackknife 1σ of that parameter.  ``albedo_dn``: A of eq. F1, DN
    per unit radiance factor.  ``rms_dn``: RMS residual.  ``n_pixels``: pixels used.  ``residual_by_law``:
    RMS residual of every candidate at its best parameter (law name → DN).  ``alternatives``: the other candidates, at
    their best parameters, that the disk does not tell from the best (eq. F2); laws with the best's radiance are left out.
    """

    law: ReflectanceLaw
    parameter: str | None
    sigma: float
    albedo_dn: float
    rms_dn: float
    n_pixels: int
    residual_by_law: dict[str, float]
    alternatives: tuple[ReflectanceLaw, ...] = ()


def disk_geometry(camera: Camera, uv: F64, shape_matrix: F64, r_cam_m: F64, sun_dir_cam: F64) -> tuple[F64, F64, F64, F64]:
    """μ₀, μ, α (rad) and a hit mask at pixels ``uv`` (N, 2): rays through the pixels against the
    ellipsoid xᵀ A x = 1 centred at ``r_cam_m`` (camera frame)."""
    d = camera.pixel_to_ray(uv)  # (N, 3) unit rays
    A = shape_matrix
    c = -np.asarray(r_cam_m, dtype=np.float64)  # camera relative to the body centre
    Ad = d @ A
    a2 = np.einsum("ij,ij->i", Ad, d)
    b2 = Ad @ c
    c2 = c @ A @ c - 1.0
    disc = b2 * b2 - a2 * c2
    hit = disc > 0
    s = (-b2 - np.sqrt(np.where(hit, disc, 0.0))) / a2  # nearest intersection
    p = c[None, :] + s[:, None] * d  # surface point, body-centred
    n = p @ A
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    sun = np.asarray(sun_dir_cam, dtype=np.float64) / np.linalg.norm(sun_dir_cam)
    mu = -np.einsum("ij,ij->i", n, d)
    mu0 = n @ sun
    alpha = np.arccos(np.clip(-(d @ sun), -1.0, 1.0))
    return mu0, mu, alpha, hit


def clear_of_limb_and_terminator(mu0: F64, mu: F64, *, radius_px: float, margin_px: float) -> NDArray[np.bool_]:
    """Disk pixels (cosines μ₀, μ) farther than ``margin_px`` inside the limb and on the day side of the terminator,
    on a disk of apparent radius ``radius_px``: the depth inside the limb is ≈ R μ²/2, and μ₀ grows ≈ 1/R per px
    from the terminator."""
    r = max(radius_px, 1.0)
    return (mu > np.sqrt(min(2.0 * margin_px / r, 1.0))) & (mu0 > max(0.05, margin_px / r))


def estimate_law(image: ArrayLike, camera: Camera, *, shape_matrix: ArrayLike, r_cam_m: ArrayLike, sun_dir_cam: ArrayLike,
                 background_dn: float, radius_px: float, psf_sigma_px: float, bbox: tuple[int, int, int, int] | None = None,
                 candidates: tuple[ReflectanceLaw, ...] = CANDIDATES, saturated_dn: float = np.inf) -> LawEstimate | Failure:
    """Fit eq. F1 for each candidate law and return the best (see the module note).

    Parameters
    ----------
    image : (H, W) DN; camera : Camera
    shape_matrix : (3, 3) — the body's A in the camera frame (``Body.shape_matrix(R_cam_from_body)``).
    r_cam_m : (3,) — body centre, camera frame (the extraction's position estimate).
    sun_dir_cam : (3,) — unit vector body → Sun, camera frame.
    background_dn : float — sky level b of eq. F1.
    radius_px : float — apparent radius, px (sets the limb margin in μ).
    psf_sigma_px : float — edge width, px (sets the margins).
    bbox : (u0, v0, u1, v1), optional — pixels to consider (default the whole image).
    candidates : laws to fit (their free parameter is varied within its range).
    saturated_dn : float — pixels at or above it are saturated: they and their neighbours
        (``opnav.image.saturation.near_saturation``) are left out (default: none are).
    """
    samples = _disk_samples(image, camera, shape_matrix, r_cam_m, sun_dir_cam, background_dn, radius_px, psf_sigma_px, bbox,
                            saturated_dn)
    if isinstance(samples, Failure):
        return samples
    uv, y, mu0, mu, alpha = samples
    centre = uv.mean(axis=0)
    sector = (np.floor((np.arctan2(uv[:, 1] - centre[1], uv[:, 0] - centre[0]) + np.pi) / (2 * np.pi) * SECTORS)
              .astype(int) % SECTORS)
    grids = {law.name: _grid(law, mu0, mu, alpha) for law in candidates}
    fits = {name: _best(grid, y, np.ones(y.size, dtype=bool)) for name, grid in grids.items()}
    best_name = min(fits, key=lambda k: fits[k][2])
    law = next(c for c in candidates if c.name == best_name)
    values, f = grids[best_name]
    value, albedo, rss = fits[best_name]
    name = law.free_parameter
    sigma = 0.0
    if name is not None:
        law = law.with_parameter(name, value)
        p_jack = np.array([_best(grids[best_name], y, sector != j)[0] for j in range(SECTORS) if np.any(sector == j)])
        sigma = float(np.sqrt((len(p_jack) - 1) / len(p_jack) * np.sum((p_jack - p_jack.mean()) ** 2)))
    n = int(y.size)
    at_best = {c.name: c if c.free_parameter is None else c.with_parameter(c.free_parameter, fits[c.name][0])
               for c in candidates}
    alternatives = tuple(alt for other, alt in at_best.items() if other != best_name
                         and fits[other][2] - rss <= ALTERNATIVE_CHI2 * rss / n and not _same_radiance(alt, law))
    return LawEstimate(law, name, sigma, albedo, float(np.sqrt(rss / n)), n,
                       {k: float(np.sqrt(v[2] / n)) for k, v in fits.items()}, alternatives)


def _same_radiance(a: ReflectanceLaw, b: ReflectanceLaw) -> bool:
    """Whether two laws give the same radiance factor (lunar-Lambert at L = 0 and Minnaert at k = 1 are both Lambert's),
    to 1e-9 at grazing and normal incidence and emission and phases 0–90°."""
    mu0, mu, alpha = (g.ravel() for g in np.meshgrid([0.01, 0.1, 0.5, 1.0], [0.01, 0.1, 0.5, 1.0], [0.0, 0.5, 1.5]))
    fa, fb = a.radiance_factor(mu0, mu, alpha), b.radiance_factor(mu0, mu, alpha)
    return bool(np.allclose(fa, fb, rtol=1e-9, atol=1e-12))


def albedo_scale(image: ArrayLike, camera: Camera, law: ReflectanceLaw, *, shape_matrix: ArrayLike, r_cam_m: ArrayLike,
                 sun_dir_cam: ArrayLike, background_dn: float, radius_px: float, psf_sigma_px: float,
                 bbox: tuple[int, int, int, int] | None = None, saturated_dn: float = np.inf) -> float | Failure:
    """A of eq. F1 (DN per unit radiance factor) for the given ``law`` on the lit disk's unsaturated pixels (the
    pixels and margins of :func:`estimate_law`): A = Σ f y / Σ f²."""
    samples = _disk_samples(image, camera, shape_matrix, r_cam_m, sun_dir_cam, background_dn, radius_px, psf_sigma_px, bbox,
                            saturated_dn)
    if isinstance(samples, Failure):
        return samples
    _, y, mu0, mu, alpha = samples
    f = law.radiance_factor(mu0, mu, alpha)
    ff = float(f @ f)
    return float(f @ y) / ff if ff > 0 else Failure(FailureCode.TOO_FEW_POINTS, "the law gives no radiance on the lit disk")


def _disk_samples(image, camera, shape_matrix, r_cam_m, sun_dir_cam, background_dn, radius_px, psf_sigma_px, bbox, saturated_dn):
    """(uv (N, 2), y = DN − b (N,), μ₀, μ, α) of the lit-disk pixels the fits use (a regular subsample of ``bbox``
    clear of the limb, the terminator and saturated pixels, at most ``MAX_PIXELS``), or the Failure of too few."""
    img = np.asarray(image, dtype=np.float64)
    h, w = img.shape
    u0, v0, u1, v1 = (0, 0, w, h) if bbox is None else bbox
    n_box = max((u1 - u0) * (v1 - v0), 1)
    step = max(1, int(np.sqrt(n_box / (4 * MAX_PIXELS))))
    vv, uu = np.mgrid[v0:v1:step, u0:u1:step]
    uv = np.column_stack([uu.ravel(), vv.ravel()]).astype(np.float64)
    mu0, mu, alpha, hit = disk_geometry(camera, uv, np.asarray(shape_matrix, dtype=np.float64),
                                        np.asarray(r_cam_m, dtype=np.float64), np.asarray(sun_dir_cam, dtype=np.float64))
    use = hit & clear_of_limb_and_terminator(mu0, mu, radius_px=radius_px, margin_px=3.0 * psf_sigma_px + 1.5)
    n_lit = int(use.sum())
    if np.isfinite(saturated_dn):
        use &= ~near_saturation(img[v0:v1, u0:u1], saturated_dn)[::step, ::step].ravel()
    if use.sum() > MAX_PIXELS:
        use[np.flatnonzero(use)[np.random.default_rng(0).permutation(use.sum())[MAX_PIXELS:]]] = False
    if use.sum() < MIN_PIXELS:
        why = f" ({n_lit - int(use.sum())} of {n_lit} saturated)" if np.isfinite(saturated_dn) and n_lit > use.sum() else ""
        return Failure(FailureCode.TOO_FEW_POINTS, f"{int(use.sum())} lit-disk pixels clear of the limb and terminator{why}, "
                                                   f"the law fit needs {MIN_PIXELS}")
    y = img[uv[use, 1].astype(np.intp), uv[use, 0].astype(np.intp)] - background_dn
    return uv[use], y, mu0[use], mu[use], alpha[use]


def _grid(law: ReflectanceLaw, mu0: F64, mu: F64, alpha: F64) -> tuple[F64, F64]:
    """The law's free-parameter values (G,) across its range and the radiance factors (G, N) at them (one row
    for a law without a free parameter)."""
    if law.free_parameter is None:
        return np.array([np.nan]), law.radiance_factor(mu0, mu, alpha)[None, :]
    values, laws = _grid_laws(law)
    if law.name == "hapke":  # one call for the grid of w (ReflectanceLaw.radiance_factors), the same bits
        return values, law.radiance_factors(law.free_parameter, values, mu0, mu, alpha)
    return values, np.stack([g.radiance_factor(mu0, mu, alpha) for g in laws])


@lru_cache(maxsize=16)
def _grid_laws(law: ReflectanceLaw) -> tuple[F64, tuple[ReflectanceLaw, ...]]:
    """The ``GRID_POINTS`` values across the range of ``law``'s free parameter and the law at each (made once)."""
    name = law.free_parameter
    rng = PARAMETER_RANGES[name]
    lo = rng.lo + (1e-6 if rng.lo_open else 0.0)
    hi = rng.hi - (1e-6 if rng.hi_open else 0.0)
    values = np.linspace(lo, hi, GRID_POINTS)
    values.setflags(write=False)
    return values, tuple(law.with_parameter(name, float(v)) for v in values)


def _best(grid: tuple[F64, F64], y: F64, use: NDArray[np.bool_]) -> tuple[float, float, float]:
    """(parameter, albedo A, residual sum of squares) of eq. F1 on the pixels ``use``: A in closed form at each
    grid value, the minimum of the RSS curve refined by a parabola through it and its neighbours (the RSS
    is smooth in the parameter), and A and the RSS there by linear interpolation of the grid."""
    values, f = grid
    fu, yu = f[:, use], y[use]
    ff = np.einsum("gn,gn->g", fu, fu)
    fy = fu @ yu
    A = np.where(ff > 0, fy / np.where(ff > 0, ff, 1.0), 0.0)
    rss = float(yu @ yu) - A * fy  # Σ (y − A f)² at the least-squares A
    rss = np.where(np.isfinite(rss), rss, np.inf)  # a parameter value where the law is undefined
    k = int(np.argmin(rss))
    if values.size < 3:
        return float(values[k]), float(A[k]), float(rss[k])
    j = min(max(k, 1), values.size - 2)
    r0, r1, r2 = rss[j - 1], rss[j], rss[j + 1]
    if not np.isfinite(r0 + r1 + r2):
        return float(values[k]), float(A[k]), float(rss[k])
    curv = r0 - 2.0 * r1 + r2
    t = 0.5 * (r0 - r2) / curv if curv > 0 else float(k - j)
    t = float(np.clip(t, -1.0, 1.0))
    h = values[j + 1] - values[j]
    value = float(np.clip(values[j] + t * h, values[0], values[-1]))
    w = abs(t)
    fv = (1.0 - w) * fu[j] + w * fu[j + (1 if t > 0 else -1)]  # f at the refined value, interpolated in the parameter
    ffv = float(fv @ fv)
    Av = float(fv @ yu) / ffv if ffv > 0 else 0.0
    r = yu - Av * fv
    rv = float(r @ r)
    if rv > rss[k]:  # the refinement did not help (the RSS is not parabolic there)
        return float(values[k]), float(A[k]), float(rss[k])
    return value, Av, rv


__all__ = ["CANDIDATES", "LawEstimate", "albedo_scale", "clear_of_limb_and_terminator", "disk_geometry", "estimate_law"]
