"""Monte Carlo studies (ensemble NEES bounds, determinism across worker counts, failed runs) and the
replay report against the simulator's Cramér–Rao bound."""

from __future__ import annotations

import json
import re
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from opnav.frame import Frame
from opnav.mcap_format import DatasetReader, write_dataset
from opnav.sim.scenario import parse_scenario
from opnav.sim.simulator import simulate

from replay.cli import main
from replay.harness import FRAME_COLUMNS, read_frame_values
from replay.montecarlo import RunResult, StudyOptions, ensemble, nees_bounds, run_study, study_metrics, write_study
from replay.replay_cmd import ReplayOptions, replay_dataset

from replay_fixtures import rrd_column, small_scenario_text

FX = 875.0


def _tiny_text(n_frames: int = 3) -> str:
    """default.toml at 128² (body ~20 px radius), ``n_frames`` frames, the per-pixel signal of the full-size camera."""
    text = small_scenario_text(n_frames, width=128, fx=FX)
    return re.sub(r"(?m)^exposure_s = \S+", f"exposure_s = {1.6e-4 * (FX / 3500.0) ** 2!r}", text)


@pytest.fixture(scope="module")
def tiny_toml(tmp_path_factory):
    path = tmp_path_factory.mktemp("mc") / "tiny.toml"
    path.write_text(_tiny_text(), encoding="utf-8")
    return path


def _run(run: int, index, nees, err, sig, *, ok: bool = True, center=None) -> RunResult:
    index = np.asarray(index, dtype=np.int64)
    n = index.size
    center = np.full((n, 2), 0.1) if center is None else np.asarray(center, float).reshape(n, 2)
    return RunResult(run, 100 + run, ok, "" if ok else "broken", index, np.asarray(err, float).reshape(n, 3),
                     np.asarray(sig, float).reshape(n, 3), np.asarray(nees, float), np.full(n, 1e8), center,
                     np.full(n, 0.01), None)  # fmt: skip


def test_nees_bounds_are_the_chi_square_quantiles_of_the_run_average():
    for n in (1, 3, 20, 50):
        lo, hi = nees_bounds(n)
        assert lo == pytest.approx(chi2.ppf(0.025, 3 * n) / n, rel=1e-12)
        assert hi == pytest.approx(chi2.ppf(0.975, 3 * n) / n, rel=1e-12)
    # what the bounds mean: the run-average NEES of a consistent filter (e ~ N(0, P)) falls inside 95 % of the time
    rng = np.random.default_rng(7)
    n_runs, trials = 20, 4000
    L = np.linalg.cholesky(np.array([[4.0, 1.0, 0.0], [1.0, 2.0, 0.5], [0.0, 0.5, 1.0]]))
    e = rng.standard_normal((trials, n_runs, 3)) @ L.T
    P_inv = np.linalg.inv(L @ L.T)
    avg = np.einsum("tri,ij,trj->tr", e, P_inv, e).mean(axis=1)
    lo, hi = nees_bounds(n_runs)
    inside = np.mean((avg >= lo) & (avg <= hi))
    assert 0.94 < inside < 0.96, inside
    with pytest.raises(ValueError, match="n_runs"):
        nees_bounds(0)


