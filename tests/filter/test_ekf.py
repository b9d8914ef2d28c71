"""NavFilter on synthetic flybys: Monte Carlo consistency (NEES/NIS), ±3σ containment, outlier gating,
a 6-hour data gap, initialisation, predict-only steps and RTS smoothing.

Truth: analytic two-body hyperbola (universal-variable Kepler) and exact limb geometry
(``opnav.geometry.limb_truth``); noise: Gaussian with each measurement's stated covariance.
"""

from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest
from bias_fixtures import BIAS_SIGMA_PX
from bias_fixtures import biased as _biased
from bias_fixtures import constant_plus_markov as _constant_plus_markov
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from filter.ekf import FilterStep, NavConfig, NavFilter
from filter.init import InitConfig, InitMode, Prior
from filter.models import ModelKind
from filter.nees_band import nees_band
from filter.smoother import rts_smooth
from filter.synthetic import flyby_scenario, measure_scenario
from opnav.bodies import get_body
from opnav.camera import Camera
from opnav.failure import Failure, FailureCode
from opnav.measure.measurement import Measurement
from opnav.stats import mean_chi2_band

MARS = get_body("Mars")
CAM = Camera.from_fov(np.radians(20.0), 1024)
Q_BODY = Rotation.from_euler("x", 25.2, degrees=True).as_quat()  # Mars' obliquity-like pole tilt
POLE = tuple(Rotation.from_quat(Q_BODY).apply([0.0, 0.0, 1.0]))
P0 = np.diag([50e3**2] * 3 + [5.0**2] * 3)
N_RUNS = 50
NOISE = dict(centroid_sigma_px=0.1, radius_sigma_px=0.1)


def _scenario(t_rel_s, seed=0):
    return flyby_scenario(MARS, CAM, t_rel_s, v_inf_mps=3000.0, periapsis_m=MARS.mean_radius_m + 2000e3,
                          plane=Rotation.from_euler("x", 30.0, degrees=True), q_inertial_from_body=Q_BODY,
                          pointing_offset_rad=np.radians(2.0), seed=seed)


def _irregular_times(n, cadence_s, seed):
    """Approach times from two days out, irregular cadence (±25 % jitter, integer seconds)."""
    rng = np.random.default_rng(seed)
    steps = np.round(cadence_s * rng.uniform(0.75, 1.25, n - 1))
    return -2 * 86400.0 + np.r_[0.0, np.cumsum(steps)]


def _config(kind, prior=None, **kw):
    init = InitConfig(mode=InitMode.PRIOR, prior=prior) if prior is not None else InitConfig()
    return NavConfig(model=kind, init=init, pole_inertial=POLE, **kw)


def _run(nav, scn, meas, q_meas):
    return [nav.process(int(t), m, q, CAM, q_inertial_from_body=scn.q_inertial_from_body)
            for t, m, q in zip(scn.t_ns, meas, q_meas)]


def _nees(steps, x_true):
    return np.array([(s.x_post - x) @ np.linalg.solve(s.P_post, s.x_post - x) for s, x in zip(steps, x_true)])


@lru_cache(maxsize=None)
def _monte_carlo(kind, n_steps):
    """N_RUNS runs from priors sampled around truth; returns the scenario and each run's steps."""
    scn = _scenario(_irregular_times(n_steps, 3600.0, seed=11))
    runs = []
    for k in range(N_RUNS):
        rng = np.random.default_rng(1000 + k)
        meas, q_meas, _ = measure_scenario(scn, rng, **NOISE)
        x0 = scn.x_true[0] + np.linalg.cholesky(P0) @ rng.normal(size=6)
        nav = NavFilter(_config(kind, Prior(int(scn.t_ns[0]), x0, P0)), MARS)
        runs.append((_run(nav, scn, meas, q_meas), nav.summary()))
    return scn, runs


def _band(dof, n_runs=N_RUNS, p=0.95):
    return mean_chi2_band(dof, n_runs, p).bounds


