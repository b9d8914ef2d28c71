"""Disk-resolved reflectance laws as radiance factors I/F, and a typed law description.

Base layer: numpy only, so the simulator (``opnav.sim.render``) and the measurement stage (the
photometric limb-offset model) evaluate the same laws.

All laws are plain vectorised functions of the cosines of the incidence and emission angles,
mu0 = cos i and mu = cos e, and of the phase angle α (rad), and return the radiance factor
I/F = π·L / E_sun, where L is the reflected radiance (W m⁻² sr⁻¹) and E_sun the solar irradiance
at the body (W m⁻²).  :class:`ReflectanceLaw` names one law and its parameters, validates them,
and evaluates it (:meth:`ReflectanceLaw.radiance_factor`).

    Lambert             I/F = A·mu0                                                  (1)
    Lommel–Seeliger     I/F = A·2·mu0 / (mu0 + mu)                                   (2)
    lunar-Lambert       I/F = A·[(1 − L)·mu0 + 2L·mu0 / (mu0 + mu)]                  (3)
    McEwen's L(α)       L = 1 − 0.019·α + 2.42e-4·α² − 1.46e-6·α³,  α in degrees     (4)
    Minnaert            I/F = A·mu0^k·mu^(k − 1)                                     (5)
    Hapke (IMSA)        R(mu0, mu, α) = (w/4)·mu0/(mu0 + mu)·{[1 + B(α)]·p(α)
                                         + H(mu0)·H(mu) − 1}                         (6)
      H function        H(x) ≈ (1 + 2x) / (1 + 2γx),   γ = √(1 − w)                  (7)
                        H(x) ≈ 1 / {1 − w x [r₀ + (1 − 2r₀x)/2 · ln((1 + x)/x)]},
                        r₀ = (1 − γ)/(1 + γ)                                        (7′)
      phase function    p(α) = (1 − ξ²) / (1 + 2ξ·cos α + ξ²)^(3/2)                  (8)
      opposition surge  B(α) = B0 / (1 + tan(α/2) / h)                               (9)
    Hapke, normalised   I/F = A·R(mu0, mu, α) / R(1, 1, 0)                           (10)

Normalisation.  Every law returns ``albedo`` A at normal incidence and emission
(mu0 = mu = 1, hence α = 0), so the laws can be swapped at the same albedo and an albedo texture
multiplies any of them.  Eqs. (1)–(5) are written that way.  Hapke's eq. (6) is the physical
radiance factor of a surface of single-scattering albedo w; the law ``"hapke"`` uses its
normalised form, eq. (10): the shape in (mu0, mu, α) — limb darkening, phase function and
opposition surge — is Hapke's, the scale is A.  For the physical I/F call :func:`hapke_imsa`,
or pass ``albedo = hapke_normal_albedo(...)`` (= R(1, 1, 0)), which makes eq. (10) equal eq. (6).

Points that are unlit (mu0 ≤ 0) or turned away from the observer (mu ≤ 0) return 0 in every law.

Behaviour at zero phase (mu0 = mu) across the disk: Lommel–Seeliger is flat (I/F = A), Lambert
is limb-darkened as mu, lunar-Lambert lies between them, Minnaert goes as mu^(2k − 1) (flat at
k = ½, Lambert at k = 1), and Hapke with small w, isotropic particles (ξ = 0) and no surge
(B0 = 0) tends to Lommel–Seeliger (H → 1 as w → 0); multiple scattering (larger w) darkens
its limb.  L(α) of eq. (4) falls below zero past α ≈ 105°, where the polynomial leaves the range
McEwen fitted; it is clipped to [0, 1] so the model stays between Lambert and Lommel–Seeliger.

Parameters and tuning (ranges are checked; :data:`PARAMETER_RANGES`, defaults :data:`DEFAULTS`):

=========================  ======  ===========  =================================================
parameter                  symbol  range        meaning
=========================  ======  ===========  =================================================
lunar_lambert_L            L       [0, 1]       0 = Lambert, 1 = Lommel–Seeliger; None = L(α), eq. 4
minnaert_k                 k       [0, 1]       limb darkening; ~0.5–0.7 dark regolith, 1 = Lambert
single_scattering_albedo   w       (0, 1]       dark bodies 0.1–0.3, icy bodies > 0.9
asymmetry                  ξ       (−1, 1)      ⟨cos θ⟩ of the particle phase function, θ the
                                                scattering angle (θ = π − α): ξ < 0 backscatters
                                                (most regoliths, −0.2 to −0.4), ξ > 0 forward
opposition_amplitude       B0      ≥ 0          shadow-hiding surge amplitude (≤ 1 for pure SHOE)
opposition_width           h       > 0          surge half-width in tan(α/2), typically 0.02–0.1
=========================  ======  ===========  =================================================

The free parameter an estimator varies (:attr:`ReflectanceLaw.free_parameter`) is L for
lunar-Lambert, k for Minnaert and w for Hapke; Lambert and Lommel–Seeliger have none.  Eq. (7)
is Hapke's 1981 approximation of Chandrasekhar's H function for isotropic scatterers: within
4.1 % of the exact function for all w and x in [0, 1], the error largest near w = 0.99, x = 0.13
(2 % at w = 0.5); eq. (7′) is his 2002 one, within 1 %, the default since session 19 (before it, eq. 7).  The tests
check both against the exact H solved from its integral equation.  A law stated as "hapke" alone leaves the H
function open (``ReflectanceLaw.h_function`` None): it is evaluated with eq. (7′) and the change to eq. (7) is a
consider term of the limb (:meth:`ReflectanceLaw.variants`).  Macroscopic roughness (Hapke 1984) and the
coherent-backscatter surge are not modelled.

References
----------
McEwen, A. S. (1991), Photometric functions for photoclinometry and other applications,
Icarus 92, 298–311 (lunar-Lambert function, eq. 3; L(α) polynomial, eq. 4).
Minnaert, M. (1941), The reciprocity principle in lunar photometry, ApJ 93, 403–410 (eq. 5).
Hapke, B. (1981), Bidirectional reflectance spectroscopy 1. Theory, JGR 86(B4), 3039–3054
(bidirectional reflectance with isotropic multiple scattering, eq. 16 → eq. 6 here as π·r; the
H-function approximation, eq. 7).
Hapke, B. (1986), Bidirectional reflectance spectroscopy 4. The extinction coefficient and the
opposition effect, Icarus 67, 264–280 (B0, h and the surge of eq. 9).
Hapke, B. (2002), Bidirectional reflectance spectroscopy 5. The coherent backscatter opposition effect and
anisotropic scattering, Icarus 157, 523–534 (the H-function approximation, eq. 13 → eq. 7′ here).
Hapke, B. (2012), Theory of Reflectance and Emittance Spectroscopy, 2nd ed., Cambridge UP:
§8 (Lambert and Lommel–Seeliger laws, eqs. 1–2; the isotropic multiple-scattering
approximation, IMSA, eq. 6; γ = √(1 − w), eq. 8.22b; H-function approximations, §8.5),
§6 (Henyey–Greenstein phase function, eq. 8), eq. 9.22 (shadow-hiding surge B_SH, eq. 9).
Equation numbers of the 2012 edition are as cited by its users; the book was not at hand.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

MCEWEN_L_COEFFS_DEG = (1.0, -0.019, 2.42e-4, -1.46e-6)
"""Coefficients of McEwen's L(α) polynomial, eq. (4), lowest power first, α in degrees."""

