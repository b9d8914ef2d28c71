"""Detector model: expected electrons → digital numbers.

Given the noise-free expected signal S (electrons per pixel, quantum efficiency already
applied) the model draws, in this order:

    e = S + D·t + H                       dark current D (e⁻/s) and fixed hot pixels H   (1)
    e ~ Poisson(e)          for e < T      photon + dark shot noise (if ``shot_noise``)     (2)
    e = round(e + √e · z)   for e ≥ T      its normal approximation, z ~ N(0, 1)           (2')
    e += cosmic-ray tracks                Poisson(N_cr) hits per frame                     (3)
    e = min(e, full_well_e)               pixel saturation (blooming is not modelled)     (4)
    e += σ_read · z'                      read noise, z' ~ N(0, 1) drawn in float32       (5)
    DN = clip(round(e / g + bias), 0, 2^bits − 1)   (eqs. 5–6 in float32)                  (6)

so that for a flat field the DN mean is S/g + bias and its variance (S + σ_read²)/g² + 1/12
(the last term from rounding).  Above T = ``POISSON_NORMAL_THRESHOLD_E`` (1000 e⁻) the shot
noise is the continuity-corrected normal approximation (2'): integer electrons with mean e
(unbiased to < 1e-12 e⁻) and variance e + 1/12 (8e-5 above Poisson's at T, less beyond), but
without Poisson's skewness 1/√e (≤ 0.032) — numpy's Poisson sampler costs ≈ 75 ns per draw there,
a normal ≈ 17.  Hot pixels are a fixed pattern of the sensor (drawn from
``hot_pixel_seed``, the same in every frame); everything else comes from the caller's
generator (the Poisson draws in pixel order, then the normals of eq. 2', the cosmic rays, the
read noise), so a frame is a deterministic function of (signal, config, rng state).

References
----------
Janesick, J. R. (2007), Photon Transfer, SPIE Press, ch. 2–4 (photon-transfer relations above).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

POISSON_NORMAL_THRESHOLD_E = 1000.0
"""Mean electrons at and above which the shot noise is drawn from the normal approximation (eq. 2')."""


@dataclass(frozen=True)
class SensorConfig:
    """Detector and read-out chain.

    Attributes
    ----------
    exposure_s : float
        Exposure time, s (> 0).  Scales the optical signal and the dark current.
    quantum_efficiency : float
        Fraction of incident photons that yield an electron, in (0, 1]; applied by the renderer.
    gain_e_per_dn : float
        Conversion gain, electrons per digital number (> 0); larger = coarser quantisation.
    read_noise_e : float
        Read-noise standard deviation, electrons (≥ 0).
    bias_dn : float
        Offset added by the ADC, DN (≥ 0); keeps read noise on dark pixels from clipping at 0.
    bits : int
        ADC resolution, 12 or 16; output saturates at 2^bits − 1.
    full_well_e : float
        Pixel capacity, electrons (> 0); charge beyond it is lost (no blooming).
    shot_noise : bool
        Draw Poisson photon/dark noise; False keeps the expected value (for noise studies).
    dark_current_e_per_s : float
        Dark current, electrons per second per pixel (≥ 0).
    hot_pixel_fraction : float
        Fraction of pixels that are hot, in [0, 1).
    hot_pixel_e : float
        Extra expected electrons per exposure in a hot pixel (≥ 0).
    hot_pixel_seed : int
        Seed of the fixed hot-pixel map (a property of the sensor, not of the frame).
    cosmic_rays_per_frame : float
        Mean number of cosmic-ray hits per frame (≥ 0), Poisson distributed.
    cosmic_ray_e : float
        Mean charge deposited by one hit, electrons (exponentially distributed).
    cosmic_ray_max_length_px : float
        Tracks have uniformly random length in [0, this] px and random direction.
    """

    exposure_s: float = 5e-5
    quantum_efficiency: float = 0.6
    gain_e_per_dn: float = 2.0
    read_noise_e: float = 10.0
    bias_dn: float = 100.0
    bits: int = 12
    full_well_e: float = 20000.0
    shot_noise: bool = True
    dark_current_e_per_s: float = 0.0
    hot_pixel_fraction: float = 0.0
    hot_pixel_e: float = 2000.0
    hot_pixel_seed: int = 0
    cosmic_rays_per_frame: float = 0.0
    cosmic_ray_e: float = 3000.0
    cosmic_ray_max_length_px: float = 8.0

    def __post_init__(self) -> None:
        def need(name: str, ok: bool, what: str) -> None:
            if not ok:
                raise ValueError(f"SensorConfig.{name} must be {what}, got {getattr(self, name)!r}")

        finite = {n: np.isfinite(float(getattr(self, n))) for n in (
            "exposure_s", "quantum_efficiency", "gain_e_per_dn", "read_noise_e", "bias_dn", "full_well_e",
            "dark_current_e_per_s", "hot_pixel_fraction", "hot_pixel_e", "cosmic_rays_per_frame", "cosmic_ray_e",
            "cosmic_ray_max_length_px")}
        need("exposure_s", finite["exposure_s"] and self.exposure_s > 0, "> 0 s")
        need("quantum_efficiency", finite["quantum_efficiency"] and 0 < self.quantum_efficiency <= 1, "in (0, 1]")
        need("gain_e_per_dn", finite["gain_e_per_dn"] and self.gain_e_per_dn > 0, "> 0")
        need("read_noise_e", finite["read_noise_e"] and self.read_noise_e >= 0, ">= 0")
        need("bias_dn", finite["bias_dn"] and self.bias_dn >= 0, ">= 0")
        need("bits", self.bits in (12, 16), "12 or 16")
        need("full_well_e", finite["full_well_e"] and self.full_well_e > 0, "> 0")
        need("dark_current_e_per_s", finite["dark_current_e_per_s"] and self.dark_current_e_per_s >= 0, ">= 0")
        need("hot_pixel_fraction", finite["hot_pixel_fraction"] and 0 <= self.hot_pixel_fraction < 1, "in [0, 1)")
        need("hot_pixel_e", finite["hot_pixel_e"] and self.hot_pixel_e >= 0, ">= 0")
        need("cosmic_rays_per_frame", finite["cosmic_rays_per_frame"] and self.cosmic_rays_per_frame >= 0, ">= 0")
        need("cosmic_ray_e", finite["cosmic_ray_e"] and self.cosmic_ray_e >= 0, ">= 0")
        need("cosmic_ray_max_length_px", finite["cosmic_ray_max_length_px"] and self.cosmic_ray_max_length_px >= 0,
             ">= 0")

    @property
    def max_dn(self) -> int:
        """Largest output value, 2^bits − 1."""
        return (1 << self.bits) - 1

    @property
    def saturation_dn(self) -> float:
        """The DN a saturated pixel reads (before read noise): min(full_well_e / gain + bias, 2^bits − 1), eqs. (4), (6)."""
        return float(min(self.full_well_e / self.gain_e_per_dn + self.bias_dn, self.max_dn))


@lru_cache(maxsize=8)
def hot_pixel_indices(shape: tuple[int, int], sensor: SensorConfig) -> NDArray[np.intp]:
    """Flat indices of this sensor's hot pixels: a seeded random ``hot_pixel_fraction`` of an image of
    ``shape``.  A pure function of its arguments, memoised (drawing the pattern costs ~50 ms at
    2048²); the returned array is read-only."""
    n = int(round(sensor.hot_pixel_fraction * shape[0] * shape[1]))
    idx = np.random.default_rng(sensor.hot_pixel_seed).choice(shape[0] * shape[1], size=n, replace=False)
    idx.setflags(write=False)
    return idx


def hot_pixel_map(shape: tuple[int, int], sensor: SensorConfig) -> F64:
    """Fixed-pattern hot-pixel electrons (H, W) of this sensor: ``hot_pixel_e`` at the pixels of
    :func:`hot_pixel_indices`, zero elsewhere (eq. 1)."""
    hot = np.zeros(shape)
    hot.flat[hot_pixel_indices(tuple(shape), sensor)] = sensor.hot_pixel_e
    return hot


def cosmic_ray_hits(shape: tuple[int, int], sensor: SensorConfig,
                    rng: np.random.Generator) -> tuple[NDArray[np.intp], F64]:
    """Flat pixel indices (unique, sorted) and charge of this frame's cosmic rays (eq. 3):
    Poisson(``cosmic_rays_per_frame``) straight tracks, each with an exponential total charge spread
    evenly along its length; a pixel several track samples fall in gets their sum."""
    n = int(rng.poisson(sensor.cosmic_rays_per_frame))
    if n == 0:
        return np.empty(0, dtype=np.intp), np.empty(0)
    h, w = shape
    start = rng.uniform([-0.5, -0.5], [w - 0.5, h - 0.5], size=(n, 2))
    length = rng.uniform(0.0, sensor.cosmic_ray_max_length_px, size=n)
    angle = rng.uniform(0.0, 2.0 * np.pi, size=n)
    charge = rng.exponential(sensor.cosmic_ray_e, size=n)
    steps = np.maximum(1, np.ceil(2.0 * length).astype(int) + 1)  # samples every ≤ 0.5 px
    track = np.repeat(np.arange(n), steps)
    frac = np.concatenate([np.linspace(0.0, 1.0, k) if k > 1 else np.zeros(1) for k in steps])
    u = start[track, 0] + frac * length[track] * np.cos(angle[track])
    v = start[track, 1] + frac * length[track] * np.sin(angle[track])
    col, row = np.rint(u).astype(int), np.rint(v).astype(int)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    pixels, which = np.unique(row[inside] * w + col[inside], return_inverse=True)
    deposit = np.zeros(pixels.size)
    np.add.at(deposit, which, (charge / steps)[track][inside])  # in track order, as onto a zero image
    return pixels, deposit


def apply_sensor(signal_e: ArrayLike, sensor: SensorConfig, rng: np.random.Generator) -> NDArray[np.uint16]:
    """Turn expected electrons into a uint16 image of digital numbers, eqs. (1)–(6).

    Parameters
    ----------
    signal_e : array_like of shape (H, W)
        Noise-free expected optical signal, electrons (quantum efficiency applied), ≥ 0.
    sensor : SensorConfig
    rng : numpy.random.Generator
        Source of all per-frame randomness; the same state gives the same bytes.

    Returns
    -------
    ndarray of shape (H, W), uint16
        Digital numbers in [0, 2^bits − 1].

    Raises
    ------
    ValueError
        If ``signal_e`` is not a 2-D array of finite non-negative numbers.

    Without dark current the electrons of eqs. (1)–(4) are kept in float64 only where they are
    non-zero (the lit pixels, the hot pixels and the cosmic-ray hits) and every other pixel is
    read noise alone: no full-frame float64 copy, the same bytes as the dense formulation.
    """
    s = np.asarray(signal_e, dtype=np.float64)
    if s.ndim != 2:
        raise ValueError(f"signal_e must be a 2-D (H, W) array, got shape {s.shape}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    flat = np.ascontiguousarray(s).reshape(-1)
    dark = sensor.dark_current_e_per_s * sensor.exposure_s
    hot = hot_pixel_indices(tuple(s.shape), sensor)
    if dark > 0:  # every pixel is lit: dense
        lit, e = None, flat
    else:  # only non-zero means are drawn and stored (a zero mean draws nothing)
        nonzero = flat != 0
        if sensor.hot_pixel_e > 0:
            nonzero[hot] = True
        lit = np.flatnonzero(nonzero)
        e = flat[lit]
    lo, hi = e.min(initial=0.0), e.max(initial=0.0)  # a NaN propagates to both; the others are 0
    if not (lo >= 0 and hi < np.inf):
        raise ValueError("signal_e must be finite and non-negative electrons")
    e = e + dark  # eq. (1), a new array
    if sensor.hot_pixel_e > 0 and hot.size:
        e[hot if lit is None else np.searchsorted(lit, hot)] += sensor.hot_pixel_e
    if sensor.shot_noise:  # eqs. (2) and (2')
        bright = e >= POISSON_NORMAL_THRESHOLD_E
        faint, bright = np.flatnonzero(~bright), np.flatnonzero(bright)
        e[faint] = rng.poisson(e[faint])
        mean = e[bright]
        e[bright] = np.rint(mean + np.sqrt(mean) * rng.standard_normal(mean.size))
    pixels, deposit = cosmic_ray_hits(s.shape, sensor, rng)  # eq. (3)
    extra, extra_e = pixels[:0], deposit[:0]  # hits on pixels not stored (e = 0 there: 0 + deposit)
    if lit is None:
        e[pixels] += deposit
    elif pixels.size:
        at = np.searchsorted(lit, pixels)
        found = at < lit.size
        found[found] = lit[at[found]] == pixels[found]
        e[at[found]] += deposit[found]
        extra, extra_e = pixels[~found], deposit[~found]
    np.minimum(e, sensor.full_well_e, out=e)  # eq. (4); rounding to float32 is monotonic, so it commutes with min
    extra_e = np.minimum(extra_e, sensor.full_well_e)
    # float32 from here on (6e-8 relative; DN < 2¹⁶)
    if sensor.read_noise_e > 0:
        dn = rng.standard_normal(flat.size, dtype=np.float32)  # eq. (5): σ_read z'
        dn *= np.float32(sensor.read_noise_e)
    else:
        dn = np.zeros(flat.size, dtype=np.float32)
    if lit is None:
        dn += e.astype(np.float32)
    else:
        dn[lit] += e.astype(np.float32)
        dn[extra] += extra_e.astype(np.float32)
    dn /= np.float32(sensor.gain_e_per_dn)  # eq. (6), in place
    dn += np.float32(sensor.bias_dn)
    np.rint(dn, out=dn)
    np.clip(dn, 0, sensor.max_dn, out=dn)
    return dn.astype(np.uint16).reshape(s.shape)
