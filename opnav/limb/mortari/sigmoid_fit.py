"""Circular-sigmoid least squares (CSF-LS, Mortari et al., § "final estimation"): body centre and
radius fitted to the image intensities around the limb.

Maths
-----
The OCR text names the model ("circular sigmoid function") but prints no formula; the one used
here is the natural reading, a radially symmetric smoothed step across a circle,

    I(x) = b + h(φ) · S((R − |x − c|) / s),   φ = atan2(x_v − c_v, x_u − c_u)              (S1)

with background b (DN), centre c (px), radius R (px), edge scale s (px) and a sigmoid S rising from
0 (outside) to 1 (inside).  ``profile="logistic"`` is S(t) = 1/(1 + e⁻ᵗ) (the paper's word,
sigmoid); ``profile="gauss"`` is the Gaussian CDF Φ(t), the profile of a Gaussian-blurred straight
step sampled at points (the pixel box widens it to a near-Gaussian of σ² = σ_psf² + 1/12).  Both
are symmetric; the reported ``edge_sigma_px`` is the Gaussian-equivalent σ (s for ``gauss``,
s·π/√3 for ``logistic``, same variance).

The step h(φ) = h₀ + Σ_{k ≤ K} (α_k cos kφ + β_k sin kφ) may vary along the limb (``harmonics`` K;
K = 0 is the paper's constant step).  A lit limb's contrast falls towards the cusps; with a
constant h the fit moves the low-contrast ends of the arc inward, i.e. shrinks R and pulls c
towards the sub-solar point: −1.1 px in centre and −0.8 px in radius on the rendered gibbous 60°
scene, against 0.1 px with K = 2 (``docs/results/mortari.md``).

With x = pixel centres (u, v) and r_k = I(x_k) − I_k, θ = (c_u, c_v, R, b, h₀, α, β, ln s) minimises
Σ r_k² (MINPACK Levenberg–Marquardt, ``scipy.optimize.leastsq``, analytic Jacobian):

    ∂I/∂c = h S′(t) (x − c)/(ρ s) + S h′(φ) ∂φ/∂c,  ∂φ/∂c = (x_v − c_v, −(x_u − c_u))/ρ²,
    ∂I/∂R = h S′(t)/s,  ∂I/∂b = 1,  ∂I/∂h₀ = S,  ∂I/∂α_k = S cos kφ,  ∂I/∂β_k = S sin kφ,
    ∂I/∂ln s = −h S′(t) t,   ρ = |x − c|,  t = (R − ρ)/s.                                   (S2)

A non-circular limb (oblate body, or a sphere far off-axis in a wide field) uses the ellipse form
with fixed axis ratio a/b and orientation θ (from the known body and attitude, as the paper assumes
for the Earth, or from Halir–Flusser): x − c is replaced by y = T(x − c), T = R_θ diag(1/q, q) R_θᵀ,
q = √(a/b), which maps the ellipse of centre c and geometric-mean radius R onto the circle |y| = R.
The zero level set is then exactly the ellipse; the edge scale seen along the image normal varies by
the factor q^{±1} around the limb (±0.3 % for Mars, ±3 % for Jupiter), which changes the width, not
the location, of the symmetric step.  Same Jacobian with ∂ρ/∂c = −Tᵀy/ρ, ∂φ/∂c = Tᵀ(y_v, −y_u)/ρ².

The covariance of (c_u, c_v, R) is σ̂² (JᵀJ)⁻¹ with σ̂² the residual variance (Gauss–Markov, white
pixel noise): the CSF-LS estimate's own precision, not a limb-point covariance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import leastsq
from scipy.special import expit, ndtr

from opnav.failure import Failure, FailureCode
from opnav.geometry import Ellipse
from opnav.limb.circle_fit import Circle

F64 = NDArray[np.float64]

PROFILES = ("logistic", "gauss")
_LOGISTIC_SIGMA = np.pi / np.sqrt(3.0)  # standard deviation of the logistic distribution of unit scale
_INV_SQRT2PI = 1.0 / np.sqrt(2.0 * np.pi)


@dataclass(frozen=True)
class SigmoidFit:
    """CSF-LS result.

    ``shape``: the fitted limb, a :class:`~opnav.limb.circle_fit.Circle` or an :class:`~opnav.geometry.Ellipse`
    (axis ratio and angle as given).  ``background_dn``: b.  ``step_dn``: mean of h(φ) over the fitted
    pixels.  ``step_harmonics_dn``: (2K,) α₁, β₁, … (h₀ = ``step_dn`` on a full limb)  ``edge_sigma_px``: Gaussian-equivalent edge width (pixel box
    included).  ``cov``: (3, 3) covariance of (c_u, c_v, R).  ``rms_dn``: RMS residual.  ``n_pixels``:
    pixels fitted.  ``n_evaluations``: model evaluations of the solver.
    """

    shape: Circle | Ellipse
    background_dn: float
    step_dn: float
    step_harmonics_dn: F64
    edge_sigma_px: float
    cov: F64
    rms_dn: float
    n_pixels: int
    n_evaluations: int


def _profile(name: str, t: F64) -> tuple[F64, F64]:
    """S(t) and S′(t) of the chosen sigmoid."""
    if name == "logistic":
        s = expit(t)
        return s, s * (1.0 - s)
    return ndtr(t), _INV_SQRT2PI * np.exp(-0.5 * t * t)


def _modes(c: F64, s: F64, k_max: int) -> F64:
    """(N, 2K) columns cos φ, sin φ, cos 2φ, sin 2φ, … from c = cos φ, s = sin φ (angle-addition recurrence)."""
    out = np.empty((c.size, 2 * k_max))
    ck, sk = c, s
    for k in range(k_max):
        out[:, 2 * k], out[:, 2 * k + 1] = ck, sk
        ck, sk = ck * c - sk * s, sk * c + ck * s
    return out


class _Model:
    """Eq. S1 and S2 for one data set; θ = (c_u, c_v, R, b, h₀, α₁, β₁, …, ln s).

    The ellipse form measures distance in the metric that maps the fixed-shape ellipse onto a circle:
    y = T (x − c) with T = R_θ diag(1/q, q) R_θᵀ, q = √(a/b), and ρ = |y| (T = 1 for a circle).
    The model terms of the last θ are cached (MINPACK asks for the residuals and then the Jacobian at
    the same point), and the Jacobian is returned transposed, (P, N): MINPACK's column-major layout.
    """

    def __init__(self, uv: F64, y: F64, profile: str, k_max: int, ellipse: Ellipse | None):
        self.uv, self.y = uv, y
        self.profile, self.k, self.ellipse = profile, k_max, ellipse
        self.T = None  # the identity for a circle
        if ellipse is not None:
            q = np.sqrt(ellipse.semi_axes_px[0] / ellipse.semi_axes_px[1])
            c, s = np.cos(ellipse.angle_rad), np.sin(ellipse.angle_rad)
            rot = np.array([[c, -s], [s, c]])
            self.T = rot @ np.diag([1.0 / q, q]) @ rot.T
        self._key: bytes | None = None
        self._parts_of_key: tuple = ()

    def shape(self, th: F64) -> Circle | Ellipse:
        if self.ellipse is None:
            return Circle(th[:2].copy(), float(th[2]))
        a, b = self.ellipse.semi_axes_px
        g = th[2] / np.sqrt(a * b)
        return Ellipse(th[:2].copy(), np.array([a * g, b * g]), self.ellipse.angle_rad)

    def parts(self, th: F64):
        """(y, ρ, modes, h, s, t, S, S′) at θ."""
        key = th.tobytes()
        if key != self._key:
            yv = self.uv - th[:2] if self.T is None else (self.uv - th[:2]) @ self.T.T  # y = T (x − c)
            rho = np.maximum(np.hypot(yv[:, 0], yv[:, 1]), 1e-12)
            modes = _modes(yv[:, 0] / rho, yv[:, 1] / rho, self.k)
            h = th[4] + modes @ th[5 : 5 + 2 * self.k]
            s = np.exp(th[-1])
            t = (th[2] - rho) / s
            S, dS = _profile(self.profile, t)
            self._key, self._parts_of_key = key, (yv, rho, modes, h, s, t, S, dS)
        return self._parts_of_key

    def residuals(self, th: F64) -> F64:
        _, _, _, h, _, _, S, _ = self.parts(th)
        return th[3] + h * S - self.y

    def jacobian_t(self, th: F64) -> F64:
        """Jᵀ (P, N) of the residuals."""
        yv, rho, modes, h, s, t, S, dS = self.parts(th)
        kk = np.arange(1, self.k + 1)
        alpha, beta = th[5 : 5 + 2 * self.k : 2], th[6 : 6 + 2 * self.k : 2]
        dh_dphi = (modes[:, 0::2] * kk) @ beta - (modes[:, 1::2] * kk) @ alpha  # h′(φ)
        g = h * dS / s
        r2 = rho * rho
        Jt = np.empty((th.size, h.size))
        # eq. S2: ∂ρ/∂c = −Tᵀy/ρ, ∂φ/∂c = Tᵀ(y_v, −y_u)/ρ²
        dc = (g / rho)[:, None] * yv + (S * dh_dphi / r2)[:, None] * np.column_stack([yv[:, 1], -yv[:, 0]])
        Jt[0:2] = (dc if self.T is None else dc @ self.T).T
        Jt[2] = g
        Jt[3] = 1.0
        Jt[4] = S
        Jt[5 : 5 + 2 * self.k] = (S[:, None] * modes).T
        Jt[-1] = -h * dS * t
        return Jt


def fit_sigmoid(
    uv: ArrayLike,
    values_dn: ArrayLike,
    initial: Circle | Ellipse,
    *,
    profile: str = "gauss",
    harmonics: int = 2,
    edge_sigma0_px: float = 1.0,
    max_evaluations: int = 200,
) -> SigmoidFit | Failure:
    """CSF-LS: fit eq. S1 (circle, or its fixed-shape ellipse form) to pixel intensities.

    Parameters
    ----------
    uv : array_like (N, 2), px
        Pixel centres (u, v) around the limb (both sides of the edge, a few edge widths each).
    values_dn : array_like (N,), DN
        Their intensities.
    initial : Circle or Ellipse
        Starting limb (Taubin's circle; an ellipse whose axis ratio and angle are kept).
    profile : {"logistic", "gauss"}
        Sigmoid of eq. S1 (module note).
    harmonics : int
        K, harmonics of the step along the limb (0: the paper's constant step).
    edge_sigma0_px : float
        Starting Gaussian-equivalent edge width, px.
    max_evaluations : int
        Solver budget (model evaluations).

    Returns
    -------
    SigmoidFit, or a falsy Failure (fewer pixels than twice the unknowns, no convergence, a
    fitted step that is not bright inside, a non-positive radius).
    """
    p = np.asarray(uv, dtype=np.float64)
    y = np.asarray(values_dn, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or y.shape != (p.shape[0],):
        raise ValueError(f"fit_sigmoid: uv must be (N, 2) and values_dn (N,), got {p.shape} and {y.shape}")
    if profile not in PROFILES:
        raise ValueError(f"fit_sigmoid: profile must be one of {PROFILES}, got {profile!r}")
    if harmonics < 0:
        raise ValueError(f"fit_sigmoid: harmonics must be >= 0, got {harmonics!r}")
    if not (np.isfinite(edge_sigma0_px) and edge_sigma0_px > 0):
        raise ValueError(f"fit_sigmoid: edge_sigma0_px must be positive, got {edge_sigma0_px!r}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(y))):
        raise ValueError("fit_sigmoid: uv and values_dn must be finite")
    ellipse = initial if isinstance(initial, Ellipse) else None
    n_par = 6 + 2 * harmonics
    if p.shape[0] < 2 * n_par:
        return Failure(FailureCode.TOO_FEW_POINTS, f"{p.shape[0]} pixels for {n_par} CSF-LS unknowns")
    lo, hi = np.percentile(y, [5.0, 95.0])
    s0 = edge_sigma0_px / (_LOGISTIC_SIGMA if profile == "logistic" else 1.0)
    r0 = initial.radius_px if ellipse is None else float(np.sqrt(np.prod(initial.semi_axes_px)))
    x0 = np.concatenate([initial.center_px, [r0, lo, hi - lo], np.zeros(2 * harmonics), [np.log(s0)]])
    model = _Model(p, y, profile, harmonics, ellipse)
    # MINPACK lmder with scipy least_squares(method="lm", x_scale="jac")'s tolerances, without its wrapper's overhead
    th, _, info, message, ier = leastsq(model.residuals, x0, Dfun=model.jacobian_t, full_output=True, col_deriv=True,
                                        ftol=1e-8, xtol=1e-8, gtol=1e-8, maxfev=max_evaluations)
    if ier not in (1, 2, 3, 4) or not np.all(np.isfinite(th)):
        return Failure(FailureCode.NOT_CONVERGED, f"CSF-LS stopped after {info['nfev']} evaluations ({message})")
    fun = model.residuals(th)
    h_data = model.parts(th)[3]
    if np.mean(h_data) <= 0:
        return Failure(FailureCode.NOT_AN_EDGE, f"fitted step {np.mean(h_data):.4g} DN is not brighter inside")
    if th[2] <= 0:
        return Failure(FailureCode.NOT_A_CIRCLE, f"fitted radius {th[2]:.4g} px")
    dof = max(p.shape[0] - n_par, 1)
    J = model.jacobian_t(th).T
    try:
        cov = float(np.sum(fun**2) / dof) * np.linalg.inv(J.T @ J)[:3, :3]
    except np.linalg.LinAlgError:
        return Failure(FailureCode.DEGENERATE_POINTS, "the CSF-LS normal matrix is singular")
    width = float(np.exp(th[-1])) * (_LOGISTIC_SIGMA if profile == "logistic" else 1.0)
    return SigmoidFit(model.shape(th), float(th[3]), float(np.mean(h_data)), th[5 : 5 + 2 * harmonics].copy(), width, cov,
                      float(np.sqrt(np.mean(fun**2))), p.shape[0], int(info["nfev"]))
