"""The hypothesise-and-verify driver (opnav.robust) on planted lines and constants, against a hand loop."""

from __future__ import annotations

import numpy as np
import pytest

from opnav.failure import Failure, FailureCode
from opnav.robust import Scoring, hypothesise_and_verify


def planted_line(rng: np.random.Generator, n: int = 200, outlier_fraction: float = 0.4):
    """Points (n, 2) on y = 0.5 x + 3 with σ = 0.05 noise, a fraction of them moved 2–20 off the line."""
    x = rng.uniform(-50.0, 50.0, n)
    y = 0.5 * x + 3.0 + rng.normal(0.0, 0.05, n)
    bad = rng.random(n) < outlier_fraction
    y[bad] += rng.choice([-1.0, 1.0], bad.sum()) * rng.uniform(2.0, 20.0, bad.sum())
    return np.column_stack([x, y]), bad


def line_problem(p: np.ndarray):
    """Lines (a, b, c), a² + b² = 1, through point pairs, and the signed distances of the points."""

    def fit(s):
        d = p[s[:, 1]] - p[s[:, 0]]
        length = np.hypot(d[:, 0], d[:, 1])
        usable = length > 1e-9  # a repeated point gives no line
        nrm = np.column_stack([-d[:, 1], d[:, 0]])[usable] / length[usable, None]
        c = -np.sum(nrm * p[s[usable, 0]], axis=1)
        return np.column_stack([nrm, c]), usable

    def residuals(m):
        return m[:, :2] @ p.T + m[:, 2:3]

    return fit, residuals


def test_finds_a_planted_line_among_40_percent_outliers():
    rng = np.random.default_rng(3)
    p, bad = planted_line(rng)
    fit, residuals = line_problem(p)
    samples = rng.integers(0, len(p), size=(300, 2))
    best = hypothesise_and_verify(samples, fit, residuals, threshold=0.2)
    a, b, c = best.model
    assert abs(-a / b - 0.5) < 0.01 and abs(-c / b - 3.0) < 0.2
    assert not np.any(best.inliers & bad)  # every planted outlier is at least 2 off the line
    assert best.inliers[~bad].mean() > 0.95
    assert any(np.array_equal(best.sample, s) for s in samples)  # a drawn sample, and its line goes through it
    np.testing.assert_allclose(residuals(best.model[None])[0, best.sample], 0.0, atol=1e-9)
    assert best.n_samples == 300 and best.n_usable <= 300


def test_matches_a_hand_written_loop():
    rng = np.random.default_rng(11)
    p, _ = planted_line(rng, n=120, outlier_fraction=0.5)
    fit, residuals = line_problem(p)
    samples = rng.integers(0, len(p), size=(150, 2))
    samples[::7, 1] = samples[::7, 0]  # some unusable samples (repeated point)
    t = 0.3
    for scoring, loss in [
        (Scoring.MSAC, lambda r: np.minimum(r * r, t * t)),
        (Scoring.RANSAC, lambda r: (np.abs(r) > t).astype(float)),
    ]:
        best_cost, best_k = np.inf, None
        for k, s in enumerate(samples):
            m, ok = fit(s[None])
            if ok[0]:
                cost = loss(residuals(m)[0]).sum()
                if cost < best_cost:  # strict: the first one wins ties
                    best_cost, best_k = cost, k
        got = hypothesise_and_verify(samples, fit, residuals, threshold=t, scoring=scoring)
        np.testing.assert_array_equal(got.sample, samples[best_k])
        assert got.cost == pytest.approx(best_cost, rel=1e-12)
        assert got.n_samples == len(samples) and got.n_usable == len(samples) - len(samples[::7])


def constant_problem(x: np.ndarray):
    """One point per sample, the model is its value, the residual x − model."""
    return (lambda s: (x[s[:, 0]], np.ones(len(s), bool))), (lambda m: x[None, :] - m[:, None])


def test_msac_ranks_equal_inlier_counts_by_fit_and_ransac_keeps_the_first():
    x = np.array([-0.4, 0.4, 0.0, 5.0])
    fit, residuals = constant_problem(x)
    samples = np.array([[0], [2]])  # models −0.4 and 0.0: three inliers each within t = 1
    ransac = hypothesise_and_verify(samples, fit, residuals, threshold=1.0, scoring=Scoring.RANSAC)
    msac = hypothesise_and_verify(samples, fit, residuals, threshold=1.0, scoring=Scoring.MSAC)
    assert ransac.model == -0.4 and ransac.cost == 1.0  # tie on N_k = 1: the first sample
    assert msac.model == 0.0 and msac.cost == pytest.approx(0.16 + 0.16 + 0.0 + 1.0)  # eq. R3: outlier costs t²
    np.testing.assert_array_equal(msac.inliers, [True, True, True, False])


