"""``opnav calibrate-bias``: the innovation likelihood of the bias model recovers a known (τ, f), and the command runs on
datasets with clear errors for bad input."""

import numpy as np
import pytest
from bias_fixtures import biased, constant_plus_markov
from replay_fixtures import make_dataset
from scipy.spatial.transform import Rotation

from filter.ekf import NavConfig
from filter.models import ModelKind
from filter.synthetic import flyby_scenario, measure_scenario
from opnav.bodies import get_body
from opnav.camera import Camera
from replay.bias_calibration import FrameRecord, MeasuredSequence, calibrate
from replay.cli import main

MARS = get_body("Mars")
CAM = Camera.from_fov(np.radians(20.0), 1024)
Q_BODY = Rotation.from_euler("x", 25.2, degrees=True).as_quat()


def _sequences(n_runs: int, f: float, tau_s: float) -> list[MeasuredSequence]:
    """Flybys (15 frames, ~1 h cadence) whose horizon fixes carry offsets that are a constant part f of their
    variance plus a Gauss–Markov part with time constant τ (``bias_fixtures``)."""
    rng0 = np.random.default_rng(3)
    t = -2 * 86400.0 + np.r_[0.0, np.cumsum(np.round(3600.0 * rng0.uniform(0.75, 1.25, 14)))]
    scn = flyby_scenario(MARS, CAM, t, v_inf_mps=3000.0, periapsis_m=MARS.mean_radius_m + 2000e3,
                         plane=Rotation.from_euler("x", 30.0, degrees=True), q_inertial_from_body=Q_BODY,
                         pointing_offset_rad=np.radians(2.0), seed=0)
    config = NavConfig(model=ModelKind.POSITION, pole_inertial=tuple(Rotation.from_quat(Q_BODY).apply([0.0, 0.0, 1.0])),
                       limb_bias_states=True)
    out = []
    for k in range(n_runs):
        rng = np.random.default_rng(700 + k)
        meas, q_meas, _ = measure_scenario(scn, rng, centroid_sigma_px=0.1, radius_sigma_px=0.1)
        meas, _ = biased(meas, rng, constant_plus_markov(t - t[0], f, tau_s, rng))
        frames = tuple(FrameRecord(int(tk), q, Q_BODY, CAM, m, x[:3]) for tk, q, m, x in zip(scn.t_ns, q_meas, meas, scn.x_true))
        out.append(MeasuredSequence(f"run{k}", frames, MARS, config))
    return out


def test_the_innovation_likelihood_recovers_the_offsets_tau_and_constant_fraction():
    """40 sequences (~1 h cadence) with half of the offset variance constant and the rest Gauss–Markov with τ = 7,200 s:
    of a grid of τ (1,800 s … ∞) and f (0 … 0.8) the likelihood ranks (7,200 s, 0.5) first, with a margin, and its mean
    position NEES is nearer 3 than that of the Gauss–Markov-only model with the same τ (f = 0)."""
    scores = calibrate(_sequences(40, 0.5, 7200.0), (1800.0, 7200.0, 28800.0, float("inf")), (0.0, 0.25, 0.5, 0.8))
    best, second = scores[:2]
    assert (best.tau_s, best.constant_fraction) == (7200.0, 0.5), [(s.tau_s, s.constant_fraction) for s in scores[:4]]
    assert second.neg_log_likelihood - best.neg_log_likelihood > 10.0
    assert best.n_updates >= 40 * 12 and len(best.mean_nees) == 40
    gm_only = next(s for s in scores if (s.tau_s, s.constant_fraction) == (7200.0, 0.0))
    assert abs(np.mean(best.mean_nees) - 3.0) < abs(np.mean(gm_only.mean_nees) - 3.0)


def test_calibrate_bias_command_prints_the_table_and_the_replay_flags(tmp_path, capsys):
    path = make_dataset(tmp_path / "small.mcap", 4)
    rc = main(["calibrate-bias", str(path), "--taus", "2000", "inf", "--fractions", "0", "0.5"])
    out = capsys.readouterr().out
    assert rc == 0
    rows = [line for line in out.splitlines() if line.startswith("| ") and not line.startswith("| τ")]
    assert len(rows) == 4 and all(line.count("|") == 7 for line in rows), out
    assert "best: opnav replay DATASET --bias-tau " in out and "--bias-constant-fraction" in out


@pytest.mark.parametrize("argv, message", [
    (["--fractions", "1.0"], "--fractions in [0, 1)"),
    (["--taus", "0"], "--taus must be > 0"),
])
def test_calibrate_bias_rejects_bad_grids(tmp_path, capsys, argv, message):
    assert main(["calibrate-bias", str(tmp_path / "none.mcap"), *argv]) == 2
    assert message in capsys.readouterr().err


def test_calibrate_bias_names_an_unreadable_dataset(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file")
    assert main(["calibrate-bias", str(bad)]) == 2
    assert str(bad) in capsys.readouterr().err