H_APPROXIMATIONS = ("2002", "1981")
"""Hapke's approximations of Chandrasekhar's H function (:func:`chandrasekhar_h`), the default (the closer one) first."""

LAWS = ("lambert", "lommel_seeliger", "lunar_lambert", "minnaert", "hapke")
"""Names of the reflectance laws, as used by ``ReflectanceLaw.name`` and ``SurfaceConfig.reflectance``."""

LAW_PARAMETERS: dict[str, tuple[str, ...]] = {
    "lambert": (),
    "lommel_seeliger": (),
    "lunar_lambert": ("lunar_lambert_L",),
    "minnaert": ("minnaert_k",),
    "hapke": ("single_scattering_albedo", "asymmetry", "opposition_amplitude", "opposition_width"),
}
"""The parameters (``ReflectanceLaw`` field names) each law uses, its free parameter first."""

DEFAULTS: dict[str, float | None] = {
    "lunar_lambert_L": None,
    "minnaert_k": 0.7,
    "single_scattering_albedo": 0.25,
    "asymmetry": -0.3,
    "opposition_amplitude": 1.0,
    "opposition_width": 0.06,
}
"""Default law parameters, shared by :class:`ReflectanceLaw` and ``opnav.sim.render.SurfaceConfig``.
The Hapke defaults describe a dark, backscattering regolith of the order fitted to the Moon and
dark asteroids; they are placeholders, not a fit to any body."""


