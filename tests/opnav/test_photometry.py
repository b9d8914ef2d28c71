import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import fsolve

from opnav.bodies import body_from_radii
from opnav.camera import Camera
from opnav.photometry import (
    DEFAULTS,
    H_APPROXIMATIONS,
    LAW_PARAMETERS,
    LAWS,
    PARAMETER_RANGES,
    REFLECTANCE,
    ReflectanceLaw,
    chandrasekhar_h,
    hapke,
    hapke_imsa,
    hapke_normal_albedo,
    henyey_greenstein,
    lambert,
    lommel_seeliger,
    lunar_lambert,
    mcewen_L,
    minnaert,
    opposition_surge,
)
from opnav.sim.render import AU_M, LIGHT_SPEED_M_S, PLANCK_J_S, OpticsConfig, SurfaceConfig, render_signal

SPHERE = body_from_radii([1.0e6, 1.0e6, 1.0e6])


def test_models_share_the_normal_albedo_and_vanish_when_unlit():
    for name, model in REFLECTANCE.items():
        assert model(1.0, 1.0, 0.0, albedo=0.3) == pytest.approx(0.3), name
        assert model(-0.2, 0.5, 1.0, albedo=0.3) == 0.0
        assert model(0.5, -0.1, 1.0, albedo=0.3) == 0.0
    mu0, mu = np.array([0.9, 0.5, 0.1]), np.array([0.3, 0.6, 0.95])
    np.testing.assert_allclose(lambert(mu0, mu, 0.4, albedo=0.2), 0.2 * mu0)
    np.testing.assert_allclose(lommel_seeliger(mu0, mu, 0.4, albedo=0.2), 0.4 * mu0 / (mu0 + mu))
    np.testing.assert_allclose(lunar_lambert(mu0, mu, 0.4, albedo=0.2, L=0.0), lambert(mu0, mu, 0.4, albedo=0.2))
    np.testing.assert_allclose(lunar_lambert(mu0, mu, 0.4, albedo=0.2, L=1.0), lommel_seeliger(mu0, mu, 0.4, albedo=0.2))


def test_mcewen_L_polynomial():
    assert mcewen_L(0.0) == 1.0
    # McEwen 1991: L(α) = 1 − 0.019 α + 2.42e-4 α² − 1.46e-6 α³ (α in degrees)
    assert mcewen_L(np.radians(60.0)) == pytest.approx(1 - 0.019 * 60 + 2.42e-4 * 3600 - 1.46e-6 * 216000)
    L = mcewen_L(np.radians(np.arange(0, 180, 5)))
    assert np.all(np.diff(L) <= 0) and L.min() == 0.0 and L.max() == 1.0


def _render(reflectance, rho, *, L=None, camera=None, sun=None, **law):
    cam = camera or Camera(3.0e5, 3.0e5, 63.5, 63.5, 128, 128)
    sun = np.array([0.0, 0.0, -1.0]) if sun is None else sun
    optics = OpticsConfig(psf_sigma_px=0.0, aperture_diameter_m=0.1, transmission=0.9)
    surface = SurfaceConfig(reflectance=reflectance, albedo=0.25, lunar_lambert_L=L, **law)
    sig, _ = render_signal(cam, SPHERE, np.eye(3), np.array([0.0, 0.0, rho]), sun, 2.0 * AU_M,
                           surface=surface, optics=optics, exposure_s=0.02, quantum_efficiency=0.5)
    e_per_w = optics.aperture_area_m2 * 0.9 * 0.5 * 0.02 / (PLANCK_J_S * LIGHT_SPEED_M_S / 600e-9)
    return sig, e_per_w, cam


@pytest.mark.parametrize("reflectance, disk_factor", [("lambert", 2.0 / 3.0), ("lommel_seeliger", 1.0)])
def test_total_flux_matches_analytic_and_falls_as_inverse_square(reflectance, disk_factor):
    rho = 1.0e6 / np.sin(40.0 / 3.0e5)  # 40 px apparent radius
    near, e_per_w, _ = _render(reflectance, rho)
    far, _, _ = _render(reflectance, 2.0 * rho)
    # zero-phase sphere: irradiance at the aperture = E_sun · albedo · disk_factor · (R/ρ)²
    # (geometric albedo 2A/3 for Lambert, A for Lommel–Seeliger); E_sun at 2 AU.  The finite
    # distance tilts the Sun line from the view line by up to R/ρ = 1.3e-4 rad, an O(R/ρ) correction.
    irradiance = 1361.0 / 4.0 * 0.25 * disk_factor * (1.0e6 / rho) ** 2
    assert near.sum() == pytest.approx(irradiance * e_per_w, rel=3e-4)
    assert near.sum() / far.sum() == pytest.approx(4.0, rel=1e-3)