def test_ensemble_averages_over_the_runs_that_have_an_estimate():
    # run 1 has no estimate at frame 0 and misses frame 2; run 2 failed and must not count
    a = _run(0, [0, 1, 2], [2.0, 3.0, 4.0], [[1, 2, 3], [2, 2, 2], [1, 1, 1]], [[1, 1, 1], [2, 2, 2], [1, 1, 1]],
             center=[[0.1, 0.0], [0.3, 0.2], [0.1, 0.1]])
    b = _run(1, [0, 1], [np.nan, 5.0], [[np.nan] * 3, [0, 0, 4]], [[np.nan] * 3, [4, 4, 4]], center=[[0.3, 0.0], [0.1, 0.2]])
    c = _run(2, [0, 1, 2], [100.0] * 3, np.full((3, 3), 9.0), np.ones((3, 3)), ok=False)
    ens = ensemble([a, b, c])
    np.testing.assert_array_equal(ens.index, [0, 1, 2])
    np.testing.assert_array_equal(ens.n_runs, [1, 2, 1])
    np.testing.assert_allclose(ens.mean_nees, [2.0, 4.0, 4.0])
    for k, m in enumerate(ens.n_runs):
        assert ens.lower95[k] == pytest.approx(chi2.ppf(0.025, 3 * m) / m)
        assert ens.upper95[k] == pytest.approx(chi2.ppf(0.975, 3 * m) / m)
    np.testing.assert_allclose(ens.error_rms_m[1], np.sqrt([2.0, 2.0, 10.0]))
    np.testing.assert_allclose(ens.mean_sigma_m[1], [3.0, 3.0, 3.0])
    # centre: bias = mean over runs, scatter = √(Σ‖e − bias‖² / (M − 1)), NaN with one run
    np.testing.assert_allclose(ens.center_bias_px[:2], [[0.2, 0.0], [0.2, 0.2]])
    np.testing.assert_allclose(ens.center_scatter_px[:2], [np.sqrt(0.02), np.sqrt(0.02)])
    assert np.isnan(ens.center_scatter_px[2])
    m = study_metrics([a, b, c], scenario="hand-made", seed=100, options=StudyOptions())
    assert m["runs"] == {"total": 3, "ok": 2, "failed": [{"run": 2, "seed": 102, "reason": "broken"}]}
    fin = m["ensemble"]["final"]  # finals: run 0 at frame 2 (e = 1, σ = 1), run 1 at frame 1 (e = (0, 0, 4), σ = 4)
    assert fin["error_rms_m"] == pytest.approx({"along": np.sqrt(0.5), "cross1": np.sqrt(0.5), "cross2": np.sqrt(8.5)})
    assert fin["fraction_inside_3sigma"] == {"along": 1.0, "cross1": 1.0, "cross2": 1.0, "all": 1.0}
    assert m["ensemble"]["nees"]["lower95"] == pytest.approx(chi2.ppf(0.025, 6) / 2)
    assert m["ensemble"]["center_scatter_over_crlb"]["median"] == pytest.approx(np.sqrt(0.02) / 0.01)
    assert m["ensemble"]["nees"]["fraction_of_steps_inside95"] == pytest.approx(
        np.mean([(lo <= x <= hi) for x, lo, hi in zip(ens.mean_nees, ens.lower95, ens.upper95)]))


def test_study_is_reproducible_whatever_the_number_of_workers(tiny_toml, tmp_path):
    options = StudyOptions(keep_datasets=True)
    serial = run_study(tiny_toml, runs=3, seed=5, options=options, out_dir=tmp_path / "w1", workers=1)
    parallel = run_study(tiny_toml, runs=3, seed=5, options=options, out_dir=tmp_path / "w2", workers=2)
    assert [r.run for r in parallel] == [0, 1, 2] and all(r.ok for r in serial + parallel), [r.reason for r in serial + parallel]
    write_study(serial, tmp_path / "w1", scenario="tiny", seed=5, options=options, wall_s=1.0)
    write_study(parallel, tmp_path / "w2", scenario="tiny", seed=5, options=options, wall_s=2.0)
    assert (tmp_path / "w1" / "metrics.json").read_bytes() == (tmp_path / "w2" / "metrics.json").read_bytes()
    metrics = json.loads((tmp_path / "w1" / "metrics.json").read_text())
    assert [r["seed"] for r in metrics["per_run"]] == [5, 6, 7]
    assert len({r["final_error_m"] for r in metrics["per_run"]}) == 3  # the noise differs between runs
    # ... but the trajectory is the scenario's: same truth, different images
    f0 = list(DatasetReader(tmp_path / "w1" / "runs" / "run_000.mcap"))
    f1 = list(DatasetReader(tmp_path / "w2" / "runs" / "run_001.mcap"))
    assert all(np.array_equal(a.truth.position_m, b.truth.position_m) for a, b in zip(f0, f1))
    assert not np.array_equal(f0[0].image, f1[0].image)
    assert not np.array_equal(f0[0].q_inertial_from_cam, f1[0].q_inertial_from_cam)
    for name in ("montecarlo.md", "errors.png", "nees.png", "runs/run_002/frames.csv"):
        assert (tmp_path / "w2" / name).stat().st_size > 0, name
    md = (tmp_path / "w2" / "montecarlo.md").read_text()
    assert "95 % bounds for 3 runs" in md and "| 2 | 7 | ok |" in md
    # the plots' time axis is the replay's: seconds since the first frame, the scenario's cadence apart
    cadence = float(re.search(r"(?m)^cadence_s = (\S+)", _tiny_text()).group(1))
    np.testing.assert_allclose(ensemble(serial).time_s, cadence * ensemble(serial).index, rtol=1e-12)


def test_run_datasets_are_deleted_unless_kept(tiny_toml, tmp_path):
    """``opnav montecarlo`` keeps no run's MCAP (≈ 34 MB each for the default scenario) unless --keep-datasets."""
    (run,) = run_study(tiny_toml, runs=1, seed=5, options=StudyOptions(), out_dir=tmp_path, workers=1)
    assert run.ok, run.reason
    assert not list((tmp_path / "runs").glob("*.mcap")) and (tmp_path / "runs" / "run_000" / "frames.csv").exists()