def test_inlier_rule_at_the_threshold():
    x = np.array([0.0, 1.0, 3.0])
    fit, residuals = constant_problem(x)
    s = np.array([[0]])
    # RANSAC: |r| ≤ t is an inlier (Mortari's "farther than d_min" are the outliers); MSAC: |r| < t
    np.testing.assert_array_equal(
        hypothesise_and_verify(s, fit, residuals, threshold=1.0, scoring=Scoring.RANSAC).inliers, [True, True, False]
    )
    np.testing.assert_array_equal(
        hypothesise_and_verify(s, fit, residuals, threshold=1.0, scoring="msac").inliers, [True, False, False]
    )


def test_inlier_residuals_cover_all_points_while_scoring_uses_a_subset():
    x = np.array([0.0, 0.1, 9.0, 0.05, 9.1])
    sub = np.array([0, 1, 2])
    best = hypothesise_and_verify(
        np.array([[2], [0]]),
        lambda s: (x[s[:, 0]], np.ones(len(s), bool)),
        lambda m: x[None, sub] - m[:, None],
        threshold=0.5,
        inlier_residuals=lambda m: x - m,
    )
    assert best.model == 0.0 and best.inliers.tolist() == [True, True, False, True, False]


def test_non_finite_residuals_are_outliers():
    x = np.array([0.0, 0.1, np.nan, np.inf])
    fit, residuals = constant_problem(x)
    for scoring, cost in [(Scoring.MSAC, 0.01 + 2 * 0.25), (Scoring.RANSAC, 2.0)]:
        best = hypothesise_and_verify(np.array([[0]]), fit, residuals, threshold=0.5, scoring=scoring)
        assert best.cost == pytest.approx(cost)
        assert best.inliers.tolist() == [True, True, False, False]


def test_same_seed_same_result():
    def run(seed):
        rng = np.random.default_rng(5)
        p, _ = planted_line(rng, outlier_fraction=0.6)
        fit, residuals = line_problem(p)
        samples = np.random.default_rng(seed).integers(0, len(p), size=(50, 2))
        return hypothesise_and_verify(samples, fit, residuals, threshold=0.2)

    a, b, c = run(1), run(1), run(2)
    np.testing.assert_array_equal(a.model, b.model)
    np.testing.assert_array_equal(a.inliers, b.inliers)
    np.testing.assert_array_equal(a.sample, b.sample)
    assert a.cost == b.cost
    assert not np.array_equal(a.sample, c.sample)  # another seed draws other samples


def test_no_usable_sample_is_a_failure_and_misuse_raises():
    x = np.array([0.0, 1.0])
    none = hypothesise_and_verify(
        np.array([[0], [1]]), lambda s: (x[:0], np.zeros(len(s), bool)), lambda m: x[None] - m[:, None], threshold=1.0
    )
    assert isinstance(none, Failure) and not none and none.code is FailureCode.DEGENERATE_POINTS
    assert "2 minimal samples" in none.reason
    empty = hypothesise_and_verify(np.empty((0, 5), np.intp), lambda s: (x[:0], np.zeros(0, bool)), None, threshold=1.0)
    assert not empty
    fit, residuals = constant_problem(x)
    with pytest.raises(ValueError, match="2-D integer"):
        hypothesise_and_verify(np.array([0, 1]), fit, residuals, threshold=1.0)
    with pytest.raises(ValueError, match="2-D integer"):
        hypothesise_and_verify(np.array([[0.0]]), fit, residuals, threshold=1.0)
    with pytest.raises(ValueError, match="positive"):
        hypothesise_and_verify(np.array([[0]]), fit, residuals, threshold=0.0)
    with pytest.raises(ValueError, match="positive"):
        hypothesise_and_verify(np.array([[0]]), fit, residuals, threshold=float("nan"))
    with pytest.raises(ValueError, match="usable mask"):
        hypothesise_and_verify(np.array([[0]]), lambda s: (x[:1], np.ones(2, bool)), residuals, threshold=1.0)
    with pytest.raises(ValueError, match="models for"):
        hypothesise_and_verify(np.array([[0]]), lambda s: (x[:2], np.ones(1, bool)), residuals, threshold=1.0)
    with pytest.raises(ValueError, match="residuals must return"):
        hypothesise_and_verify(np.array([[0]]), fit, lambda m: x, threshold=1.0)
    with pytest.raises(ValueError):
        hypothesise_and_verify(np.array([[0]]), fit, residuals, threshold=1.0, scoring="lmeds")