def test_zero_phase_disk_lommel_seeliger_flat_lambert_darkened_lunar_lambert_between():
    rho = 1.0e6 / np.sin(40.0 / 3.0e5)
    ls, _, cam = _render("lommel_seeliger", rho)
    lam, _, _ = _render("lambert", rho)
    ll_half, _, _ = _render("lunar_lambert", rho, L=0.5)
    ll_default, _, _ = _render("lunar_lambert", rho)
    vv, uu = np.mgrid[0:128, 0:128]
    rad = np.hypot(uu - 63.5, vv - 63.5) / 40.0
    interior = rad < 0.9
    assert ls[interior].std() / ls[interior].mean() < 1e-3
    centre = ls[interior].max()
    # Lambert: I ∝ mu = sqrt(1 − ρ²) for a far sphere at zero phase
    np.testing.assert_allclose(lam[interior] / centre, np.sqrt(1.0 - rad[interior] ** 2), rtol=5e-3)
    assert lam[rad < 0.5].min() > lam[(rad > 0.8) & interior].max()
    np.testing.assert_allclose(ll_half, 0.5 * (ls + lam), rtol=1e-12, atol=1e-9 * centre)
    assert np.all(lam[interior] < ll_half[interior]) and np.all(ll_half[interior] < ls[interior])
    # McEwen's L(0) = 1: lunar-Lambert → Lommel–Seeliger (per-point phase here ≤ 0.008°)
    np.testing.assert_allclose(ll_default[interior], ls[interior], rtol=3e-4)
    assert np.all(ll_default[interior] <= ls[interior])


def test_lit_fraction_follows_phase():
    """Half-lit sphere at 90° phase: the lit half of the disk only, terminator through the centre."""
    rho = 1.0e6 / np.sin(40.0 / 3.0e5)
    sig, _, _ = _render("lambert", rho, sun=np.array([1.0, 0.0, 0.0]))
    assert sig[:, :63].sum() == 0.0
    assert sig[64, 66:100].min() > 0.0


# ---- Minnaert and Hapke: closed forms, limits and normalisation ----------------------------------

MU0 = np.array([0.9, 0.5, 0.1, 1.0, 0.3])
MU = np.array([0.3, 0.6, 0.95, 1.0, 0.3])
PHASE = np.array([0.4, 1.2, 2.0, 0.0, 0.05])


def test_minnaert_closed_form_lambert_at_k1_flat_at_k_half():
    assert minnaert(0.5, 0.25, 0.3, albedo=0.2, k=0.5) == pytest.approx(0.2 * math.sqrt(0.5) * 2.0)  # 0.5^½·0.25^-½
    np.testing.assert_allclose(minnaert(MU0, MU, PHASE, albedo=0.2, k=0.6), 0.2 * MU0**0.6 * MU**-0.4, rtol=1e-14)
    # k = 1 is Lambert to the bit (mu0¹·mu⁰), with a per-point albedo too
    albedo = np.linspace(0.1, 0.3, MU0.size)
    assert np.array_equal(minnaert(MU0, MU, PHASE, albedo=albedo, k=1.0), lambert(MU0, MU, PHASE, albedo=albedo))
    mu = np.linspace(0.01, 1.0, 50)  # zero phase (mu0 = mu): k = ½ flat like Lommel–Seeliger
    np.testing.assert_allclose(minnaert(mu, mu, 0.0, albedo=0.3, k=0.5), 0.3, rtol=1e-14)
    np.testing.assert_allclose(lommel_seeliger(mu, mu, 0.0, albedo=0.3), 0.3, rtol=1e-14)
    assert minnaert(0.0, 0.0, 0.0, albedo=1.0, k=0.3) == 0.0  # no 0 ** (k − 1) at the limb