@dataclass(frozen=True, slots=True)
class ParameterRange:
    """Allowed values of one law parameter: between ``lo`` and ``hi``, each end open or closed."""

    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False

    def __contains__(self, value: object) -> bool:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            return False
        v = float(value)
        if not np.isfinite(v):
            return False
        return (v > self.lo if self.lo_open else v >= self.lo) and (v < self.hi if self.hi_open else v <= self.hi)

    def __str__(self) -> str:
        if np.isinf(self.hi):
            return f"{'>' if self.lo_open else '>='} {self.lo:g}"
        return f"in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}{')' if self.hi_open else ']'}"


PARAMETER_RANGES: dict[str, ParameterRange] = {
    "lunar_lambert_L": ParameterRange(0.0, 1.0),
    "minnaert_k": ParameterRange(0.0, 1.0),
    "single_scattering_albedo": ParameterRange(0.0, 1.0, lo_open=True),
    "asymmetry": ParameterRange(-1.0, 1.0, lo_open=True, hi_open=True),
    "opposition_amplitude": ParameterRange(0.0, np.inf),
    "opposition_width": ParameterRange(0.0, np.inf, lo_open=True),
}
"""Allowed values of each law parameter (``lunar_lambert_L`` may also be None: McEwen's L(α))."""


def check_parameter(owner: str, name: str, value: object, *, label: str | None = None) -> float | None:
    """``value`` as a float if it is allowed for law parameter ``name``, else a ValueError that names
    ``label`` (default ``owner.name``, e.g. ``SurfaceConfig.minnaert_k``), the range and the value."""
    if name not in PARAMETER_RANGES:
        raise ValueError(f"{owner}: unknown law parameter {name!r} (known: {', '.join(PARAMETER_RANGES)})")
    if value is None and name == "lunar_lambert_L":
        return None
    rng = PARAMETER_RANGES[name]
    if value not in rng:
        extra = " or None" if name == "lunar_lambert_L" else ""
        raise ValueError(f"{label or f'{owner}.{name}'} must be {rng}{extra}, got {value!r}")
    return float(value)  # type: ignore[arg-type]


def _checked_values(owner: str, name: str, value: object, *, label: str) -> float | F64:
    """:func:`check_parameter` of a scalar, or of each element of an array (returned as a float64 array)."""
    if np.ndim(value) == 0:
        return check_parameter(owner, name, value, label=label)
    values = np.asarray(value, dtype=np.float64)
    for v in values.ravel():
        check_parameter(owner, name, float(v), label=label)
    return values


def _visible(mu0: F64, mu: F64) -> NDArray[np.bool_]:
    return (mu0 > 0.0) & (mu > 0.0)


def lambert(mu0: ArrayLike, mu: ArrayLike, phase: ArrayLike, *, albedo: float | ArrayLike) -> F64:
    """Lambert radiance factor, eq. (1).

    Parameters
    ----------
    mu0, mu : array_like
        Cosines of the incidence and emission angles (any broadcastable shapes).
    phase : array_like
        Phase angle, rad (unused by this model; kept so all models share one signature).
    albedo : float or array_like
        Lambert albedo A (I/F at normal incidence), ≥ 0; an array gives a per-point albedo.

    Returns
    -------
    ndarray
        I/F, zero where mu0 ≤ 0 or mu ≤ 0.
    """
    mu0 = np.asarray(mu0, dtype=np.float64)
    mu = np.asarray(mu, dtype=np.float64)
    return np.where(_visible(mu0, mu), np.asarray(albedo, dtype=np.float64) * mu0, 0.0)  # eq. (1)


