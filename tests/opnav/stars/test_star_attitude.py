"""Star identification and attitude: exact on noise-free centroids, covariance against Monte Carlo
scatter, failure values for a wrong prior or too few stars, the dataset's catalogue, and replay
with ``--attitude stars``.

Truth: centroids are the analytic pinhole projections of catalogue directions through a known
attitude (no image, so the solve alone is tested), except in the replay test, which renders a
small dataset and compares with the simulator's true attitude.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from opnav.camera import Camera
from opnav.frame import DatasetInfo
from opnav.mcap_format import DatasetReader, write_dataset
from opnav.sim.scenario import parse_scenario
from opnav.sim.simulator import dataset_info, plan_simulation, simulate
from opnav.stars.attitude import StarIdOptions, attitude_error_rad, star_attitude
from opnav.stars.catalog import StarCatalog, dataset_catalog
from opnav.sim.starfield import random_catalog
from opnav.failure import Failure, FailureCode

from replay.cli import main
from replay.replay_cmd import ReplayOptions, replay_dataset
from replay.stages import build_pipeline
from replay_fixtures import rrd_column, rrd_entities, small_scenario_text

CAMERA = Camera(3500.0, 3500.0, 511.5, 511.5, 1024, 1024)  # datasets/default.toml's camera
SIGMA_PRIOR = 2e-5
PRIOR_COV = np.eye(3) * SIGMA_PRIOR**2


@pytest.fixture(scope="module")
def catalog() -> StarCatalog:
    dirs, mags = random_catalog(4000, seed=1, mag_min=-7.0, mag_max=-3.0)
    return StarCatalog(dirs, mags, "test sky")


def _truth_centroids(catalog: StarCatalog, R_inertial_from_cam: Rotation, camera: Camera = CAMERA):
    """Exact pinhole centroids (N, 2) of the catalogue stars in the field and their catalogue rows."""
    b = R_inertial_from_cam.inv().apply(catalog.dir_inertial)
    rows = np.flatnonzero(b[:, 2] > 0)
    uv = camera.project(b[rows])
    inside = camera.in_image(uv)
    return uv[inside], rows[inside]


def _prior(R_true: Rotation, rng: np.random.Generator, sigma: float = SIGMA_PRIOR) -> np.ndarray:
    return (R_true * Rotation.from_rotvec(rng.normal(size=3) * sigma)).as_quat()


def test_noise_free_truth_centroids_give_the_exact_attitude(catalog):
    rng = np.random.default_rng(11)
    for seed in range(3):
        R_true = Rotation.random(random_state=seed)
        uv, rows = _truth_centroids(catalog, R_true)
        order = rng.permutation(len(uv))  # detections come in any order
        cov = np.tile(np.eye(2) * 0.05**2, (len(uv), 1, 1))
        result = star_attitude(CAMERA, catalog, uv[order], cov, _prior(R_true, rng), PRIOR_COV)
        assert result, result.reason
        assert result.n_matched == len(uv) >= 10
        assert np.array_equal(result.catalog_index, rows[order][result.detection_index])
        assert np.max(np.abs(attitude_error_rad(result.q_inertial_from_cam, R_true.as_quat()))) < 1e-9
        assert np.max(np.abs(result.residuals_px)) < 1e-6


def test_distorted_camera_centroids_on_the_raw_image_give_the_exact_attitude(catalog):
    camera = Camera(3500.0, 3490.0, 515.0, 508.0, 1024, 1024, dist=(-0.12, 0.03, 2e-4, -1e-4, 0.0))
    rng = np.random.default_rng(12)
    R_true = Rotation.random(random_state=21)
    uv, rows = _truth_centroids(catalog, R_true, camera)  # Camera.project applies the distortion
    b = R_true.inv().apply(catalog.dir_inertial[rows])
    ideal_shift = np.max(np.linalg.norm(uv - (b / b[:, 2:3] @ camera.K.T)[:, :2], axis=1))
    cov = np.tile(np.eye(2) * 0.05**2, (len(uv), 1, 1))
    result = star_attitude(camera, catalog, uv, cov, _prior(R_true, rng), PRIOR_COV)
    assert result and result.n_matched == len(uv)
    assert np.max(np.abs(attitude_error_rad(result.q_inertial_from_cam, R_true.as_quat()))) < 1e-9
    assert ideal_shift > 1.0  # the distortion is large enough to break the identification if it were ignored


def test_covariance_matches_the_scatter_over_seeds(catalog):
    """Per-star anisotropic centroid noise; eq. (3)'s σ per camera axis within 20 % of 400 draws' scatter."""
    rng = np.random.default_rng(5)
    R_true = Rotation.random(random_state=7)
    uv, _ = _truth_centroids(catalog, R_true)
    n = len(uv)
    sig = rng.uniform(0.03, 0.3, size=(n, 2))  # σu, σv per star, px
    rho = rng.uniform(-0.5, 0.5, size=n)
    cov = np.empty((n, 2, 2))
    cov[:, 0, 0], cov[:, 1, 1] = sig[:, 0] ** 2, sig[:, 1] ** 2
    cov[:, 0, 1] = cov[:, 1, 0] = rho * sig[:, 0] * sig[:, 1]
    L = np.linalg.cholesky(cov)
    errors, covs = [], []
    for _ in range(400):
        noisy = uv + np.einsum("nij,nj->ni", L, rng.normal(size=(n, 2)))
        result = star_attitude(CAMERA, catalog, noisy, cov, _prior(R_true, rng), PRIOR_COV)
        assert result, result.reason
        errors.append(attitude_error_rad(result.q_inertial_from_cam, R_true.as_quat()))
        covs.append(result.cov_rad2)
    errors = np.array(errors)
    predicted = np.sqrt(np.diag(np.mean(covs, axis=0)))
    measured = errors.std(axis=0)
    assert np.all(np.abs(measured / predicted - 1.0) < 0.2), (measured, predicted)
    assert np.all(np.abs(errors.mean(axis=0)) < 4.0 * predicted / np.sqrt(len(errors)))
    assert predicted[2] > 3.0 * predicted[0]  # roll about the boresight is the weak axis of a narrow field


def test_a_prior_outside_the_gate_fails_instead_of_answering(catalog):
    rng = np.random.default_rng(3)
    R_true = Rotation.random(random_state=1)
    uv, _ = _truth_centroids(catalog, R_true)
    cov = np.tile(np.eye(2) * 0.05**2, (len(uv), 1, 1))
    wrong = (R_true * Rotation.from_rotvec([1e-3, -5e-4, 0.0])).as_quat()  # ≈ 4 px off, 50σ of the prior
    result = star_attitude(CAMERA, catalog, uv + rng.normal(size=uv.shape) * 0.05, cov, wrong, PRIOR_COV)
    assert not result and result.status == "too_few_matches"
    assert np.all(np.isnan(result.q_inertial_from_cam)) and np.all(np.isnan(result.cov_rad2))
    # the same prior with a σ that covers it identifies and solves
    wide = star_attitude(CAMERA, catalog, uv, cov, wrong, np.eye(3) * 1e-3**2)
    assert wide and np.max(np.abs(attitude_error_rad(wide.q_inertial_from_cam, R_true.as_quat()))) < 1e-9


def test_too_few_stars_is_a_status(catalog):
    rng = np.random.default_rng(4)
    R_true = Rotation.random(random_state=2)
    uv, _ = _truth_centroids(catalog, R_true)
    cov = np.tile(np.eye(2) * 0.05**2, (2, 1, 1))
    result = star_attitude(CAMERA, catalog, uv[:2], cov, _prior(R_true, rng), PRIOR_COV)
    assert not result and result.status == "too_few_stars" and result.n_detected == 2
    none = star_attitude(CAMERA, catalog, np.zeros((0, 2)), np.zeros((0, 2, 2)), _prior(R_true, rng), PRIOR_COV)
    assert none.status == "too_few_stars" and none.n_matched == 0
    # enough detections but only two catalogue stars bright enough to be predicted
    mags = np.sort(catalog.magnitude[_truth_centroids(catalog, R_true)[1]])
    dim = StarIdOptions(mag_limit=float(mags[1]))
    cov_all = np.tile(np.eye(2) * 0.05**2, (len(uv), 1, 1))
    limited = star_attitude(CAMERA, catalog, uv, cov_all, _prior(R_true, rng), PRIOR_COV, options=dim)
    assert limited.status == "too_few_stars" and limited.n_predicted == 2


def test_ambiguous_pairs_are_dropped_and_false_detections_ignored(catalog):
    rng = np.random.default_rng(9)
    R_true = Rotation.random(random_state=4)
    uv, rows = _truth_centroids(catalog, R_true)
    extra = np.vstack([uv[0] + [0.05, 0.0], rng.uniform(0, 1023, size=(30, 2))])  # a twin of star 0 and clutter
    det = np.vstack([uv, extra])
    cov = np.tile(np.eye(2) * 0.05**2, (len(det), 1, 1))
    result = star_attitude(CAMERA, catalog, det, cov, _prior(R_true, rng), PRIOR_COV)
    assert result, result.reason
    assert 0 not in result.detection_index and len(uv) not in result.detection_index  # both twins dropped
    assert set(result.detection_index.tolist()) == set(range(1, len(uv)))  # every real star, no clutter
    assert not result.matched[len(uv):].any()
    assert np.max(np.abs(attitude_error_rad(result.q_inertial_from_cam, R_true.as_quat()))) < 1e-9


def test_bad_input_raises(catalog):
    q = Rotation.identity().as_quat()
    with pytest.raises(ValueError, match="uv_px"):
        star_attitude(CAMERA, catalog, np.zeros((3, 3)), np.zeros((3, 2, 2)), q, PRIOR_COV)
    with pytest.raises(ValueError, match="cov_px2"):
        star_attitude(CAMERA, catalog, np.zeros((3, 2)), np.zeros((3, 2, 2)), q, PRIOR_COV)
    with pytest.raises(ValueError, match="positive definite"):
        star_attitude(CAMERA, catalog, np.zeros((3, 2)), np.tile(-np.eye(2), (3, 1, 1)), q, PRIOR_COV)
    with pytest.raises(ValueError, match="prior_cov_rad2"):
        star_attitude(CAMERA, catalog, np.zeros((3, 2)), np.tile(np.eye(2), (3, 1, 1)), q, -PRIOR_COV)
    with pytest.raises(ValueError, match="not unit"):
        star_attitude(CAMERA, catalog, np.zeros((3, 2)), np.tile(np.eye(2), (3, 1, 1)), 2 * q, PRIOR_COV)


def test_dataset_catalog_is_the_simulated_sky():
    scenario = parse_scenario(small_scenario_text(2), source="small.toml")
    plan = plan_simulation(scenario)
    catalog = dataset_catalog(dataset_info(scenario))
    assert np.array_equal(catalog.dir_inertial, plan.stars_dir_inertial)
    assert np.array_equal(catalog.magnitude, plan.stars_mag)
    with pytest.raises(ValueError, match="'bare' has no star catalogue.*scenario_toml"):
        dataset_catalog(DatasetInfo("Mars", (3.4e6,) * 3, 4.3e13, scenario="bare"))
    no_stars = small_scenario_text(2).replace("enabled = true", "enabled = false")
    with pytest.raises(ValueError, match="has no star catalogue.*disabled"):
        dataset_catalog(dataset_info(parse_scenario(no_stars, source="dark.toml")))


def _star_dataset(path: Path, text: str) -> Path:
    info, frames = simulate(parse_scenario(text, source=path.stem + ".toml"))
    write_dataset(path, info, frames)
    return path


N_REPLAY = 4


def _log_texts(rrd: Path) -> list[str]:
    """Every TextLog line on ``/log`` (several per frame possible)."""
    import rerun as rr

    texts = []
    for chunk in rr.chunk.RrdReader(rrd).stream().filter(content="/log").to_chunks():
        batch = chunk.to_record_batch()
        if chunk.entity_path == "/log" and "TextLog:text" in batch.schema.names:
            texts += [t for row in batch.column("TextLog:text").to_pylist() for t in row]
    return texts


@pytest.fixture(scope="module")
def star_dataset(tmp_path_factory) -> Path:
    """The default scenario at its full 1024² (the star field needs the resolution), 4 frames, a denser sky."""
    text = small_scenario_text(N_REPLAY, width=1024, fx=3500.0).replace("count = 4000", "count = 12000")
    return _star_dataset(tmp_path_factory.mktemp("stars") / "stars.mcap", text)


def test_replay_with_star_attitude_beats_the_stored_pointing_and_logs_the_stars(star_dataset, tmp_path):
    out = replay_dataset(star_dataset, ReplayOptions(attitude="stars"), rrd=tmp_path / "s.rrd", report_dir=tmp_path / "rep",
                         progress=False, plots=False)  # fmt: skip
    assert out.metrics["frames"]["total"] == N_REPLAY and out.metrics["frames"]["measured"] == N_REPLAY
    att = out.metrics["filter"]["attitude"]
    assert att["frames_with_measurement"] == {"stars": N_REPLAY} and att["stored_fallback_reasons"] == {}
    entities = rrd_entities(tmp_path / "s.rrd")
    for path in ("/world/camera/image/stars/matched", "/errors/attitude/stars", "/errors/attitude/stored"):
        assert "frame" in entities.get(path, set()), path
    # the logged errors are the star solve's, scored here against the simulator's true attitude
    logged = rrd_column(tmp_path / "s.rrd", "/errors/attitude/stars", "Scalars:scalars")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(star_dataset)
        pipeline, _ = build_pipeline(reader.info, ReplayOptions(attitude="stars"))
        stars_err, stored_err, sigma = [], [], []
        for frame in reader:
            attitude = pipeline.attitude(frame, pipeline.extract(frame))
            assert attitude.source == "stars" and attitude.solve.n_matched >= 10, attitude.reason
            stars_err.append(attitude_error_rad(attitude.q_inertial_from_cam, frame.truth.q_inertial_from_cam))
            stored_err.append(attitude_error_rad(frame.q_inertial_from_cam, frame.truth.q_inertial_from_cam))
            sigma.append(np.sqrt(np.diag(attitude.cov_rad2)))
            assert np.allclose(np.asarray(logged[frame.index].values), stars_err[-1], rtol=0, atol=1e-15)
    stars_err, stored_err, sigma = np.array(stars_err), np.array(stored_err), np.array(sigma)
    # pointing (rotation about camera x and y) is what carries the body's LOS: the stars beat the stored attitude there
    rms = lambda e: float(np.sqrt(np.mean(e[:, :2] ** 2)))  # noqa: E731
    assert rms(stars_err) < 0.5 * rms(stored_err), (stars_err, stored_err)
    assert np.all(sigma[:, :2] < 2e-5)  # and say so: the solve's σ is below the dataset's 2e-5 rad
    assert np.all(np.abs(stars_err) < 4.0 * sigma)  # errors inside their reported 4σ, roll included


def test_replay_with_stars_on_a_starless_dataset_is_a_clear_error(tmp_path, capsys):
    text = small_scenario_text(2).replace("enabled = true", "enabled = false")
    path = _star_dataset(tmp_path / "dark.mcap", text)
    assert main(["replay", str(path), "--attitude", "stars", "--report", str(tmp_path / "r"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "'default' has no star catalogue" in err and "[stars] table is disabled" in err


def test_a_failed_star_solve_falls_back_to_the_stored_attitude_counted_and_logged(star_dataset, tmp_path):
    """The last frame's stored attitude is moved 1 mrad (far outside its 2e-5 rad σ): identification finds
    no pair, the frame is measured with the stored attitude, counted by reason and logged."""
    import dataclasses

    from replay import harness, rerun_log

    LAST = N_REPLAY - 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(star_dataset)
        pipeline, _ = build_pipeline(reader.info, ReplayOptions(attitude="stars"))
        off = Rotation.from_rotvec([1e-3, 0.0, 0.0])

        def frames():
            for frame in reader:
                if frame.index == LAST:
                    frame = dataclasses.replace(frame, q_inertial_from_cam=(Rotation.from_quat(frame.q_inertial_from_cam) * off).as_quat())
                yield frame

        rec = rerun_log.new_recording("star-fallback")
        rec.save(tmp_path / "f.rrd")
        records = []
        logger = rerun_log.RecordLogger(rec)
        result = harness.run_replay(reader.info, frames(), pipeline, on_record=lambda r: (records.append(r), logger(r))[1])
        logger.finish()
        rec.disconnect()
    assert result.counts["measured"] >= N_REPLAY - 1  # the 1-mrad frame may be gated by the filter: it is wrong
    att = result.filter_summary["attitude"]
    assert att["frames_with_measurement"] == {"stars": N_REPLAY - 1, "stored": 1}
    assert att["stored_fallback_reasons"] == {"too_few_matches": 1}
    used = records[LAST].attitude
    assert used.source == "stored" and used.reason.startswith("too_few_matches: 0 of")
    assert np.array_equal(used.q_inertial_from_cam, records[LAST].frame.q_inertial_from_cam)
    assert np.allclose(used.cov_rad2, np.eye(3) * 2e-5**2, rtol=1e-12, atol=0)
    texts = _log_texts(tmp_path / "f.rrd")
    assert any(t.startswith(f"frame {LAST}: ") and "stored attitude used — too_few_matches" in t for t in texts), texts


def test_attitude_covariance_of_a_measurement_matches_the_filters_diagonal_model():
    """For a diagonal Σ_θ, with_attitude_covariance then an exact-attitude model gives the R that
    filter.models builds from the same σ itself (an independent implementation of eq. A(p))."""
    from filter.models import ModelKind, ViewGeometry, to_model_measurement
    from opnav.measure.measurement import Measurement
    from opnav.stars.attitude import with_attitude_covariance

    rng = np.random.default_rng(2)
    p = np.array([4.0e6, -2.5e6, 9.0e7])
    m = p / np.linalg.norm(p)
    A = rng.normal(size=(3, 3))
    pos_cov = A @ A.T * 1e6
    e = np.linalg.svd(np.eye(3) - np.outer(m, m))[0][:, :2]
    los_cov = e @ np.array([[4e-11, 1e-11], [1e-11, 2e-11]]) @ e.T
    center = (CAMERA.K @ m)[:2] / m[2]
    meas = Measurement(7, "du", "ok", "", center, np.array([[0.01, 0.002], [0.002, 0.02]]), m, los_cov, 0.02, 1e-6,
                       float(np.linalg.norm(p)), 1e3, p, pos_cov, 100, 0)  # fmt: skip
    sigma = np.array([2e-5, 3e-5, 7e-5])
    inflated = with_attitude_covariance(meas, np.diag(sigma**2), CAMERA)
    geom = ViewGeometry(np.eye(3), CAMERA, np.array([3.4e6] * 3))
    for kind in ModelKind:
        theirs = to_model_measurement(meas, kind, geom, attitude_sigma_rad=tuple(sigma))
        ours = to_model_measurement(inflated, kind, geom)
        assert np.allclose(ours.R, theirs.R, rtol=1e-10, atol=0), kind
        assert not np.allclose(ours.R, to_model_measurement(meas, kind, geom).R, rtol=1e-3, atol=0), kind
    assert with_attitude_covariance(Measurement.failure(7, "du", Failure(FailureCode.NO_BODY, "x")), np.eye(3), CAMERA).status == "no_body"