def test_a_run_without_an_estimate_is_reported_with_its_reason(tmp_path):
    dark = re.sub(r"(?m)^albedo = .*$", "albedo = 0.0", _tiny_text(2))  # nothing to see: no measurement, no estimate
    path = tmp_path / "dark.toml"
    path.write_text(dark, encoding="utf-8")
    code = main(["montecarlo", str(path), "--runs", "1", "--workers", "1", "--out", str(tmp_path / "out"), "--no-progress"])
    assert code == 1
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["runs"]["ok"] == 0 and metrics["ensemble"] is None
    (failed,) = metrics["runs"]["failed"]
    assert failed["run"] == 0 and failed["reason"].startswith("no filter estimate (0 of 2 frames measured")
    assert "failed: no filter estimate" in (tmp_path / "out" / "montecarlo.md").read_text()
    assert main(["montecarlo", str(path), "--runs", "0", "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    assert main(["montecarlo", str(path), "--runs", "1", "--method", "nope", "--out", str(tmp_path / "x"), "--no-progress"]) == 2


def test_report_scores_the_centre_against_the_crlb_of_the_truth(tmp_path):
    info, frames = simulate(parse_scenario(_tiny_text(3), source="tiny"))
    frames = list(frames)
    with_bound = tmp_path / "b.mcap"
    write_dataset(with_bound, info, frames)
    out = replay_dataset(with_bound, ReplayOptions(), rrd=tmp_path / "b.rrd", report_dir=tmp_path / "rb", progress=False)
    m = out.metrics
    # independent: bound from the dataset's truth, error from the frames.csv estimate and the truth centre
    truth = {f.index: f.truth for f in DatasetReader(with_bound)}
    col = {n: i for i, n in enumerate(FRAME_COLUMNS)}
    ratios, sigmas = [], []
    for v in read_frame_values(tmp_path / "rb" / "frames.csv"):
        if v[col["status"]] not in ("measured", "gated"):
            continue
        t = truth[v[col["index"]]]
        sigma = np.sqrt(np.trace(t.crlb_center_cov_px2))
        err = np.hypot(v[col["center_u_px"]] - t.center_px[0], v[col["center_v_px"]] - t.center_px[1])
        ratios.append(err / sigma)
        sigmas.append(sigma)
    assert len(ratios) >= 2
    assert m["center_crlb_px"]["rms"] == pytest.approx(np.sqrt(np.mean(np.square(sigmas))), rel=1e-12)
    assert m["center_error_over_crlb"]["median"] == pytest.approx(np.median(ratios), rel=1e-9)
    assert m["center_error_over_crlb"]["rms"] == pytest.approx(np.sqrt(np.mean(np.square(ratios))), rel=1e-9)
    assert m["radius_error_over_crlb"]["n"] == len(ratios) and m["radius_error_over_crlb"]["rms"] > 0
    report = (tmp_path / "rb" / "report.md").read_text()
    assert f"| {m['center_error_over_crlb']['median']:.3g} | {m['center_error_over_crlb']['rms']:.3g} |" in report
    assert (tmp_path / "rb" / "crlb.png").stat().st_size > 0
    logged = rrd_column(tmp_path / "b.rrd", "/errors/center/crlb", "Scalars:scalars")
    for index, value in logged.items():
        assert value.as_py() == [pytest.approx(np.sqrt(np.trace(truth[index].crlb_center_cov_px2)), rel=1e-12)]
    assert len(logged) == len(truth)

    # the same frames without the bound (an older file): n/a, no crash, no CRLB plot
    old = [Frame(**{**f.__dict__, "truth": replace(f.truth, crlb_center_cov_px2=None, crlb_radius_sigma_px=None)}) for f in frames]
    write_dataset(tmp_path / "o.mcap", info, old)
    m = replay_dataset(tmp_path / "o.mcap", ReplayOptions(), rrd=tmp_path / "o.rrd", report_dir=tmp_path / "ro", progress=False).metrics
    assert m["center_crlb_px"] == {"rms": None, "n": 0}
    assert m["center_error_over_crlb"] == {"median": None, "rms": None, "n": 0}
    assert m["center_error_px"]["n"] >= 2  # every other key still there
    assert "| centre ‖Δ(u,v)‖, px | n/a | n/a | n/a | 0 |" in (tmp_path / "ro" / "report.md").read_text()
    assert not (tmp_path / "ro" / "crlb.png").exists()
    assert rrd_column(tmp_path / "o.rrd", "/errors/center/crlb", "Scalars:scalars") == {}
