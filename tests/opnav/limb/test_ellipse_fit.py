"""Halir–Flusser direct fit and MSAC against exact ellipses."""

import numpy as np
import pytest

from opnav.failure import Failure
from opnav.limb.ellipse_fit import halir_flusser, msac_ellipse, sampson_distance
from opnav.geometry import Ellipse, conic_to_ellipse, ellipse_to_conic

ELLIPSES = [
    Ellipse(np.array([512.3, 400.7]), np.array([300.0, 200.0]), 0.4),
    Ellipse(np.array([1500.2, -20.5]), np.array([1200.0, 1199.0]), 2.9),  # nearly circular, large, off-image
    Ellipse(np.array([30.0, 40.0]), np.array([12.0, 5.0]), 1.2),
]


@pytest.mark.parametrize("e", ELLIPSES)
def test_noise_free_points_give_the_exact_conic(e):
    p = e.points(50, t=np.linspace(0.2, 4.0, 50))  # a partial arc
    C = halir_flusser(p)
    np.testing.assert_allclose(C, ellipse_to_conic(e), atol=1e-7)
    got = conic_to_ellipse(C)
    np.testing.assert_allclose(got.center_px, e.center_px, atol=1e-5 * e.semi_axes_px[0])
    np.testing.assert_allclose(got.semi_axes_px, e.semi_axes_px, rtol=1e-7)


def test_sampson_distance_is_geometric_for_a_circle():
    e = Ellipse(np.array([10.0, 20.0]), np.array([50.0, 50.0]), 0.0)
    pts = np.array([[60.5, 20.0], [10.0, 69.0]])
    np.testing.assert_allclose(sampson_distance(ellipse_to_conic(e), pts), [0.5, -1.0], atol=0.02)



def test_sampson_distance_of_a_stack_matches_one_conic_at_a_time():
    rng = np.random.default_rng(2)
    pts = rng.uniform(-100.0, 1500.0, (40, 2))
    stack = np.stack([ellipse_to_conic(e) for e in ELLIPSES])
    d = sampson_distance(stack, pts)  # the MSAC scoring form: (K, N), linear forms as matrix products
    assert d.shape == (len(ELLIPSES), len(pts))
    for k, C in enumerate(stack):
        np.testing.assert_allclose(d[k], sampson_distance(C, pts), rtol=1e-12, atol=1e-12 * np.abs(d[k]).max())
    with pytest.raises(ValueError, match="conic must be"):
        sampson_distance(np.eye(2), pts)

def test_msac_with_30_percent_outliers():
    rng = np.random.default_rng(7)
    e = ELLIPSES[0]
    p = e.points(600) + rng.normal(0, 0.05, (600, 2))
    out = rng.random(600) < 0.3
    p[out] += rng.normal(0, 15.0, (out.sum(), 2)) + 3.0 * np.sign(rng.normal(size=(out.sum(), 1)))
    fit = msac_ellipse(p, seed=1)
    assert fit
    np.testing.assert_allclose(fit.ellipse.center_px, e.center_px, atol=0.02)
    np.testing.assert_allclose(fit.ellipse.semi_axes_px, e.semi_axes_px, atol=0.03)
    far = np.abs(sampson_distance(e.to_conic(), p)) > 1.0
    assert not np.any(fit.inliers & far)  # no real outlier kept
    assert fit.inliers[~out].mean() > 0.99
    assert fit.rms_residual_px < 0.08
    again = msac_ellipse(p, seed=1)
    np.testing.assert_array_equal(again.conic, fit.conic)  # same seed, same result


def test_failures_are_values():
    assert isinstance(msac_ellipse(np.zeros((4, 2))), Failure)
    assert not msac_ellipse(np.zeros((4, 2)))
    line = np.c_[np.linspace(0, 10, 20), np.linspace(0, 5, 20)]
    assert not msac_ellipse(line)
    with pytest.raises(ValueError, match="points must be"):
        msac_ellipse(np.zeros((10, 3)))