@pytest.mark.parametrize("kind, n_steps", [(ModelKind.LOS_DIAMETER, 20), (ModelKind.PIXEL_RADIUS, 12), (ModelKind.POSITION, 12)])
def test_monte_carlo_consistency(kind, n_steps):
    scn, runs = _monte_carlo(kind, n_steps)
    nees = np.array([_nees(steps, scn.x_true) for steps, _ in runs])  # (runs, steps)
    lo, hi = _band(6)
    avg = nees.mean(axis=0)
    assert np.mean((avg >= lo) & (avg <= hi)) >= 0.9, avg
    assert lo <= avg.mean() <= hi
    nis = np.array([[s.nis if s.status == "updated" else np.nan for s in steps] for steps, _ in runs])
    assert np.mean(np.isnan(nis)) < 0.01  # almost every frame updates
    nis_avg = np.nanmean(nis, axis=0)
    lo3, hi3 = _band(3)
    assert np.mean((nis_avg >= lo3) & (nis_avg <= hi3)) >= 0.9, nis_avg
    assert lo3 <= nis_avg.mean() <= hi3
    err = np.array([[s.x_post - x for s, x in zip(steps, scn.x_true)] for steps, _ in runs])
    sig = np.array([[np.sqrt(np.diag(s.P_post)) for s in steps] for steps, _ in runs])
    assert np.mean(np.abs(err) <= 3 * sig) >= 0.99
    # the filter actually learns: the final position covariance is far below the prior propagated alone
    for steps, _ in runs:
        Phi = np.linalg.multi_dot([s.stm for s in steps[::-1]])
        P_free = Phi @ P0 @ Phi.T
        assert np.trace(steps[-1].P_post[:3, :3]) < 0.5 * np.trace(P_free[:3, :3])
        assert np.sqrt(np.linalg.eigvalsh(steps[-1].P_post[:3, :3]).min()) < 0.2 * 50e3  # cross-range from the LOS


def test_summary_reports_counts_and_mean_nis():
    _, runs = _monte_carlo(ModelKind.POSITION, 12)
    steps, summary = runs[0]
    assert summary.n_steps == 12 and summary.nis_dof == 3
    assert summary.n_updates + summary.n_rejected + summary.counts.get("predicted", 0) == 12
    assert summary.mean_nis == pytest.approx(np.mean([s.nis for s in steps if s.status == "updated"]))
    np.testing.assert_array_equal(summary.final_x, steps[-1].x_post)


def test_rts_smoother_is_consistent_and_tighter():
    scn, runs = _monte_carlo(ModelKind.POSITION, 12)
    nees, shrink, first_shrink, err_f, err_s = [], [], [], [], []
    for steps, _ in runs:
        sm = rts_smooth(steps)
        e = sm.x - scn.x_true
        nees.append(np.einsum("ni,nij,nj->n", e, np.linalg.inv(sm.P), e))
        shrink.append(np.sqrt(np.einsum("nii->ni", sm.P)[:, :3]) / np.array([s.sigma_position_m for s in steps]))
        # principal position σ of the first state, smoothed / filtered (ascending: cross-range first)
        first_shrink.append(np.sqrt(np.linalg.eigvalsh(sm.P[0, :3, :3]) / np.linalg.eigvalsh(steps[0].P_post[:3, :3])))
        err_f.append(steps[0].x_post[:3] - scn.x_true[0, :3])
        err_s.append(e[0, :3])
    lo, hi = _band(6)
    avg = np.mean(nees, axis=0)
    assert np.mean((avg >= lo) & (avg <= hi)) >= 0.9, avg
    assert np.all(np.array(shrink) <= 1.0 + 1e-9)
    assert np.all(np.array(first_shrink)[:, :2] < 0.7)  # later frames pin the first state's cross-range
    assert np.sqrt(np.mean(np.square(err_s))) < np.sqrt(np.mean(np.square(err_f)))
    np.testing.assert_allclose(rts_smooth(runs[0][0]).x[-1], runs[0][0][-1].x_post)  # last state is unchanged


def test_outliers_are_gated_without_divergence():
    scn = _scenario(_irregular_times(120, 1200.0, seed=5), seed=5)
    rng = np.random.default_rng(42)
    meas, q_meas, outliers = measure_scenario(scn, rng, outlier_fraction=0.1, outlier_px=20.0, **NOISE)
    assert 6 <= outliers.sum() <= 20
    nav = NavFilter(_config(ModelKind.LOS_DIAMETER), MARS)  # default two-frame initialisation
    steps = _run(nav, scn, meas, q_meas)
    first_live = next(i for i, s in enumerate(steps) if s.has_state)
    outlier_steps = [s for s, o in zip(steps[first_live + 1:], outliers[first_live + 1:]) if o]
    assert all(s.status == "rejected" and s.code == "gated_nis" and s.gated for s in outlier_steps)
    good_rejected = sum(s.status == "rejected" for s, o in zip(steps, outliers) if not o)
    assert good_rejected <= 2
    summary = nav.summary()
    assert summary.reasons["gated_nis"] == len(outlier_steps) + good_rejected
    assert "NIS" in outlier_steps[0].reason and "χ²" in outlier_steps[0].reason
    nees = _nees(steps[first_live:], scn.x_true[first_live:])
    assert nees[-1] < chi2.ppf(0.999, 6)
    assert np.mean(nees < chi2.ppf(0.999, 6)) >= 0.98
    # without the gate the same data drives the filter off (so the gate is what keeps it consistent)
    ungated = NavFilter(_config(ModelKind.LOS_DIAMETER, gate_probability=1.0), MARS)
    nees_ungated = _nees(_run(ungated, scn, meas, q_meas)[first_live:], scn.x_true[first_live:])
    assert np.mean(nees_ungated > chi2.ppf(0.999, 6)) > 0.2


