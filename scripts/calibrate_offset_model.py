"""Calibration of the fast limb-offset model's consider terms on this project's renderer
(``opnav.sim.limb_scenarios``) — never on the independent renderer that ``scripts/bench_transfer.py``
evaluates with.

    python scripts/calibrate_offset_model.py [--scenes 24] [--seeds 3] [--seed 7]
    python scripts/calibrate_offset_model.py --floor-only --floor-laws all [--floor-radius all] [--floor-triaxial]
        [--floor-by-law] [--scenes 120]
    python scripts/calibrate_offset_model.py --albedo [--scenes 120] [--seed 1] [--profile-fit]
    python scripts/calibrate_offset_model.py --triaxial [--scenes 250] [--seed 31] [--check-seed 32]

1. Model floor (``opnav.measure.pipeline.MODEL_FLOOR_PX``): on noise-free, smooth frames at random
   phases, radii and centres (lunar-Lambert, PSF σ 0.8 px) with the law known, the corrected points'
   offsets from the exact limb conic are split into b₀ + b₁ cos φ + b₂ sin φ; the floor is the RMS of
   b₀ and of |(b₁, b₂)| over the frames; with ``--floor-laws all --floor-radius all`` the radius law of each phase bin
   (``MODEL_FLOOR_PX``) and, with ``--floor-by-law``, each reflectance law's scale on it (``MODEL_FLOOR_LAW_SCALE``);
   with ``--profile-fit`` the limb-profile fit's floor (``PROFILE_FLOOR_PX``, ``PLAIN_FLOOR_PX``), whose radius law
   also scales with the PSF σ that fit solved, (σ / 1 px)^κ per phase bin.
2. Scatter gain (``SCATTER_GAIN``): on noisy, albedo-textured frames (amplitude 0.1–0.35, scale
   0.03–0.1 of the radius) the centre NEES (2 dof) is computed for gains 1–4 of the measured limb
   scatter; the gain whose mean NEES is 2 is printed.
3. Albedo gain (``--albedo``: ``ALBEDO_OFFSET_GAIN``, ``ALBEDO_RADIUS_EXPONENT``): on noisy frames at random
   radii (20–300 px), phases (0–90°), laws (lunar-Lambert, Lommel–Seeliger, Lambert), PSF σ (0.6–1.4 px) and
   textures (contrast 0.05–0.35 on 80 % of them, scale 0.02–0.15 R) with the law known, the corrected limb's
   mean and first-harmonic offsets from the exact conic are fitted as Gaussian with σ = g c (R/100)^(−β), c the
   measured albedo contrast (``opnav.measure.albedo_contrast``), gross failures (> 10 Student-t scales) left out; with
   ``--profile-fit`` for the limb placed by the limb-profile fit, apart for the frames it placed with its fine albedo
   model (``PROFILE_RICH_ALBEDO_*``) and the others (``PROFILE_ALBEDO_OFFSET_GAIN``).
4. Triaxial term (``--triaxial``: ``TRIAXIAL_FLOOR_PX``): on the floor's noise-free frames of triaxial bodies (axes
   0.5–1 of the longest), σ² = floor² + (k η)² with η = 1 − c/a, k fitted per phase bin by Gaussian maximum likelihood
   (``opnav.measure.pipeline.model_floor``), then checked on frames of another seed.
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np
from scipy.optimize import minimize, minimize_scalar
from scipy.spatial.transform import Rotation

from opnav.limb import ExtractionConfig, profile_fit
from opnav.limb.ellipse_fit import sampson_distance
from opnav.limb.points import ALBEDO_MODELS
from opnav.limb.profile_fit import GRADIENT_MIN_RADIUS_PX
from opnav.measure.measurement import measure_extraction
from opnav.measure.pipeline import (
    ALBEDO_REFERENCE_RADIUS_PX,
    FLOOR_KNEE_PX,
    FLOOR_PSF_REFERENCE_PX,
    PROFILE_BAND_ALBEDO_OFFSET_GAIN,
    PROFILE_BAND_ALBEDO_PHASE_EXPONENT,
    PROFILE_BAND_ALBEDO_RADIUS_EXPONENT,
    Photometry,
    albedo_length,
    band_albedo_sigma,
    band_phase_factor,
    corrected_noise_model,
    disk_albedo_sigma,
    model_floor,
    model_floor_px,
    photometric_extract,
    radius_law_px,
)
from opnav.sim.limb_scenarios import LimbScenario, build, noisy_image, reference_signal
from opnav.sim.render import OpticsConfig, SurfaceConfig
from opnav.sim.sensor import SensorConfig, apply_sensor

GAINS = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0)
PHASE_BINS = ((0.0, 60.0), (60.0, 100.0), (100.0, 180.0))
FINE_PHASE_BINS = ((0.0, 60.0), (60.0, 100.0), (100.0, 120.0), (120.0, 135.0), (135.0, 180.0))


def random_scenario(rng, name: str, *, textured: bool) -> LimbScenario:
    radius = float(np.exp(rng.uniform(np.log(40.0), np.log(300.0))))
    margin = radius + 20.0
    centre = (float(rng.uniform(margin, 1024 - margin)), float(rng.uniform(margin, 1024 - margin)))
    surface = SurfaceConfig()
    if textured:
        surface = SurfaceConfig(texture_amplitude=float(rng.uniform(0.1, 0.35)), texture_scale=float(rng.uniform(0.03, 0.1)),
                                texture_seed=int(rng.integers(1 << 16)))
    return LimbScenario(name, radius_px=radius, center_px=centre, phase_deg=float(rng.uniform(0.0, 120.0)),
                        sun_azimuth_deg=float(rng.uniform(0.0, 360.0)), surface=surface)


FLOOR_LAWS = ("lunar_lambert", "lommel_seeliger", "lambert", "minnaert", "hapke")


FLOOR_RADII_PX = {"large": (40.0, 300.0), "small": (12.0, 40.0), "all": (12.0, 300.0)}
"""Apparent-radius ranges of the floor frames (``--floor-radius``), log-uniform."""


QUIET = SensorConfig(gain_e_per_dn=1.0, read_noise_e=0.0, shot_noise=False, bias_dn=100.0, bits=16, full_well_e=1e9,
                     quantum_efficiency=1.0)
"""A noise-free 16-bit sensor: the floor frames' and the triaxial frames' images."""
TRIAXIAL_AXIS_RATIO = (0.85, 1.0)
"""Range of the two shorter semi-axes over the longest (uniform) of ``--floor-triaxial`` bodies."""
MOON_RADIUS_M = 1737400.0


def floor_scenario(rng, name: str, radii: tuple[float, float] = FLOOR_RADII_PX["large"], *,
                   triaxial: bool = False, ratios: tuple[float, float] = TRIAXIAL_AXIS_RATIO) -> LimbScenario:
    """A smooth floor frame over every law, PSF σ 0.5–1.5 px and phases to 150° (``--floor-laws all``); with
    ``triaxial`` a Moon-size ellipsoid whose shorter semi-axes are :data:`TRIAXIAL_AXIS_RATIO` of the longest, at a
    uniformly random orientation (the osculating-sphere approximation of the model is then tested too)."""
    radius = float(np.exp(rng.uniform(np.log(radii[0]), np.log(radii[1]))))
    margin = radius + 20.0
    centre = (float(rng.uniform(margin, 1024 - margin)), float(rng.uniform(margin, 1024 - margin)))
    shape = {}
    if triaxial:
        ratios = np.sort(rng.uniform(*ratios, size=2))[::-1]
        euler = Rotation.random(random_state=int(rng.integers(1 << 31))).as_euler("xyz", degrees=True)
        shape = {"radii_m": (MOON_RADIUS_M, MOON_RADIUS_M * float(ratios[0]), MOON_RADIUS_M * float(ratios[1])),
                 "euler_deg": tuple(float(x) for x in euler)}
    return LimbScenario(name, radius_px=radius, center_px=centre, phase_deg=float(rng.uniform(0.0, 150.0)),
                        sun_azimuth_deg=float(rng.uniform(0.0, 360.0)),
                        surface=SurfaceConfig(reflectance=str(rng.choice(FLOOR_LAWS))),
                        optics=OpticsConfig(psf_sigma_px=float(rng.uniform(0.5, 1.5))), **shape)


def gaussian_power_fit(b: np.ndarray, radius: np.ndarray, dof: int, *, reference_px: float, start: tuple[float, ...],
                       contrast: np.ndarray | float = 1.0, length: np.ndarray | None = None) -> tuple[float, ...]:
    """(a, γ) of the Gaussian maximum-likelihood fit of offsets ``b`` (``dof`` components per frame summed in b²) with
    σ = a · contrast · (R / ``reference_px``)^(−γ) per component, Nelder–Mead from (a, γ) = ``start``: the standard
    deviation a covariance must carry (a Student-t scale is not one).  With ``length`` ℓ (a pattern's correlation length
    in units of its reference) σ gains a factor ℓ^δ and the result is (a, γ, δ), from ``start`` (a, γ, δ)."""
    def nll(p):
        sig = np.exp(p[0]) * (radius / reference_px) ** (-p[1]) * contrast
        if length is not None:
            sig = sig * length ** p[2]
        return float(np.sum(dof * np.log(sig) + 0.5 * b**2 / sig**2))
    r = minimize(nll, [np.log(start[0]), *start[1:]], method="Nelder-Mead")
    return (float(np.exp(r.x[0])), *map(float, r.x[1:]))


def radius_law_fit(b: np.ndarray, radius: np.ndarray, dof: int, psf: np.ndarray | None = None) -> tuple[float, ...]:
    """(a, γ, γₛ) of the floor's radius law per component, σ = a (R/40)^(−γ) at R ≥ 40 px and a (R/40)^(−γₛ) below
    (``opnav.measure.pipeline.model_floor_px``), by Gaussian maximum likelihood (Nelder–Mead from a = 0.05, γ = γₛ = 0.5):
    one power law over 12–300 px left the 12–25 px frames at RMS z 1.3–1.9, the small limbs' slope being 1.1–1.6
    against 0.4–0.9 above 40 px.  With ``psf`` (each frame's PSF σ, px) also κ of a factor (σ / 1 px)^κ:
    (a, γ, γₛ, κ)."""
    knee = FLOOR_KNEE_PX
    scaled = np.ones_like(radius) if psf is None else psf / FLOOR_PSF_REFERENCE_PX

    def nll(p):
        sig = np.exp(p[0]) * (radius / knee) ** -np.where(radius >= knee, p[1], p[2])
        if psf is not None:
            sig = sig * scaled ** p[3]
        return float(np.sum(dof * np.log(sig) + 0.5 * b**2 / sig**2))
    r = minimize(nll, [np.log(0.05), 0.5, 0.5] + ([] if psf is None else [1.0]), method="Nelder-Mead",
                 options={"maxiter": 4000, "maxfev": 4000})
    return (float(np.exp(r.x[0])), *map(float, r.x[1:]))


def floor_radius_law(b0, b1, phases, radii, bins, psf=None) -> list[tuple[float, ...]]:
    """Per phase bin: RMS offsets by radius and the fitted σ = a (R/40)^(−γ) (``--floor-radius all``); returns the
    rows (phase up to, a₀, γ₀, γ₀ₛ, a₁, γ₁, γ₁ₛ) of the bins with at least 5 frames, with ``psf`` (each frame's PSF σ)
    σ = a (R/40)^(−γ) (σ_PSF / 1 px)^κ and the rows (…, κ₀, κ₁)."""
    edges = (12.0, 25.0, 40.0, 80.0, 160.0, 300.0)
    print("\n| phase, deg | " + " | ".join(f"{lo:g}–{hi:g} px σ0 / σ1" for lo, hi in itertools.pairwise(edges))
          + " | a0 | γ0 | γ0 below 40 px | a1 | γ1 | γ1 below 40 px |\n|" + "---|" * (len(edges) + 6))
    rows = []
    for lo, hi in bins:
        m = (phases >= lo) & (phases < hi)
        if m.sum() < 5:
            continue
        cells = []
        for r0, r1 in itertools.pairwise(edges):
            k = m & (radii >= r0) & (radii < r1)
            cells.append(f"{np.sqrt(np.mean(b0[k] ** 2)):.3f} / {np.sqrt(np.mean(b1[k] ** 2) / 2):.3f} ({int(k.sum())})"
                         if k.any() else "—")
        a0, g0, h0, *k0 = radius_law_fit(b0[m], radii[m], 1, None if psf is None else psf[m])
        a1, g1, h1, *k1 = radius_law_fit(b1[m], radii[m], 2, None if psf is None else psf[m])
        kappa = "" if psf is None else f" κ0 {k0[0]:.2f} κ1 {k1[0]:.2f} |"
        print(f"| {lo:g}–{hi:g} | " + " | ".join(cells) + f" | {a0:.4f} | {g0:.2f} | {h0:.2f} | {a1:.4f} | {g1:.2f} | {h1:.2f} |"
              + kappa)
        rows.append((hi, round(a0, 4), round(g0, 2), round(h0, 2), round(a1, 4), round(g1, 2), round(h1, 2),
                     *(round(k, 2) for k in (*k0, *k1))))
    return rows


def law_scales(b0, b1, phases, radii, laws, rows, bins, psf=None) -> dict[str, tuple[tuple[float, float, float], ...]]:
    """Per reflectance law and phase bin, the Gaussian maximum-likelihood scale kᵢ = RMS(bᵢ / σᵢ) (b₁ of 2 components)
    of the offsets over the pooled radius law ``rows`` (``--floor-by-law``: ``opnav.measure.pipeline.MODEL_FLOOR_LAW_SCALE``);
    prints the table with its frame counts."""
    psf = np.full(len(radii), FLOOR_PSF_REFERENCE_PX) if psf is None else psf
    pooled = np.array([radius_law_px(rows, p, r, s) for p, r, s in zip(phases, radii, psf)])
    table = {}
    print("\n| law | " + " | ".join(f"{lo:g}–{hi:g}° k0 / k1 (frames)" for lo, hi in bins) + " |\n|" + "---|" * (len(bins) + 1))
    for law in sorted(set(laws)):
        cells, out = [], []
        for lo, hi in bins:
            m = (laws == law) & (phases >= lo) & (phases < hi)
            if m.sum() < 5:
                cells.append("—")
                continue
            k0 = float(np.sqrt(np.mean((b0[m] / pooled[m, 0]) ** 2)))
            k1 = float(np.sqrt(np.mean((b1[m] / pooled[m, 1]) ** 2) / 2))
            cells.append(f"{k0:.2f} / {k1:.2f} ({int(m.sum())})")
            out.append((hi, round(k0, 2), round(k1, 2)))
        print(f"| {law} | " + " | ".join(cells) + " |")
        table[str(law)] = tuple(out)
    return table


def floor_check(b0, b1, phases, radii, laws, models, *, profile_fit: bool = False, psf=None) -> None:
    """RMS z₀ / z₁ of the frames' offsets against the pipeline's floor as it stands (``model_floor_px`` at each frame's
    phase, radius and law; the limb-profile fit's with ``profile_fit``, for the albedo model each frame kept), by
    apparent radius: on frames of a seed not calibrated on, how well the floor holds."""
    psf = [None] * len(radii) if psf is None else psf
    floor = np.array([model_floor_px(p, r, str(law), profile_fit=profile_fit, plain=m == "plain", psf_sigma_px=s)
                      for p, r, law, m, s in zip(phases, radii, laws, models, psf)])
    print("\n| radius, px | frames | RMS z0 | RMS z1 |\n|---|---|---|---|")
    for lo, hi in ((12.0, 40.0), (40.0, 100.0), (100.0, 300.0), (12.0, 300.0)):
        m = (radii >= lo) & (radii <= hi)
        if m.any():
            print(f"| {lo:g}–{hi:g} | {int(m.sum())} | {np.sqrt(np.mean((b0[m] / floor[m, 0]) ** 2)):.2f} | "
                  f"{np.sqrt(np.mean((b1[m] / floor[m, 1]) ** 2) / 2):.2f} |")


def offset_coefficients(conic, uv_ideal_px: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(b₀, b₁, b₂): the points' distances from the true limb ``conic`` fitted by b₀ + b₁ n_u + b₂ n_v (least squares)."""
    d = sampson_distance(conic, uv_ideal_px)
    b, *_ = np.linalg.lstsq(np.column_stack([np.ones(len(normal)), normal[:, 0], normal[:, 1]]), d, rcond=None)
    return b


def offset_modes(points, conic) -> tuple[float, float]:
    b = offset_coefficients(conic, points.uv_ideal_px, points.normal)
    return float(b[0]), float(np.hypot(b[1], b[2]))


ALBEDO_LAWS = ("lunar_lambert", "lommel_seeliger", "lambert")


def albedo_scenario(rng, name: str) -> LimbScenario:
    radius = float(np.exp(rng.uniform(np.log(20.0), np.log(300.0))))
    amp = float(rng.choice([0.0, rng.uniform(0.05, 0.35)], p=[0.2, 0.8]))
    scale = float(np.exp(rng.uniform(np.log(0.02), np.log(0.15))))
    law = str(rng.choice(ALBEDO_LAWS))
    psf = float(rng.uniform(0.6, 1.4))
    margin = radius + 20.0
    return LimbScenario(name, radius_px=radius, center_px=(float(rng.uniform(margin, 1024 - margin)), float(rng.uniform(margin, 1024 - margin))),
                        phase_deg=float(rng.uniform(0.0, 90.0)), sun_azimuth_deg=float(rng.uniform(0.0, 360.0)),
                        surface=SurfaceConfig(reflectance=law, texture_amplitude=amp, texture_seed=int(rng.integers(1 << 16)),
                                              texture_scale=scale),
                        optics=OpticsConfig(psf_sigma_px=psf))


def band_albedo_scenario(rng, name: str) -> LimbScenario:
    """A textured limb the limb-profile fit places without its albedo gradient (12–40 px), full to crescent
    (phase 0–150°), every law, PSF 0.5–1.5 px: the frames of ``--albedo-band``."""
    radius = float(np.exp(rng.uniform(np.log(12.0), np.log(GRADIENT_MIN_RADIUS_PX))))
    amp = float(rng.uniform(0.02, 0.3))
    scale = float(np.exp(rng.uniform(np.log(0.02), np.log(0.15))))
    margin = radius + 20.0
    centre = (float(rng.uniform(margin, 1024 - margin)), float(rng.uniform(margin, 1024 - margin)))
    return LimbScenario(name, radius_px=radius, center_px=centre, phase_deg=float(rng.uniform(0.0, 150.0)),
                        sun_azimuth_deg=float(rng.uniform(0.0, 360.0)),
                        surface=SurfaceConfig(reflectance=str(rng.choice(FLOOR_LAWS)), texture_amplitude=amp,
                                              texture_seed=int(rng.integers(1 << 16)), texture_scale=scale),
                        optics=OpticsConfig(psf_sigma_px=float(rng.uniform(0.5, 1.5))))


def band_albedo_gain(scenes: int, seed: int) -> None:
    """Step 3b: the band-contrast albedo term of limbs the profile fit places without its gradient,
    σ = g c_b (R/100)^(−β) per component (``PROFILE_BAND_ALBEDO_*`` of ``opnav.measure.pipeline``; c_b the fit's
    ``band_contrast``, eq. F3 of ``opnav.limb.profile_fit``), fitted by Gaussian maximum likelihood to the mean and
    first-harmonic offsets of ``scenes`` noisy textured frames (:func:`band_albedo_scenario`), law given."""
    rng = np.random.default_rng(seed)
    config = ExtractionConfig()
    rows = []
    for k in range(scenes):
        sc = build(band_albedo_scenario(rng, f"band_albedo_{k}"))
        fe = photometric_extract(noisy_image(sc, 2000 + k), sc.camera, config, body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                                 sun_dir_cam=sc.sun_dir_cam, photometry=Photometry(law=sc.scenario.surface.law))
        e = fe.extraction
        fit = None if e.limb_offsets is None else e.limb_offsets.fit
        if fit is None or fit.gradient or not np.isfinite(fit.band_contrast) or fit.band_contrast <= 0:
            continue
        inl = e.fit.inliers
        b = offset_coefficients(sc.truth.conic, e.limb_points.uv_ideal_px[inl], e.limb_points.normal[inl])
        rows.append((float(np.sqrt(np.prod(e.fit.ellipse.semi_axes_px))), fit.band_contrast, *b, sc.scenario.phase_deg,
                     sc.scenario.surface.texture_amplitude, FLOOR_LAWS.index(sc.scenario.surface.reflectance),
                     *disk_albedo_sigma(e), *band_albedo_sigma(e)))
    a = np.array(rows)
    disk = a[:, 8] > 0
    if disk.any():  # the frames whose lit disk gives eq. C2 too: which term states their offsets
        print(f"{int(disk.sum())} of the frames have the lit disk's contrast too; RMS z₀ / z₁ there (the constants in "
              "opnav.measure.pipeline):")
        for name, s0, s1 in (("eq. C2 (lit disk)", a[disk, 8], a[disk, 9]), ("eq. C4 (band)", a[disk, 10], a[disk, 11]),
                             ("the larger", np.maximum(a[disk, 8], a[disk, 10]), np.maximum(a[disk, 9], a[disk, 11]))):
            z0 = a[disk, 2] / s0
            z1 = np.r_[a[disk, 3], a[disk, 4]] / np.r_[s1, s1]
            print(f"  {name}: {np.sqrt(np.mean(z0**2)):.2f} / {np.sqrt(np.mean(z1**2)):.2f}")
    radius, c, phase, amp, law = a[:, 0], a[:, 1], a[:, 5], a[:, 6], a[:, 7]
    b1 = np.hypot(a[:, 3], a[:, 4])
    lit = band_phase_factor(phase)
    g0, beta0, delta0 = gaussian_power_fit(a[:, 2], radius, 1, reference_px=ALBEDO_REFERENCE_RADIUS_PX, start=(1.0, 0.2, 1.0),
                                           contrast=c, length=lit)
    g1, beta1, delta1 = gaussian_power_fit(b1, radius, 2, reference_px=ALBEDO_REFERENCE_RADIUS_PX, start=(1.0, 0.2, 1.0),
                                           contrast=c, length=lit)
    print(f"band-contrast albedo term over {len(a)} textured frames of 12–{GRADIENT_MIN_RADIUS_PX:g} px "
          f"(of {scenes}), σ = g·c_b·(R/100)^−β·(1 + α/90°)^δ:")
    print(f"PROFILE_BAND_ALBEDO_OFFSET_GAIN = ({g0:.3f}, {g1:.3f})\nPROFILE_BAND_ALBEDO_RADIUS_EXPONENT = ({beta0:.3f}, {beta1:.3f})"
          f"\nPROFILE_BAND_ALBEDO_PHASE_EXPONENT = ({delta0:.3f}, {delta1:.3f})")
    (h0, h1), (gamma0, gamma1), (e0, e1) = (PROFILE_BAND_ALBEDO_OFFSET_GAIN, PROFILE_BAND_ALBEDO_RADIUS_EXPONENT,
                                            PROFILE_BAND_ALBEDO_PHASE_EXPONENT)
    t0 = h0 * c * (radius / ALBEDO_REFERENCE_RADIUS_PX) ** -gamma0 * lit**e0
    t1 = h1 * c * (radius / ALBEDO_REFERENCE_RADIUS_PX) ** -gamma1 * lit**e1
    print(f"with the constants in opnav.measure.pipeline ({h0}, {h1}; {gamma0}, {gamma1}; {e0}, {e1}): RMS z₀ / z₁ "
          f"{np.sqrt(np.mean((a[:, 2] / t0) ** 2)):.2f} / {np.sqrt(np.mean((np.r_[a[:, 3], a[:, 4]] / np.r_[t1, t1]) ** 2)):.2f}")
    s0 = g0 * c * (radius / ALBEDO_REFERENCE_RADIUS_PX) ** -beta0 * lit**delta0
    s1 = g1 * c * (radius / ALBEDO_REFERENCE_RADIUS_PX) ** -beta1 * lit**delta1
    print(f"c_b against the texture amplitude: median ratio {np.median(c / amp):.3f} (quartiles "
          f"{np.percentile(c / amp, 25):.3f} / {np.percentile(c / amp, 75):.3f})")
    print("\n| frames by | frames | RMS z₀ / z₁, this fit | with the constants in opnav.measure.pipeline |\n|---|---|---|---|")
    groups = ([(f"phase {lo:g}–{hi:g}°", (phase >= lo) & (phase < hi)) for lo, hi in ((0, 60), (60, 100), (100, 150))]
              + [(f"R {lo}–{hi} px", (radius >= lo) & (radius < hi)) for lo, hi in ((12, 20), (20, 30), (30, 40))]
              + [(f"amplitude {lo:g}–{hi:g}", (amp >= lo) & (amp < hi)) for lo, hi in ((0.02, 0.08), (0.08, 0.16), (0.16, 0.3))]
              + [(f"law {name}", law == k) for k, name in enumerate(FLOOR_LAWS)])
    for name, m in groups:
        if m.any():
            rms = [np.sqrt(np.mean(np.square(z))) for z in (a[m, 2] / s0[m], np.r_[a[m, 3], a[m, 4]] / np.r_[s1[m], s1[m]],
                                                             a[m, 2] / t0[m], np.r_[a[m, 3], a[m, 4]] / np.r_[t1[m], t1[m]])]
            print(f"| {name} | {int(m.sum())} | {rms[0]:.2f} / {rms[1]:.2f} | {rms[2]:.2f} / {rms[3]:.2f} |")


def t_scale_fit(b: np.ndarray, radius: np.ndarray, contrast: np.ndarray, nu: float = 4.0) -> tuple[float, float]:
    """(g, β) of the Student-t (ν) maximum-likelihood fit of offsets ``b`` with scale g c (R/100)^(−β)."""
    def nll(p):
        s = np.exp(p[0]) * (radius / 100.0) ** (-p[1]) * contrast
        return float(np.sum(np.log(s) + 0.5 * (nu + 1.0) * np.log1p((b / s) ** 2 / nu)))
    r = minimize(nll, [np.log(0.6), 0.2], method="Nelder-Mead")
    return float(np.exp(r.x[0])), float(r.x[1])


def gaussian_scale_fit(b: np.ndarray, radius: np.ndarray, contrast: np.ndarray, length: np.ndarray, dof: int) -> tuple[float, float, float]:
    """(g, β, δ) of the albedo term σ = g c (R/100)^(−β) ℓ^δ per component, ℓ the pattern's relative correlation length
    (:func:`opnav.measure.pipeline.albedo_length`; :func:`gaussian_power_fit`)."""
    return gaussian_power_fit(b, radius, dof, reference_px=ALBEDO_REFERENCE_RADIUS_PX, start=(0.6, 0.2, 0.5),
                              contrast=contrast, length=length)


GROSS_FAILURE_SCALES = 10.0
"""Frames whose mean offset exceeds this many Student-t scales are gross failures (a limb arc lost in a dark, limb-
darkened patch), not the texture's offsets, and stay out of the Gaussian fit."""


def albedo_gain(scenes: int, seed: int, *, profile_fit: bool = False) -> None:
    """Step 3: the rows of ``scenes`` textured frames, then the albedo term fitted to them (:func:`albedo_fit`); with
    ``profile_fit`` apart for the frames whose limb the fit placed with its fine albedo model
    (``PROFILE_RICH_ALBEDO_*``) and for the others (``PROFILE_ALBEDO_*``)."""
    rng = np.random.default_rng(seed)
    config = ExtractionConfig()
    rows, models = [], []
    for k in range(scenes):
        sc = build(albedo_scenario(rng, f"albedo_{k}"))
        if sc.scenario.surface.texture_amplitude == 0:
            continue
        img = noisy_image(sc, 1000 + k)
        fe = photometric_extract(img, sc.camera, config, body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                                 sun_dir_cam=sc.sun_dir_cam, photometry=Photometry(law=sc.scenario.surface.law, profile_fit=profile_fit))
        e = fe.extraction
        if e.limb_offsets is None or not np.isfinite(e.limb_offsets.albedo_contrast) or (profile_fit and e.limb_offsets.fit is None):
            continue
        inl = e.fit.inliers
        b = offset_coefficients(sc.truth.conic, e.limb_points.uv_ideal_px[inl], e.limb_points.normal[inl])
        radius = float(np.sqrt(np.prod(e.fit.ellipse.semi_axes_px)))
        rows.append((radius, e.limb_offsets.albedo_contrast, *b, albedo_length(e.limb_offsets.albedo_correlation_px, radius),
                     sc.scenario.surface.texture_scale, ALBEDO_LAWS.index(sc.scenario.surface.reflectance), sc.scenario.phase_deg,
                     sc.scenario.optics.psf_sigma_px))
        models.append(e.limb_offsets.fit.model if profile_fit else "")
    a, models = np.array(rows), np.array(models)
    if not profile_fit:
        albedo_fit(a, f"{len(a)} textured frames")
        return
    rich = models == "rich"
    albedo_fit(a[~rich], f"{int((~rich).sum())} textured frames the fit placed with its full or uniform albedo model "
                         "(PROFILE_ALBEDO_*)")
    if rich.any():
        albedo_fit(a[rich], f"{int(rich.sum())} textured frames the fit placed with its fine albedo model (PROFILE_RICH_ALBEDO_*)")


def albedo_fit(a: np.ndarray, label: str) -> None:
    """The albedo term σ = g c (R/100)^(−β) ℓ^δ fitted to the rows ``a`` of :func:`albedo_gain` (the whole of the noisy
    frames' offsets: the terrain, and so the term, persists from frame to frame while the noise does not, and the fit's
    own covariance holds part of the texture's misfit too), with its RMS z by texture scale, law, phase, PSF and radius."""
    radius, c, length, scale, law, phase, psf = a[:, 0], a[:, 1], a[:, 5], a[:, 6], a[:, 7], a[:, 8], a[:, 9]
    g0, beta0 = t_scale_fit(a[:, 2], radius, c)
    g1, beta1 = t_scale_fit(np.r_[a[:, 3], a[:, 4]], np.r_[radius, radius], np.r_[c, c])
    gross = np.abs(a[:, 2]) > GROSS_FAILURE_SCALES * g0 * c * (radius / 100.0) ** -beta0
    ok = ~gross
    b1 = np.hypot(a[ok, 3], a[ok, 4])
    h0, gamma0, delta0 = gaussian_scale_fit(a[ok, 2], radius[ok], c[ok], length[ok], 1)
    h1, gamma1, delta1 = gaussian_scale_fit(b1, radius[ok], c[ok], length[ok], 2)
    p0, q0 = gaussian_power_fit(a[ok, 2], radius[ok], 1, reference_px=ALBEDO_REFERENCE_RADIUS_PX, start=(0.6, 0.2), contrast=c[ok])
    p1, q1 = gaussian_power_fit(b1, radius[ok], 2, reference_px=ALBEDO_REFERENCE_RADIUS_PX, start=(0.6, 0.2), contrast=c[ok])
    print(f"\nalbedo gain over {label}, σ = g·c·(R/100)^−β·ℓ^δ ({int(gross.sum())} gross failures, > "
          f"{GROSS_FAILURE_SCALES:g} t scales, left out of the Gaussian fits; ℓ {np.min(length):.3f}–{np.max(length):.3f}):")
    print("| offset | g | β | δ | without ℓ: g | β | Student-t (ν = 4) scale g | β |\n|---|---|---|---|---|---|---|---|")
    print(f"| mean b₀ | {h0:.3f} | {gamma0:.3f} | {delta0:.3f} | {p0:.3f} | {q0:.3f} | {g0:.3f} | {beta0:.3f} |")
    print(f"| first harmonic (each) | {h1:.3f} | {gamma1:.3f} | {delta1:.3f} | {p1:.3f} | {q1:.3f} | {g1:.3f} | {beta1:.3f} |")
    s0 = h0 * c * (radius / ALBEDO_REFERENCE_RADIUS_PX) ** -gamma0 * length**delta0
    s1 = h1 * c * (radius / ALBEDO_REFERENCE_RADIUS_PX) ** -gamma1 * length**delta1
    t0 = p0 * c * (radius / ALBEDO_REFERENCE_RADIUS_PX) ** -q0
    t1 = p1 * c * (radius / ALBEDO_REFERENCE_RADIUS_PX) ** -q1
    def rms(x):
        return float(np.sqrt(np.mean(np.square(x))))
    groups = ([(f"scale {lo:g}–{hi:g} R", (scale >= lo) & (scale < hi)) for lo, hi in ((0.0, 0.04), (0.04, 0.08), (0.08, 0.2))]
              + [(f"law {name}", law == k) for k, name in enumerate(ALBEDO_LAWS)]
              + [(f"phase {lo:g}–{hi:g}°", (phase >= lo) & (phase < hi)) for lo, hi in ((0, 30), (30, 60), (60, 90))]
              + [(f"PSF {lo:g}–{hi:g} px", (psf >= lo) & (psf < hi)) for lo, hi in ((0.6, 0.9), (0.9, 1.15), (1.15, 1.4))]
              + [(f"R {lo}–{hi} px", (radius >= lo) & (radius < hi)) for lo, hi in ((15, 40), (40, 80), (80, 160), (160, 320))])
    print("\n| frames by | frames | RMS z₀ / z₁ with ℓ | without ℓ |\n|---|---|---|---|")
    for name, m in groups:
        m = m & ok
        if m.any():
            print(f"| {name} | {int(m.sum())} | {rms(a[m, 2] / s0[m]):.2f} / {rms(np.r_[a[m, 3], a[m, 4]] / np.r_[s1[m], s1[m]]):.2f} | "
                  f"{rms(a[m, 2] / t0[m]):.2f} / {rms(np.r_[a[m, 3], a[m, 4]] / np.r_[t1[m], t1[m]]):.2f} |")
    print("\n| R, px | frames | RMS b₀ / c | RMS b₁,₂ / c |\n|---|---|---|---|")
    for lo, hi in ((15, 40), (40, 80), (80, 160), (160, 320)):
        m = (radius >= lo) & (radius < hi)
        if m.any():
            z1 = np.r_[a[m, 3], a[m, 4]] / np.r_[c[m], c[m]]
            print(f"| {lo}–{hi} | {int(m.sum())} | {np.sqrt(np.mean((a[m, 2] / c[m]) ** 2)):.3f} | {np.sqrt(np.mean(z1 ** 2)):.3f} |")


TRIAXIAL_RATIOS = (0.5, 1.0)
"""Range of the shorter semi-axes over the longest of the ``--triaxial`` frames (a Phobos-like body is 0.7–0.8)."""
TRIAXIAL_PHASE_BINS = ((0.0, 60.0), (60.0, 120.0), (120.0, 180.0))


def triaxial_rows(scenes: int, seed: int) -> np.ndarray:
    """(η, phase, b₀, |b₁, b₂|, floor σ₀, σ₁) of the corrected limb of ``scenes`` noise-free triaxial floor frames."""
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(scenes):
        sc = build(floor_scenario(rng, f"triaxial_{k}", FLOOR_RADII_PX["all"], triaxial=True, ratios=TRIAXIAL_RATIOS))
        img = apply_sensor(sc.signal_e * (20000.0 / sc.signal_e.max()), QUIET, np.random.default_rng(0))
        e = photometric_extract(img, sc.camera, ExtractionConfig(), body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                                sun_dir_cam=sc.sun_dir_cam, photometry=Photometry(law=sc.scenario.surface.law)).extraction
        if e.limb_offsets is None:
            continue
        radii = np.asarray(sc.body.radii_m)
        rows.append((1.0 - radii.min() / radii.max(), sc.scenario.phase_deg, *offset_modes(e.limb_points, sc.truth.conic),
                     *model_floor(e, sc.sun_dir_cam)))
    return np.array(rows)


def triaxial_term(scenes: int, seed: int, check_seed: int) -> None:
    a = triaxial_rows(scenes, seed)
    k = np.zeros((len(TRIAXIAL_PHASE_BINS), 2))
    for i, (lo, hi) in enumerate(TRIAXIAL_PHASE_BINS):
        m = (a[:, 1] >= lo) & (a[:, 1] < hi)
        for j, dof in ((0, 1), (1, 2)):
            eta, b, f = a[m, 0], a[m, 2 + j], a[m, 4 + j]

            def nll(lk, eta=eta, b=b, f=f, dof=dof):
                s2 = f**2 + (np.exp(lk) * eta) ** 2
                return float(np.sum(dof * 0.5 * np.log(s2) + 0.5 * b**2 / s2))
            k[i, j] = float(np.exp(minimize_scalar(nll, bounds=(np.log(1e-3), np.log(2.0)), method="bounded").x))
    print(f"triaxial term over {len(a)} frames (seed {seed}): σ² = floor² + (k η)²")
    print("| phase, deg | k₀ px | k₁ px |\n|---|---|---|")
    for (lo, hi), (k0, k1) in zip(TRIAXIAL_PHASE_BINS, k):
        print(f"| {lo:g}–{hi:g} | {k0:.3f} | {k1:.3f} |")
    h = triaxial_rows(scenes, check_seed)
    kk = k[np.searchsorted([hi for _, hi in TRIAXIAL_PHASE_BINS], h[:, 1], side="right").clip(0, len(k) - 1)]
    print(f"\ncheck on {len(h)} frames (seed {check_seed}), RMS z₀ / z₁ with the term (without):")
    print("| η | frames | with | without |\n|---|---|---|---|")
    for lo, hi in ((0.0, 0.1), (0.1, 0.2), (0.2, 0.35), (0.35, 0.6)):
        m = (h[:, 0] >= lo) & (h[:, 0] < hi)
        if m.any():
            z = [np.sqrt(np.mean((h[m, 2 + j] / np.hypot(h[m, 4 + j], kk[m, j] * h[m, 0])) ** 2 / (1 + j))) for j in (0, 1)]
            w = [np.sqrt(np.mean((h[m, 2 + j] / h[m, 4 + j]) ** 2 / (1 + j))) for j in (0, 1)]
            print(f"| {lo:g}–{hi:g} | {int(m.sum())} | {z[0]:.2f} / {z[1]:.2f} | {w[0]:.2f} / {w[1]:.2f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=24)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--floor-only", action="store_true", help="only the model floor (step 1)")
    ap.add_argument("--floor-laws", choices=("lunar_lambert", "all"), default="lunar_lambert",
                    help="the floor frames' laws: lunar-Lambert at PSF 0.8 px and phase ≤ 120° (the original), or every "
                         "law, PSF 0.5–1.5 px, phase ≤ 150°")
    ap.add_argument("--floor-radius", choices=tuple(FLOOR_RADII_PX), default="large",
                    help="with --floor-laws all: apparent radii 40–300 px (large, the original), 12–40 px (small) or 12–300 px (all, "
                         "with the radius law of each phase bin)")
    ap.add_argument("--floor-triaxial", action="store_true",
                    help="with --floor-laws all: triaxial bodies (shorter axes 0.85–1 of the longest) at random orientations")
    ap.add_argument("--floor-by-law", action="store_true",
                    help="with --floor-radius all: also each reflectance law's scale on the pooled radius law, per phase bin")
    ap.add_argument("--profile-fit", action="store_true",
                    help="the floor (PROFILE_FLOOR_PX) or, with --albedo, the albedo gain (PROFILE_ALBEDO_OFFSET_GAIN) of the "
                         "limb-profile fit (Photometry(profile_fit=True)) instead of the offset model's")
    ap.add_argument("--profile-model", choices=("select", *ALBEDO_MODELS), default="select",
                    help="with --profile-fit: the albedo model the fit keeps (opnav.limb.profile_fit.MODEL_CHOICE); "
                         "'plain' calibrates PLAIN_FLOOR_PX, 'full' PROFILE_FLOOR_PX")
    ap.add_argument("--floor-reference", type=int, default=0, metavar="F",
                    help="the floor frames rendered on a grid F× finer, blurred there and binned (reference_signal; 8 "
                         "suffices), not by the renderer's own PSF and pixel tiers (0, the default)")
    ap.add_argument("--albedo", action="store_true", help="only the albedo gain (step 3)")
    ap.add_argument("--albedo-band", action="store_true",
                    help="only the band-contrast albedo term of limbs the profile fit places without its gradient (step 3b)")
    ap.add_argument("--triaxial", action="store_true", help="only the triaxial term (step 4)")
    ap.add_argument("--check-seed", type=int, default=32, help="with --triaxial: the seed of the check frames")
    args = ap.parse_args(argv)
    profile_fit.MODEL_CHOICE = args.profile_model
    if args.triaxial:
        triaxial_term(args.scenes, args.seed, args.check_seed)
        return 0
    if args.albedo:
        albedo_gain(args.scenes, args.seed, profile_fit=args.profile_fit)
        return 0
    if args.albedo_band:
        band_albedo_gain(args.scenes, args.seed)
        return 0
    rng = np.random.default_rng(args.seed)
    config = ExtractionConfig()
    b0, b1, phases, laws, radii, models, psfs = [], [], [], [], [], [], []
    fallbacks = 0
    for k in range(args.scenes):
        name = f"floor_{k}"
        sc = build(floor_scenario(rng, name, FLOOR_RADII_PX[args.floor_radius], triaxial=args.floor_triaxial)
                   if args.floor_laws == "all"
                   else random_scenario(rng, name, textured=False))
        signal = sc.signal_e if not args.floor_reference else reference_signal(sc, args.floor_reference)
        img = apply_sensor(signal * (20000.0 / signal.max()), QUIET, np.random.default_rng(0))
        fe = photometric_extract(img, sc.camera, config, body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                                 sun_dir_cam=sc.sun_dir_cam,
                                 photometry=Photometry(law=sc.scenario.surface.law, profile_fit=args.profile_fit))
        if fe.extraction.limb_offsets is None:
            continue
        if args.profile_fit and fe.extraction.limb_offsets.fit is None:
            fallbacks += 1
            continue
        m0, m1 = offset_modes(fe.extraction.limb_points, sc.truth.conic)
        b0.append(m0)
        b1.append(m1)
        phases.append(sc.scenario.phase_deg)
        laws.append(sc.scenario.surface.reflectance)
        radii.append(sc.scenario.radius_px)
        models.append(fe.extraction.limb_offsets.fit.model if args.profile_fit else "")
        psfs.append(fe.extraction.limb_offsets.psf_sigma_px)  # the fitted σ with the limb-profile fit, as the floor reads it
    b0, b1, phases = np.array(b0), np.array(b1), np.array(phases)
    if args.profile_fit:
        kept = ", ".join(f"{m} {models.count(m)}" for m in ALBEDO_MODELS if m in models)
        print(f"limb-profile fit, {args.profile_model} model (kept: {kept}); {fallbacks} frames fell back to the offset "
              "model and are left out")
    print(f"model floor over {len(b0)} noise-free smooth frames: σ0 = RMS b0 = {np.sqrt(np.mean(np.square(b0))):.4f} px, "
          f"σ1 = RMS |b1, b2| = {np.sqrt(np.mean(np.square(b1))):.4f} px (mean b0 {np.mean(b0):+.4f})")
    print("\n| phase, deg | frames | σ0 px | σ1 px |\n|---|---|---|---|")
    bins = FINE_PHASE_BINS if args.floor_laws == "all" else PHASE_BINS
    for lo, hi in bins:
        m = (phases >= lo) & (phases < hi)
        if m.any():
            print(f"| {lo:g}–{hi:g} | {int(m.sum())} | {np.sqrt(np.mean(b0[m] ** 2)):.4f} | {np.sqrt(np.mean(b1[m] ** 2)):.4f} |")
    radii = np.array(radii)
    laws = np.array(laws)
    psf = np.array(psfs) if args.profile_fit else None  # the profile fit's floors scale with the PSF; the offset model's not
    if args.floor_radius == "all":
        rows = tuple(floor_radius_law(b0, b1, phases, radii, bins, psf))
        prefix = ("PLAIN" if args.profile_model == "plain" else "PROFILE") if args.profile_fit else "MODEL"
        print(f"\n{prefix}_FLOOR_PX rows: {rows!r}")
        if args.floor_by_law:
            name = f"{prefix}_FLOOR_LAW_SCALE"
            print(f"\n{name} rows: {law_scales(b0, b1, phases, radii, laws, rows, bins, psf)!r}")
    if args.floor_laws == "all":
        floor_check(b0, b1, phases, radii, laws, models, profile_fit=args.profile_fit, psf=psf)
    if len(set(laws)) > 1:
        print("\n| law | phase, deg | frames | σ0 px | σ1 px |\n|---|---|---|---|---|")
        for law in sorted(set(laws)):
            for lo, hi in bins:
                m = (laws == law) & (phases >= lo) & (phases < hi)
                if m.any():
                    print(f"| {law} | {lo:g}–{hi:g} | {int(m.sum())} | {np.sqrt(np.mean(b0[m] ** 2)):.4f} | "
                          f"{np.sqrt(np.mean(b1[m] ** 2)):.4f} |")
    if args.floor_only:
        return 0
    nees = {g: [] for g in GAINS}
    for k in range(args.scenes):
        sc = build(random_scenario(rng, f"texture_{k}", textured=True))
        for seed in range(args.seeds):
            img = noisy_image(sc, 1000 + seed)
            fe = photometric_extract(img, sc.camera, config, body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                                     sun_dir_cam=sc.sun_dir_cam, photometry=Photometry(law=sc.scenario.surface.law))
            if fe.extraction.limb_offsets is None:
                continue
            for g in GAINS:
                m = measure_extraction(0, sc.camera, fe.extraction, image=img, radii_m=sc.body.radii_m,
                                       R_cam_from_body=sc.R_cam_from_body, gain_e_per_dn=sc.sensor.gain_e_per_dn,
                                       bias_dn=sc.sensor.bias_dn, sun_dir_cam=sc.sun_dir_cam,
                                       noise_model=corrected_noise_model(fe.extraction, scatter_gain=g))
                if m:
                    e = m.center_px - sc.truth.center_px
                    nees[g].append(float(e @ np.linalg.solve(m.center_cov_px2, e)))
    print(f"\ncentre NEES (2 dof) of {len(nees[GAINS[0]])} textured frames against the scatter gain:")
    print("| gain | mean NEES | median NEES |\n|---|---|---|")
    means = []
    for g in GAINS:
        means.append(float(np.mean(nees[g])))
        print(f"| {g:g} | {means[-1]:.2f} | {np.median(nees[g]):.2f} |")
    gains, means = np.array(GAINS), np.array(means)
    best = float(np.interp(2.0, means[::-1], gains[::-1])) if means.min() <= 2.0 <= means.max() else float(gains[np.argmin(np.abs(means - 2))])
    print(f"\nSCATTER_GAIN for a mean centre NEES of 2: {best:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
