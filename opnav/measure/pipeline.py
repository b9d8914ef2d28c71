"""One image → limb → photometric correction → measurement: the function ``opnav measure`` and
``opnav replay`` both call, so the two give the same numbers on the same frame.

    extract (``opnav.limb.extraction``)
    →  reflectance law: given (dataset metadata or the command line), or estimated from the lit disk
       (``opnav.measure.reflectance_fit``)
    →  fast limb-offset model and refit (``opnav.limb.offset_model.correct``), on by default for every
       method it covers (``du``, ``du-poly``, ``du-gauss``, ``mortari``, ``zhang``); the PSF solved on the frame
       or, in replay, once for the sequence (``Photometry.solved_psf_px``, ``opnav.measure.psf_calibration``)
    →  the consider σs of the corrected offsets (:func:`offset_uncertainty`) and the lit disk's albedo contrast
       (``opnav.measure.albedo_contrast``)
    →  horizon / cone measurement with covariance (``opnav.measure.measurement.measure_extraction``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from opnav.bodies import Body
from opnav.camera import Camera
from opnav.failure import Failure, FailureCode
from opnav.geometry import phase_angle_deg
from opnav.image.noise import background_stats
from opnav.limb.ellipse_fit import sampson_distance
from opnav.limb.extraction import extract
from opnav.limb.offset_model import (
    MODEL_METHODS,
    BodyView,
    body_view,
    correct,
    estimate_clip,
    estimate_clipped_psf,
    estimate_psf,
    predict_offsets,
    step_fit_radius,
)
from opnav.limb.points import LimbOffsetProfile, unwrap_arc
from opnav.limb.profile_fit import correct_by_profile
from opnav.limb.result import ExtractionResult
from opnav.limb.types import ExpectedBody, ExtractionConfig
from opnav.measure.albedo_contrast import albedo_contrast
from opnav.measure.limb_noise import DU_ZERNIKE5_CORRECTED, EdgeNoiseModel
from opnav.measure.measurement import Measurement, measure_extraction
from opnav.measure.noise_models import default_noise_model
from opnav.measure.reflectance_fit import LawEstimate, albedo_scale, estimate_law
from opnav.photometry import PARAMETER_RANGES, ReflectanceLaw

DEFAULT_LAW = ReflectanceLaw("lunar_lambert")
"""Law assumed when none is given and the image does not constrain one (McEwen's lunar-Lambert)."""
DEFAULT_LAW_SPREAD = (ReflectanceLaw("lambert"), ReflectanceLaw("lommel_seeliger"))
"""With the default law, the offsets are uncertain by the spread between these two extremes."""
PROFILE_LAW_MARGIN = 10.0
"""Where the law would default and the limb-profile fit places the limb, the band is fitted with :data:`DEFAULT_LAW` and
each law of :data:`DEFAULT_LAW_SPREAD` and the likeliest kept; the others whose −2 ln L is within this much of it
("very strong" evidence against the rest on Kass and Raftery's scale, *J. Am. Stat. Assoc.* 90, 773, 1995) stay in the
offsets' spread (:func:`offset_uncertainty`)."""
MODEL_FLOOR_PX = ((60.0, 0.0061, 0.17, 1.18, 0.0042, 0.14, 1.26), (100.0, 0.0060, -0.06, 1.50, 0.0040, 0.22, 1.74),
                  (120.0, 0.0179, 0.54, 1.48, 0.0085, 0.43, 1.85), (135.0, 0.0510, 0.52, 0.90, 0.0311, 0.75, 0.72),
                  (180.0, 0.1393, 0.83, 1.70, 0.0748, 0.81, 2.20))
"""(phase up to, deg; a₀, γ₀, γ₀ₛ, a₁, γ₁, γ₁ₛ): what the offset model leaves of the mean and (each) first-harmonic limb
offset on noise-free frames with the law and PSF known, σᵢ = aᵢ (R / 40 px)^(−γᵢ) at apparent radius R ≥ ``FLOOR_KNEE_PX``
and aᵢ (R / 40 px)^(−γᵢₛ) below it (:func:`model_floor`):
the model is built from 1-D limb profiles, which lose accuracy as the limb's curvature over the operator window grows
(σ ∝ R^−0.5…−1), and near the cusps of crescents it misses most.  Gaussian maximum-likelihood fits per phase bin over
2,789 smooth frames of this project's renderer, every law, PSF σ 0.5–1.5 px, radius 12–300 px, phase to 150°
(``scripts/calibrate_offset_model.py --floor-only --floor-laws all --floor-radius all --floor-by-law --scenes 2800 --seed
12``; 700 frames until session 12, 1,396 in session 13);
never the independent renderer the benchmark evaluates with.  Session 10: refitted after the tiles' offsets became
trimmed means of their points near the tile's arc (``opnav.limb.offset_model._tile_means``, ``_tile_core``), which
halved what the model leaves past 100° of phase.  Session 11: refitted on the renderer with the exact pixel response of
the PSF (``opnav.sim.psf``): within ±0.002 px of session 10's below 120°, 135–180° 0.134 → 0.179 px at 40 px (60
frames in that bin).  Session 12: refitted after the profile came to be read at the fitted limb's normal, with a tile
at each end of the arc and the PSF solve mended (``opnav.limb.offset_model``): a₀ 0.024 → 0.012 px to 60°, 0.028 →
0.014 to 100°, 0.045 → 0.029 to 120°, 0.081 → 0.061 to 135°, 0.179 → 0.133 px past it.  Session 13: a slope of its own
below 40 px (γₛ 1.2–2.2, against γ 0.1–0.6 above it) and, after the profile came to be fitted to the tiles' points at
their own azimuths (``opnav.limb.offset_model._smooth``), refitted over twice the frames: a₀ 0.006–0.092 px.  On frames
of other seeds (not calibrated on), RMS z₀ / z₁ over the 299 frames of 12–40 px of seed 41 1.52 / 1.46 → 1.33 / 1.25
(its 12–18 px frames 1.75 → 1.26), over the 399 frames of 12–300 px of seed 43 1.03 / 0.95 → 0.95 / 0.89.  Session 14:
scaled per law by :data:`MODEL_FLOOR_LAW_SCALE`, refitted after the tiles came to take the limb's own pixel phases
(``opnav.limb.offset_model._limb_phases``) over twice the frames (the second 1,395 had stood at RMS z 1.3 / 1.2 under a
fit to the first): RMS z₀ / z₁ over 797 frames of seed 43 (not calibrated on; ``--scenes 800 --seed 43``, its last
table) 1.04 / 1.00, 12–40 px 0.93 / 0.89, 40–100 px 1.16 / 1.15, 100–300 px 1.04 / 0.98."""
FLOOR_PSF_REFERENCE_PX = 1.0
"""PSF σ, px, at which :data:`PROFILE_FLOOR_PX`'s and :data:`PLAIN_FLOOR_PX`'s rows give their aᵢ."""
FLOOR_KNEE_PX = 40.0
"""Apparent radius, px, below which :data:`MODEL_FLOOR_PX`'s floor follows its small-limb slope γₛ: small limbs lose
accuracy faster (their few points average the tiles' pixel-phase errors less, and the arc curves more over a window)."""
MODEL_FLOOR_LAW_SCALE = {
    "hapke": ((60.0, 0.48, 0.60), (100.0, 0.87, 1.10), (120.0, 0.93, 1.05), (135.0, 1.01, 1.16), (180.0, 1.38, 1.43)),
    "lambert": ((60.0, 1.87, 1.58), (100.0, 0.78, 0.96), (120.0, 0.72, 0.94), (135.0, 0.70, 0.67), (180.0, 0.91, 0.85)),
    "lommel_seeliger": ((60.0, 0.55, 0.66), (100.0, 0.92, 1.12), (120.0, 0.81, 0.97), (135.0, 1.10, 1.20),
                        (180.0, 1.08, 1.14)),
    "lunar_lambert": ((60.0, 0.50, 0.62), (100.0, 0.67, 0.88), (120.0, 0.66, 0.80), (135.0, 0.58, 0.59), (180.0, 0.68, 0.69)),
    "minnaert": ((60.0, 0.62, 1.08), (100.0, 1.53, 0.93), (120.0, 1.55, 1.15), (135.0, 1.33, 1.14), (180.0, 0.84, 0.63)),
}
"""(phase up to, deg; k₀, k₁) by reflectance law (the law the correction used, given or estimated): the factor on
:data:`MODEL_FLOOR_PX`'s pooled radius law for that law, the Gaussian maximum-likelihood scale RMS(bᵢ / σᵢ) of the same
2,789 frames' offsets per law and phase bin (36–235 frames per cell; the command of :data:`MODEL_FLOOR_PX`).
Lambert's dark limb at low phase leaves 1.9× the pooled floor, lunar-Lambert's bright one 0.5×.  Session 14: replaced
the lower bound on large limbs by law (the RMS over 40–300 px per law and phase bin, which at 150–300 px stood above the
radius law and left those frames at RMS z 0.1–0.8); with session 13's model, on 797 frames of seed 43 (not calibrated on) RMS z₀ / z₁ went 0.89 / 0.85 → 1.07 /
1.05 (100–300 px 0.64 / 0.57 → 0.94 / 0.95) and the law-and-bin cells' mean |ln RMS z₀| / |ln RMS z₁| 0.43 / 0.42 →
0.32 / 0.26 (the pooled law alone 0.38 / 0.29)."""
PROFILE_FLOOR_PX = ((60.0, 0.0041, 0.42, 0.54, 0.0027, 0.57, 0.50, 0.54, 0.64),
                    (100.0, 0.0027, -0.04, 1.57, 0.0012, 0.98, 1.48, 0.73, 1.41),
                    (120.0, 0.0052, 0.40, 1.76, 0.0050, 1.60, 0.65, 1.01, 1.43),
                    (135.0, 0.0074, 0.55, 1.21, 0.0082, 1.46, -0.08, 1.13, 1.69),
                    (180.0, 0.0098, 0.85, 1.54, 0.0101, 1.26, 0.46, 1.13, 1.75))
"""The model floor of a limb placed by the limb-profile fit (``opnav.limb.profile_fit``), in :data:`MODEL_FLOOR_PX`'s
form: what the fit leaves of the mean and first-harmonic limb offsets on 2,697 noise-free frames of this project's
renderer (12–300 px, every law, PSF 0.5–1.5 px, phase to 150°; ``python scripts/calibrate_offset_model.py --floor-only
--floor-laws all --floor-radius all --floor-by-law --scenes 2800 --seed 12 --profile-fit``, whose frames the fit could
not take are the offset model's and left out).  Session 16, refitted over 2,712 frames (77 left out) after the fit
gained its albedo gradient (eq. F2) and lost the fits that ran out of iterations: 0–60° a₀ 0.0046 → 0.0041 px, 135–180°
0.0185 → 0.0090 px; on 780 frames of seed 43, not calibrated on (``--scenes 800 --seed 43 --profile-fit``), RMS z₀ / z₁
1.16 / 1.04 (12–40 px 1.49 / 1.12, 40–100 px 0.89 / 0.95, 100–300 px 0.92 / 1.02).  Session 18: times (σ_PSF / 1 px)^κᵢ
(the rows' last two columns, :func:`radius_law_px`), σ_PSF the fit's own: the fit's model error grows with the blur (the
same 40 noise-free scenes at PSF 0.5 / 1.0 / 1.5 px: first-harmonic RMS 0.0011 / 0.0015 / 0.0019 px at 0–30° and 0.0007 /
0.0016 / 0.0040 px at 100–150°, the model chosen by the data), which a floor pooled over PSF 0.5–1.5 px overstated at
0.5 px and understated at 1.5 px; refitted with --profile-model full over the same 2,712 frames (κ₀ 0.54–1.14, κ₁
0.64–1.71; aᵢ at 1 px within 0.001 px of the rows before); on the 783 frames of seed 43 RMS z₀ / z₁ 1.16 / 0.88 (12–40 px
1.51 / 1.11, 40–100 px 0.86 / 0.61, 100–300 px 0.92 / 0.79; the rows before 1.15 / 0.87)."""
PROFILE_FLOOR_LAW_SCALE = {
    "hapke": ((60.0, 0.64, 0.28), (100.0, 0.65, 1.15), (120.0, 1.07, 1.43), (135.0, 1.11, 1.34), (180.0, 1.05, 1.14)),
    "lambert": ((60.0, 1.47, 1.62), (100.0, 0.51, 0.90), (120.0, 0.33, 0.57), (135.0, 0.68, 0.81), (180.0, 0.76, 1.09)),
    "lommel_seeliger": ((60.0, 0.70, 0.35), (100.0, 0.58, 1.32), (120.0, 0.95, 1.34),
                        (135.0, 1.10, 1.19), (180.0, 1.03, 1.15)),
    "lunar_lambert": ((60.0, 0.61, 0.29), (100.0, 0.51, 0.67), (120.0, 0.44, 0.60),
                      (135.0, 0.55, 0.78), (180.0, 0.84, 0.94)),
    "minnaert": ((60.0, 1.16, 1.34), (100.0, 1.88, 0.87), (120.0, 1.56, 0.53),
                 (135.0, 1.31, 0.66), (180.0, 1.29, 0.49)),
}
""":data:`MODEL_FLOOR_LAW_SCALE` of :data:`PROFILE_FLOOR_PX`, from the same frames (each cell the Gaussian
maximum-likelihood scale of its 27–235 frames)."""
PLAIN_FLOOR_PX = ((60.0, 0.0082, 0.59, 0.61, 0.0070, 0.73, 0.70, 0.74, 0.94),
                  (100.0, 0.0055, 0.26, 1.17, 0.0053, 1.02, 1.32, 0.81, 1.40),
                  (120.0, 0.0083, 0.41, 0.75, 0.0076, 1.11, 0.91, 1.11, 1.76),
                  (135.0, 0.0142, 0.56, 0.59, 0.0139, 1.09, 0.39, 1.26, 1.65),
                  (180.0, 0.0173, 0.60, 0.63, 0.0165, 0.99, -0.07, 1.22, 1.66))
PLAIN_FLOOR_LAW_SCALE = {
    "hapke": ((60.0, 0.46, 0.25), (100.0, 0.56, 0.65), (120.0, 0.63, 0.95), (135.0, 0.56, 0.75), (180.0, 0.59, 0.81)),
    "lambert": ((60.0, 1.90, 1.81), (100.0, 1.32, 1.63), (120.0, 0.88, 1.23), (135.0, 1.12, 1.27), (180.0, 1.02, 1.30)),
    "lommel_seeliger": ((60.0, 0.46, 0.26), (100.0, 0.54, 0.61), (120.0, 0.58, 0.88),
                        (135.0, 0.53, 0.72), (180.0, 0.43, 0.58)),
    "lunar_lambert": ((60.0, 0.41, 0.26), (100.0, 0.61, 0.84), (120.0, 1.04, 1.24),
                      (135.0, 1.02, 1.33), (180.0, 1.11, 1.26)),
    "minnaert": ((60.0, 0.76, 1.10), (100.0, 1.43, 0.81), (120.0, 1.58, 0.60),
                 (135.0, 1.48, 0.80), (180.0, 1.53, 0.86)),
}
""":data:`PROFILE_FLOOR_PX` and :data:`PROFILE_FLOOR_LAW_SCALE` of the limb-profile fit's uniform-albedo model (kept where
the data choose it, ``opnav.limb.profile_fit.MODEL_CHOICE``), from the same 2,712 frames with that model forced
(``... --profile-fit --profile-model plain``): 0–60° a₀ / a₁ 0.0085 / 0.0070 px at 40 px (the full model's 0.0041 /
0.0027), Lambert's 1.9× the pooled law: a constant brightness along the arc cannot take what the 1-D profiles miss
along it.  Noise-free, so it is the floor of every frame the model could be given; a noisy frame keeps it only where
the full model fits no better, i.e. where its own model error is below the noise.  Session 18: with the PSF factor of
:data:`PROFILE_FLOOR_PX` (κ₀ 0.74–1.26, κ₁ 0.94–1.75), refitted over 2,725 frames of seed 12."""
TRIAXIAL_FLOOR_PX = ((60.0, 0.113, 0.090), (120.0, 0.274, 0.174), (180.0, 0.340, 0.228))
"""(phase up to, deg; k₀, k₁ px): on a triaxial body the model floor gains k η in quadrature, η = 1 − c/a its shortest
over its longest radius (:func:`model_floor`): the osculating sphere of eq. P1 (with the section radius of
``opnav.limb.offset_model.section_radius_ratio``) misses more as the body departs from a sphere, by about as much at
every apparent radius (a fitted R^−γ gave γ = 0.03–0.09).  Gaussian maximum likelihood per phase bin over 247 noise-free
frames of this renderer (axes 0.5–1 of the longest at random orientations, every law, PSF 0.5–1.5 px, radius 12–300 px,
phase to 150°; ``scripts/calibrate_offset_model.py --triaxial --scenes 250 --seed 31``), RMS z 1.00–1.04 per bin.  On
the frames of another seed (32): RMS z₀ / z₁ 0.60 / 0.64 at η < 0.1, 0.67 / 0.75 at 0.1–0.2, 0.93 / 1.01 at 0.2–0.35,
1.34 / 1.34 at 0.35–0.5, against 1.0–5.7 without the term (docs/results/photometric.md, session 12).  Session 13, refitted
over the floor with its small-limb slope and the profile fitted to the tiles' points: k within 0.006 px of session 12's,
RMS z on seed 32 0.62–1.32 / 0.70–1.32.  Session 14, refitted over the tiles at the limb's pixel phases and the floor
scaled by law: 0–60° 0.118 → 0.113, 60–120° 0.261 → 0.274, 120–180° 0.345 → 0.340 px (k₀); RMS z on seed 32 0.58–1.16 /
0.62–1.20."""
SCATTER_GAIN = 2.8
"""Factor on the measured limb scatter (:func:`corrected_noise_model`), calibrated so that the centre
NEES of textured frames of this project's renderer is χ²(2) (``scripts/calibrate_offset_model.py``)."""
SCATTER_CORRELATION = 0.95
"""Correlation amplitude of the limb's measured scatter (:func:`limb_scatter`) at zero lag: nearly all of it
is spatially correlated (texture), the white part is the image noise's."""
SCATTER_LENGTH_PX = (2.0, 60.0)
"""Bounds of the scatter's measured correlation length, px of arc."""
ALBEDO_OFFSET_GAIN = (1.599, 1.546)
"""(g₀, g₁) px per unit relative albedo contrast at an apparent radius of :data:`ALBEDO_REFERENCE_RADIUS_PX` and a
pattern correlation length ℓ = 1 (:func:`albedo_length`): the standard deviation of the mean and (each) first-harmonic
limb offset an albedo pattern leaves on the corrected limb (eq. C2), fitted with :data:`ALBEDO_RADIUS_EXPONENT` and
:data:`ALBEDO_LENGTH_EXPONENT` by Gaussian maximum likelihood to 166 textured frames of this project's renderer (radius
20–300 px, contrast 0.05–0.35, texture scale 0.02–0.15 R, three laws, phase 0–90°; one gross failure, a mean offset of
30 Student-t scales, left out), ``scripts/calibrate_offset_model.py --albedo --scenes 200 --seed 1``; never the
independent renderer.  (Until session 9 these were the fit's Student-t ν = 4 scales, 0.95 / 0.93, which are not
standard deviations; until session 11 the fit had no ℓ, and the fine patterns' σ were 1.3–1.5× too large, the coarse
ones' 1.4× too small.  Fitted on the renderer with the PSF's exact pixel response, ``opnav.sim.psf``; on the former
sampled-Gaussian blur the same frames gave 1.530 / 1.493, β 0.511 / 0.409, δ 0.924 / 0.821; before session 12's model
changes — the profile read at the fitted limb's normal, end tiles, the PSF solve — 1.635 / 1.567, β 0.570 / 0.443, δ
1.116 / 1.019.)"""
ALBEDO_REFERENCE_RADIUS_PX = 100.0
ALBEDO_RADIUS_EXPONENT = (0.565, 0.445)
"""(β₀, β₁): σ ∝ R^(−β) for the mean and the first harmonic at a fixed ℓ; small limbs show the texture's offsets
more."""
ALBEDO_REFERENCE_LENGTH = 0.5
"""The pattern's correlation length (eq. C3 of ``opnav.measure.albedo_contrast``) the gains refer to, in units of the
strip √(6R) px an operator's window reads into the disk (:func:`albedo_length`)."""
ALBEDO_LENGTH_EXPONENT = (1.124, 1.038)
"""(δ₀, δ₁): σ ∝ ℓ^δ.  Patterns fine against the strip average out along it and along the arc; coarse ones tip the
profile of every point alike (texture scale 0.02–0.04 R: RMS z 0.68 without ℓ, 1.04 with it; 0.08–0.15 R: 1.46, 1.13)."""
PROFILE_ALBEDO_OFFSET_GAIN = (1.306, 1.205)
PROFILE_ALBEDO_RADIUS_EXPONENT = (0.205, 0.287)
PROFILE_ALBEDO_LENGTH_EXPONENT = (0.763, 0.848)
"""(g₀, g₁), (β₀, β₁), (δ₀, δ₁) of :data:`ALBEDO_OFFSET_GAIN`, :data:`ALBEDO_RADIUS_EXPONENT` and
:data:`ALBEDO_LENGTH_EXPONENT` for a limb placed by the limb-profile fit (``opnav.limb.profile_fit``, its albedo
gradient of eq. F2 included), fitted the same way to the 153 textured frames of the same draw that the fit took
(``scripts/calibrate_offset_model.py --albedo --scenes 200 --seed 1 --profile-fit``; one gross failure left out):
RMS z₀ / z₁ 0.75–1.13 / 0.81–1.15 over the texture scales, 0.96–1.08 over the laws.  The fit follows the brightness
along the arc and its first-order change away from the limb, so what a pattern leaves falls off more slowly with the
radius than the offset model's (β 0.21 / 0.29 against 0.57 / 0.45) and less with its scale.  Fitted while the fit
chose between its full and uniform-albedo models only (``--profile-model full`` gives the full model's alone); they stay
for the frames that keep those models now that a finer one is a candidate (:data:`PROFILE_RICH_ALBEDO_OFFSET_GAIN`)."""
PROFILE_RICH_ALBEDO_OFFSET_GAIN = (0.653, 0.609)
PROFILE_RICH_ALBEDO_RADIUS_EXPONENT = (0.404, 0.327)
PROFILE_RICH_ALBEDO_LENGTH_EXPONENT = (0.036, -0.017)
"""The same for a limb the fit placed with its fine albedo model (``LimbProfileFit.model == "rich"``,
``opnav.limb.profile_fit.RICH_BRIGHTNESS_DEGREE``), fitted to the 319 textured frames of the draws of seeds 1, 2 and 3
that chose it (40–320 px; ``calibrate_offset_model.py --albedo --scenes 200 --seed 1 --profile-fit``, ``--seed 2``,
``--seed 3``): RMS z₀ / z₁ 0.96–1.04 / 0.93–1.05 over the texture scales, 0.98–1.01 / 0.92–1.04 over the radii; on the
draw of seed 4 (115 frames, not fitted) 0.96 / 0.96 (0.84 / 0.81 at 40–80 px, 1.05 / 1.01 at 160–320 px).  As for the
full model the term takes the whole of the noisy frames' offsets (the terrain persists from frame to frame; the fit's
own covariance, which the measurement adds, holds part of the texture's misfit too): fitted beside that covariance
instead (0.34 / 0.38, β 0.29 / 0.35; before the fine model's κ was fitted anew and the filter's bias states started
afresh at a change of model) the flyby's filter NEES rose 3.3 → 4.8 and the Moon approach's to 5.7, above its one-run
band, while each frame's centre NEES stayed inside or below its band.  The fine model follows the pattern along the arc
and across the band: what it leaves is half of the full model's at 100 px, falls off faster with the radius (β 0.40 /
0.33) and hardly depends on the pattern's correlation length (δ 0.04 / −0.02)."""
PROFILE_BAND_ALBEDO_OFFSET_GAIN = (1.543, 1.375)
PROFILE_BAND_ALBEDO_RADIUS_EXPONENT = (0.144, 0.298)
PROFILE_BAND_ALBEDO_PHASE_EXPONENT = (1.267, 0.843)
"""(g₀, g₁), (β₀, β₁), (δ₀, δ₁) of eq. C4 (:func:`albedo_offset_sigma`): the mean and first-harmonic offsets per unit band
contrast c_b of a limb the profile fit placed without its albedo gradient.

Fitted by Gaussian maximum likelihood to the 539 textured noisy frames with c_b > 0 among those of ``python
scripts/calibrate_offset_model.py --albedo-band --scenes 800 --seed 21``: 12–40 px, every law, phase 0–150°, PSF
0.5–1.5 px, texture 2–30 % of 0.02–0.15 R, this project's renderer only (never the independent one).  c_b is eq. F3 with
a margin of one standard error (``opnav.limb.profile_fit.BAND_CONTRAST_SE``, session 20).

Held out on the 282 such frames of seed 23 (not fitted), RMS z₀ / z₁:

| frames | with these constants | with 2 SE and its constants (sessions 19–20) |
|---|---|---|
| all | 1.13 / 1.00 | 1.25 / 0.98 |
| phase 0–60° / 60–100° / 100–150° | 1.19 / 0.92, 0.63 / 0.69, 1.37 / 1.35 | 1.48 / 0.99, 0.72 / 0.77, 1.15 / 1.15 |
| radius 12–20 / 20–30 / 30–40 px | 1.13 / 0.91, 0.92 / 0.86, 1.23 / 1.23 | 1.52 / 1.06, 1.08 / 0.97, 0.76 / 0.74 |
| texture below 8 % / 8–16 % / 16–30 % | 1.11 / 0.84, 0.89 / 0.81, 1.36 / 1.25 | 1.78 / 1.00, 0.94 / 0.88, 1.17 / 1.07 |
| Lommel–Seeliger / lunar-Lambert limbs | 1.29 / 1.01, 1.43 / 1.30 | 2.08 / 1.26, 0.88 / 0.76 |

The constants are uncertain because g and β trade: the frames span 12–40 px and R_ref is 100 px.  A 1.5-SE margin gave
g 3.70 / 2.84 with β −0.55 / −0.27; with 2 SE, the first 400 frames alone gave 0.908 / 1.050 and 0.491 / 0.490.
Fitted without the phase factor, the crescents' RMS z was 1.4–1.6 and the full disks' 0.7–0.8.  c_b is 0.27–0.42 of the
texture amplitude (quartiles)."""
ALBEDO_LENGTH_RANGE = (0.4, 1.5)
"""ℓ is held within the calibration frames' measured range (0.41–1.48)."""
CLIP_RELATIVE_SIGMA = {"lit disk": 0.02, "edge profile": 0.15}
"""1σ relative error of a clipped limb's clip level c (eq. P2 of ``opnav.limb.offset_model``; consider term of
:func:`offset_uncertainty`) by where its brightness scale came from: the law fit on the unsaturated lit disk
(0.1 % on the benchmark's gibbous renders, 2 % allowed for the law's extrapolation to the limb), or the edge's profile
with the PSF known (``estimate_clip``: 3–25 % from 1.5× to 16× over the level, ``scripts/bench_saturation.py``)."""
PSF_RELATIVE_SIGMA = 0.03
"""1σ relative error of the PSF σ solved by ``opnav.limb.offset_model.estimate_psf`` (consider term)."""
LAW_REFIT_AZIMUTHS = 8
"""Tiles of the coarse correction whose position the law is fitted again with (:func:`photometric_extract`)."""
SENSITIVITY_AZIMUTHS = 8
"""Tiles of the consider-term profiles (law parameter and PSF perturbed)."""


@dataclass(frozen=True)
class Clip:
    """The saturation level of a clipped limb in the law's radiance units (``level``, eq. P2 of
    ``opnav.limb.offset_model``) and where its brightness scale came from (``source``: a key of
    :data:`CLIP_RELATIVE_SIGMA`)."""

    level: float
    source: str


PROFILE_FIT_DEFAULT = True
"""Whether the product path (``opnav measure``, ``opnav replay``, studies) places the limb by the limb-profile fit
(``Photometry.profile_fit``; ``--profile-fit`` / ``--no-profile-fit``)."""


@dataclass(frozen=True)
class Photometry:
    """How the photometric limb-offset correction is made.

    Attributes
    ----------
    enabled : bool
        False: the raw limb (``--no-photometric``).
    law : ReflectanceLaw or None
        The body's reflectance law; None: estimated from the image (:func:`estimate_law`), or, when the lit disk is too
        small to constrain it, :data:`DEFAULT_LAW` — with the limb-profile fit the likeliest of it and
        :data:`DEFAULT_LAW_SPREAD` by the fit of the limb's own profile (:data:`PROFILE_LAW_MARGIN`).
    psf_sigma_px : float or None
        Gaussian PSF σ, px, known (the law fit and the correction use it); None: solved through the offset model
        from the edge width the image shows (``opnav.limb.offset_model.estimate_psf``).
    solved_psf_px : float or None
        With ``psf_sigma_px`` None: a PSF σ already solved that way for the sequence
        (``opnav.measure.psf_calibration``), used instead of this frame's own solve and for nothing else (the law
        fit keeps the frame's edge width, as without it).
    profile_fit : bool
        True: the limb is placed by the maximum-likelihood fit of the modelled limb profile to the pixels around it
        (``opnav.limb.profile_fit.correct_by_profile``; the PSF σ fitted with it unless ``psf_sigma_px`` is given)
        instead of by moving the operator's points by the offset model, which stays where that fit cannot be made
        (a clipped limb, too few band pixels, no convergence).
    """

    enabled: bool = True
    law: ReflectanceLaw | None = None
    psf_sigma_px: float | None = None
    solved_psf_px: float | None = None
    profile_fit: bool = PROFILE_FIT_DEFAULT

    def __post_init__(self) -> None:
        if self.law is not None and not isinstance(self.law, ReflectanceLaw):
            raise ValueError(f"Photometry.law must be None or an opnav.photometry.ReflectanceLaw, got {type(self.law).__name__}")
        if self.psf_sigma_px is not None and not (np.isfinite(self.psf_sigma_px) and self.psf_sigma_px > 0):
            raise ValueError(f"Photometry.psf_sigma_px must be None or > 0, got {self.psf_sigma_px!r}")
        if self.solved_psf_px is not None and not (np.isfinite(self.solved_psf_px) and self.solved_psf_px > 0):
            raise ValueError(f"Photometry.solved_psf_px must be None or > 0, got {self.solved_psf_px!r}")


@dataclass(frozen=True)
class FrameMeasurement:
    """What one image gave.

    ``extraction``: the limb as measured (photometrically corrected when ``extraction.limb_offsets`` is
    set).  ``raw``: the extraction before the correction (the same object when none was made).
    ``law``: the law the correction used; ``law_estimate``: the fit it came from (None when given or
    defaulted).  ``photometry``: a short note — "off", "given", "estimated", "default (why)", or why no
    correction was made.  ``measurement``: the measurement with covariance.  The consider σs of the
    corrected offsets (:func:`offset_uncertainty`) are ``extraction.limb_offsets.sigma_px``.
    """

    extraction: ExtractionResult
    raw: ExtractionResult
    measurement: Measurement | None
    law: ReflectanceLaw | None
    law_estimate: LawEstimate | None
    photometry: str


def measure_image(t_ns: int, image: ArrayLike, camera: Camera, config: ExtractionConfig | None = None, *,
                  body: Body | None, R_cam_from_body: ArrayLike | None = None, sun_dir_cam: ArrayLike | None = None,
                  photometry: Photometry = Photometry(), gain_e_per_dn: float | None = None,
                  expected: ExpectedBody | None = None, **measure_kw) -> FrameMeasurement:
    """Extract, correct and measure one image (see the module note).

    ``measure_kw`` go to :func:`opnav.measure.measurement.measure_extraction` (noise model, options).
    Without a body, a Sun direction or a method the offset model covers, or for a self-luminous body
    (``Body.self_luminous``, the Sun: its limb is an emission limb, not a reflectance one), no correction is
    made and ``photometry`` says why.
    """
    fe = photometric_extract(image, camera, config, body=body, R_cam_from_body=R_cam_from_body, sun_dir_cam=sun_dir_cam,
                             photometry=photometry, expected=expected)
    if fe.extraction.limb_offsets is not None and "noise_model" not in measure_kw:
        measure_kw["noise_model"] = corrected_noise_model(fe.extraction)
    R = None if R_cam_from_body is None else np.asarray(R_cam_from_body, dtype=np.float64)
    meas = measure_extraction(t_ns, camera, fe.extraction, image=image, radii_m=None if body is None else body.radii_m,
                              R_cam_from_body=R, gain_e_per_dn=gain_e_per_dn, sun_dir_cam=sun_dir_cam, **measure_kw)
    return replace(fe, measurement=meas)


def photometric_extract(image: ArrayLike, camera: Camera, config: ExtractionConfig | None = None, *, body: Body | None,
                        R_cam_from_body: ArrayLike | None = None, sun_dir_cam: ArrayLike | None = None,
                        photometry: Photometry = Photometry(), expected: ExpectedBody | None = None) -> FrameMeasurement:
    """The extraction and photometric steps of :func:`measure_image` (``measurement`` left None): what
    replay's extraction stage runs, so that its measurement stage gets the same corrected limb."""
    config = ExtractionConfig() if config is None else config
    R = None if R_cam_from_body is None else np.asarray(R_cam_from_body, dtype=np.float64)
    sun = None if sun_dir_cam is None else np.asarray(sun_dir_cam, dtype=np.float64)
    raw = extract(image, camera, config, sun_dir_cam=sun, body=body, R_cam_from_body=R, expected=expected)
    result, law, estimate, note, clip, spread = _corrected(image, camera, config, raw, body, R, sun, photometry)
    if result.limb_offsets is not None:
        t0 = time.perf_counter()
        clip_for = None if clip is None else (lambda alt: _clip_level(image, camera, config, raw, body, R, sun, photometry, alt, None))
        fitted = result.limb_offsets.fit is not None and photometry.psf_sigma_px is None
        sigma = offset_uncertainty(result, camera, config, law, estimate, sun, note, clip=clip, clip_for=clip_for,
                                   view=body_view(raw, body, R), psf_fitted=fitted, default_spread=spread)
        contrast, correlation = _albedo_contrast(image, camera, result, body, R, sun, law)
        result = replace(_with_time(result, "photometric_sigma", 1e3 * (time.perf_counter() - t0)),
                         limb_offsets=replace(result.limb_offsets, sigma_px=sigma, albedo_contrast=contrast,
                                              albedo_correlation_px=correlation))
    return FrameMeasurement(result, raw, None, law, estimate, note)


def offset_uncertainty(result: ExtractionResult, camera: Camera, config: ExtractionConfig, law: ReflectanceLaw,
                       estimate: LawEstimate | None, sun_dir_cam, note: str, *, clip: Clip | None = None,
                       clip_for=None, view: BodyView | None = None, psf_fitted: bool = False,
                       default_spread: tuple[ReflectanceLaw, ...] = DEFAULT_LAW_SPREAD) -> tuple[float, float]:
    """(σ₀, σ₁) px of the mean and first-harmonic limb offsets the correction leaves, for this frame.

    Root-sum-square of: the model floor at the frame's phase (:func:`model_floor`); the change of the predicted offsets
    when the law's free parameter moves by its jackknife σ (estimated law) and, the largest over them, between it and
    each law the disk fits as well (``LawEstimate.alternatives``, eq. F2 of ``opnav.measure.reflectance_fit``), or
    between it and each of ``default_spread`` (a defaulted law: Lambert and Lommel–Seeliger; those the limb profile did
    not rule out where it chose the law, :data:`PROFILE_LAW_MARGIN`); the largest change between the law and its other
    published forms at the same parameters (``ReflectanceLaw.variants``: Hapke's H function of eq. 7′ of
    ``opnav.photometry``, which a law named "hapke" does not pin, given or estimated) — not for a limb placed by the
    limb-profile fit, which carries that change in its modes' covariance (``LimbProfileFit.form_cov_px2``); the change
    when the PSF σ moves by :data:`PSF_RELATIVE_SIGMA` (not with ``psf_fitted``: a PSF solved with the limb by the
    limb-profile fit, whose covariance holds its uncertainty); on
    a clipped limb (``clip``, eq. P2 of ``opnav.limb.offset_model``) the change when the clip level moves by its
    :data:`CLIP_RELATIVE_SIGMA`, each alternative law with its own clip level (``clip_for(law)``: the same image gives
    another brightness scale under another law), and the changes taken from the clipped model at the same
    :data:`SENSITIVITY_AZIMUTHS` (a clipped profile varies faster along the limb than the tiles' spacing).  Each
    change δ' − δ is split by least squares over the points into b₀ + b₁ cos φ + b₂ sin φ; σ₀ = |b₀|,
    σ₁ = |(b₁, b₂)|.  δ is the unperturbed model on the same :data:`SENSITIVITY_AZIMUTHS` tiles as δ' (not the
    correction's own denser profile, whose other pixel phases and smoothing degree would count as a perturbation).
    """
    prof = result.limb_offsets
    pts = result.limb_points
    normal = prof.normals(pts)
    psf = prof.psf_sigma_px
    modes = np.column_stack([np.ones(len(normal)), normal[:, 0], normal[:, 1]])
    reference: list[np.ndarray] = []  # the unperturbed model on the perturbed ones' tiles, made when a perturbation needs it

    def split(other: LimbOffsetProfile | object) -> tuple[float, float]:
        if not isinstance(other, LimbOffsetProfile):
            return 0.0, 0.0
        if not reference:  # the same tiles as the perturbed profiles, so their difference is the perturbation's
            same = predicted(law, psf)
            reference.append((same if isinstance(same, LimbOffsetProfile) else prof).at(normal))
        b, *_ = np.linalg.lstsq(modes, other.at(normal) - reference[0], rcond=None)
        return abs(float(b[0])), float(np.hypot(b[1], b[2]))

    def predicted(alt: ReflectanceLaw, sigma_px: float, level: float | None = None, radiance=None) -> LimbOffsetProfile | object:
        if level is None and clip is not None:
            other = clip_for(alt) if clip_for is not None and alt != law else clip
            level = (other if isinstance(other, Clip) else clip).level
        return predict_offsets(pts, result.fit.ellipse, camera, config, sun_dir_cam=sun_dir_cam,
                               radiance=alt.radiance_factor if radiance is None else radiance, psf_sigma_px=sigma_px,
                               n_azimuths=SENSITIVITY_AZIMUTHS, clip=level, view=view)

    def widest(spread) -> tuple[float, float]:  # the largest of the changes, per mode
        return max(a for a, _ in spread), max(b for _, b in spread)

    parts = [model_floor(result, sun_dir_cam, view)]
    if not psf_fitted:  # a PSF the limb-profile fit solved with the limb: its uncertainty is in that fit's covariance
        parts.append(split(predicted(law, psf * (1.0 + PSF_RELATIVE_SIGMA))))
    if clip is not None:
        parts.append(split(predicted(law, psf, clip.level * (1.0 + CLIP_RELATIVE_SIGMA[clip.source]))))
    if estimate is not None and estimate.parameter is not None and estimate.sigma > 0:
        value = getattr(law, estimate.parameter)
        lo, hi = _range(estimate.parameter)
        moved = float(np.clip(value + estimate.sigma if value + estimate.sigma <= hi else value - estimate.sigma, lo, hi))
        parts.append(split(predicted(law.with_parameter(estimate.parameter, moved), psf)))
    if estimate is not None and estimate.alternatives:  # laws the disk does not tell from the estimate (eq. F2)
        parts.append(widest([split(predicted(alt, psf)) for alt in estimate.alternatives]))
    if estimate is None and note.startswith("default") and default_spread:
        parts.append(widest([split(predicted(alt, psf)) for alt in default_spread]))
    if prof.fit is None and law.variants():  # what the law's name leaves open (Hapke's H function)
        parts.append(widest([split(predicted(law, psf, radiance=form)) for form in law.variants()]))
    arr = np.array(parts)
    return float(np.sqrt(np.sum(arr[:, 0] ** 2))), float(np.sqrt(np.sum(arr[:, 1] ** 2)))


def radius_law_px(rows, phase_deg: float, radius_px: float, psf_sigma_px: float | None = None) -> tuple[float, float]:
    """(σ₀, σ₁) px of the radius law ``rows`` (:data:`MODEL_FLOOR_PX`'s form) at a phase angle (deg) and apparent radius
    (px): aᵢ (R / 40 px)^(−γᵢ) from :data:`FLOOR_KNEE_PX` up, aᵢ (R / 40 px)^(−γᵢₛ) below it; rows with two more
    columns (κ₀, κ₁: :data:`PROFILE_FLOOR_PX`'s form) times (σ / :data:`FLOOR_PSF_REFERENCE_PX`)^κᵢ at PSF σ
    ``psf_sigma_px`` (None: the reference)."""
    row = next((row[1:] for row in rows if phase_deg <= row[0]), rows[-1][1:])
    a0, g0, h0, a1, g1, h1 = row[:6]
    r = float(radius_px) / FLOOR_KNEE_PX
    small = radius_px < FLOOR_KNEE_PX
    s0, s1 = a0 * r ** -(h0 if small else g0), a1 * r ** -(h1 if small else g1)
    if len(row) > 6 and psf_sigma_px is not None:
        p = float(psf_sigma_px) / FLOOR_PSF_REFERENCE_PX
        s0, s1 = s0 * p ** row[6], s1 * p ** row[7]
    return s0, s1


def model_floor_px(phase_deg: float, radius_px: float, law: str | None = None, *,
                   profile_fit: bool = False, plain: bool = False, psf_sigma_px: float | None = None) -> tuple[float, float]:
    """(σ₀, σ₁) px of the model floor at a phase angle (deg) and apparent radius (px) for reflectance law ``law``:
    :data:`MODEL_FLOOR_PX`'s radius law (:func:`radius_law_px`) times the law's :data:`MODEL_FLOOR_LAW_SCALE` (1 for
    another or no law); with ``profile_fit`` (a limb placed by ``opnav.limb.profile_fit``) :data:`PROFILE_FLOOR_PX`'s at
    the PSF σ ``psf_sigma_px`` (that fit's; None: :data:`FLOOR_PSF_REFERENCE_PX`) times
    :data:`PROFILE_FLOOR_LAW_SCALE`'s, and with ``plain`` too (that fit's uniform-albedo model) :data:`PLAIN_FLOOR_PX`'s
    times :data:`PLAIN_FLOOR_LAW_SCALE`'s."""
    if profile_fit:
        rows, scales = (PLAIN_FLOOR_PX, PLAIN_FLOOR_LAW_SCALE) if plain else (PROFILE_FLOOR_PX, PROFILE_FLOOR_LAW_SCALE)
    else:
        rows, scales = MODEL_FLOOR_PX, MODEL_FLOOR_LAW_SCALE
    s0, s1 = radius_law_px(rows, phase_deg, radius_px, psf_sigma_px)
    k0, k1 = next((row[1:] for row in scales.get(law, ()) if phase_deg <= row[0]), (1.0, 1.0))
    return s0 * k0, s1 * k1


def floor_law_name(law: ReflectanceLaw | None) -> str | None:
    """The law whose floor scale applies to ``law``: itself, but for the parameter values at which a law is another one
    exactly — lunar-Lambert with L = 0 and Minnaert with k = 1 are Lambert, lunar-Lambert with L = 1 is Lommel–Seeliger
    (an estimated law lands there at its range's ends: the held-out Lambert full disk's fit gave lunar-Lambert L = 0,
    whose floor scale, 0.54 / 0.27 at 0–60°, is a third of Lambert's and left its NEES at 4.2 against 1.3 with the law
    given)."""
    if law is None:
        return None
    if law.name == "lunar_lambert" and law.lunar_lambert_L is not None and law.lunar_lambert_L in (0.0, 1.0):
        return "lambert" if law.lunar_lambert_L == 0.0 else "lommel_seeliger"
    if law.name == "minnaert" and law.minnaert_k == 1.0:
        return "lambert"
    return law.name


def model_floor(result: ExtractionResult, sun_dir_cam, view: BodyView | None = None) -> tuple[float, float]:
    """(σ₀, σ₁) of :func:`model_floor_px` at the phase angle of ``result``'s line of sight, its fitted limb's radius and
    the law its correction used (``result.limb_offsets.law``, :func:`floor_law_name`), the limb-profile fit's where that fit placed the limb
    (``limb_offsets.fit``); for a triaxial body (``view``) with
    :data:`TRIAXIAL_FLOOR_PX`'s term added in quadrature."""
    phase = phase_angle_deg(result.measurement.los_cam, sun_dir_cam)
    law = None if result.limb_offsets is None else floor_law_name(result.limb_offsets.law)
    fitted = result.limb_offsets is not None and result.limb_offsets.fit is not None
    s0, s1 = model_floor_px(phase, float(np.sqrt(np.prod(result.fit.ellipse.semi_axes_px))), law, profile_fit=fitted,
                            plain=fitted and result.limb_offsets.fit.model == "plain",
                            psf_sigma_px=result.limb_offsets.psf_sigma_px if fitted else None)
    if view is None:
        return s0, s1
    radii = np.linalg.eigvalsh(view.A) ** -0.5
    eta = 1.0 - float(radii.min() / radii.max())
    k0, k1 = next((row[1:] for row in TRIAXIAL_FLOOR_PX if phase <= row[0]), TRIAXIAL_FLOOR_PX[-1][1:])
    return float(np.hypot(s0, k0 * eta)), float(np.hypot(s1, k1 * eta))


def corrected_noise_model(extraction: ExtractionResult, *, scatter_gain: float | None = None) -> EdgeNoiseModel:
    """The limb-point noise model of a corrected extraction, for this frame.

    The method's own operator terms (eq. N1 window and efficiency, along-limb noise correlation of
    ``DU_ZERNIKE5_CORRECTED``, or ``MORTARI_NOISE``/``ZHANG_NOISE``); the consider σ₀, σ₁ of the
    corrected offsets from ``extraction.limb_offsets.sigma_px`` instead of the calibrated tables; and the
    scatter the limb shows beyond the image noise (:func:`limb_scatter`: albedo texture at the limb,
    which no reflectance law predicts) as the correlated pattern term, with its measured correlation
    length: the part of the scatter beyond the operator's own pixel-phase pattern, scaled by
    ``scatter_gain`` (default :data:`SCATTER_GAIN`: the fit absorbs the scatter's long-wavelength part
    into the limb's position, where the residuals cannot show it), added to that pattern in quadrature and marked
    persistent (``persistent_pattern_sigma_px``: the same terrain from frame to frame, so its exact share in the
    offset modes joins ``Measurement.offset_cov_px2``, which the filter's bias states carry); and the mean and
    first-harmonic offsets the albedo pattern implies (:func:`albedo_offset_sigma`, eqs. C2 and C4) as the
    persistent offsets' floor (``persistent_offset_sigma_px``): where the pattern's share in a mode falls short of
    it, the solve adds the rest to the frame's consider term (eq. H6 of :mod:`opnav.measure.horizon`).
    """
    own = default_noise_model(extraction.method, corrected=True)
    base = DU_ZERNIKE5_CORRECTED if own is DU_ZERNIKE5_CORRECTED else own
    s0, s1 = extraction.limb_offsets.sigma_px
    model = replace(base, bias_sigma_px=s0, harmonic_sigma_px=s1, phase_deg=(), bias_sigma_by_phase_px=(),
                    harmonic_sigma_by_phase_px=(), cross_harmonic_sigma_by_phase_px=(),
                    bias_harmonic_correlation_by_phase=(), angular_radius_deg=())
    sigma, length = limb_scatter(extraction)
    excess = np.sqrt(max(sigma * sigma - model.pattern_sigma_px**2, 0.0))  # beyond the operator's own pattern
    excess *= SCATTER_GAIN if scatter_gain is None else scatter_gain
    if excess > 0:
        model = replace(model, pattern_sigma_px=float(np.hypot(model.pattern_sigma_px, excess)),
                        pattern_correlation_amplitude=SCATTER_CORRELATION, pattern_correlation_length_px=length,
                        persistent_pattern_sigma_px=excess)
    return replace(model, persistent_offset_sigma_px=albedo_offset_sigma(extraction))


def albedo_length(correlation_px: float, radius_px: float) -> float:
    """ℓ: the albedo pattern's correlation length over the strip √(6R) px an operator reads into the disk, in units of
    :data:`ALBEDO_REFERENCE_LENGTH`, held within :data:`ALBEDO_LENGTH_RANGE` (1 when not measured)."""
    if not np.isfinite(correlation_px):
        return 1.0
    ell = correlation_px / np.sqrt(6.0 * max(radius_px, 1.0)) / ALBEDO_REFERENCE_LENGTH
    return float(np.clip(ell, *ALBEDO_LENGTH_RANGE))


def band_phase_factor(phase_deg):
    """1 + α/90°: the phase factor of eq. C4 (a crescent's thin lit band shows its pattern more)."""
    return 1.0 + np.asarray(phase_deg, dtype=np.float64) / 90.0


def albedo_offset_sigma(extraction: ExtractionResult) -> tuple[float, float]:
    """(σ₀, σ₁) px of the arc's mean and (each) first-harmonic limb offset that the surface's albedo pattern leaves on a
    limb of apparent radius R.

    From the lit disk's albedo contrast c (``limb_offsets.albedo_contrast``, ``opnav.measure.albedo_contrast``):
    σ = g c (R / R_ref)^(−β) ℓ^δ (eq. C2; g, R_ref, β, δ: :data:`ALBEDO_OFFSET_GAIN`, :data:`ALBEDO_REFERENCE_RADIUS_PX`,
    :data:`ALBEDO_RADIUS_EXPONENT`, :data:`ALBEDO_LENGTH_EXPONENT`; ℓ the pattern's relative correlation length,
    :func:`albedo_length` of ``limb_offsets.albedo_correlation_px``; the ``PROFILE_`` constants for a limb placed by the
    limb-profile fit, the ``PROFILE_RICH_`` ones where it kept its fine albedo model); none when c was not measured.  A
    limb the profile fit placed without the albedo's gradient (smaller than ``opnav.limb.profile_fit.GRADIENT_MIN_RADIUS_PX``:
    small disks and crescents, whose lit disk seldom gives c) has the contrast the fit leaves in its own band, c_b
    (``LimbProfileFit.band_contrast``, eq. F3 there):

        σ = g_b c_b (R / R_ref)^(−β_b) (1 + α/90°)^δ_b                                                   (C4)

    (α the phase angle, ``LimbProfileFit.phase_deg``; :data:`PROFILE_BAND_ALBEDO_OFFSET_GAIN`,
    :data:`PROFILE_BAND_ALBEDO_RADIUS_EXPONENT`, :data:`PROFILE_BAND_ALBEDO_PHASE_EXPONENT`), which is taken where c_b is
    measured and positive: on the 165 frames of the held-out draw that give both (``calibrate_offset_model.py
    --albedo-band --scenes 400 --seed 23``) eq. C4 states the offsets at RMS z₀ / z₁ 0.85 / 0.76, eq. C2 at 1.08 / 1.04,
    the larger of the two at 0.73 / 0.66.  (0, 0) when neither was measured.
    The fit absorbs these modes, so the limb scatter (:func:`limb_scatter`) cannot show them; the terrain is the same from
    frame to frame, so they are persistent offsets (the filter's bias states carry them)."""
    band = band_albedo_sigma(extraction)
    return band if band[0] > 0 or band[1] > 0 else disk_albedo_sigma(extraction)


def band_albedo_sigma(extraction: ExtractionResult) -> tuple[float, float]:
    """(σ₀, σ₁) px of eq. C4 (:func:`albedo_offset_sigma`); (0, 0) for a limb the profile fit did not place without its
    albedo gradient or whose band contrast is not measured."""
    fit = None if extraction.limb_offsets is None else extraction.limb_offsets.fit
    if fit is None or fit.gradient or not np.isfinite(fit.band_contrast):
        return 0.0, 0.0
    r = max(float(np.sqrt(np.prod(extraction.fit.ellipse.semi_axes_px))), 1.0) / ALBEDO_REFERENCE_RADIUS_PX
    (g0, g1), (beta0, beta1), (d0, d1) = (PROFILE_BAND_ALBEDO_OFFSET_GAIN, PROFILE_BAND_ALBEDO_RADIUS_EXPONENT,
                                          PROFILE_BAND_ALBEDO_PHASE_EXPONENT)
    cb, lit = fit.band_contrast, band_phase_factor(fit.phase_deg)
    return g0 * cb * r**-beta0 * lit**d0, g1 * cb * r**-beta1 * lit**d1


def disk_albedo_sigma(extraction: ExtractionResult) -> tuple[float, float]:
    """(σ₀, σ₁) px of eq. C2 (:func:`albedo_offset_sigma`); (0, 0) where the lit disk's contrast is not measured."""
    fit = None if extraction.limb_offsets is None else extraction.limb_offsets.fit
    c = extraction.limb_offsets.albedo_contrast if extraction.limb_offsets is not None else float("nan")
    if not np.isfinite(c):
        return 0.0, 0.0
    radius = float(np.sqrt(np.prod(extraction.fit.ellipse.semi_axes_px)))
    r = max(radius, 1.0) / ALBEDO_REFERENCE_RADIUS_PX
    ell = albedo_length(extraction.limb_offsets.albedo_correlation_px, radius)
    if fit is not None and fit.model == "rich":
        (g0, g1), (beta0, beta1), (delta0, delta1) = (PROFILE_RICH_ALBEDO_OFFSET_GAIN, PROFILE_RICH_ALBEDO_RADIUS_EXPONENT,
                                                      PROFILE_RICH_ALBEDO_LENGTH_EXPONENT)
    elif fit is not None:
        (g0, g1), (beta0, beta1), (delta0, delta1) = (PROFILE_ALBEDO_OFFSET_GAIN, PROFILE_ALBEDO_RADIUS_EXPONENT,
                                                      PROFILE_ALBEDO_LENGTH_EXPONENT)
    else:
        (g0, g1), (beta0, beta1), (delta0, delta1) = ALBEDO_OFFSET_GAIN, ALBEDO_RADIUS_EXPONENT, ALBEDO_LENGTH_EXPONENT
    return g0 * c * r**-beta0 * ell**delta0, g1 * c * r**-beta1 * ell**delta1


def limb_scatter(extraction: ExtractionResult) -> tuple[float, float]:
    """(σ, L) px: the limb points' correlated scatter about their fitted limb beyond white noise, and its
    correlation length along the limb.

    The fit's inlier residuals r, ordered along the arc, have robust variance s² (1.4826·MAD)²; white
    noise alone gives var(Δr) = 2σ_w² between neighbours, so σ² = max(s² − σ_w², 0) is the part that is
    correlated over neighbouring points.  L is where the residuals' autocorrelation falls below 1/e
    (in px of arc), within [``SCATTER_LENGTH_PX``].  (0, 0) for fewer than 20 inliers.
    """
    pts, fit = extraction.limb_points, extraction.fit
    inl = fit.inliers
    if inl.sum() < 20:
        return 0.0, 0.0
    r = sampson_distance(fit.conic, pts.uv_ideal_px[inl])
    phi = unwrap_arc(np.arctan2(pts.normal[inl, 1], pts.normal[inl, 0]))
    order = np.argsort(phi)
    r, phi = r[order] - np.median(r), phi[order]
    mad = 1.4826 * float(np.median(np.abs(r)))
    white = 1.4826 * float(np.median(np.abs(np.diff(r)))) / np.sqrt(2.0)
    sigma = float(np.sqrt(max(mad * mad - white * white, 0.0)))
    spacing = float(np.median(np.diff(phi))) * float(np.sqrt(np.prod(fit.ellipse.semi_axes_px)))
    lo, hi = SCATTER_LENGTH_PX
    if sigma == 0.0 or not spacing > 0:
        return sigma, lo
    rc = np.clip(r, -4 * mad, 4 * mad)
    var = float(rc @ rc)
    length = hi
    for lag in range(1, min(len(rc) // 4, int(hi / spacing) + 1)):
        if float(rc[:-lag] @ rc[lag:]) / var < np.exp(-1.0):
            length = lag * spacing
            break
    return sigma, float(np.clip(length, lo, hi))


def _range(parameter: str) -> tuple[float, float]:
    r = PARAMETER_RANGES[parameter]
    return r.lo, r.hi


def _corrected(image, camera, config, raw, body, R, sun, photometry):
    """(result, law, law estimate, note, clip of :func:`_clip_level`, the laws a defaulted law's offsets spread over) of the
    photometric step; a clipped limb whose brightness scale the image does not give is left raw, the note says why."""
    why = _no_correction(config, raw, body, sun, photometry)
    if why:
        return raw, None, None, why, None, DEFAULT_LAW_SPREAD
    image = np.asarray(image, dtype=np.float64)
    raw, law, estimate, note, clip = _frame_law(image, camera, config, raw, body, R, sun, photometry)
    if isinstance(clip, Failure):
        return raw, None, None, clip.reason, None, DEFAULT_LAW_SPREAD
    psf = photometry.solved_psf_px if photometry.psf_sigma_px is None else photometry.psf_sigma_px
    if clip is not None and psf is None:
        psf = _clipped_psf(image, camera, config, raw, body, R, sun, law, clip)
    result, spread = raw, DEFAULT_LAW_SPREAD
    if photometry.profile_fit and clip is None:
        laws = (law, *DEFAULT_LAW_SPREAD) if estimate is None and note.startswith("default") else (law,)
        fits = {}
        for alt in laws:  # a defaulted law: the one the limb profile finds likeliest
            out = correct_by_profile(raw, image, camera, config, alt, sun_dir_cam=sun, body=body, R_cam_from_body=R,
                                     psf_sigma_px=psf, fit_psf=photometry.psf_sigma_px is None, law_known=photometry.law is not None)
            if out.limb_offsets is not None:
                fits[alt] = out
        if fits:
            best = min(fits, key=lambda alt: fits[alt].limb_offsets.fit.neg2_log_likelihood)
            result = fits[best]
            if len(laws) > 1:
                like = fits[best].limb_offsets.fit.neg2_log_likelihood
                spread = tuple(alt for alt in laws if alt != best and (
                    alt not in fits or fits[alt].limb_offsets.fit.neg2_log_likelihood - like < PROFILE_LAW_MARGIN))
                law, note = best, f"{note}; {best.name} chosen by the limb profile"
    if result.limb_offsets is None:
        result = correct(raw, image, camera, config, law, sun_dir_cam=sun, body=body, R_cam_from_body=R, psf_sigma_px=psf,
                         clip=None if clip is None else clip.level)
    if result.limb_offsets is None:
        note = f"{note}; the offset model gave no profile: raw limb"
    elif photometry.profile_fit and clip is None and result.limb_offsets.fit is None:
        note = f"{note}; the limb-profile fit could not be made: offset model"
    elif clip is not None:
        note = (f"{note}; clipped edge modelled ({raw.saturation.n_points} of {len(raw.limb_points.uv_px)} points saturated, "
                f"scale from the {clip.source})")
    return result, law, estimate, note, clip, spread


def frame_psf(image: ArrayLike, camera: Camera, config: ExtractionConfig | None = None, *, body: Body | None,
              R_cam_from_body: ArrayLike | None = None, sun_dir_cam: ArrayLike | None = None,
              photometry: Photometry = Photometry()) -> tuple[float, int] | None:
    """(PSF σ px, limb points) that :func:`photometric_extract` would solve on this image with ``photometry``'s law
    (``opnav.limb.offset_model.estimate_psf``, the same law given, estimated or defaulted), without the correction
    itself (on a clipped limb, fitted to its edge profile); None where no correction would be made.  What a sequence's PSF is calibrated from
    (``opnav.measure.psf_calibration``)."""
    config = ExtractionConfig() if config is None else config
    R = None if R_cam_from_body is None else np.asarray(R_cam_from_body, dtype=np.float64)
    sun = None if sun_dir_cam is None else np.asarray(sun_dir_cam, dtype=np.float64)
    raw = extract(image, camera, config, sun_dir_cam=sun, body=body, R_cam_from_body=R)
    if _no_correction(config, raw, body, sun, photometry) or raw.limb_points is None or raw.fit is None:
        return None
    image = np.asarray(image, dtype=np.float64)
    raw, law, _, _, clip = _frame_law(image, camera, config, raw, body, R, sun, photometry)
    if isinstance(clip, Failure):
        return None
    if clip is None:
        sigma = estimate_psf(image, raw.limb_points, raw.fit.ellipse, camera, config, sun_dir_cam=sun, radiance=law.radiance_factor,
                             view=body_view(raw, body, R))
    else:
        sigma = _clipped_psf(image, camera, config, raw, body, R, sun, law, clip)
    return float(sigma), len(raw.limb_points.uv_px)


def _clipped_psf(image, camera, config, raw, body, R, sun, law, clip: Clip) -> float:
    """The PSF σ of ``raw``'s clipped limb from its edge profile (``opnav.limb.offset_model.estimate_clipped_psf``)."""
    _, background = _lit_box(image, raw)
    return estimate_clipped_psf(image, raw.limb_points, raw.fit.ellipse, camera, config, sun_dir_cam=sun, radiance=law.radiance_factor,
                                clip=clip.level, background_dn=background, level_dn=raw.saturation.level_dn,
                                radius_px=step_fit_radius(raw, config), view=body_view(raw, body, R))


def _no_correction(config, raw, body, sun, photometry) -> str:
    """Why no photometric correction is made on ``raw`` ("" when one is)."""
    if not photometry.enabled:
        return "off"
    if config.method not in MODEL_METHODS:
        return f"no model for method {config.method!r}"
    if body is None or sun is None:
        return "needs the body and the Sun direction"
    if body.self_luminous:
        return f"none for a self-luminous body ({body.name}: no reflectance limb)"
    if not raw or raw.measurement is None or raw.measurement.position_cam_m is None:
        return "extraction failed"
    return ""


def _frame_law(image, camera, config, raw, body, R, sun, photometry):
    """(raw with the law fit's time, law, law estimate, note, clip): the law given, else estimated from the lit disk
    (its saturated pixels left out), else :data:`DEFAULT_LAW`; ``clip`` of :func:`_clip_level`."""
    if photometry.law is not None:
        return raw, photometry.law, None, "given", _clip_level(image, camera, config, raw, body, R, sun, photometry, photometry.law, None)
    t0 = time.perf_counter()
    fit = _law_fit(image, camera, raw, body, R, sun, photometry, raw.measurement.position_cam_m)
    clip = _clip_level(image, camera, config, raw, body, R, sun, photometry, DEFAULT_LAW, fit if fit else None)
    if fit and not isinstance(clip, Failure):
        law, estimate, note = fit.law, fit, "estimated"
        # the fit maps the disk with the raw limb's position, off by the very offset being corrected (0.6 % of
        # range on a Lambert full disk, which biased L by 0.02 and the corrected radius by 0.1 px): fitted
        # again with the position of a first, coarse correction (PSF = the edge width, LAW_REFIT_AZIMUTHS tiles)
        blur = float(np.median(raw.limb_points.blur_px))
        first = correct(raw, image, camera, config, law, sun_dir_cam=sun, body=body, R_cam_from_body=R,
                        psf_sigma_px=photometry.psf_sigma_px or blur, n_azimuths=LAW_REFIT_AZIMUTHS,
                        clip=None if clip is None else clip.level, match_phases=False)
        if first.limb_offsets is not None and first.measurement is not None and first.measurement.position_cam_m is not None:
            again = _law_fit(image, camera, raw, body, R, sun, photometry, first.measurement.position_cam_m)
            if again:
                law, estimate = again.law, again
                clip = _clip_level(image, camera, config, raw, body, R, sun, photometry, law, again)
    else:
        law, estimate, note = DEFAULT_LAW, None, f"default ({fit.reason})" if not fit else "default"
    return _with_time(raw, "law_fit", 1e3 * (time.perf_counter() - t0)), law, estimate, note, clip


def _albedo_contrast(image, camera, result, body, R, sun, law) -> tuple[float, float]:
    """(contrast, correlation length px) of :func:`opnav.measure.albedo_contrast.albedo_contrast` on the corrected
    ``result``'s lit disk (NaN when too few of its pixels are clear of the limb and the terminator)."""
    if result.measurement is None or result.measurement.position_cam_m is None:
        return float("nan"), float("nan")
    ellipse, seg = result.fit.ellipse, result.segmentation
    radius = float(np.sqrt(np.prod(ellipse.semi_axes_px)))
    if seg is not None:
        bbox, background = seg.bbox, seg.background_dn
    else:  # mortari segments nothing: the fitted limb's box with room for the sky
        h, w = np.shape(image)
        reach = float(max(ellipse.semi_axes_px)) + 3.0 * result.limb_offsets.psf_sigma_px + 10.0
        (cu, cv), background = ellipse.center_px, None
        bbox = (max(int(cu - reach), 0), max(int(cv - reach), 0), min(int(cu + reach) + 1, w), min(int(cv + reach) + 1, h))
    c = albedo_contrast(image, camera, law=law, shape_matrix=body.shape_matrix(R), r_cam_m=result.measurement.position_cam_m,
                        sun_dir_cam=sun, background_dn=background, radius_px=radius, psf_sigma_px=result.limb_offsets.psf_sigma_px,
                        bbox=bbox, centre_px=ellipse.center_px, saturated_dn=_saturated_dn(result))
    return (float("nan"), float("nan")) if c is None else (c.contrast, c.correlation_px)


def _law_fit(image, camera, raw, body, R, sun, photometry, r_cam_m):
    """:func:`estimate_law` on the lit disk of ``raw``'s segmentation, mapped with the position ``r_cam_m``."""
    seg = raw.segmentation
    return estimate_law(image, camera, shape_matrix=body.shape_matrix(R), r_cam_m=r_cam_m, sun_dir_cam=sun,
                        background_dn=0.0 if seg is None else seg.background_dn,
                        radius_px=float(np.sqrt(np.prod(raw.fit.ellipse.semi_axes_px))),
                        psf_sigma_px=float(np.median(raw.limb_points.blur_px)) if photometry.psf_sigma_px is None
                        else photometry.psf_sigma_px, bbox=None if seg is None else seg.bbox, saturated_dn=_saturated_dn(raw))


def _lit_box(image, result: ExtractionResult) -> tuple[tuple[int, int, int, int], float]:
    """(bbox, sky DN) of ``result``'s body: the segmentation's; without one (``mortari``) the fitted limb's box with
    room for the PSF and the sky level of ``opnav.image.noise.background_stats``."""
    seg = result.segmentation
    if seg is not None:
        return seg.bbox, seg.background_dn
    h, w = np.shape(image)
    (cu, cv), reach = result.fit.ellipse.center_px, float(max(result.fit.ellipse.semi_axes_px)) + 10.0
    bbox = (max(int(cu - reach), 0), max(int(cv - reach), 0), min(int(cu + reach) + 1, w), min(int(cv + reach) + 1, h))
    return bbox, float(background_stats(np.asarray(image, dtype=np.float64))[0])


def _saturated_dn(result: ExtractionResult) -> float:
    """The DN at and above which ``result``'s image is saturated (+inf: no level)."""
    return float("inf") if result.saturation is None else result.saturation.threshold_dn


def _clip_level(image, camera, config, raw, body, R, sun, photometry, law, estimate) -> Clip | None | Failure:
    """The :class:`Clip`: the saturation level in ``law``'s radiance units, (L − b)/A (eq. P2 of ``opnav.limb.offset_model``), when
    limb points see saturated pixels; None when none does; a Failure saying why when the lit disk has too few
    unsaturated pixels to give the brightness scale A (from ``estimate``, the law fit, else
    :func:`opnav.measure.reflectance_fit.albedo_scale` of ``law``) and no PSF σ is known to fit the clip to the edge's
    shape (``opnav.limb.offset_model.estimate_clip``)."""
    sat, pts = raw.saturation, raw.limb_points
    if sat is None or sat.level_dn is None or pts.saturated is None or not pts.saturated.any():
        return None
    bbox, background = _lit_box(image, raw)
    if estimate is not None:
        scale = estimate.albedo_dn
    else:
        scale = albedo_scale(image, camera, law, shape_matrix=body.shape_matrix(R), r_cam_m=raw.measurement.position_cam_m,
                             sun_dir_cam=sun, background_dn=background, radius_px=float(np.sqrt(np.prod(raw.fit.ellipse.semi_axes_px))),
                             psf_sigma_px=photometry.psf_sigma_px or float(np.median(pts.blur_px)), bbox=bbox,
                             saturated_dn=sat.threshold_dn)
        known_psf = photometry.psf_sigma_px or photometry.solved_psf_px
        if isinstance(scale, Failure) and known_psf:  # a lit disk saturated throughout: the clip from the edge's shape
            return Clip(estimate_clip(image, pts, raw.fit.ellipse, camera, config, sun_dir_cam=sun, radiance=law.radiance_factor,
                                      psf_sigma_px=known_psf, background_dn=background, level_dn=sat.level_dn,
                                      radius_px=step_fit_radius(raw, config), view=body_view(raw, body, R)), "edge profile")
        if isinstance(scale, Failure):
            return Failure(FailureCode.TOO_FEW_POINTS, f"none: the limb is clipped ({sat.n_points} of {len(pts.uv_px)} points see "
                                                       f"pixels saturated at {sat.level_dn:g} DN, {sat.source}) and the lit disk "
                                                       f"gives no brightness scale to model it ({scale.reason}) and no PSF σ is given "
                                                       "to fit it to the edge: raw limb")
    if not scale > 0:
        return Failure(FailureCode.TOO_FEW_POINTS, "none: the limb is clipped and the lit disk's brightness scale is not positive: raw limb")
    return Clip((sat.level_dn - background) / scale, "lit disk")


def _with_time(result: ExtractionResult, name: str, ms: float) -> ExtractionResult:
    return replace(result, timings_ms={**result.timings_ms, name: ms})


__all__ = ["DEFAULT_LAW", "FLOOR_KNEE_PX", "Clip", "FrameMeasurement", "Photometry", "albedo_offset_sigma", "band_albedo_sigma",
           "band_phase_factor", "corrected_noise_model", "disk_albedo_sigma", "floor_law_name", "frame_psf", "limb_scatter",
           "measure_image", "model_floor", "model_floor_px", "offset_uncertainty", "photometric_extract"]