def _hapke_scalar(mu0, mu, g, w, xi, b0, h, form="2002"):
    """Eqs. (6)–(9) with the H of eq. (7′) or (7) written out once more, scalar, from the formulae in the module note."""
    gamma = math.sqrt(1 - w)
    r0 = (1 - gamma) / (1 + gamma)
    if form == "1981":
        H = lambda x: (1 + 2 * x) / (1 + 2 * gamma * x)
    else:
        H = lambda x: 1 / (1 - w * x * (r0 + (1 - 2 * r0 * x) / 2 * math.log((1 + x) / x)))
    p = (1 - xi**2) / (1 + 2 * xi * math.cos(g) + xi**2) ** 1.5
    B = b0 / (1 + math.tan(g / 2) / h)
    return w / 4 * mu0 / (mu0 + mu) * ((1 + B) * p + H(mu0) * H(mu) - 1)


def test_hapke_closed_form_and_hand_values():
    params = {"single_scattering_albedo": 0.4, "asymmetry": -0.3, "opposition_amplitude": 0.8, "opposition_width": 0.05}
    got = hapke_imsa(MU0, MU, PHASE, **params)
    want = [_hapke_scalar(a, b, g, 0.4, -0.3, 0.8, 0.05) for a, b, g in zip(MU0, MU, PHASE)]
    np.testing.assert_allclose(got, want, rtol=1e-13)
    old = [_hapke_scalar(a, b, g, 0.4, -0.3, 0.8, 0.05, "1981") for a, b, g in zip(MU0, MU, PHASE)]
    np.testing.assert_allclose(hapke_imsa(MU0, MU, PHASE, **params, h_function="1981"), old, rtol=1e-13)
    # w = 1, isotropic, no surge, eq. 7: H(x) = 1 + 2x, so R(1, 1, 0) = ¼·½·(1 + 9 − 1) = 9/8 and R(1, ½, ·) = ¼·⅔·(1 + 6 − 1) = 1
    iso = {"single_scattering_albedo": 1.0, "asymmetry": 0.0, "opposition_amplitude": 0.0, "h_function": "1981"}
    assert hapke_imsa(1.0, 1.0, 0.0, **iso) == pytest.approx(9 / 8, rel=1e-15)
    assert hapke_imsa(1.0, 0.5, 0.7, **iso) == pytest.approx(1.0, rel=1e-15)
    # normalised law = physical / R(1, 1, 0); albedo = R(1, 1, 0) restores the physical I/F
    r110 = hapke_normal_albedo(**params)
    assert r110 == pytest.approx(_hapke_scalar(1, 1, 0, 0.4, -0.3, 0.8, 0.05), rel=1e-14)
    np.testing.assert_allclose(hapke(MU0, MU, PHASE, albedo=r110, **params), got, rtol=1e-14)
    np.testing.assert_allclose(hapke(MU0, MU, PHASE, albedo=1.0, **params), got / r110, rtol=1e-14)
    assert hapke(1.0, 1.0, 0.0, albedo=0.3, **params) == pytest.approx(0.3, rel=1e-14)
    assert hapke(-0.1, 0.5, 0.3, albedo=0.3) == 0.0 and hapke(0.5, 0.0, 0.3, albedo=0.3) == 0.0


def test_henyey_greenstein_and_opposition_surge():
    alpha = np.linspace(0.0, np.pi, 4001)
    for xi in (-0.6, -0.3, 0.0, 0.4):
        p = henyey_greenstein(alpha, xi)
        mean = 0.5 * np.trapezoid(p * np.sin(alpha), alpha)  # ∫ p dΩ / 4π
        assert mean == pytest.approx(1.0, abs=2e-4), xi
        assert p[0] == pytest.approx((1 - xi) / (1 + xi) ** 2)
    assert np.all(np.diff(henyey_greenstein(alpha, -0.3)) < 0)  # ξ < 0: brightest at opposition
    assert np.all(henyey_greenstein(alpha, 0.0) == 1.0)
    assert opposition_surge(0.0, 0.8, 0.05) == 0.8
    assert opposition_surge(2 * np.arctan(0.05), 0.8, 0.05) == pytest.approx(0.4)  # halves at tan(α/2) = h
    assert opposition_surge(np.pi, 0.8, 0.05) < 1e-15