def lommel_seeliger(mu0: ArrayLike, mu: ArrayLike, phase: ArrayLike, *, albedo: float | ArrayLike) -> F64:
    """Lommel–Seeliger radiance factor, eq. (2), normalised to ``albedo`` at mu0 = mu = 1.

    Parameters and return value as :func:`lambert`.
    """
    mu0 = np.asarray(mu0, dtype=np.float64)
    mu = np.asarray(mu, dtype=np.float64)
    ok = _visible(mu0, mu)
    with np.errstate(invalid="ignore", divide="ignore"):
        ls = 2.0 * mu0 / (mu0 + mu)  # eq. (2)
    return np.where(ok, np.asarray(albedo, dtype=np.float64) * ls, 0.0)


def mcewen_L(phase: ArrayLike) -> F64:
    """McEwen's lunar-Lambert limb parameter L(α), eq. (4), clipped to [0, 1]; ``phase`` in rad."""
    alpha_deg = np.degrees(np.abs(np.asarray(phase, dtype=np.float64)))
    c = MCEWEN_L_COEFFS_DEG
    L = c[-1] * alpha_deg  # eq. (4) by Horner's rule, as numpy's polyval (without its x·0 pass), in place
    L += c[-2]
    for coeff in c[-3::-1]:
        L *= alpha_deg
        L += coeff
    return np.clip(L, 0.0, 1.0, out=L if isinstance(L, np.ndarray) else None)


def lunar_lambert(
    mu0: ArrayLike,
    mu: ArrayLike,
    phase: ArrayLike,
    *,
    albedo: float | ArrayLike,
    L: float | None = None,
) -> F64:
    """McEwen's lunar-Lambert radiance factor, eq. (3).

    Parameters
    ----------
    mu0, mu, phase, albedo
        As :func:`lambert`; ``phase`` (rad) sets L through eq. (4) when ``L`` is None.
    L : float, optional
        Fixed limb parameter in [0, 1] (0 = Lambert, 1 = Lommel–Seeliger); default McEwen's L(α).

    Returns
    -------
    ndarray
        I/F, zero where mu0 ≤ 0 or mu ≤ 0.
    """
    mu0 = np.asarray(mu0, dtype=np.float64)
    mu = np.asarray(mu, dtype=np.float64)
    if L is None:
        L_arr = mcewen_L(phase)
    else:
        if not (np.isfinite(L) and 0.0 <= L <= 1.0):
            raise ValueError(f"lunar-Lambert L must be in [0, 1], got {L!r}")
        L_arr = np.float64(L)
    ok = _visible(mu0, mu)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = (1.0 - L_arr) * mu0 + 2.0 * L_arr * mu0 / (mu0 + mu)  # eq. (3)
    return np.where(ok, np.asarray(albedo, dtype=np.float64) * f, 0.0)


def minnaert(
    mu0: ArrayLike,
    mu: ArrayLike,
    phase: ArrayLike,
    *,
    albedo: float | ArrayLike,
    k: float = DEFAULTS["minnaert_k"],  # type: ignore[assignment]
) -> F64:
    """Minnaert radiance factor, eq. (5), normalised to ``albedo`` at mu0 = mu = 1.

    Parameters
    ----------
    mu0, mu, phase, albedo
        As :func:`lambert` (``phase`` unused).
    k : float
        Minnaert exponent in [0, 1]: 1 = Lambert, ½ = flat disk at zero phase; below ½ the
        zero-phase disk brightens without bound towards the limb (as mu^(2k − 1)).

    Returns
    -------
    ndarray
        I/F, zero where mu0 ≤ 0 or mu ≤ 0.
    """
    k = check_parameter("minnaert", "minnaert_k", k, label="minnaert: k")
    mu0 = np.asarray(mu0, dtype=np.float64)
    mu = np.asarray(mu, dtype=np.float64)
    ok = _visible(mu0, mu)
    m0, m = np.where(ok, mu0, 1.0), np.where(ok, mu, 1.0)  # no 0 ** (k − 1) outside the lit disk
    f = m0**k * m ** (k - 1.0)  # eq. (5)
    return np.where(ok, np.asarray(albedo, dtype=np.float64) * f, 0.0)