def test_six_hour_gap():
    """20-min frames for 12 h, then 3 h of frames without a measurement, 3 h without frames, then 6 h more."""
    before = -2 * 86400.0 + np.arange(0, 12 * 3600, 1200.0)
    blind = before[-1] + np.arange(1200.0, 3 * 3600 + 1, 1200.0)
    after = before[-1] + 6 * 3600.0 + 1200.0 + np.arange(0, 6 * 3600, 1200.0)
    scn = _scenario(np.r_[before, blind, after])
    n_b, n_blind = len(before), len(blind)
    nees_after, sig_ratio = [], []
    for k in range(10):
        rng = np.random.default_rng(200 + k)
        meas, q_meas, _ = measure_scenario(scn, rng, **NOISE)
        meas = meas[:n_b] + [None] * n_blind + meas[n_b + n_blind:]
        x0 = scn.x_true[0] + np.linalg.cholesky(P0) @ rng.normal(size=6)
        nav = NavFilter(_config(ModelKind.LOS_DIAMETER, Prior(int(scn.t_ns[0]), x0, P0)), MARS)
        steps = _run(nav, scn, meas, q_meas)
        assert [s.status for s in steps[n_b:n_b + n_blind]] == ["predicted"] * n_blind
        assert all(s.code == "no_measurement" for s in steps[n_b:n_b + n_blind])
        first_after = steps[n_b + n_blind]
        assert first_after.dt_s == pytest.approx(3 * 3600.0 + 1200.0)
        assert first_after.status == "updated"
        sig_ratio.append(np.trace(first_after.P_prior[:3, :3]) / np.trace(steps[n_b - 1].P_post[:3, :3]))
        nees_after.append(_nees(steps[n_b + n_blind:], scn.x_true[n_b + n_blind:]))
        assert nav.summary().reasons["no_measurement"] == n_blind
    assert min(sig_ratio) > 1.0  # the uncertainty grows over the gap
    lo, hi = _band(6, n_runs=10, p=0.99)
    avg = np.mean(nees_after, axis=0)
    assert np.mean((avg >= lo) & (avg <= hi)) >= 0.9, avg


@pytest.mark.parametrize("mode", [InitMode.TWO_FRAMES, InitMode.MEASUREMENT_PRIOR_VELOCITY])
def test_initialisation_from_measurements_is_consistent(mode):
    scn = _scenario(-2 * 86400.0 + np.arange(0.0, 4 * 3600.0, 3600.0))
    v_true = scn.x_true[0, 3:]
    nees = []
    for k in range(40):
        rng = np.random.default_rng(300 + k)
        meas, q_meas, _ = measure_scenario(scn, rng, **NOISE)
        v_prior = v_true + rng.normal(0.0, 500.0, 3)
        init = InitConfig(mode=mode, velocity_mps=tuple(v_prior), velocity_sigma_mps=500.0)
        nav = NavFilter(NavConfig(model=ModelKind.POSITION, init=init), MARS)
        steps = _run(nav, scn, meas, q_meas)
        k0 = 1 if mode is InitMode.TWO_FRAMES else 0
        assert [s.status for s in steps[:k0 + 1]] == ["waiting"] * k0 + ["initialised"]
        assert np.all(np.isnan(steps[0].x_post)) == (k0 == 1)
        nees.append(_nees(steps[k0:], scn.x_true[k0:]))
    lo, hi = _band(6, n_runs=40, p=0.99)
    avg = np.mean(nees, axis=0)
    assert np.all((avg >= lo) & (avg <= hi)), avg


def test_failed_and_missing_measurements_are_predict_only_steps():
    scn = _scenario(-2 * 86400.0 + np.arange(0.0, 5 * 3600.0, 3600.0))
    meas, q_meas, _ = measure_scenario(scn, np.random.default_rng(1), **NOISE)
    prior = Prior(int(scn.t_ns[0]), scn.x_true[0], P0)
    nav = NavFilter(_config(ModelKind.POSITION, prior), MARS)
    failed = Measurement.failure(int(scn.t_ns[2]), "du", Failure(FailureCode.TOO_FEW_POINTS, "only 3 limb points"))
    no_shape = Measurement(**{**meas[3].__dict__, "position_cam_m": np.full(3, np.nan)})
    steps = _run(nav, scn, [meas[0], None, failed, no_shape, meas[4]], q_meas)
    assert [s.status for s in steps] == ["updated", "predicted", "predicted", "predicted", "updated"]
    assert [s.code for s in steps[1:4]] == ["no_measurement", "measurement_too_few_points", "missing_position_cam_m"]
    assert "only 3 limb points" in steps[2].reason
    np.testing.assert_array_equal(steps[2].x_post, steps[2].x_prior)
    assert np.isnan(steps[1].nis) and np.isfinite(steps[4].nis)
    assert nav.summary().reasons == {"no_measurement": 1, "measurement_too_few_points": 1, "missing_position_cam_m": 1}