def test_sampson_jacobian_matches_central_differences():
    from opnav.limb.ellipse_fit import sampson_jacobian

    rng = np.random.default_rng(5)
    a = np.array([1.0, 0.3, 0.7, -0.4, 0.2, -0.9])
    pts = rng.normal(0.0, 1.2, (25, 2))

    def conic(c):
        A, B, C, D, E, F = c
        return np.array([[A, B / 2, D / 2], [B / 2, C, E / 2], [D / 2, E / 2, F]])

    h = 1e-6
    num = np.stack([(sampson_distance(conic(a + h * e), pts) - sampson_distance(conic(a - h * e), pts)) / (2 * h)
                    for e in np.eye(6)], axis=1)
    np.testing.assert_allclose(sampson_jacobian(conic(a), pts), num, atol=1e-7 * np.abs(num).max())


def test_five_point_conics_are_the_cofactor_null_vectors():
    """The Laplace-expansion cofactors equal the 5×5 determinants (LU) and the conics pass through their points."""
    from opnav.limb.ellipse_fit import _five_point_conics

    rng = np.random.default_rng(8)
    xn = rng.normal(size=(300, 5, 2))
    x, y = xn[..., 0], xn[..., 1]
    G = np.stack([x * x, x * y, y * y, x, y, np.ones_like(x)], axis=-1)
    drop = np.array([[c for c in range(6) if c != j] for j in range(6)])
    want = np.linalg.det(G[:, :, drop].transpose(0, 2, 1, 3)) * np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
    C = _five_point_conics(xn)
    got = np.stack([C[:, 0, 0], 2 * C[:, 0, 1], C[:, 1, 1], 2 * C[:, 0, 2], 2 * C[:, 1, 2], C[:, 2, 2]], axis=1)
    scale = np.abs(want).max(axis=1, keepdims=True)
    np.testing.assert_allclose(got / scale, want / scale, rtol=0, atol=1e-12)
    p = np.concatenate([xn, np.ones((300, 5, 1))], axis=2)
    np.testing.assert_allclose(np.einsum("kni,kij,knj->kn", p, C, p) / scale, 0.0, atol=1e-12)


def test_sampson_from_entries_is_bitwise_the_3x3_form():
    """The Levenberg–Marquardt loops' entry forms give exactly the values of the 3×3 forms."""
    from opnav.limb.ellipse_fit import sampson_distance_xy, sampson_jacobian, sampson_jacobian_xy

    rng = np.random.default_rng(7)
    C = rng.normal(size=(3, 3))
    C = C + C.T
    uv = rng.normal(0.0, 300.0, (101, 2))
    x, y = np.ascontiguousarray(uv.T)
    entries = (C[0, 0], C[0, 1], C[1, 1], C[0, 2], C[1, 2], C[2, 2])
    np.testing.assert_array_equal(sampson_distance_xy(*entries, x, y), sampson_distance(C, uv))
    np.testing.assert_array_equal(sampson_jacobian_xy(*entries, x, y).T, sampson_jacobian(C, uv))
    assert not np.array_equal(sampson_distance_xy(*entries, y, x), sampson_distance(C, uv))


def _limb_with_outliers(rng, n: int, fraction: float):
    """Points on ELLIPSES[0] with 0.05 px noise, ``fraction`` of them moved 3–40 px off (a 240° arc)."""
    p = ELLIPSES[0].points(n, t=np.linspace(0.3, 0.3 + 4.2, n)) + rng.normal(0, 0.05, (n, 2))
    out = rng.random(n) < fraction
    p[out] += rng.normal(0, 15.0, (out.sum(), 2)) + 3.0 * np.sign(rng.normal(size=(out.sum(), 1)))
    return p


def test_a_looser_refinement_keeps_the_inliers_and_the_centre():
    p = _limb_with_outliers(np.random.default_rng(5), 200, 0.2)
    tight, loose = msac_ellipse(p), msac_ellipse(p, refine_tol=1e-5)  # 1e-5: what fit_limb uses ahead of the body refit
    np.testing.assert_array_equal(loose.inliers, tight.inliers)
    np.testing.assert_allclose(loose.ellipse.center_px, tight.ellipse.center_px, atol=1e-4)
    unrefined = msac_ellipse(p, refine=False)
    assert np.abs(unrefined.ellipse.center_px - tight.ellipse.center_px).max() > 1e-4  # the refinement does move it