def chandrasekhar_h(x: ArrayLike, w: float | ArrayLike, approximation: str = H_APPROXIMATIONS[0]) -> F64:
    """Hapke's approximation of Chandrasekhar's H function for isotropic scatterers, eq. (7) or (7′).

    ``"1981"``: H(x) ≈ (1 + 2x) / (1 + 2γx), γ = √(1 − w), eq. (7): H ≡ 1 at w = 0, H = 1 + 2x at w = 1;
    within 4.1 % of the exact H for x in [0, 1].  ``"2002"``: Hapke's second approximation (Hapke 2002,
    *Icarus* 157, 523, eq. 13),

        H(x) ≈ 1 / {1 − w x [r₀ + (1 − 2 r₀ x)/2 · ln((1 + x)/x)]},   r₀ = (1 − γ)/(1 + γ)             (7′)

    within 1 % (x ln((1 + x)/x) → 0 as x → 0, so H(0) = 1).  A law named "hapke" pins neither unless its
    ``ReflectanceLaw.h_function`` does: the two differ by up to 3 % at w = 0.5 (:meth:`ReflectanceLaw.variants`).

    Parameters
    ----------
    x : array_like
        Cosine mu0 or mu, ≥ 0.
    w : float or array_like
        Single-scattering albedo in [0, 1]; an array (e.g. (G, 1)) broadcasts against ``x``.
    approximation : str
        ``"2002"`` (eq. 7′, this module's default) or ``"1981"`` (eq. 7).
    """
    w_values = np.asarray(w, dtype=np.float64)
    if not np.all(np.isfinite(w_values) & (w_values >= 0.0) & (w_values <= 1.0)):
        raise ValueError(f"chandrasekhar_h: w must be in [0, 1], got {w!r}")
    if approximation not in H_APPROXIMATIONS:
        raise ValueError(f"chandrasekhar_h: approximation must be one of {H_APPROXIMATIONS}, got {approximation!r}")
    x = np.asarray(x, dtype=np.float64)
    gamma = np.sqrt(1.0 - w)  # Hapke 2012 eq. 8.22b
    if approximation == "1981":
        return (1.0 + 2.0 * x) / (1.0 + 2.0 * gamma * x)  # eq. (7)
    r0 = (1.0 - gamma) / (1.0 + gamma)
    with np.errstate(divide="ignore", invalid="ignore"):
        xlog = np.where(x > 0.0, x * np.log1p(1.0 / np.where(x > 0.0, x, 1.0)), 0.0)
    return 1.0 / (1.0 - w * (r0 * x + 0.5 * (1.0 - 2.0 * r0 * x) * xlog))  # eq. (7′)


def henyey_greenstein(phase: ArrayLike, asymmetry: float) -> F64:
    """One-term Henyey–Greenstein particle phase function of the phase angle, eq. (8).

    p(α) = (1 − ξ²) / (1 + 2ξ cos α + ξ²)^(3/2), normalised to a mean of 1 over the sphere;
    ξ = ⟨cos θ⟩ with θ = π − α the scattering angle, so ξ < 0 peaks at α = 0 (backscattering).
    """
    xi = check_parameter("henyey_greenstein", "asymmetry", asymmetry, label="henyey_greenstein: asymmetry")
    c = np.cos(np.asarray(phase, dtype=np.float64))
    return (1.0 - xi * xi) / (1.0 + 2.0 * xi * c + xi * xi) ** 1.5  # eq. (8)


def opposition_surge(phase: ArrayLike, amplitude: float, width: float) -> F64:
    """Shadow-hiding opposition surge B(α) = B0 / (1 + tan(α/2) / h), eq. (9); ``phase`` in rad."""
    b0 = check_parameter("opposition_surge", "opposition_amplitude", amplitude, label="opposition_surge: amplitude")
    h = check_parameter("opposition_surge", "opposition_width", width, label="opposition_surge: width")
    half = 0.5 * np.abs(np.asarray(phase, dtype=np.float64))
    return b0 / (1.0 + np.tan(half) / h)  # eq. (9)