def test_misuse_raises():
    scn = _scenario(-2 * 86400.0 + np.arange(0.0, 3 * 3600.0, 3600.0))
    meas, q_meas, _ = measure_scenario(scn, np.random.default_rng(1), **NOISE)
    nav = NavFilter(_config(ModelKind.POSITION, Prior(int(scn.t_ns[0]), scn.x_true[0], P0)), MARS)
    nav.process(int(scn.t_ns[1]), meas[1], q_meas[1], CAM)
    with pytest.raises(ValueError, match="time went backwards"):
        nav.process(int(scn.t_ns[0]), meas[0], q_meas[0], CAM)
    with pytest.raises(ValueError, match="differs from frame time"):
        nav.process(int(scn.t_ns[2]), meas[1], q_meas[2], CAM)
    with pytest.raises(ValueError, match="q_inertial_from_cam"):
        nav.process(int(scn.t_ns[2]), meas[2], np.array([0.0, 0.0, 0.0, 2.0]), CAM)
    with pytest.raises(ValueError, match="gate_probability"):
        NavConfig(gate_probability=0.0)
    with pytest.raises(ValueError, match="needs a prior"):
        InitConfig(mode=InitMode.PRIOR)


def test_process_frame_equals_process_and_repeated_times_are_allowed():
    from opnav.frame import Frame

    scn = _scenario(-2 * 86400.0 + np.array([0.0, 3600.0, 3600.0, 7200.0]))
    meas, q_meas, _ = measure_scenario(scn, np.random.default_rng(2), **NOISE)
    prior = Prior(int(scn.t_ns[0]) + 1800 * 10**9, scn.x_true[0], P0)  # prior later than the first frame
    a = NavFilter(_config(ModelKind.LOS_DIAMETER, prior), MARS)
    b = NavFilter(_config(ModelKind.LOS_DIAMETER, prior), MARS)
    for i, (t, m, q) in enumerate(zip(scn.t_ns, meas, q_meas)):
        frame = Frame(i, int(t), np.zeros((4, 4), np.uint16), CAM, 0.01, q, scn.q_inertial_from_body, np.array([1.0, 0, 0]))
        sa = a.process_frame(frame, m)
        sb = b.process(int(t), m, q, CAM, q_inertial_from_body=scn.q_inertial_from_body)
        np.testing.assert_array_equal(sa.x_post, sb.x_post)
        assert sa.status == "updated"
    assert a.steps[0].dt_s == pytest.approx(-1800.0)  # predicted backwards from the prior
    assert a.steps[2].dt_s == 0.0 and np.array_equal(a.steps[2].stm, np.eye(6))
    assert np.trace(a.steps[2].P_post) < np.trace(a.steps[1].P_post)  # a second image at the same time still informs


def test_lost_filter_resets_after_consecutive_rejections_and_recovers():
    """A confidently wrong prior (1000 km off, 1 km σ) gates every frame; after 5 rejections the filter
    re-initialises from the measurements and becomes consistent again.  With the reset disabled it stays lost."""
    scn = _scenario(_irregular_times(40, 1800.0, seed=9), seed=9)
    meas, q_meas, _ = measure_scenario(scn, np.random.default_rng(8), **NOISE)
    bad = Prior(int(scn.t_ns[0]), scn.x_true[0] + np.r_[1e6, 0, 0, 0, 0, 0], np.diag([1e3**2] * 3 + [0.1**2] * 3))
    nav = NavFilter(_config(ModelKind.LOS_DIAMETER, bad), MARS)
    steps = _run(nav, scn, meas, q_meas)
    assert [s.code for s in steps[:5]] == ["gated_nis"] * 4 + ["gated_nis_reset"]
    assert steps[5].status == "initialised"
    assert nav.summary().reasons["gated_nis_reset"] == 1
    nees = _nees(steps[5:], scn.x_true[5:])
    assert np.mean(nees < chi2.ppf(0.999, 6)) >= 0.95 and nees[-1] < chi2.ppf(0.999, 6)
    sm = rts_smooth(steps)  # smoothing runs per segment and does not cross the reset
    np.testing.assert_array_equal(sm.x[4], steps[4].x_post)
    stuck = NavFilter(_config(ModelKind.LOS_DIAMETER, bad, max_consecutive_rejections=0), MARS)
    assert all(s.status == "rejected" for s in _run(stuck, scn, meas, q_meas))


