"""The clipped sky (opnav.image.clipped_sky): detection, the censored fit against scipy's, and the moments (eqs. K0–K2)
against sampled clipped pixels."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from opnav.image.clipped_sky import SkyFloor, censored_moments, sky_floor


def _clipped_sky(n: int, mean_e: float, read_e: float, gain: float, seed: int) -> np.ndarray:
    """Integer DN of a sky clipped at 0 e⁻ before a 100 DN bias (as a detector that cuts negative electrons)."""
    rng = np.random.default_rng(seed)
    return np.rint(np.maximum(rng.normal(mean_e, read_e, n), 0.0) / gain + 100.0)


def test_a_sky_clipped_at_its_floor_is_told_and_its_gaussian_recovered():
    v = _clipped_sky(4000, 0.0, 15.0, 4.0, 1)
    floor = sky_floor(v)
    assert floor is not None
    assert floor.level_dn == 100.0 and floor.threshold_dn == 100.5
    assert 0.5 < floor.fraction < 0.6  # half the sky plus the values that round to the floor
    assert floor.sigma_dn == pytest.approx(15.0 / 4.0, rel=0.05)  # the clipped pixels' own spread is 2.2 DN
    assert np.std(v) < 0.65 * floor.sigma_dn
    assert floor.mean_dn == pytest.approx(100.0, abs=0.2)
    at = v == v.min()
    top = np.quantile(v, 0.95) + 0.5
    ref = stats.norm.fit(stats.CensoredData(uncensored=v[~at & (v < top)], left=np.full(int(at.sum()), 100.5),
                                            right=np.full(int(np.sum(v >= top)), top)))
    np.testing.assert_allclose((floor.mean_dn, floor.sigma_dn), ref, rtol=1e-5)


def test_stars_in_the_sky_do_not_widen_it():
    v = _clipped_sky(4000, 0.0, 15.0, 4.0, 5)
    clean = sky_floor(v)
    v[::100] = 900.0  # 1 % of the sky on stars
    starry = sky_floor(v)
    assert starry.sigma_dn == pytest.approx(clean.sigma_dn, rel=0.05)  # the 900 DN pixels read as sky: σ ≈ 60 DN
    assert starry.mean_dn == pytest.approx(clean.mean_dn, abs=0.1)


def test_an_unclipped_a_flat_or_a_rounded_sky_is_no_floor():
    rng = np.random.default_rng(2)
    assert sky_floor(np.rint(rng.normal(100.0, 3.75, 4000))) is None  # Gaussian: ~0.1 % at its minimum
    assert sky_floor(np.full(1000, 100.0)) is None  # flat (a noise-free frame)
    assert sky_floor(np.rint(rng.normal(100.2, 0.3, 4000))) is None  # rounding of a nearly flat sky, σ < 1 DN
    assert sky_floor(_clipped_sky(30, 0.0, 15.0, 4.0, 3)) is None  # too few values


def test_the_moments_match_sampled_clipped_pixels():
    floor = SkyFloor(level_dn=100.0, threshold_dn=100.5, mean_dn=100.0, sigma_dn=3.75, fraction=0.55)
    rng = np.random.default_rng(4)
    mu = np.array([95.0, 100.0, 101.5, 104.0, 112.0])
    s = np.array([3.75, 3.75, 4.0, 4.5, 5.0])
    x = rng.normal(mu[:, None], s[:, None], (len(mu), 400_000))
    y = np.where(x < floor.threshold_dn, floor.level_dn, x)
    mean, slope, var = censored_moments(mu, s, floor)
    np.testing.assert_allclose(mean, y.mean(axis=1), atol=0.02)
    np.testing.assert_allclose(var, y.var(axis=1), rtol=0.01)
    h = 1e-4
    numeric = (censored_moments(mu + h, s, floor)[0] - censored_moments(mu - h, s, floor)[0]) / (2 * h)
    np.testing.assert_allclose(slope, numeric, rtol=1e-6)
    far = censored_moments(np.array([200.0]), np.array([4.0]), floor)
    np.testing.assert_allclose([far[0][0], far[1][0], far[2][0]], [200.0, 1.0, 16.0], rtol=1e-9)