def hapke_imsa(
    mu0: ArrayLike,
    mu: ArrayLike,
    phase: ArrayLike,
    *,
    single_scattering_albedo: float = DEFAULTS["single_scattering_albedo"],  # type: ignore[assignment]
    asymmetry: float = DEFAULTS["asymmetry"],  # type: ignore[assignment]
    opposition_amplitude: float = DEFAULTS["opposition_amplitude"],  # type: ignore[assignment]
    opposition_width: float = DEFAULTS["opposition_width"],  # type: ignore[assignment]
    h_function: str = H_APPROXIMATIONS[0],
) -> F64:
    """Hapke's physical radiance factor with isotropic multiple scattering, eq. (6) with eqs. (7)–(9).

    Parameters
    ----------
    mu0, mu : array_like
        Cosines of the incidence and emission angles.
    phase : array_like
        Phase angle α, rad.
    single_scattering_albedo, asymmetry, opposition_amplitude, opposition_width : float
        w, ξ, B0 and h; see the module table.  w may be an array (e.g. (G, 1)): the terms in the angles alone are then
        computed once and broadcast (each value checked; the same bits as one call per value).
    h_function : str
        The approximation of H, eq. (7) ``"1981"`` or (7′) ``"2002"`` (:func:`chandrasekhar_h`).

    Returns
    -------
    ndarray
        I/F = π·r(i, e, α), zero where mu0 ≤ 0 or mu ≤ 0.
    """
    w = _checked_values("hapke", "single_scattering_albedo", single_scattering_albedo, label="hapke: single_scattering_albedo")
    mu0 = np.asarray(mu0, dtype=np.float64)
    mu = np.asarray(mu, dtype=np.float64)
    ok = _visible(mu0, mu)
    m0, m = np.where(ok, mu0, 1.0), np.where(ok, mu, 1.0)
    single = (1.0 + opposition_surge(phase, opposition_amplitude, opposition_width)) * henyey_greenstein(phase, asymmetry)
    multiple = chandrasekhar_h(m0, w, h_function) * chandrasekhar_h(m, w, h_function) - 1.0
    r = 0.25 * w * m0 / (m0 + m) * (single + multiple)  # eq. (6)
    return np.where(ok, r, 0.0)


def hapke_normal_albedo(
    *,
    single_scattering_albedo: float = DEFAULTS["single_scattering_albedo"],  # type: ignore[assignment]
    asymmetry: float = DEFAULTS["asymmetry"],  # type: ignore[assignment]
    opposition_amplitude: float = DEFAULTS["opposition_amplitude"],  # type: ignore[assignment]
    opposition_width: float = DEFAULTS["opposition_width"],  # type: ignore[assignment]
    h_function: str = H_APPROXIMATIONS[0],
) -> float | F64:
    """Hapke's physical I/F at mu0 = mu = 1, α = 0, the denominator R(1, 1, 0) of eq. (10):
    (w/8)·[(1 + B0)·p(0) + H(1)² − 1] (an array for an array w)."""
    r = hapke_imsa(1.0, 1.0, 0.0, single_scattering_albedo=single_scattering_albedo, asymmetry=asymmetry,
                   opposition_amplitude=opposition_amplitude, opposition_width=opposition_width, h_function=h_function)
    return float(r) if np.ndim(r) == 0 else r


def hapke(
    mu0: ArrayLike,
    mu: ArrayLike,
    phase: ArrayLike,
    *,
    albedo: float | ArrayLike,
    single_scattering_albedo: float = DEFAULTS["single_scattering_albedo"],  # type: ignore[assignment]
    asymmetry: float = DEFAULTS["asymmetry"],  # type: ignore[assignment]
    opposition_amplitude: float = DEFAULTS["opposition_amplitude"],  # type: ignore[assignment]
    opposition_width: float = DEFAULTS["opposition_width"],  # type: ignore[assignment]
    h_function: str = H_APPROXIMATIONS[0],
) -> F64:
    """Hapke radiance factor normalised to ``albedo`` at mu0 = mu = 1 and α = 0, eq. (10).

    Parameters
    ----------
    mu0, mu, phase, albedo
        As :func:`lambert`; ``phase`` (rad) enters through eqs. (8)–(9).
    single_scattering_albedo, asymmetry, opposition_amplitude, opposition_width, h_function
        w, ξ, B0, h and the H approximation of :func:`hapke_imsa`.

    Returns
    -------
    ndarray
        I/F, zero where mu0 ≤ 0 or mu ≤ 0.  ``albedo = hapke_normal_albedo(...)`` gives Hapke's
        physical I/F, eq. (6).
    """
    params = {"single_scattering_albedo": single_scattering_albedo, "asymmetry": asymmetry,
              "opposition_amplitude": opposition_amplitude, "opposition_width": opposition_width, "h_function": h_function}
    shape = hapke_imsa(mu0, mu, phase, **params) / hapke_normal_albedo(**params)  # eq. (10)
    return np.asarray(albedo, dtype=np.float64) * shape