def test_summary_without_step_history_is_identical():
    """keep_steps=False keeps no FilterStep, and the summary (running sums) equals the one with history,
    which in turn equals the statistics recomputed from the kept steps."""
    scn = _scenario(_irregular_times(12, 1200.0, seed=5), seed=5)
    meas, q_meas, outliers = measure_scenario(scn, np.random.default_rng(3), outlier_fraction=0.3, outlier_px=20.0, **NOISE)
    assert outliers[3:].any()
    meas = list(meas)
    meas[4] = None  # a predict-only step
    summaries = []
    for keep in (True, False):
        nav = NavFilter(_config(ModelKind.LOS_DIAMETER, Prior(int(scn.t_ns[0]), scn.x_true[0], P0)), MARS, keep_steps=keep)
        steps = _run(nav, scn, meas, q_meas)
        assert len(nav.steps) == (12 if keep else 0)
        summaries.append(nav.summary())
    full, lean = summaries
    for name in ("n_steps", "counts", "reasons", "n_updates", "n_rejected", "mean_nis", "nis_dof", "mean_nis_bounds", "final_t_ns"):
        assert getattr(full, name) == getattr(lean, name), name
    np.testing.assert_array_equal(full.final_x, lean.final_x)
    np.testing.assert_array_equal(full.final_P, lean.final_P)
    upd = [s for s in steps if s.status == "updated"]
    assert full.counts == {st: sum(s.status == st for s in steps) for st in {s.status for s in steps}}
    assert full.counts.get("rejected", 0) >= 1 and full.counts.get("predicted", 0) >= 1 and len(upd) >= 5
    assert full.mean_nis == pytest.approx(np.mean([s.nis for s in upd]), rel=1e-12)
    assert [s.index for s in steps] == list(range(12))
    np.testing.assert_array_equal(full.final_x, [s for s in steps if s.has_state][-1].x_post)


@lru_cache(maxsize=None)
def _bias_runs(bias_states, mode, n_runs=30, n_steps=15):
    """Runs with a constant common limb-offset bias in every measurement: the scenario and, per run,
    (steps, true bias b)."""
    scn = _scenario(_irregular_times(n_steps, 3600.0, seed=21))
    runs = []
    for k in range(n_runs):
        rng = np.random.default_rng(2000 + k)
        meas, q_meas, _ = measure_scenario(scn, rng, **NOISE)
        meas, b = _biased(meas, rng)
        if mode is InitMode.PRIOR:
            x0 = scn.x_true[0] + np.linalg.cholesky(P0) @ rng.normal(size=6)
            init = InitConfig(mode=InitMode.PRIOR, prior=Prior(int(scn.t_ns[0]), x0, P0))
        else:
            init = InitConfig(mode=mode)
        nav = NavFilter(NavConfig(model=ModelKind.POSITION, init=init, pole_inertial=POLE, limb_bias_states=bias_states), MARS)
        steps = _run(nav, scn, meas, q_meas)
        assert all(s.has_state for s in steps[1:])  # the two-frame start waits for the first frame only
        runs.append((steps, b))
    return scn, runs


def _bias_monte_carlo(bias_states, mode, n_runs=30):
    """Position NEES (runs, steps − 1; from the second frame on) of :func:`_bias_runs`."""
    scn, runs = _bias_runs(bias_states, mode, n_runs)
    return np.array([[(s.x_post[:3] - x[:3]) @ np.linalg.solve(s.P_post[:3, :3], s.x_post[:3] - x[:3])
                      for s, x in zip(steps[1:], scn.x_true[1:])] for steps, _ in runs])


def test_rts_smoother_with_bias_states_is_consistent_and_better():
    """RTS over the 9-state runs (constant common limb bias, 30 runs): the smoothed 9-state NEES
    (position, velocity and the bias against the true b) is inside its 95 % band, the smoothed
    position error (RMS over runs and steps) is below the filtered one, and so is the bias error in px (the unit states
    times the frames' offset σ)."""
    scn, runs = _bias_runs(True, InitMode.PRIOR)
    n_runs = len(runs)
    nees, err_f, err_s, b_f, b_s = [], [], [], [], []
    for steps, b in runs:
        sm = rts_smooth(steps)
        assert sm.x.shape == (len(steps), 9) and sm.P.shape == (len(steps), 9, 9)
        truth = np.hstack([scn.x_true, np.broadcast_to(b / BIAS_SIGMA_PX, (len(steps), 3))])  # unit bias states
        e = sm.x - truth
        nees.append(np.einsum("ni,nij,nj->n", e, np.linalg.inv(sm.P), e)[1:])
        err_s.append(e[1:, :3])
        err_f.append(np.array([s.x_post[:3] for s in steps[1:]]) - scn.x_true[1:, :3])
        b_s.append(e[1:, 6:] * BIAS_SIGMA_PX)
        b_f.append(np.array([s.x_post[6:] for s in steps[1:]]) * BIAS_SIGMA_PX - b)
    lo, hi = _band(9, n_runs)
    avg = np.mean(nees, axis=0)
    assert np.mean((avg >= lo) & (avg <= hi)) >= 0.9, avg
    assert lo <= avg.mean() <= hi, avg
    rms = lambda a: float(np.sqrt(np.mean(np.square(a))))  # noqa: E731
    assert rms(err_s) < rms(err_f), (rms(err_s), rms(err_f))
    assert rms(b_s) < rms(b_f), (rms(b_s), rms(b_f))