def _exact_h(w, x, n=64):
    """Chandrasekhar's H for isotropic scattering from 1/H(x) = √(1 − w) + (w/2)∫₀¹ x'H(x')/(x + x') dx',
    solved on n Gauss–Legendre nodes (Newton, from the approximation) and then evaluated at x."""
    t, q = np.polynomial.legendre.leggauss(n)
    t, q = 0.5 * (t + 1), 0.5 * q
    inv = lambda H, xs: np.sqrt(1 - w) + 0.5 * w * np.sum(q * t * H / (np.asarray(xs)[:, None] + t), axis=1)
    H = fsolve(lambda H: H * inv(H, t) - 1.0, chandrasekhar_h(t, w), xtol=1e-13)
    return 1.0 / inv(H, x)


def test_chandrasekhar_h_formula_limits_and_accuracy():
    x = np.linspace(0.0, 1.0, 101)
    old = lambda x, w: chandrasekhar_h(x, w, "1981")
    np.testing.assert_allclose(old(x, 0.36), (1 + 2 * x) / (1 + 2 * 0.8 * x), rtol=1e-15)  # γ = 0.8
    np.testing.assert_allclose(old(x, 1.0), 1 + 2 * x, rtol=1e-15)  # conservative: γ = 0
    for form in H_APPROXIMATIONS:
        assert np.all(chandrasekhar_h(x, 0.0, form) == 1.0)  # w → 0: no multiple scattering
        np.testing.assert_allclose(chandrasekhar_h(x, 1e-9, form), 1.0, atol=1e-8)
        assert chandrasekhar_h(0.0, 0.7, form) == 1.0  # H(0) = 1 for every w
    with pytest.raises(ValueError, match="approximation must be one of"):
        chandrasekhar_h(x, 0.5, "1986")
    # against the exact H: eq. 7 within 4.1 % (Hapke's "few per cent"), largest near w = 0.99; eq. 7′ within 1 %
    assert _exact_h(1.0, np.array([1.0]))[0] == pytest.approx(2.9078, abs=1e-4)  # Chandrasekhar's H(1), w = 1
    worst = {w: np.max(np.abs(old(x, w) / _exact_h(w, x) - 1)) for w in (0.1, 0.5, 0.9, 0.99)}
    assert worst[0.1] < 0.005 and worst[0.5] < 0.025 and max(worst.values()) < 0.041, worst
    new = {w: np.max(np.abs(chandrasekhar_h(x, w) / _exact_h(w, x) - 1)) for w in (0.1, 0.5, 0.9, 0.99, 1.0)}
    assert max(new.values()) < 0.01 and new[0.5] < 0.25 * worst[0.5], new  # the default: eq. 7′


def test_a_hapke_law_without_its_h_function_has_the_other_form_as_a_variant():
    params = {"single_scattering_albedo": 0.5, "asymmetry": -0.2, "opposition_amplitude": 1.0, "opposition_width": 0.06}
    law = ReflectanceLaw("hapke", **params)
    (form,) = law.variants()
    mu0, mu, phase = np.array([0.9, 0.3, 0.05]), np.array([0.4, 0.8, 0.05]), np.array([0.6, 0.6, 0.0])
    shape = lambda h: hapke_imsa(mu0, mu, phase, h_function=h, **params) / hapke_imsa(1.0, 1.0, 0.0, h_function=h, **params)
    np.testing.assert_allclose(law.radiance_factor(mu0, mu, phase), shape("2002"), rtol=1e-14)  # evaluated with eq. 7′
    np.testing.assert_allclose(form(mu0, mu, phase), shape("1981"), rtol=1e-14)  # the other form
    assert form(1.0, 1.0, 0.0) == pytest.approx(1.0, rel=1e-15)  # normalised as the law
    assert not np.allclose(form(mu0, mu, phase), law.radiance_factor(mu0, mu, phase), rtol=1e-3)
    stated = ReflectanceLaw("hapke", **params, h_function="1981")
    assert stated.variants() == () and stated != law and stated.parameters() == law.parameters()
    np.testing.assert_allclose(stated.radiance_factor(mu0, mu, phase), shape("1981"), rtol=1e-14)
    assert ReflectanceLaw("hapke", **params, h_function="2002").radiance_factor(0.3, 0.8, 0.6) == law.radiance_factor(0.3, 0.8, 0.6)
    assert all(ReflectanceLaw(name).variants() == () for name in ("lambert", "lommel_seeliger", "lunar_lambert", "minnaert"))
    for kwargs in ({"name": "lambert", "h_function": "2002"}, {"name": "hapke", "h_function": "1986"}):
        with pytest.raises(ValueError, match="ReflectanceLaw.h_function must be None or, for the 'hapke' law"):
            ReflectanceLaw(**kwargs)


