"""Maximum-likelihood fit of the modelled limb profile to the image's own pixels around the limb.

The offset model (``opnav.limb.offset_model``) predicts where an edge operator puts a blurred, limb-darkened edge and
moves the operator's points by it; what is left is the operator's own error — its noise and the few-millipixel error
it makes with where the edge lies in its pixel.  This fit skips the operator: every pixel within a few PSF widths of
the limb is compared with the modelled image of the limb, and the limb's position is the one whose model matches best.
It is Mortari, de Dilectis and Zanetti's circular-sigmoid least squares (*Position Estimation Using Image Derivative*,
AAS; § "final estimation", ``opnav.limb.mortari.sigmoid_fit`` eq. S1) with the sigmoid replaced by the reflectance law's
own blurred, pixel-averaged limb profile and the circle by the three modes of the body-constrained limb.

Model (per band pixel i, DN; φᵢ its outward normal angle, dᵢ its signed distance outside the fitted limb, px):

    μᵢ = b + A(φᵢ) · Ē_φᵢ(dᵢ − s(φᵢ) + σ²/2R),   s(φ) = c₀ + c₁ cos φ + c₂ sin φ                        (F1)

Ē_φ is the limb profile B(t) of eq. P1 of ``opnav.limb.offset_model`` (the law's radiance across the limb, blurred by
a Gaussian PSF σ) averaged over the pixel box projected on the normal (``offset_model._box_profiles``), tabulated at
azimuths every :data:`AZIMUTH_STEP_DEG` and read between them linearly; σ²/2R is the blurred arc's level-curve shift.
s(φ) moves the limb along its normals by the three modes a body-constrained limb fit has (mean c₀: range; first
harmonic c₁, c₂: the centre), the modes of the horizon solve's offset terms (eq. H4 of ``opnav.measure.horizon``).
A(φ) = Σ aⱼ Pⱼ(x), Legendre polynomials of degree ≤ :data:`BRIGHTNESS_DEGREE` in the arc's position x ∈ [−1, 1], takes
the brightness scale and smooth albedo along the arc; b is the sky; σ is fitted too.  The albedo also changes away
from the limb, and the limb's foreshortening packs much surface into the band (5 px inside a 150 px limb reach 15° of
arc over the surface): an albedo pattern there tilts the profile, which a uniform-albedo model reads as a moved limb
(the independent renderer's Mars-like pattern: radius −0.027 px).  So on limbs of at least
:data:`GRADIENT_MIN_RADIUS_PX` the albedo is A(φ) + G(φ) μ to first order in the distance from the limb over the
surface, μ the emission cosine (≈ that distance over R near the limb), G of degree :data:`GRADIENT_DEGREE`:

    μᵢ = b + A(φᵢ) · Ē_φᵢ(tᵢ) + G(φᵢ) · Ē^μ_φᵢ(tᵢ),   tᵢ = dᵢ − s(φᵢ) + σ²/2R                               (F2)

Ē^μ the same blurred, pixel-averaged profile of the radiance times μ.  Two other albedo models are fitted after it and
kept where Schwarz's criterion prefers them (:data:`MODEL_CHOICE`): with the law given the uniform one (one brightness
for the arc, no gradient), since the full model's brightness terms trade with the centre modes; on limbs of at least
:data:`GRADIENT_MIN_RADIUS_PX` a fine one (A and G of degrees :data:`RICH_BRIGHTNESS_DEGREE` and
:data:`RICH_GRADIENT_DEGREE`), which follows a surface pattern that changes many times along the arc.  The fit is Gauss–Newton on
(c, a, g, b, σ), each step shortened to move no mode by more than :data:`MAX_STEP_PX` and σ by no more than
:data:`MAX_SIGMA_STEP` of itself, with weights 1/var(μᵢ), var = n² + κ (μᵢ − b), n the background noise and κ 1/gain
(or fitted to the residuals when the gain is not known) — the maximum-likelihood estimate for Gaussian pixel noise, whose covariance
(JᵀWJ)⁻¹ is the Cramér–Rao bound of the model (the Fisher information of Gaussian data with a known variance; Kay 1993,
*Fundamentals of Statistical Signal Processing I*, ch. 3); pixels more than :data:`OUTLIER_Z` σ off (stars, cosmic rays)
are dropped after the second iteration, and saturated ones from the start.  Where the sky outside the limb is
clipped at a floor (a detector that cuts its electrons at zero, a bias-subtracted product clipped at 0 DN:
``opnav.image.clipped_sky``), each pixel's mean, slope and variance are those of the clipped Gaussian (eqs. K1, K2
there) and n is the σ under the clip: a fit that took the clipped wing of the limb for a Gaussian one moved the
limb inward (independent renderer, low-SNR Moon: radius −0.024 → +0.004 px, position NEES 8.6 → 2.6).

Band: the pixels within ``2σ + 3`` px inside (at most :data:`MAX_INSIDE_PX`) and ``3σ + 3`` px outside the fitted limb,
over the azimuths of the extracted limb points where the limb is sunlit (:func:`lit_arc`), and not near the terminator
(:data:`TERMINATOR_SIGMAS`).

What the fit leaves in the band: an albedo pattern finer than A(φ) and G(φ) follow leaves residuals rᵢ that are
correlated from pixel to pixel (the pattern is blurred by the PSF), while the image noise is not; so the relative
albedo contrast the fit leaves in the band is

    c_b² = mean over neighbouring pixel pairs (i, j) of qᵢ qⱼ − k·s.e.,   qᵢ = rᵢ / (μᵢ − b)                          (F3)

(``LimbProfileFit.band_contrast``; pixels used and :data:`BAND_CONTRAST_SNR` noise σ above the sky; k
:data:`BAND_CONTRAST_SE` standard errors of the mean taken off; 0 where that is negative) — the measure of the surface's
pattern on a limb whose lit disk is too small or too thin to give one (``opnav.measure.pipeline.albedo_offset_sigma``,
eq. C4).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from opnav.bodies import Body
from opnav.camera import Camera
from opnav.failure import Failure, FailureCode
from opnav.geometry import Ellipse, phase_angle_deg
from opnav.image.clipped_sky import SkyFloor, censored_moments, sky_floor
from opnav.limb.fit import refit_limb
from opnav.limb.offset_model import (
    EXTENT_PX,
    BodyView,
    LimbGeometry,
    Radiance,
    _box_kernels,
    _box_profiles,
    _ellipse_points,
    blurred_profile_nodes,
    body_view,
    limb_azimuths,
    limb_geometry,
)
from opnav.limb.points import LimbOffsetProfile, LimbPoints, LimbProfileFit, distorted_pixels, ideal_pixels
from opnav.limb.result import ExtractionResult
from opnav.limb.types import ExtractionConfig
from opnav.photometry import ReflectanceLaw

F64 = NDArray[np.float64]

AZIMUTH_STEP_DEG = 3.0
"""Spacing of the azimuths the profile Ē_φ is tabulated at (read linearly between them)."""
MIN_AZIMUTHS = 16
"""At least this many tabulated azimuths over the arc."""
BRIGHTNESS_DEGREE = 4
"""Degree of the Legendre polynomial A(φ) of eq. F1 along the arc."""
MAX_INSIDE_PX = 8.0
"""The band reaches at most this far inside the limb, px."""
MAX_ITERATIONS, STILL_MOVING_PX = 15, 5e-4
"""Gauss–Newton iterations at most (3–7 are taken); a fit whose last step still moved a mode or σ by more than this
many px fails (the offset model corrects the frame): on thin noise-free crescents of this project's renderer (135–180°)
the fits that ran out of iterations, shortened steps still walking, had left the limb 0.1–0.6 px off.  Smaller last
steps are the chatter of a noisy fit whose outlier set changes from one iteration to the next (≈ 1e-4 px)."""
REVERSAL_RATIO = 0.5
"""A step that turns the modes back by more than this fraction of the last step is halved: the profile is read linearly
between its tabulated nodes, so its slope jumps there, and Gauss–Newton can cycle between two points about the optimum
(on a Mars flyby frame, ±3e-4 px in the modes and ±2e-4 px in σ until the iterations ran out)."""
TOLERANCE_PX, TOLERANCE_SD = 1e-4, 0.05
"""Gauss–Newton stops when no limb mode and not σ moves by more than ``TOLERANCE_SD`` of its own standard deviation
(from that iteration's information matrix), nor by less than ``TOLERANCE_PX``: the next step, a tenth of the last or
less, would move them by < 1 % of their σ.  Against 1e-4 px alone it saved about one iteration in three and moved the
modes by ≤ 5e-4 px, ≤ 5 % of their σ (36 fits from the demo, Mars flyby and Enceladus sequences)."""
KAPPA_ITERATIONS, KAPPA_HOLD_PX = 3, 0.01
"""Without the gain, the shot-noise factor κ is fitted to the residuals in the first this many iterations and in every
one after a step that moved the limb by more than this many px (the residuals still hold the starting limb's misfit,
which a κ held from then would keep in the weights), and held after."""
OUTLIER_Z = 5.0
"""Pixels this many σ off the model are left out from the third iteration on (stars, cosmic rays, hot pixels)."""
TERMINATOR_SIGMAS, TERMINATOR_MARGIN_PX = 4.0, 4.0
"""Band pixels nearer the terminator than this many PSF σ plus this many px are left out (:func:`terminator_distance`):
the model blurs each normal's profile along the normal, but the terminator crosses the normals obliquely and its
blurred kink is not that.  On the development set (noise-free frames of this project's renderer, every law, PSF
0.5–1.5 px, ``scripts/calibrate_offset_model.py --floor-only --floor-laws all --scenes 300 --seed 5 --profile-fit``)
σ₀ / σ₁ at 120–135° of phase went 0.0185 / 0.0160 → 0.0117 / 0.0089 → 0.0095 / 0.0067 → 0.0070 / 0.0043 px with no
clearance, 2σ + 2, 3σ + 3 and 4σ + 4 px (135–180°: 0.0226 / 0.0205 → 0.0071 / 0.0053), unchanged below 100°; on 12–40 px
limbs (``--floor-radius small --scenes 200``) 0.0568 / 0.0381 → 0.0086 / 0.0043 px at 120–135° (0.0226 / 0.0126 with the
cap below), with 24 of 200 frames (12 without, 17 capped) left with too few pixels and corrected by the offset model
instead."""
TERMINATOR_MIN_DEPTH_PX = 1.0
"""A terminator that lies nowhere deeper than this inside the limb, R (1 − |cos α|) px, is no terminator to keep clear of."""
TERMINATOR_RADIUS_FRACTION = 0.25
"""…but at most this fraction of the limb's radius: on a 12 px Lambert disk at 50° with PSF 1.5 px (this renderer, 12
noisy frames) the full clearance left so short an arc that the centre's RMS error rose 0.024 → 0.111 px; capped, 0.024
px, while a 40 px Lommel–Seeliger crescent at 125° kept its gain from the clearance (0.054 → 0.018 px, 10 frames)."""
SIGMA_NODE_PX = 0.05
"""Spacing of the three PSF σ the profile is tabulated at (read quadratically between them), px."""
MIN_PIXELS = 100
"""Fewer band pixels than this: no fit."""
LIT_ARC_STEP_DEG = 0.5
"""Sampling of the arc where :func:`lit_arc` looks for the sunlit limb."""
LIT_DEPTH_PX = 0.05
"""A limb whose lit surface starts within this depth of it counts as sunlit (near zero phase N·s < 0 on half of the
limb by the body's angular size, yet the terminator lies a few thousandths of a pixel inside)."""
MIN_CONTRAST = 5.0
"""The modelled limb must stand this many background σ above the sky."""
PROFILE_NODE_DEG = 1.0
"""Spacing of the nodes of the ``limb_offsets`` profile :func:`correct_by_profile` gives (s(φ) is smooth: linear
interpolation between them errs < 4e-5 of its first harmonic)."""
GRADIENT_DEGREE = 1
"""Degree of the Legendre polynomial G(φ) of the albedo's gradient away from the limb (eq. F2).  On the independent
renderer (``scripts/bench_transfer.py --seeds 10``, law given), degree none / 0 / 1: Mars-like albedo pattern radius
−0.027 / −0.004 / −0.004 px, centre 0.0040 / 0.0060 / 0.0042 px, position NEES 36 / 3.6 / 2.0; textured gibbous radius
−0.031 / +0.005 / +0.009 px (position error 0.016 / 0.004 / 0.005 % of range); smooth gibbous and crescent within
0.0002 px of each other; degree 4, with an arc brightness of degree 8, lost up to 2× in precision on smooth limbs
(the gradient and the PSF σ shape the edge alike)."""
GRADIENT_MIN_RADIUS_PX = 40.0
"""Limbs smaller than this (px) fit no gradient: their band reaches so deep into the disk (μ ≈ 0.8 at 5 px inside a
15 px limb) that the gradient stands for the law's own darkening — the 15 px Lambert disk's radius went +0.010 →
+0.064 px with it."""
MODEL_CHOICE = "select"
"""Which albedo model the fit keeps: "select" — the one Schwarz's criterion (``_Solution.bic``) prefers among the full
model of eq. F2, the uniform-albedo one (a constant brightness along the arc, no gradient; a candidate with the law
given only) and the fine one (:data:`RICH_BRIGHTNESS_DEGREE`, :data:`RICH_GRADIENT_DEGREE`; on limbs of at least
:data:`GRADIENT_MIN_RADIUS_PX`), the last two refitted from the full fit with its outlier set, the uniform one with its
κ too, the fine one with κ fitted anew without the gain (the full model's κ takes up the part of a pattern it cannot
follow, which left the fine model's reduced χ² at 0.2–0.3 and its covariance 2× too wide); "full", "plain" or
"rich" to force one where it is a candidate (the floor calibration's ``--profile-model``).  The full model's arc
brightness and gradient trade with the centre modes (a Legendre P₁ along the arc tilts the profile as a first-harmonic
shift does): on the independent renderer (``bench_transfer.py --seeds 10``, law given) the uniform model took the smooth
Lommel–Seeliger gibbous 0.0022 → 0.0014 px (3.3 → 2.2× the CRLB), its crescent 0.0034 → 0.0020 px, the Lambert full
disk 0.0015 → 0.0011 px, and the full model stayed on the Mars-like pattern (0.0042 px) and the textured gibbous
(0.0228 px), where the plain one alone had left 0.12 and 0.066 px."""
WALD_SKIP_MARGIN = 10.0
"""The uniform-albedo model is not fitted where the full fit's Wald statistic puts its Schwarz criterion this much
higher ("very strong" evidence against it on Kass and Raftery's scale, *J. Am. Stat. Assoc.* 90, 773, 1995): on this
project's textured default frames the statistic came within 7–87 of the refitted models' difference of 21–98 (it
errs low), and within 0.1 of it on smooth frames (where the uniform model won by 19–46)."""
RICH_BRIGHTNESS_DEGREE, RICH_GRADIENT_DEGREE = 24, 12
"""Degrees of A(φ) and G(φ) in the fine albedo model (:data:`MODEL_CHOICE`).  A surface pattern of 0.02–0.15 R
changes the albedo many times along the arc and across the band, which the full model's degrees 4 and 1 cannot follow:
on 107 textured noisy frames of this project's renderer at 40–320 px (``calibrate_offset_model.py --albedo`` draw,
seed 1, the law given, models forced), the RMS mean limb offset b₀ / first harmonic b₁,₂ fell from 0.182 / 0.186,
0.148 / 0.124, 0.112 / 0.098, 0.154 / 0.125 px (full) to 0.125 / 0.126, 0.079 / 0.078, 0.091 / 0.079, 0.071 / 0.074 px
with degrees 12 and 6 and 0.123 / 0.125, 0.070 / 0.076, 0.079 / 0.074, 0.072 / 0.062 px with 24 and 12 (R 40–60, 60–100,
100–160, 160–320 px).  Chosen by the data (``"select"``) it was kept on 213 of the 216 textured frames ≥ 40 px of the
draws of seeds 1 and 2, and the RMS offset |b| over them fell 0.265 → 0.133 px for patterns of 0.08–0.2 R, 0.318 → 0.149
at 0.05–0.08 R, 0.315 → 0.199 at 0.03–0.05 R, but only 0.194 → 0.173 px below 0.03 R, where it is worse than the full
model on half the frames (the ratio's quartiles 0.46 / 1.03 / 1.74): a pattern that fine is followed by neither.  Held
out (the independent renderer, 0.02 R texture, 200 px, 30 seeds) the textured gibbous went 0.022 → 0.050 px and its
crescent 0.078 → 0.034 px; this project's flyby, whose texture is 0.05 R, ended at 0.0030 % of range (0.0299 %)."""
MAX_STEP_PX, MAX_SIGMA_STEP = 0.5, 0.25
"""A Gauss–Newton step is shortened so that no limb mode moves by more than this many px and σ by no more than this
fraction of itself (the brightness gradient of eq. F2 and σ shape the edge alike, and a full first step could throw σ
to its bound)."""
BAND_CONTRAST_SNR = 10.0
"""The band's albedo contrast (eq. F3) is read on pixels whose modelled signal stands this many noise σ above the sky."""
BAND_CONTRAST_SE = 1.0
"""c_b² of eq. F3 is the pairs' mean less this many of its standard errors. The noise's own products average to zero,
but not on a few hundred pairs, so a smooth limb's c_b is zero on 84 % of its noise draws.  The margin also biases the
c_b of faint patterns low; with 2 SE (sessions 19–20), eq. C4 held out on seed 23 gave RMS z₀ 1.78 for textures below
8 % and 2.08 for Lommel–Seeliger limbs.  The Enceladus crescent's 24–40 px frames (5 % texture) then had a centre error
of 0.138 px RMS against 0.070 px stated (centre NEES 6.4), while without the texture it was 0.016 px.  With 1 SE and
eq. C4 refitted, those groups held out were 1.11 and 1.29 (``opnav.measure.pipeline.PROFILE_BAND_ALBEDO_OFFSET_GAIN``).
The independent renderer's smooth 12 px Lambert disk then went from NEES 2.23 to 2.11, just below its band
(2.19–3.94)."""
MAX_SHIFT_PX = 3.0
"""A fit whose limb moved farther than this from the starting limb has not converged on the limb."""
SKY_RING_PX = (4.0, 4.0, 12.0)
"""(k, near, far): the pixels from kσ + near to kσ + far px outside the limb, across the band's arc, are the sky that
tells a clipped floor (``opnav.image.clipped_sky``): nearer, the wing of a bright limb a starting limb 0.5 px off leaves
there (0.3 DN of a 3,000 DN crescent at 3.4σ) read as a sky 0.3 DN brighter and 10 % narrower."""
FLOOR_CLEAR_SIGMAS = 3.0
"""Under a clipped floor, the shot-noise factor κ is fitted only to pixels whose model stands this many noise σ above
the floor's threshold (where the clip leaves the variance as it is)."""


def signed_distance(ellipse: Ellipse, uv: F64) -> tuple[F64, F64]:
    """(d, φ): the signed distance (px, + outside) of ideal pixels ``uv`` (N, 2) from ``ellipse`` to first order,
    (q − 1)/|∇q| with q = |(x/a, y/b)| in the ellipse's axes (exact on a circle), and the outward normal angle of the
    level curve of q through each."""
    a, b = (float(x) for x in ellipse.semi_axes_px)
    c, s = np.cos(ellipse.angle_rad), np.sin(ellipse.angle_rad)
    x, y = uv[:, 0] - ellipse.center_px[0], uv[:, 1] - ellipse.center_px[1]
    xl, yl = c * x + s * y, -s * x + c * y
    q = np.maximum(np.hypot(xl / a, yl / b), 1e-12)
    gx, gy = xl / (a * a * q), yl / (b * b * q)
    return (q - 1.0) / np.hypot(gx, gy), np.arctan2(s * gx + c * gy, c * gx - s * gy)


def band_pixels(ellipse: Ellipse, arc: tuple[float, float], inside_px: float, outside_px: float, camera: Camera,
                shape: tuple[int, int]) -> NDArray[np.intp]:
    """Flat indices (sorted) of the image pixels within ``inside_px`` / ``outside_px`` of ``ellipse`` (ideal pixels)
    across the normals of the ``arc`` (φ from, to; rad), found by sampling the normals every half pixel."""
    lo, hi = arc
    step = 0.5 / float(max(ellipse.semi_axes_px))
    phi = np.arange(lo, hi + step, step)
    p, _ = _ellipse_points(phi, ellipse)
    depth = np.arange(-inside_px - 1.0, outside_px + 1.0 + 1e-9, 0.5)
    q = (p[:, None, :] + depth[None, :, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)[:, None, :]).reshape(-1, 2)
    if camera.has_distortion:
        q = distorted_pixels(camera, q)
    iu, iv = np.rint(q[:, 0]).astype(np.intp), np.rint(q[:, 1]).astype(np.intp)
    ok = (iu >= 0) & (iv >= 0) & (iu < shape[1]) & (iv < shape[0])
    iu, iv = iu[ok], iv[ok]
    if not len(iu):
        return np.zeros(0, dtype=np.intp)
    u0, v0 = int(iu.min()), int(iv.min())
    width = int(iu.max()) - u0 + 1
    mask = np.zeros((int(iv.max()) - v0 + 1) * width, dtype=bool)  # the samples' bounding box, not the whole image
    mask[(iv - v0) * width + (iu - u0)] = True
    local = np.flatnonzero(mask)
    return (local // width + v0) * shape[1] + local % width + u0


class _Tables:
    """Ē_φ (eq. F1) tabulated at the azimuths ``phi_k`` for PSF σ at three nodes σ₀ − h, σ₀, σ₀ + h
    (h = :data:`SIGMA_NODE_PX`, σ₀ the multiple of h nearest the σ asked for), read at the band pixels (azimuth cell
    ``k0``, weight ``w1``, signed distance ``d``) with the limb moved out by s: linear in t and φ, quadratic (Lagrange) in
    σ (the three tabulated together, :func:`opnav.limb.offset_model.blurred_profile_nodes`); the nodes move to the
    multiple of h nearest a σ that leaves them.  With ``gradient`` the profile of the radiance times μ (eq. F2) is
    tabulated and read alongside."""

    def __init__(self, geom: LimbGeometry, radiance: Radiance, phi_k: F64, k0: NDArray[np.intp], w1: F64, d: F64,
                 gradient: bool = False) -> None:
        self.geom, self.d = geom, d
        self.radiance, self.gradient = radiance, gradient
        self.profiles = 2 if gradient else 1
        self.kernels, self.spectra = None, {}
        self.centre = None
        self.phi_k = phi_k
        cells = np.stack([k0, k0 + 1])  # (2, N): the azimuth cells either side of each pixel, weighted as ``weights``
        self.weights = np.stack([1.0 - w1, w1])
        self.cell_radius = geom.radius_px[cells]  # (2, N); row 0 is the pixel's own cell k0
        self.rows = (np.arange(self.profiles)[:, None, None] * len(phi_k) + cells[None]).astype(np.intp)  # (profiles, 2, N)

    def _tabulate(self, sigma: float) -> None:
        j = max(round(sigma / SIGMA_NODE_PX), 1)
        t, B = blurred_profile_nodes(self.geom, self.radiance, tuple(max(i * SIGMA_NODE_PX, 0.05) for i in (j - 1, j, j + 1)),
                                     extent_px=EXTENT_PX, times_mu=self.gradient)
        if self.kernels is None:
            self.kernels = _box_kernels(float(t[1] - t[0]), np.abs(np.cos(self.phi_k)), np.abs(np.sin(self.phi_k)))
        M = len(t)
        self.E = _box_profiles(B.reshape(-1, M).astype(np.float32), self.kernels, self.spectra).reshape(3, -1)
        self.t, self.M, self.centre = t, M, j * SIGMA_NODE_PX

    def read(self, s: F64, sigma: float) -> tuple[F64, F64, F64]:
        """Ē, ∂Ē/∂d and ∂Ē/∂σ at the band pixels, each (profiles, N): the three nodes' tables read at
        t = d − s + σ²/2R with the σ²/2R of this σ (its σ-derivative σ/R added through the slope), then combined in σ
        (the table at σ and its σ-derivative)."""
        if self.centre is None or abs(sigma - self.centre) > SIGMA_NODE_PX:
            self._tabulate(sigma)
        t, M = self.t, self.M
        h = float(t[1] - t[0])
        u = (sigma - self.centre) / SIGMA_NODE_PX
        lagrange = np.array([[u * (u - 1.0) / 2.0, 1.0 - u * u, u * (u + 1.0) / 2.0],
                             [(u - 0.5) / SIGMA_NODE_PX, -2.0 * u / SIGMA_NODE_PX, (u + 0.5) / SIGMA_NODE_PX]])
        z = (np.clip(self.d - s + (0.5 * sigma * sigma) / self.cell_radius, t[0], t[-1]) - t[0]) / h  # (2, N)
        i = np.minimum(z.astype(np.intp), M - 2)
        g = z - i
        at = (self.rows * M + i).ravel()
        shape = (2,) + self.rows.shape
        lo = (lagrange @ np.take(self.E, at, axis=1)).reshape(shape)  # (table at σ, its σ-derivative; profiles, 2, N)
        diff = (lagrange @ np.take(self.E, at + 1, axis=1)).reshape(shape) - lo
        value = ((lo[0] + g * diff[0]) * self.weights).sum(axis=1)
        slope = (diff[0] * self.weights).sum(axis=1) / h
        dsigma = ((lo[1] + g * diff[1]) * self.weights).sum(axis=1) + slope * (sigma / self.cell_radius[0])
        return value, slope, dsigma


def _sky_ring(image: F64, ellipse: Ellipse, arc: tuple[float, float], sigma: float, camera: Camera) -> F64:
    """The image's values in the ring :data:`SKY_RING_PX` outside ``ellipse`` across ``arc``."""
    k, near, far = SKY_RING_PX
    a, b = k * sigma + near, k * sigma + far
    flat = band_pixels(ellipse, arc, -a - 1.0, b - 1.0, camera, image.shape)
    uv = np.column_stack([flat % image.shape[1], flat // image.shape[1]]).astype(np.float64)
    d, _ = signed_distance(ellipse, ideal_pixels(camera, uv) if camera.has_distortion else uv)
    return image.ravel()[flat[(d >= a) & (d <= b)]]


def terminator_distance(uv: F64, ellipse: Ellipse, camera: Camera, sun_dir_cam: F64) -> F64:
    """Distance (px, first order) of ideal pixels ``uv`` (N, 2) from the visible half of the terminator of the sphere
    whose limb is ``ellipse``, seen orthographically: the ellipse with semi-axes R across the Sun's image direction ŝ and
    R |cos α| along it (R the limb's geometric-mean radius, α the phase angle), whose visible half lies on the side of
    ŝ where (u·ŝ) cos α ≤ 0; from pixels on the other side, the distance to the nearer cusp (± R across ŝ).  Infinite
    where the terminator lies nowhere more than :data:`TERMINATOR_MIN_DEPTH_PX` inside the limb (near zero or 180° of
    phase it runs along the limb, crossing the normals square, as the model has it)."""
    c = np.asarray(ellipse.center_px, dtype=np.float64)
    R = float(np.sqrt(np.prod(ellipse.semi_axes_px)))
    ray = camera.K_inv @ np.array([c[0], c[1], 1.0])
    to_camera = -ray / np.linalg.norm(ray)
    s = np.asarray(sun_dir_cam, dtype=np.float64) / np.linalg.norm(sun_dir_cam)
    cos_a = float(to_camera @ s)
    across = s - cos_a * to_camera
    img = np.array([across[0] * camera.fx, across[1] * camera.fy])
    if np.linalg.norm(img) < 1e-12 or R * (1.0 - abs(cos_a)) < TERMINATOR_MIN_DEPTH_PX:  # the terminator hugs the limb
        return np.full(len(uv), np.inf)
    e_s = img / np.linalg.norm(img)
    e_t = np.array([-e_s[1], e_s[0]])
    x, y = (uv - c) @ e_t, (uv - c) @ e_s  # across ŝ, along ŝ
    b = max(R * abs(cos_a), 1e-6)
    q = np.hypot(x / R, y / b)
    g = np.hypot(x / (R * R), y / (b * b)) / np.maximum(q, 1e-12)
    near = np.abs(q - 1.0) / np.maximum(g, 1e-12)
    cusp = np.minimum(np.hypot(x - R, y), np.hypot(x + R, y))
    return np.where(y * cos_a <= 0.0, np.minimum(near, cusp), cusp)


def lit_arc(lo: float, hi: float, ellipse: Ellipse, camera: Camera, sun_dir_cam: F64,
            view: BodyView | None = None) -> tuple[float, float] | None:
    """The longest stretch of the arc [``lo``, ``hi``] (rad) whose limb is sunlit (N·s ≥ 0 at the limb itself, eq. P1, or
    the lit surface within :data:`LIT_DEPTH_PX` of it), sampled every :data:`LIT_ARC_STEP_DEG`; None when none is.

    Beyond a cusp the limb is dark and the edge the extraction may still find there (noise, or a terminator point its
    pseudo-edge test kept) is the terminator, whose place the osculating sphere of eq. P1 models less well: on the
    independent renderer's low-SNR gibbous disk (50°), whose noisy points reach 10–30° past a cusp, the fitted radius
    fell 0.029 px short over 8 frames, 0.023 px with the arc held to the sunlit limb (0.005 px held to the arc the
    noise-free frame's points cover, which stops 12° short of the cusps; holding the band farther from them, 10–30 px,
    took the bias to −0.017 … −0.002 px but the scatter up as much: not done)."""
    phi = np.linspace(lo, hi, max(2, int(np.ceil(np.degrees(hi - lo) / LIT_ARC_STEP_DEG)) + 1))
    geom = limb_geometry(phi, ellipse, camera, sun_dir_cam, view)
    # where the limb itself is unlit (N·s < 0), the lit surface starts at ρ = 1/√(1 + (N·s / cos α)²) (eq. P1's μ₀ = 0)
    ratio = np.where(geom.cos_phase > 0.0, geom.cos_limb_sun / np.maximum(geom.cos_phase, 1e-12), -np.inf)
    depth = geom.radius_px * (1.0 - 1.0 / np.sqrt(1.0 + ratio * ratio))
    lit = (geom.cos_limb_sun >= 0.0) | (depth < LIT_DEPTH_PX)
    if not lit.any():
        return None
    edges = np.flatnonzero(np.diff(np.concatenate([[0], lit.astype(np.int8), [0]])))
    starts, ends = edges[::2], edges[1::2] - 1
    k = int(np.argmax(ends - starts))
    a, b = int(starts[k]), int(ends[k])
    return (lo if a == 0 else float(phi[a])), (hi if b == len(phi) - 1 else float(phi[b]))


def fit_limb_profile(image: F64, ellipse: Ellipse, arc: tuple[float, float], camera: Camera, sun_dir_cam: F64,
                     radiance: Radiance, psf_sigma_px: float, *, noise_dn: float, gain_e_per_dn: float | None = None,
                     fit_psf: bool = True, view: BodyView | None = None, saturated_dn: float | None = None,
                     law_known: bool = True, model: str | None = None) -> LimbProfileFit | Failure:
    """Fit eq. F1 to ``image`` (DN) around ``ellipse`` (the fitted limb, ideal pixels) over ``arc`` (the limb points'
    outward normal angles, from, to: rad, contiguous), with the PSF σ ``psf_sigma_px`` (the start, with ``fit_psf``; else
    held); ``noise_dn`` the background noise σ, ``gain_e_per_dn`` the shot noise's (None: fitted), ``view`` a triaxial
    body (``offset_model.body_view``); pixels at or above ``saturated_dn`` are left out (the sensor clips each pixel
    after the optics, so the ones below its level are as the model has them).  The uniform-albedo model is a candidate
    (:data:`MODEL_CHOICE`) only with ``law_known``: the arc brightness of the full model also takes up an estimated
    law's error along the arc (held out, law estimated, uniform albedo kept: the lunar-Lambert gibbous 0.0020 → 0.0035
    px, NEES 1.8 → 5.0; the Hapke full disk's NEES 1.9 → 7.0).  ``model`` forces one albedo model where it is a
    candidate, as :data:`MODEL_CHOICE` does (None: :data:`MODEL_CHOICE`)."""
    choice = MODEL_CHOICE if model is None else model
    lit = lit_arc(float(arc[0]), float(arc[1]), ellipse, camera, sun_dir_cam, view)
    if lit is None:
        return Failure(FailureCode.TOO_FEW_POINTS, "no part of the points' arc is a sunlit limb")
    lo, hi = lit
    sigma = float(psf_sigma_px)
    inside, outside = min(2.0 * sigma + 3.0, MAX_INSIDE_PX), 3.0 * sigma + 3.0
    flat = band_pixels(ellipse, (lo, hi), inside, outside, camera, image.shape)
    uv = np.column_stack([flat % image.shape[1], flat // image.shape[1]]).astype(np.float64)
    ideal = ideal_pixels(camera, uv) if camera.has_distortion else uv
    d, phi = signed_distance(ellipse, ideal)
    phi = lo + np.mod(phi - lo, 2.0 * np.pi)
    keep = (phi <= hi) & (d >= -inside) & (d <= outside)
    radius = float(np.sqrt(np.prod(ellipse.semi_axes_px)))
    clearance = min(TERMINATOR_SIGMAS * sigma + TERMINATOR_MARGIN_PX, TERMINATOR_RADIUS_FRACTION * radius)
    keep &= terminator_distance(ideal, ellipse, camera, sun_dir_cam) >= clearance
    flat = flat[keep]
    y, d, phi = image.ravel()[flat].astype(np.float64), d[keep], phi[keep]
    if saturated_dn is not None and np.isfinite(saturated_dn):
        unclipped = y < saturated_dn
        y, d, phi, flat = y[unclipped], d[unclipped], phi[unclipped], flat[unclipped]
    if len(y) < MIN_PIXELS:
        return Failure(FailureCode.TOO_FEW_POINTS, f"{len(y)} pixels in the limb band: too few for the profile fit")
    floor = sky_floor(_sky_ring(image, ellipse, (lo, hi), sigma, camera))
    if floor is not None:  # the sky's noise under the clip, not the clipped pixels' spread
        noise_dn = floor.sigma_dn
    K = max(MIN_AZIMUTHS, int(np.ceil(np.degrees(hi - lo) / AZIMUTH_STEP_DEG)) + 1)
    phi_k = np.linspace(lo, hi, K)
    geom = limb_geometry(phi_k, ellipse, camera, sun_dir_cam, view)
    f = (phi - lo) / max(hi - lo, 1e-12) * (K - 1)
    k0 = np.clip(f.astype(np.intp), 0, K - 2)
    w1 = f - k0
    x = 2.0 * (phi - lo) / max(hi - lo, 1e-12) - 1.0
    brightness = np.polynomial.legendre.legvander(x, BRIGHTNESS_DEGREE)
    modes = np.column_stack([np.ones_like(phi), np.cos(phi), np.sin(phi)])
    gradient = brightness[:, :GRADIENT_DEGREE + 1] if radius >= GRADIENT_MIN_RADIUS_PX else None
    tables = _Tables(geom, radiance, phi_k, k0, w1, d, gradient=gradient is not None)

    c = np.zeros(3)
    P, _, _ = tables.read(modes @ c, sigma)
    design = [brightness * P[0][:, None]] + ([] if gradient is None else [gradient * P[1][:, None]])
    nb = brightness.shape[1] + (0 if gradient is None else gradient.shape[1])
    if floor is None:
        lin = np.linalg.lstsq(np.column_stack([*design, np.ones(len(y))]), y, rcond=None)[0]
        a, sky = lin[:nb], float(lin[-1])
    else:  # the sky under the clip; the brightness from the pixels well above it
        sky = floor.mean_dn
        lit = y > floor.threshold_dn + FLOOR_CLEAR_SIGMAS * floor.sigma_dn
        a = np.linalg.lstsq(np.column_stack(design)[lit], y[lit] - sky, rcond=None)[0]
    P = P[0]
    if not np.max(brightness @ a[:brightness.shape[1]]) * np.max(P) > MIN_CONTRAST * max(float(noise_dn), 1e-6):
        return Failure(FailureCode.NOT_AN_EDGE, "the limb band shows no limb brighter than the sky")
    problem = _Problem(y, modes, tables, floor, max(float(noise_dn), 1e-6) ** 2, gain_e_per_dn, fit_psf)
    full = _gauss_newton(problem, brightness, gradient, c, a, sky, sigma)
    if isinstance(full, Failure):
        return full
    fits = {"full": full}
    if law_known and (choice == "plain" or choice == "select" and not full.rules_out_plain()):
        # the uniform-albedo model, unless the data ask for more
        fits["plain"] = _gauss_newton(problem, brightness[:, :1], None, full.c.copy(), full.a[:1].copy(), full.sky, full.sigma,
                                      kappa=full.kappa, use=full.use)
    if gradient is not None and choice in ("select", "rich"):
        # the fine albedo model, where the data ask for more still (its first terms are the full model's)
        rich_b = np.polynomial.legendre.legvander(x, RICH_BRIGHTNESS_DEGREE)
        start = np.zeros(rich_b.shape[1] + RICH_GRADIENT_DEGREE + 1)
        start[:brightness.shape[1]] = full.a[:brightness.shape[1]]
        start[rich_b.shape[1]:rich_b.shape[1] + gradient.shape[1]] = full.a[brightness.shape[1]:]
        fits["rich"] = _gauss_newton(problem, rich_b, rich_b[:, :RICH_GRADIENT_DEGREE + 1], full.c.copy(), start, full.sky,
                                     full.sigma, use=full.use)
    pairs = _neighbours(flat, image.shape[1])

    def result(m: str) -> LimbProfileFit | Failure:
        return fits[m].result(floor, model=m, pairs=pairs, gradient=gradient is not None)

    if choice != "select":  # forced, where that model is a candidate
        m = choice if choice in fits else "full"
        return fits[m] if isinstance(fits[m], Failure) else result(m)
    n = int(full.use.sum())
    ranked = sorted((m for m in fits if not isinstance(fits[m], Failure)), key=lambda m: fits[m].bic(n))
    for m in ranked[:-1]:  # by Schwarz's criterion; the next where a chosen model's band does not determine the limb
        out = result(m)
        if not isinstance(out, Failure):
            return out
    return result(ranked[-1])


def _neighbours(flat: NDArray[np.intp], width: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """(i, j): the index pairs of band pixels (flat image indices ``flat``, sorted as :func:`band_pixels` gives them)
    side by side or one above the other."""
    first, second = [], []
    for offset, same_row in ((1, True), (width, False)):
        k = np.searchsorted(flat, flat + offset)
        hit = k < len(flat)
        hit[hit] &= flat[k[hit]] == flat[hit] + offset
        if same_row:
            hit &= (flat % width) != width - 1
        first.append(np.flatnonzero(hit))
        second.append(k[hit])
    return np.concatenate(first), np.concatenate(second)


@dataclass(frozen=True)
class _Problem:
    """What every Gauss–Newton fit of one band shares: the pixels ``y`` (DN), the limb modes' columns, the tables, the
    clipped floor (or None), n² (DN²), the gain (None: κ fitted) and whether σ is fitted."""

    y: F64
    modes: F64
    tables: _Tables
    floor: SkyFloor | None
    n2: float
    gain_e_per_dn: float | None
    fit_psf: bool


@dataclass(frozen=True)
class _Solution:
    """A converged fit: modes c, brightness (and gradient) coefficients a, sky, σ, κ, the pixels used, the information
    matrix, the weighted residual sum Σ w r² and Σ ln var over the pixels used, the iterations, and per pixel the residual,
    the modelled signal above the sky and the variance."""

    c: F64
    a: F64
    sky: float
    sigma: float
    kappa: float
    use: NDArray[np.bool_]
    info: F64
    chi2_sum: float
    log_var_sum: float
    iterations: int
    fit_psf: bool
    residual: F64
    signal: F64
    var: F64

    def rules_out_plain(self) -> bool:
        """Whether the Wald statistic of this full fit's arc-brightness and gradient terms, W = θᵀ C⁻¹ θ (θ their
        coefficients but the mean brightness, C their block of info⁻¹), puts the uniform-albedo model's Schwarz
        criterion :data:`WALD_SKIP_MARGIN` or more above this fit's (W − q ln n, q = len θ: the likelihood-ratio
        statistic to first order; Wald 1943, *Trans. Am. Math. Soc.* 54, 426) — then that model is not fitted.  True
        also when there is no such term."""
        q = self.a.shape[0] - 1
        if q == 0:
            return True
        block = slice(4, 4 + q)  # after the three modes and the mean brightness
        theta = self.a[1:]
        try:
            w = float(theta @ np.linalg.solve(np.linalg.inv(self.info)[block, block], theta))
        except np.linalg.LinAlgError:
            return False
        return w - q * np.log(max(int(self.use.sum()), 2)) >= WALD_SKIP_MARGIN

    @property
    def neg2_log_likelihood(self) -> float:
        """−2 ln L up to a constant, Σ (r²/var + ln var) over the pixels used."""
        return self.chi2_sum + self.log_var_sum

    def bic(self, n: int) -> float:
        """Schwarz's criterion −2 ln L + p ln n (p the fitted parameters; Schwarz 1978, *Ann. Statist.* 6, 461): the
        ln var term of −2 ln L compares fits whose κ, and so whose variances, differ."""
        return self.neg2_log_likelihood + self.info.shape[0] * np.log(max(n, 2))

    def band_contrast(self, pairs: tuple[NDArray[np.intp], NDArray[np.intp]]) -> float:
        """The relative albedo contrast the fit leaves in the band, c_b (eq. F3): √(mean qᵢqⱼ − k s.e.) over the
        neighbouring pixel pairs (i, j) both used, both :data:`BAND_CONTRAST_SNR` noise σ above the sky, q = r / signal,
        k = :data:`BAND_CONTRAST_SE` (NaN with fewer than :data:`MIN_PIXELS` such pairs)."""
        i, j = pairs
        ok = self.use[i] & self.use[j]
        bright = self.signal > BAND_CONTRAST_SNR * np.sqrt(self.var)
        ok &= bright[i] & bright[j]
        if ok.sum() < MIN_PIXELS:
            return float("nan")
        q = self.residual / np.where(bright, self.signal, 1.0)
        qq = q[i[ok]] * q[j[ok]]
        return float(np.sqrt(max(float(np.mean(qq)) - BAND_CONTRAST_SE * float(np.std(qq)) / np.sqrt(len(qq)), 0.0)))

    def result(self, floor: SkyFloor | None, *, model: str, pairs: tuple[NDArray[np.intp], NDArray[np.intp]],
               gradient: bool) -> LimbProfileFit | Failure:
        """The :class:`LimbProfileFit`: the modes' covariance (JᵀWJ)⁻¹ scaled by the reduced χ² where that exceeds 1, the
        PSF σ's σ, the band contrast over the neighbouring pixels ``pairs`` (eq. F3), ``gradient`` whether the albedo's
        gradient was a candidate; a Failure where the band does not determine the limb."""
        dof = max(int(self.use.sum()) - self.info.shape[0], 1)
        chi2 = self.chi2_sum / dof
        try:
            cov = np.linalg.inv(self.info)
        except np.linalg.LinAlgError:
            return Failure(FailureCode.DEGENERATE, "the profile fit's information matrix is singular")
        scale = max(chi2, 1.0)
        if not (np.all(np.isfinite(cov[:3, :3])) and np.max(np.diag(cov[:3, :3])) * scale < MAX_SHIFT_PX**2):
            return Failure(FailureCode.DEGENERATE, "the limb band does not determine the limb's position")
        sd = float(np.sqrt(scale * cov[-1, -1])) if self.fit_psf else 0.0
        return LimbProfileFit(self.c.copy(), scale * cov[:3, :3], self.sigma, sd, int(self.use.sum()), int((~self.use).sum()),
                              chi2, self.iterations, float("nan") if floor is None else floor.level_dn, model,
                              self.neg2_log_likelihood, band_contrast=self.band_contrast(pairs), gradient=gradient)


def _gauss_newton(problem: _Problem, brightness: F64, gradient: F64 | None, c: F64, a: F64, sky: float, sigma: float, *,
                  kappa: float | None = None, use: NDArray[np.bool_] | None = None) -> _Solution | Failure:
    """Gauss–Newton on eq. F2 (F1 without ``gradient``) from (c, a, sky, σ); κ fitted to the residuals without the gain
    unless ``kappa`` is given, the outlier set found from the third iteration unless ``use`` is given (both held)."""
    y, modes, tables, floor, n2 = problem.y, problem.modes, problem.tables, problem.floor, problem.n2
    fit_kappa = problem.gain_e_per_dn is None and kappa is None
    if kappa is None:
        kappa = 0.0 if problem.gain_e_per_dn is None else 1.0 / float(problem.gain_e_per_dn)
    fixed_use = use is not None
    use = np.ones(len(y), dtype=bool) if use is None else use
    nA = brightness.shape[1]
    nG = 0 if gradient is None else gradient.shape[1]
    J = np.empty((len(y), 3 + nA + nG + 1 + int(problem.fit_psf)))  # modes, brightness, gradient, sky, σ
    J[:, 3 + nA + nG] = 1.0
    moving, last = True, np.zeros(3)
    moved = [0, 1, 2, -1] if problem.fit_psf else [0, 1, 2]
    unit = np.arange(1, 1 + len(moved))  # the right-hand sides' columns of info⁻¹ for the ``moved`` parameters
    for iteration in range(1, MAX_ITERATIONS + 1):
        Ps, dPs, dSs = tables.read(modes @ c, sigma)
        P, dP, dS = Ps[0], dPs[0], dSs[0]
        A = brightness @ a[:nA]
        signal = A * P
        if gradient is not None:
            G = gradient @ a[nA:]
            signal = signal + G * Ps[1]
            dP_total = A * dP + G * dPs[1]
            dS_total = A * dS + G * dSs[1]
        else:
            dP_total, dS_total = A * dP, A * dS
        linear = sky + signal
        if fit_kappa and (iteration <= KAPPA_ITERATIONS or moving):  # shot noise: E[r²] = n² + κ·signal
            bright = (signal > 0) & use
            if floor is not None:
                bright &= linear - floor.threshold_dn > FLOOR_CLEAR_SIGMAS * np.sqrt(n2)
            r = y - linear
            kappa = max(float(np.sum((r[bright] ** 2 - n2) * signal[bright]) / max(np.sum(signal[bright] ** 2), 1e-12)), 0.0)
        var = n2 + kappa * np.maximum(signal, 0.0)
        slope = None
        if floor is not None:  # the pixels' mean, slope and variance under the clipped floor (eqs. K1, K2)
            linear, slope, var = censored_moments(linear, np.sqrt(var), floor)
        r = y - linear
        if iteration > 2 and not fixed_use:
            use = np.abs(r) <= OUTLIER_Z * np.sqrt(var)
        w = np.where(use, 1.0 / var, 0.0)
        np.multiply(-dP_total[:, None], modes, out=J[:, :3])
        np.multiply(brightness, P[:, None], out=J[:, 3:3 + nA])
        if gradient is not None:
            np.multiply(gradient, Ps[1][:, None], out=J[:, 3 + nA:3 + nA + nG])
        if problem.fit_psf:
            J[:, -1] = dS_total
        if slope is not None:
            J[:, 3 + nA + nG] = 1.0
            J *= slope[:, None]
        root_w = np.sqrt(w)
        Jw = J * root_w[:, None]
        info = Jw.T @ Jw  # a symmetric product (BLAS syrk): half a general one's work
        rhs = np.zeros((info.shape[0], 1 + len(moved)))  # the step, and the columns of info⁻¹ of the modes (and σ)
        rhs[:, 0] = Jw.T @ (root_w * r)
        rhs[moved, unit] = 1.0
        try:
            solved = np.linalg.solve(info, rhs)
        except np.linalg.LinAlgError:
            return Failure(FailureCode.DEGENERATE, "the profile fit's information matrix is singular")
        step = solved[:, 0]
        tolerance = np.maximum(TOLERANCE_SD * np.sqrt(np.maximum(solved[moved, unit], 0.0)), TOLERANCE_PX)
        if not problem.fit_psf:
            step = np.append(step, 0.0)
        step *= min(1.0, MAX_STEP_PX / max(float(np.max(np.abs(step[:3]))), 1e-12),
                    MAX_SIGMA_STEP * sigma / max(abs(float(step[-1])), 1e-12))
        if iteration > 2 and step[:3] @ last < 0.0 and np.max(np.abs(step[:3])) > REVERSAL_RATIO * np.max(np.abs(last)):
            step *= 0.5  # the step undoes most of the last one: halved, so that a fit that cycles settles between
        last = step[:3]
        c = c + step[:3]
        moving = float(np.max(np.abs(step[:3]))) > KAPPA_HOLD_PX
        a = a + step[3:-2]
        sky += float(step[-2])
        sigma = float(np.clip(sigma + step[-1], 0.05, 5.0))
        if not np.all(np.isfinite(c)) or np.max(np.abs(c)) > MAX_SHIFT_PX:
            return Failure(FailureCode.NOT_CONVERGED, f"the profile fit moved the limb {np.max(np.abs(c)):.2f} px: not converged")
        if np.all(np.abs(step[moved]) < tolerance):
            break
    else:
        if max(float(np.max(np.abs(step[:3]))), abs(float(step[-1]))) > STILL_MOVING_PX:
            return Failure(FailureCode.NOT_CONVERGED, f"the profile fit did not converge in {MAX_ITERATIONS} iterations "
                                                      f"(last step {np.max(np.abs(step[:3])):.2g} px)")
    return _Solution(c, a, sky, sigma, kappa, use, info, float(np.sum(w * r * r)), float(np.sum(np.log(var[use]))), iteration,
                     problem.fit_psf, r, signal, var)


def correct_by_profile(result: ExtractionResult, image: F64, camera: Camera, config: ExtractionConfig, law: ReflectanceLaw, *,
                       sun_dir_cam, body: Body | None, R_cam_from_body=None, psf_sigma_px: float | None = None,
                       fit_psf: bool = True, law_known: bool = True) -> ExtractionResult:
    """``result`` with its limb points moved onto the limb :func:`fit_limb_profile` finds for ``law`` (:func:`onto_limb`;
    the displacement as the ``limb_offsets`` profile ``−s(φ)``, every :data:`PROFILE_NODE_DEG` of the arc) and fitted again
    (``opnav.limb.fit.refit_limb``), the time as ``timings_ms["photometric"]``; the PSF starts from ``psf_sigma_px``
    (None: the points' median edge width) and is fitted with ``fit_psf``.  A failed ``result``, or one the fit cannot
    take (too few band pixels, no convergence), is returned as it is (``limb_offsets`` None): the caller then corrects it
    by the offset model or measures it raw.  ``law_known``: ``law`` was given, not estimated from the image
    (:func:`fit_limb_profile`).  Where the law has other published forms (``ReflectanceLaw.variants``: Hapke's H
    function left open), the band is fitted with each of them too, with the albedo model the law's fit chose, and the
    changes Δₖ of the modes give the fit's consider covariance ``form_cov_px2`` = mean Δₖ Δₖᵀ, which the measurement
    adds to the modes' covariance (eq. H7 of ``opnav.measure.horizon``): an error of known direction, not an isotropic
    σ.  The fit's ``phase_deg`` is the phase angle along ``result``'s line of sight."""
    if not result or result.fit is None:
        return result
    t0 = time.perf_counter()
    points, ellipse = result.limb_points, result.fit.ellipse
    phi = limb_azimuths(points, ellipse)
    sigma = float(np.median(points.blur_px)) if psf_sigma_px is None else float(psf_sigma_px)
    noise = result.noise_dn if np.isfinite(result.noise_dn) else 1.0
    image = np.asarray(image, dtype=np.float64)
    view = body_view(result, body, R_cam_from_body)

    def fitted(radiance, model=None):
        return fit_limb_profile(image, ellipse, (float(phi[0]), float(phi[-1])), camera, np.asarray(sun_dir_cam, dtype=np.float64),
                                radiance, sigma, noise_dn=noise, fit_psf=fit_psf, view=view,
                                saturated_dn=None if result.saturation is None else result.saturation.threshold_dn,
                                law_known=law_known, model=model)

    fit = fitted(law.radiance_factor)
    if isinstance(fit, Failure):
        return result
    forms = [other for other in (fitted(form, fit.model) for form in law.variants()) if not isinstance(other, Failure)]
    if forms:  # eq. F1's modes under the law's other forms (Hapke's H): what the law's name leaves open
        change = np.array([other.modes_px - fit.modes_px for other in forms])
        fit = replace(fit, form_cov_px2=change.T @ change / len(forms))
    if result.measurement is not None and result.measurement.los_cam is not None:
        fit = replace(fit, phase_deg=phase_angle_deg(result.measurement.los_cam, sun_dir_cam))
    nodes = np.linspace(phi[0], phi[-1], max(2, int(np.ceil(np.degrees(phi[-1] - phi[0]) / PROFILE_NODE_DEG)) + 1))
    profile = LimbOffsetProfile(nodes, -fit.shift_px(nodes), law=law, psf_sigma_px=fit.psf_sigma_px, ellipse=ellipse, fit=fit)
    timings = {**result.timings_ms, "photometric": 1e3 * (time.perf_counter() - t0)}
    out = refit_limb(result, camera, config, body, R_cam_from_body, onto_limb(points, ellipse, fit, camera), timings)
    return replace(out, limb_offsets=profile) if out else result


def onto_limb(points: LimbPoints, ellipse: Ellipse, fit: LimbProfileFit, camera: Camera) -> LimbPoints:
    """``points`` moved along the normals of ``ellipse`` onto the fitted limb, ``ellipse`` displaced by s(φ) (eq. F1):
    each point to distance s(φᵢ) outside ``ellipse``, its own scatter about it gone.

    Not the points moved by s alone: their scatter about ``ellipse`` (the operator's photometric offset, which varies
    along the arc, and its noise) would stay, and a solve that weights them otherwise than the fit that gave ``ellipse``
    (the horizon solve weights each point by its contrast) would find another limb — on the independent renderer's
    lunar-Lambert crescent the measured centre fell 0.06–0.07 px off while the fitted limb was within 0.005 px."""
    d, phi = signed_distance(ellipse, points.uv_ideal_px)
    move = fit.shift_px(phi) - d
    ideal = points.uv_ideal_px + move[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    return replace(points, uv_px=distorted_pixels(camera, ideal), uv_ideal_px=ideal)


__all__ = ["LimbProfileFit", "band_pixels", "correct_by_profile", "fit_limb_profile", "lit_arc", "onto_limb", "signed_distance",
           "terminator_distance"]