@pytest.mark.parametrize("mode", [InitMode.PRIOR, InitMode.TWO_FRAMES])
def test_bias_states_make_a_common_limb_bias_consistent(mode):
    n_runs = 30
    lo, hi = _band(3, n_runs)
    avg = _bias_monte_carlo(True, mode, n_runs).mean(axis=0)
    assert np.mean((avg >= lo) & (avg <= hi)) >= 0.9, avg
    assert lo <= avg.mean() <= hi, avg
    white = _bias_monte_carlo(False, mode, n_runs).mean(axis=0)  # 6 states, bias taken as white noise
    assert white[-5:].min() > hi and white.mean() > hi, white  # outside the 95 % band: inconsistent


def test_bias_states_off_is_the_six_state_filter_and_bias_state_shapes():
    scn = _scenario(_irregular_times(6, 3600.0, seed=5))
    meas, q_meas, _ = measure_scenario(scn, np.random.default_rng(7), **NOISE)
    six = _run(NavFilter(_config(ModelKind.POSITION), MARS), scn, meas, q_meas)
    nine = _run(NavFilter(_config(ModelKind.POSITION, limb_bias_states=True), MARS), scn, meas, q_meas)
    # no consider term in these measurements (σ_b = 0): the bias states stay at zero and change nothing
    for a, b in zip(six, nine):
        assert b.x_post.shape == (9,) and b.P_post.shape == (9, 9) and b.stm.shape == (9, 9)
        np.testing.assert_allclose(b.x_post[:6], a.x_post, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(b.P_post[:6, :6], a.P_post, rtol=1e-9, atol=1e-12)
        if b.has_state:
            np.testing.assert_array_equal(b.x_post[6:], 0.0)
    with pytest.raises(ValueError, match="limb_bias_tau_s"):
        NavConfig(limb_bias_states=True, limb_bias_tau_s=0.0)


def test_gauss_markov_bias_decays_with_its_time_constant():
    scn = _scenario(_irregular_times(8, 3600.0, seed=5))
    meas, q_meas, _ = measure_scenario(scn, np.random.default_rng(8), **NOISE)
    meas, _ = _biased(meas, np.random.default_rng(9))
    tau = 7200.0
    nav = NavFilter(_config(ModelKind.POSITION, limb_bias_states=True, limb_bias_tau_s=tau), MARS)
    steps = _run(nav, scn, meas, q_meas)
    for s in steps[2:]:
        decay = np.exp(-s.dt_s / tau)
        np.testing.assert_allclose(s.stm[6:, 6:], decay * np.eye(3), rtol=1e-12)
        np.testing.assert_allclose(s.Q[6:, 6:], np.eye(3) * (1 - decay**2), rtol=1e-12)  # unit bias states
        np.testing.assert_allclose(s.x_prior[6:], decay * steps[s.index - 1].x_post[6:], rtol=1e-12)


def _regime_switch_nees(n_runs=30, n_steps=15, switch=7):
    """Mean position NEES per step (from the second) over runs whose constant limb offset is drawn anew at step
    ``switch`` (another error source from then on), the measurements from there labelled by ``Measurement.offset_regime``."""
    scn = _scenario(_irregular_times(n_steps, 3600.0, seed=41))
    nees = []
    for k in range(n_runs):
        rng = np.random.default_rng(4000 + k)
        meas, q_meas, _ = measure_scenario(scn, rng, **NOISE)
        offsets = np.where(np.arange(n_steps)[:, None] < switch, BIAS_SIGMA_PX * rng.normal(size=3),
                           BIAS_SIGMA_PX * rng.normal(size=3))
        meas, _ = _biased(meas, rng, offsets)
        meas = [replace(m, offset_regime="fine albedo model") if i >= switch else m for i, m in enumerate(meas)]
        nav = NavFilter(_config(ModelKind.POSITION, limb_bias_states=True), MARS)
        steps = _run(nav, scn, meas, q_meas)
        nees.append([(s.x_post[:3] - x[:3]) @ np.linalg.solve(s.P_post[:3, :3], s.x_post[:3] - x[:3])
                     for s, x in zip(steps[1:], scn.x_true[1:])])
    return np.mean(nees, axis=0)


def test_bias_states_start_afresh_where_the_offsets_source_changes():
    """A constant limb offset that is drawn anew halfway (the limb-profile fit switching to its fine albedo model):
    with the switch labelled (``Measurement.offset_regime``) the bias states are drawn from their prior N(0, I) at that
    step (Φ = 0, Q = I, no correlation with the position left; elsewhere τ = inf holds them) and the position NEES over
    30 runs stays in its 95 % band."""
    scn = _scenario(_irregular_times(15, 3600.0, seed=41))
    meas, q_meas, _ = measure_scenario(scn, np.random.default_rng(5), **NOISE)
    meas, _ = _biased(meas, np.random.default_rng(6))
    meas = [replace(m, offset_regime="fine albedo model") if i >= 7 else m for i, m in enumerate(meas)]
    steps = _run(NavFilter(_config(ModelKind.POSITION, limb_bias_states=True), MARS), scn, meas, q_meas)
    s = steps[7]
    np.testing.assert_array_equal(s.stm[6:, 6:], 0.0)
    np.testing.assert_array_equal(s.x_prior[6:], 0.0)
    np.testing.assert_allclose(s.P_prior[6:, 6:], np.eye(3), atol=1e-15)
    np.testing.assert_allclose(s.P_prior[:6, 6:], 0.0, atol=1e-15)
    assert all(np.all(t.stm[6:, 6:] == np.eye(3)) for t in steps[2:] if t.index != 7)  # τ = inf elsewhere
    lo, hi = _band(3, 30)
    nees = _regime_switch_nees()
    assert lo <= nees.mean() <= hi and np.mean((nees >= lo) & (nees <= hi)) >= 0.8, nees


@lru_cache(maxsize=None)
def _constant_plus_markov_nees(model_fraction, n_runs=30, n_steps=15, f=0.5, tau_s=2000.0):
    """Mean position NEES per step (from the second) over runs whose offsets are constant + Gauss–Markov,
    filtered with constant fraction ``model_fraction`` (0: Gauss–Markov alone, same total σ and τ)."""
    scn = _scenario(_irregular_times(n_steps, 3600.0, seed=31))
    t_s = (scn.t_ns - scn.t_ns[0]) * 1e-9
    nees = []
    for k in range(n_runs):
        rng = np.random.default_rng(3000 + k)
        meas, q_meas, _ = measure_scenario(scn, rng, **NOISE)
        meas, _ = _biased(meas, rng, _constant_plus_markov(t_s, f, tau_s, rng))
        nav = NavFilter(NavConfig(model=ModelKind.POSITION, pole_inertial=POLE, limb_bias_states=True, limb_bias_tau_s=tau_s,
                                  limb_bias_constant_fraction=model_fraction), MARS)
        steps = _run(nav, scn, meas, q_meas)
        assert steps[-1].x_post.shape == ((12,) if model_fraction else (9,))
        nees.append([(s.x_post[:3] - x[:3]) @ np.linalg.solve(s.P_post[:3, :3], s.x_post[:3] - x[:3])
                     for s, x in zip(steps[1:], scn.x_true[1:])])
    return np.mean(nees, axis=0)


def test_constant_plus_gauss_markov_offsets_need_the_constant_states():
    """Offsets half constant, half Gauss–Markov (τ = 2,000 s at ~1 h cadence): the 12-state filter
    with f = 0.5 is consistent (position NEES in its 95 % band), Gauss–Markov alone with the same total
    σ and τ forgets the constant part and is overconfident."""
    lo, hi = _band(3, 30)
    avg = _constant_plus_markov_nees(0.5)
    assert np.mean((avg >= lo) & (avg <= hi)) >= 0.9 and lo <= avg.mean() <= hi, avg
    gm = _constant_plus_markov_nees(0.0)
    assert gm[-5:].mean() > hi, gm
    with pytest.raises(ValueError, match="limb_bias_constant_fraction"):
        NavConfig(limb_bias_states=True, limb_bias_constant_fraction=1.0)


def _steps(P_post, P_prior, stm, status="updated"):
    """FilterSteps (6 states) with the given covariances and transitions, all else NaN."""
    nan, n = np.full(3, np.nan), P_post[0].shape[0]
    return [FilterStep(k, k, status if k else "initialised", "", "", "position", 1.0, np.zeros(n), Pm, np.zeros(n), P, F,
                       np.zeros((n, n)), nan, nan, nan, np.full((3, 3), np.nan), np.nan, np.nan, False)
            for k, (P, Pm, F) in enumerate(zip(P_post, P_prior, stm))]  # fmt: skip


@pytest.mark.parametrize("a", [0.0, 0.6, 0.9])
def test_nees_band_matches_the_analytic_ar1_variance(a):
    """Stationary P = I, Φ = a I, P⁻ = I: e_k = a e_{k−1} + √(1 − a²) u (eq. B1), so the mean of n position
    NEES values |e_k|² has mean 3 and variance (6/n²) Σ_jk a^{2|j−k|}; a = 0 gives the χ² band."""
    n, eye = 40, np.eye(6)
    band = nees_band(_steps([eye] * n, [eye] * n, [a * eye] * n), draws=20000, seed=1)
    lags = np.abs(np.subtract.outer(np.arange(n), np.arange(n)))
    var = 6.0 / n**2 * np.sum(a ** (2.0 * lags))
    assert band.effective_steps == pytest.approx(6.0 / var, rel=0.05)
    assert band.median == pytest.approx(3.0, abs=3 * np.sqrt(var) / 10)
    if a == 0.0:
        np.testing.assert_allclose([band.lower, band.upper], _band(3, n), rtol=0.03)


def test_nees_band_of_a_frozen_error_is_the_single_chi2():
    """No update and no process noise (P = P⁻ = Φ P Φᵀ, Φ = I): one error repeated n times, so the mean
    NEES is one χ²₃ draw whatever n."""
    P, eye = np.diag([4.0, 1.0, 9.0, 1.0, 1.0, 1.0]), np.eye(6)
    band = nees_band(_steps([P] * 25, [P] * 25, [eye] * 25), draws=20000, seed=2)
    np.testing.assert_allclose([band.lower, band.upper], chi2.ppf([0.025, 0.975], 3), rtol=0.05)
    assert band.effective_steps == pytest.approx(1.0, rel=0.05)


def test_nees_band_covers_the_monte_carlo_spread_of_one_runs_mean_nees():
    """The 30 runs with a constant common limb bias (9 states): the spread of each run's mean NEES is
    far wider than the χ² band of independent steps, and the band of eq. (B1) from one run's own
    records predicts it — its variance within a factor 2 of the runs' and ≥ 26 of 30 runs inside."""
    scn, runs = _bias_runs(True, InitMode.PRIOR)
    means = np.array([np.mean([(s.x_post[:3] - x[:3]) @ np.linalg.solve(s.P_post[:3, :3], s.x_post[:3] - x[:3])
                               for s, x in zip(steps, scn.x_true)]) for steps, _ in runs])  # fmt: skip
    band = nees_band(runs[0][0], draws=4000, seed=3)
    assert band.n_steps == len(scn.t_ns)
    lo, hi = _band(3, band.n_steps)
    assert band.lower < lo and band.upper > hi and band.effective_steps < 0.5 * band.n_steps
    assert 0.5 < np.var(means) / (6.0 / band.effective_steps) < 2.0, (np.var(means), band)
    assert np.sum((means >= band.lower) & (means <= band.upper)) >= 26, (means, band)


def test_bias_states_follow_each_frames_offset_sigma():
    """The offset σ falls 4× along the pass (a small disk's offsets early, a large disk's late, as on the flyby) and
    the offsets are that σ times a Gauss–Markov sequence: with the states in units of each frame's offset covariance the
    position NEES is inside its 95 % band, and the last position variance is below the last frame's own fix (median
    over runs; a bias state carrying the early frames' σ in pixels kept it 4.4× larger, with NEES 1.2)."""
    n_steps, n_runs, tau = 15, 30, 7000.0
    scn = _scenario(_irregular_times(n_steps, 3600.0, seed=41))
    t_s = (scn.t_ns - scn.t_ns[0]) * 1e-9
    sigmas = BIAS_SIGMA_PX * np.geomspace(1.0, 0.25, n_steps)[:, None]
    lo, hi = _band(3, n_runs)
    nees, ratio = [], []
    for k in range(n_runs):
        rng = np.random.default_rng(5000 + k)
        meas, q_meas, _ = measure_scenario(scn, rng, **NOISE)
        unit = _constant_plus_markov(t_s, 0.0, tau, rng) / BIAS_SIGMA_PX
        meas, _ = _biased(meas, rng, sigmas * unit, sigmas=sigmas)
        steps = _run(NavFilter(_config(ModelKind.POSITION, limb_bias_states=True, limb_bias_tau_s=tau), MARS), scn, meas, q_meas)
        nees.append([(s.x_post[:3] - x[:3]) @ np.linalg.solve(s.P_post[:3, :3], s.x_post[:3] - x[:3])
                     for s, x in zip(steps[2:], scn.x_true[2:])])
        ratio.append(np.trace(steps[-1].P_post[:3, :3]) / np.trace(meas[-1].position_cov_cam_m2))
    avg = np.mean(nees, axis=0)
    assert lo <= avg.mean() <= hi and np.mean((avg >= lo) & (avg <= hi)) >= 0.8, avg
    assert np.median(ratio) < 0.8, ratio


def test_the_step_by_step_recorder_gives_the_band_of_the_kept_steps():
    """``NeesBandRecorder`` fed each step as it comes (a filter that keeps no history) gives exactly ``nees_band`` of
    the same steps, and refuses a run without a state."""
    from filter.nees_band import NeesBandRecorder

    scn, runs = _bias_runs(True, InitMode.PRIOR)
    steps = runs[0][0]
    recorder = NeesBandRecorder(draws=2000, seed=4)
    for s in steps:
        recorder.add(s)
    assert recorder.band() == nees_band(steps, draws=2000, seed=4) and recorder.n_steps == len(steps)
    with pytest.raises(ValueError, match="no step carries a state"):
        NeesBandRecorder().band()