def test_hapke_tends_to_lommel_seeliger_as_w_goes_to_zero():
    """Isotropic particles, no surge: R = (w/4)·mu0/(mu0 + mu)·H(mu0)H(mu), and H → 1 as w → 0."""
    iso = {"asymmetry": 0.0, "opposition_amplitude": 0.0}
    ls = lommel_seeliger(MU0, MU, PHASE, albedo=0.2)
    for w, tol in ((1e-2, 1e-2), (1e-4, 1e-4), (1e-8, 1e-8)):
        np.testing.assert_allclose(hapke(MU0, MU, PHASE, albedo=0.2, single_scattering_albedo=w, **iso), ls, rtol=tol)
    # multiple scattering darkens the zero-phase limb relative to the centre
    mu = np.array([0.05, 0.5, 1.0])
    bright = hapke(mu, mu, 0.0, albedo=1.0, single_scattering_albedo=0.95, **iso)
    assert np.all(np.diff(bright) > 0) and bright[-1] == pytest.approx(1.0)


# ---- ReflectanceLaw ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", LAWS)
def test_law_radiance_factor_dispatches_and_is_normalised(name):
    law = ReflectanceLaw(name)
    assert law.radiance_factor(1.0, 1.0, 0.0) == pytest.approx(1.0, rel=1e-14)
    assert law.radiance_factor(1.0, 1.0, 0.0, 0.3) == pytest.approx(0.3, rel=1e-14)
    direct = REFLECTANCE[name](MU0, MU, PHASE, albedo=0.2)  # the function's defaults = the law's defaults
    assert np.array_equal(law.radiance_factor(MU0, MU, PHASE, 0.2), direct)
    assert list(law.parameters()) == list(LAW_PARAMETERS[name])
    assert law.free_parameter == (LAW_PARAMETERS[name][0] if LAW_PARAMETERS[name] else None)
    grid = law.radiance_factor(MU0[:, None], MU[None, :], 0.3)  # broadcasts
    assert grid.shape == (MU0.size, MU.size) and np.all(np.isfinite(grid)) and np.all(grid > 0)


def test_law_parameters_reach_the_functions():
    assert np.array_equal(ReflectanceLaw("lunar_lambert", lunar_lambert_L=0.3).radiance_factor(MU0, MU, PHASE, 0.2),
                          lunar_lambert(MU0, MU, PHASE, albedo=0.2, L=0.3))
    assert np.array_equal(ReflectanceLaw("minnaert", minnaert_k=0.55).radiance_factor(MU0, MU, PHASE, 0.2),
                          minnaert(MU0, MU, PHASE, albedo=0.2, k=0.55))
    params = {"single_scattering_albedo": 0.6, "asymmetry": 0.2, "opposition_amplitude": 0.3, "opposition_width": 0.1}
    assert np.array_equal(ReflectanceLaw("hapke", **params).radiance_factor(MU0, MU, PHASE, 0.2),
                          hapke(MU0, MU, PHASE, albedo=0.2, **params))
    assert ReflectanceLaw("hapke", **params).parameters() == params


def test_with_parameter_varies_the_free_parameter():
    ll = ReflectanceLaw("lunar_lambert")
    assert ll.parameters() == {"lunar_lambert_L": None}
    assert ll.with_parameter("lunar_lambert_L", 0.4) == ReflectanceLaw("lunar_lambert", lunar_lambert_L=0.4)
    assert ll.with_parameter("lunar_lambert_L", 0.4).with_parameter("lunar_lambert_L", None) == ll
    k = ReflectanceLaw("minnaert").with_parameter("minnaert_k", 1)
    assert k.minnaert_k == 1.0 and isinstance(k.minnaert_k, float) and hash(k) == hash(ReflectanceLaw("minnaert", minnaert_k=1.0))
    h = ReflectanceLaw("hapke").with_parameter("single_scattering_albedo", 0.9)
    assert h.single_scattering_albedo == 0.9 and h.asymmetry == DEFAULTS["asymmetry"]
    with pytest.raises(ValueError, match="the 'minnaert' law has no parameter 'lunar_lambert_L'"):
        k.with_parameter("lunar_lambert_L", 0.5)
    with pytest.raises(ValueError, match="the 'lambert' law has no parameter 'minnaert_k' .its parameters: none"):
        ReflectanceLaw("lambert").with_parameter("minnaert_k", 0.5)
    with pytest.raises(ValueError, match=r"ReflectanceLaw.minnaert_k must be in \[0, 1\], got 1.5"):
        k.with_parameter("minnaert_k", 1.5)