def _hapke_radiance(mu0: ArrayLike, mu: ArrayLike, phase: ArrayLike, albedo: float | ArrayLike = 1.0, **kwargs) -> F64:
    """:func:`hapke` in :meth:`ReflectanceLaw.radiance_factor`'s signature (``albedo`` positional too)."""
    return hapke(mu0, mu, phase, albedo=albedo, **kwargs)


Reflectance = Callable[..., F64]

REFLECTANCE: dict[str, Reflectance] = {
    "lambert": lambert,
    "lommel_seeliger": lommel_seeliger,
    "lunar_lambert": lunar_lambert,
    "minnaert": minnaert,
    "hapke": hapke,
}
"""Reflectance functions by name (keys = :data:`LAWS`); each takes (mu0, mu, phase, *, albedo, <parameters>)."""


def get_reflectance(name: str) -> Reflectance:
    """Look a reflectance model up by name; the error names the parameter and the known models."""
    try:
        return REFLECTANCE[name]
    except KeyError:
        raise ValueError(f"reflectance must be one of {sorted(REFLECTANCE)}, got {name!r}") from None


@dataclass(frozen=True, slots=True)
class ReflectanceLaw:
    """One reflectance law and its parameters (the fields a law does not use stay at their defaults).

    Attributes
    ----------
    name : str
        One of :data:`LAWS`: "lambert", "lommel_seeliger", "lunar_lambert", "minnaert", "hapke".
    lunar_lambert_L : float or None
        Lunar-Lambert limb parameter L in [0, 1], eq. (3): 0 = Lambert, 1 = Lommel–Seeliger.
        None uses McEwen's L(α), eq. (4): 1 at zero phase, 0.53 at 40°, 0 past 105°.
    minnaert_k : float
        Minnaert exponent k in [0, 1], eq. (5): 1 = Lambert; ½ = flat disk at zero phase.  Fits to
        dark regoliths give about 0.5–0.7, depending on phase.
    single_scattering_albedo : float
        Hapke's w in (0, 1], eq. (6): sets the weight of multiple scattering, which darkens the
        limb relative to Lommel–Seeliger.  About 0.1–0.3 for dark bodies, > 0.9 for icy ones.
    asymmetry : float
        ξ in (−1, 1) of the one-term Henyey–Greenstein phase function, eq. (8): the mean cosine of
        the scattering angle; negative = backscattering (regoliths: −0.2 to −0.4).
    opposition_amplitude : float
        B0 ≥ 0 of the shadow-hiding surge, eq. (9): the brightening factor 1 + B0 at zero phase
        (≤ 1 for shadow hiding alone; 0 switches the surge off).
    opposition_width : float
        h > 0 of eq. (9): the surge halves at tan(α/2) = h; 0.02–0.1 for regoliths (smaller =
        more porous surface).
    h_function : str or None
        Hapke only: the H function the law is stated with, ``"2002"`` (eq. 7′) or ``"1981"`` (eq. 7); None leaves it
        open — the law is evaluated with the first of :data:`H_APPROXIMATIONS` and the other is a :meth:`variants`.
    """

    name: str
    lunar_lambert_L: float | None = DEFAULTS["lunar_lambert_L"]
    minnaert_k: float = DEFAULTS["minnaert_k"]  # type: ignore[assignment]
    single_scattering_albedo: float = DEFAULTS["single_scattering_albedo"]  # type: ignore[assignment]
    asymmetry: float = DEFAULTS["asymmetry"]  # type: ignore[assignment]
    opposition_amplitude: float = DEFAULTS["opposition_amplitude"]  # type: ignore[assignment]
    opposition_width: float = DEFAULTS["opposition_width"]  # type: ignore[assignment]
    h_function: str | None = None

    def __post_init__(self) -> None:
        if self.name not in LAWS:
            raise ValueError(f"ReflectanceLaw.name must be one of {', '.join(map(repr, LAWS))}, got {self.name!r}")
        used = LAW_PARAMETERS[self.name]
        for p, default in DEFAULTS.items():
            value = check_parameter("ReflectanceLaw", p, getattr(self, p))
            if p not in used and value != default:
                raise ValueError(f"ReflectanceLaw.{p} = {getattr(self, p)!r} does not apply to the {self.name!r} law "
                                 f"(its parameters: {', '.join(used) or 'none'})")
            object.__setattr__(self, p, value)  # plain float (or None), so equal laws compare and hash equal
        if self.h_function is not None and (self.name != "hapke" or self.h_function not in H_APPROXIMATIONS):
            raise ValueError(f"ReflectanceLaw.h_function must be None or, for the 'hapke' law, one of "
                             f"{', '.join(map(repr, H_APPROXIMATIONS))}; got {self.h_function!r} for {self.name!r}")

    @property
    def free_parameter(self) -> str | None:
        """The parameter an estimator varies: L (lunar-Lambert), k (Minnaert), w (Hapke); None otherwise."""
        used = LAW_PARAMETERS[self.name]
        return used[0] if used else None

    def parameters(self) -> dict[str, float | None]:
        """The law's parameters by field name, free parameter first ({} for Lambert and Lommel–Seeliger)."""
        return {p: getattr(self, p) for p in LAW_PARAMETERS[self.name]}

    def with_parameter(self, name: str, value: float | None) -> ReflectanceLaw:
        """The same law with parameter ``name`` set to ``value`` (validated).

        Raises
        ------
        ValueError
            If the law has no parameter ``name`` or ``value`` is outside its range.
        """
        used = LAW_PARAMETERS[self.name]
        if name not in used:
            raise ValueError(f"the {self.name!r} law has no parameter {name!r} (its parameters: {', '.join(used) or 'none'})")
        return dataclasses.replace(self, **{name: value})

    def radiance_factor(self, mu0: ArrayLike, mu: ArrayLike, phase: ArrayLike,
                        albedo: float | ArrayLike = 1.0) -> F64:
        """I/F of this law, normalised to ``albedo`` at mu0 = mu = 1 (eqs. 1–5, 10).

        Parameters
        ----------
        mu0, mu : array_like
            Cosines of the incidence and emission angles (broadcastable).
        phase : array_like
            Phase angle, rad.
        albedo : float or array_like
            I/F at normal incidence and emission, ≥ 0 (per point if an array); 1 gives the law's shape.

        Returns
        -------
        ndarray
            I/F, zero where mu0 ≤ 0 or mu ≤ 0.
        """
        return REFLECTANCE[self.name](mu0, mu, phase, albedo=albedo, **self._kwargs())

    def radiance_factors(self, name: str, values: ArrayLike, mu0: ArrayLike, mu: ArrayLike, phase: ArrayLike) -> F64:
        """:meth:`radiance_factor` at unit albedo with parameter ``name`` set to each of ``values`` (G,): (G, …).

        Hapke's w is evaluated in one call, with the terms in the angles alone computed once (:func:`hapke_imsa`).
        Every other parameter is evaluated one value at a time.  Either way, each value is checked as
        :meth:`with_parameter` checks it, and the result has the same bits as the calls one by one.
        """
        values = np.asarray(values, dtype=np.float64)
        if self.name == "hapke" and name == "single_scattering_albedo":
            return REFLECTANCE["hapke"](mu0, mu, phase, albedo=1.0, **{**self._kwargs(), name: values[:, None]})
        return np.stack([self.with_parameter(name, float(v)).radiance_factor(mu0, mu, phase) for v in values])

    def variants(self) -> tuple[Callable[..., F64], ...]:
        """Radiance factors (as :meth:`radiance_factor`) of the other published forms of this law at the same
        parameters — what its name and parameters leave open: for Hapke with no ``h_function`` stated the H function of
        eq. (7) instead of eq. (7′) (:func:`chandrasekhar_h`); () for a Hapke law whose H is stated and for the laws
        given in closed form."""
        if self.name != "hapke" or self.h_function is not None:
            return ()
        kwargs = self.parameters()
        return tuple(functools.partial(_hapke_radiance, h_function=h, **kwargs) for h in H_APPROXIMATIONS[1:])

    def _kwargs(self) -> dict[str, float | None]:
        if self.name == "lunar_lambert":
            return {"L": self.lunar_lambert_L}
        if self.name == "minnaert":
            return {"k": self.minnaert_k}
        if self.name == "hapke":
            return {**self.parameters(), "h_function": self.h_function or H_APPROXIMATIONS[0]}
        return self.parameters()