BAD_LAWS = [
    ({"name": "phong"}, "ReflectanceLaw.name must be one of 'lambert', 'lommel_seeliger'"),
    ({"name": "lunar_lambert", "lunar_lambert_L": -0.1}, r"lunar_lambert_L must be in \[0, 1\] or None, got -0.1"),
    ({"name": "minnaert", "minnaert_k": float("nan")}, r"minnaert_k must be in \[0, 1\], got nan"),
    ({"name": "minnaert", "minnaert_k": True}, r"minnaert_k must be in \[0, 1\], got True"),
    ({"name": "minnaert", "minnaert_k": "0.5"}, r"minnaert_k must be in \[0, 1\], got '0.5'"),
    ({"name": "hapke", "single_scattering_albedo": 0.0}, r"single_scattering_albedo must be in \(0, 1\], got 0.0"),
    ({"name": "hapke", "single_scattering_albedo": 1.01}, r"single_scattering_albedo must be in \(0, 1\]"),
    ({"name": "hapke", "asymmetry": 1.0}, r"asymmetry must be in \(-1, 1\), got 1.0"),
    ({"name": "hapke", "opposition_amplitude": -0.5}, r"opposition_amplitude must be >= 0, got -0.5"),
    ({"name": "hapke", "opposition_width": 0.0}, r"opposition_width must be > 0, got 0.0"),
    ({"name": "lambert", "minnaert_k": 0.5}, "ReflectanceLaw.minnaert_k = 0.5 does not apply to the 'lambert' law"),
    ({"name": "minnaert", "single_scattering_albedo": 0.5}, "does not apply to the 'minnaert' law .its parameters: minnaert_k"),
]


@pytest.mark.parametrize("kwargs, message", BAD_LAWS, ids=[m[:40] for _, m in BAD_LAWS])
def test_law_validation_names_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ReflectanceLaw(**kwargs)


def test_parameter_ranges_cover_every_parameter():
    assert set(PARAMETER_RANGES) == set(DEFAULTS) == {p for ps in LAW_PARAMETERS.values() for p in ps}
    assert tuple(LAW_PARAMETERS) == LAWS == tuple(REFLECTANCE)
    for name, default in DEFAULTS.items():
        assert default is None or default in PARAMETER_RANGES[name], name
    with pytest.raises(ValueError, match=r"minnaert: k must be in \[0, 1\], got 2"):
        minnaert(0.5, 0.5, 0.0, albedo=1.0, k=2)


# ---- SurfaceConfig carries the law ---------------------------------------------------------------


def test_surface_config_law_and_with_law():
    assert SurfaceConfig().law == ReflectanceLaw("lunar_lambert")
    assert SurfaceConfig(reflectance="lambert", lunar_lambert_L=0.5).law == ReflectanceLaw("lambert")  # L ignored
    assert SurfaceConfig(reflectance="minnaert", minnaert_k=0.6).law == ReflectanceLaw("minnaert", minnaert_k=0.6)
    hp = ReflectanceLaw("hapke", single_scattering_albedo=0.5, asymmetry=-0.1, opposition_amplitude=0.0, opposition_width=0.2)
    s = SurfaceConfig(albedo=0.3, texture_amplitude=0.1).with_law(hp)
    assert s.reflectance == "hapke" and s.albedo == 0.3 and s.texture_amplitude == 0.1
    assert s.law == replace(hp, h_function=H_APPROXIMATIONS[0])  # an open H function is rendered with the default
    assert s.with_law(replace(hp, h_function="1981")).law == replace(hp, h_function="1981")
    with pytest.raises(ValueError, match="SurfaceConfig.h_function must be one of"):
        SurfaceConfig(reflectance="hapke", h_function="exact")
    assert s.with_law(ReflectanceLaw("lunar_lambert", lunar_lambert_L=0.2)).law.lunar_lambert_L == 0.2
    for kwargs, message in (({"minnaert_k": -1.0}, r"SurfaceConfig.minnaert_k must be in \[0, 1\], got -1.0"),
                            ({"opposition_width": -0.1}, "SurfaceConfig.opposition_width must be > 0"),
                            ({"lunar_lambert_L": 1.5}, r"SurfaceConfig.lunar_lambert_L must be in \[0, 1\] or None"),
                            ({"reflectance": "phong"}, "reflectance must be one of")):
        with pytest.raises(ValueError, match=message):
            SurfaceConfig(**kwargs)
    with pytest.raises(ValueError, match="law must be an opnav.photometry.ReflectanceLaw"):
        SurfaceConfig().with_law("hapke")


@pytest.mark.parametrize("reflectance, L", [("lambert", None), ("lommel_seeliger", None), ("lunar_lambert", None),
                                            ("lunar_lambert", 0.3)])
def test_old_laws_through_surface_law_are_the_old_calls_to_the_bit(reflectance, L):
    """The renderer now calls SurfaceConfig.law.radiance_factor; for the three old laws that is exactly the call it
    made before (function(mu0, mu, phase, albedo=..., [L=...])), so old scenarios render bit-identically."""
    rng = np.random.default_rng(5)
    mu0, mu = rng.uniform(-0.2, 1.0, 1000), rng.uniform(-0.05, 1.0, 1000)
    phase, albedo = rng.uniform(0.0, np.pi, 1000), rng.uniform(0.0, 0.4, 1000)
    old = REFLECTANCE[reflectance]
    want = old(mu0, mu, phase, albedo=albedo, L=L) if old is lunar_lambert else old(mu0, mu, phase, albedo=albedo)
    got = SurfaceConfig(reflectance=reflectance, lunar_lambert_L=L).law.radiance_factor(mu0, mu, phase, albedo)
    assert np.array_equal(got, want)


def test_minnaert_k1_renders_as_lambert_and_hapke_renders():
    rho = 1.0e6 / np.sin(40.0 / 3.0e5)
    sun = np.array([0.5, 0.0, -np.sqrt(0.75)])  # 30° phase
    lam, _, _ = _render("lambert", rho, sun=sun)
    assert np.array_equal(_render("minnaert", rho, sun=sun, minnaert_k=1.0)[0], lam)
    mn, _, _ = _render("minnaert", rho, sun=sun, minnaert_k=0.6)
    assert mn.sum() > lam.sum()  # k < 1 brightens the limb
    # Hapke with w → 0, isotropic particles and no surge renders as Lommel–Seeliger
    ls, _, _ = _render("lommel_seeliger", rho, sun=sun)
    hp_ls, _, _ = _render("hapke", rho, sun=sun, single_scattering_albedo=1e-6, asymmetry=0.0, opposition_amplitude=0.0)
    np.testing.assert_allclose(hp_ls, ls, rtol=1e-5, atol=1e-9 * ls.max())
    hp, _, _ = _render("hapke", rho, sun=sun)
    assert np.all(np.isfinite(hp)) and hp.sum() > 0 and np.array_equal(hp > 0, ls > 0)


@pytest.mark.parametrize("law", [ReflectanceLaw("hapke"), ReflectanceLaw("hapke", h_function="1981"),
                                 ReflectanceLaw("minnaert"), ReflectanceLaw("lunar_lambert", lunar_lambert_L=0.5)])
def test_radiance_factors_over_a_parameter_grid_are_the_one_by_one_calls_to_the_bit(law):
    """``ReflectanceLaw.radiance_factors`` (Hapke's w in one broadcast call) against one call per value, over lit and
    unlit points and phases 0–140°; a value outside the parameter's range is refused naming the parameter."""
    rng = np.random.default_rng(5)
    mu0, mu, phase = rng.uniform(-0.1, 1.0, 400), rng.uniform(-0.05, 1.0, 400), rng.uniform(0.0, 2.5, 400)
    name = law.free_parameter
    values = np.linspace(0.05, 0.95, 7)
    grid = law.radiance_factors(name, values, mu0, mu, phase)
    one_by_one = np.stack([law.with_parameter(name, float(v)).radiance_factor(mu0, mu, phase) for v in values])
    assert grid.shape == (7, 400) and np.array_equal(grid, one_by_one)
    with pytest.raises(ValueError, match=name if law.name != "hapke" else "single_scattering_albedo"):
        law.radiance_factors(name, np.array([0.5, 1.5]), mu0, mu, phase)
