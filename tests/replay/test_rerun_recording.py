"""The Rerun recording of a replay: valid file, expected entities and timelines, lossless images, float64 series."""

from __future__ import annotations

import subprocess
import warnings

import numpy as np
import pytest
import rerun as rr
from replay_fixtures import make_dataset, rrd_column, rrd_entities
from scipy.stats import chi2

from opnav.limb.points import ALBEDO_MODELS
from opnav.mcap_format import DatasetReader
from replay import rerun_log
from replay.replay_cmd import ReplayOptions, replay_dataset

N = 4
IMAGE = "/world/camera/image"


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rec")
    dataset = make_dataset(tmp / "small.mcap", N)
    rrd = tmp / "small.rrd"
    out = replay_dataset(dataset, ReplayOptions(image_every=2), rrd=rrd, report_dir=tmp / "rep", progress=False, plots=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        frames = list(DatasetReader(dataset))
    return rrd, out, frames


def test_rrd_verify_passes(replayed):
    rrd, _, _ = replayed
    proc = subprocess.run(["rerun", "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_expected_entities_timelines_and_blueprint(replayed):
    rrd, _, _ = replayed
    ents = rrd_entities(rrd)
    per_frame = [
        IMAGE, f"{IMAGE}/segmentation", f"{IMAGE}/edges", f"{IMAGE}/limb/points", f"{IMAGE}/conic/fit",
        f"{IMAGE}/conic/true", f"{IMAGE}/center/measured", f"{IMAGE}/center/true", f"{IMAGE}/stars/true",
        "/world/body", "/world/camera", "/world/los", "/world/truth/position", "/world/estimate/position",
        "/world/estimate/covariance", "/errors/center", "/errors/los/los", "/errors/los/radius",
        "/errors/position/along", "/errors/position/cross1", "/errors/position/cross2", "/errors/position/norm",
        "/filter/nees", "/filter/nis", "/filter/limb_nis", "/timing/stages", "/timing/logging",
        "/errors/velocity/along", "/errors/horizon/along", "/filter/innovation/0", "/filter/innovation/2", "/log",
    ]  # fmt: skip
    for entity in per_frame:
        assert entity in ents, f"{entity} missing from the recording"
        assert {"frame", "time"} <= ents[entity], f"{entity} lacks the frame/time timelines: {ents[entity]}"
    for static in ("/dataset", "/world/trajectory/true", "/world/trajectory/estimate"):
        assert static in ents
    reader = rr.chunk.RrdReader(rrd)
    # the one sent when the file opens, and the one framed on the trajectory at the end (made active)
    assert len(reader.blueprints()) == 2


def test_frame_log_has_one_line_per_frame_and_bounds_beside_nis_nees(replayed):
    rrd, out, _ = replayed
    lines = rrd_column(rrd, "/log", "TextLog:text")
    rows = {r.index: r for r in out.result.rows}
    assert sorted(lines) == sorted(rows)  # clean frames too, not only failures
    for k, value in lines.items():
        text = value[0].as_py()
        assert text.startswith(f"frame {k}: {rows[k].status}")
        if np.isfinite(rows[k].nis):
            assert f"NIS {rows[k].nis:.3g} ({rows[k].nis_dof} dof" in text
    nees = rrd_column(rrd, "/filter/nees", "Scalars:scalars")
    assert nees
    lo, hi = chi2.ppf([0.025, 0.975], 3)
    for k, value in nees.items():
        v = value.values.to_numpy()
        assert v[0] == rows[k].nees
        np.testing.assert_allclose(v[1:], [lo, hi], rtol=1e-12)
    nis = rrd_column(rrd, "/filter/nis", "Scalars:scalars")
    assert nis
    for k, value in nis.items():
        np.testing.assert_allclose(value.values.to_numpy()[1:], chi2.ppf([0.025, 0.975], rows[k].nis_dof), rtol=1e-12)


def test_velocity_horizon_and_innovation_series_are_the_rows(replayed):
    rrd, out, _ = replayed
    rows = {r.index: r for r in out.result.rows}
    checked = 0
    for path, err, sig in (("/errors/velocity/cross1", "velocity_error_rtn_mps", "velocity_sigma_rtn_mps"),
                           ("/errors/horizon/along", "meas_position_error_rtn_m", "meas_position_sigma_rtn_m"),
                           ("/filter/innovation/1", "innovation", "innovation_sigma")):  # fmt: skip
        k_axis = 0 if path.endswith("along") else 1
        for k, value in rrd_column(rrd, path, "Scalars:scalars").items():
            e, up, down = value.values.to_numpy()
            assert e == getattr(rows[k], err)[k_axis]
            assert up == -down == 3.0 * getattr(rows[k], sig)[k_axis]
            checked += 1
    assert checked >= 3 * (N - 2)


def test_images_are_lossless_uint16_and_thinned_by_image_every(replayed):
    rrd, _, frames = replayed
    buffers = rrd_column(rrd, IMAGE, "Image:buffer")
    assert sorted(buffers) == [0, 2]  # --image-every 2
    for k, value in buffers.items():
        raw = np.asarray(value.values.flatten().to_numpy(zero_copy_only=False), dtype=np.uint8)
        img = raw.view("<u2").reshape(frames[k].image.shape)
        np.testing.assert_array_equal(img, frames[k].image)


def test_error_series_are_float64_and_match_the_report(replayed):
    rrd, out, _ = replayed
    series = rrd_column(rrd, "/errors/center", "Scalars:scalars")
    assert series, "no centre-error series"
    rows = {r.index: r for r in out.result.rows}
    for k, value in series.items():
        assert str(value.type.value_type) == "double"
        np.testing.assert_array_equal(value.values.to_numpy(), rows[k].center_error_px)  # float64, bit-exact
    along = rrd_column(rrd, "/errors/position/along", "Scalars:scalars")
    assert along
    for k, value in along.items():
        e, plus, minus = value.values.to_numpy()
        assert e == rows[k].position_error_rtn_m[0] and plus == -minus == 3.0 * rows[k].position_sigma_rtn_m[0]


def test_3d_positions_are_body_centred_km(replayed):
    rrd, _, frames = replayed
    pts = rrd_column(rrd, "/world/truth/position", "Points3D:positions")
    for k, value in pts.items():
        logged = np.asarray(value.values.to_pylist()[0], dtype=np.float64)
        np.testing.assert_allclose(logged, frames[k].truth.position_m * 1e-3, rtol=1e-6)  # float32 in km


def test_the_photometric_correction_is_logged_per_point_and_as_series(replayed):
    """Per limb point: the correction arrow and its predicted offset and residual (AnyValues); per frame: the PSF
    σ, the consider σs, the mean predicted offset and the albedo contrast under /photometry (the correction is on
    by default)."""
    rrd, _, frames = replayed
    ents = rrd_entities(rrd)
    for entity in (f"{IMAGE}/limb/offsets", "/photometry/psf_sigma_px", "/photometry/offset_sigma_px",
                   "/photometry/mean_offset_px"):
        assert entity in ents and {"frame", "time"} <= ents[entity], entity
    offsets = rrd_column(rrd, f"{IMAGE}/limb/offsets", "predicted_offset_px")
    arrows = rrd_column(rrd, f"{IMAGE}/limb/offsets", "Arrows2D:vectors")
    assert offsets and set(offsets) == set(arrows)
    for k, value in offsets.items():
        delta = np.asarray(value.values if hasattr(value, "values") else value, dtype=np.float64).ravel()
        assert np.all(np.isfinite(delta)) and np.all(np.abs(delta) < 1.5) and len(delta) == len(arrows[k].values)
    psf = rrd_column(rrd, "/photometry/psf_sigma_px", "Scalars:scalars")
    assert all(0.3 < float(np.asarray(v.values)[0]) < 3.0 for v in psf.values())
    contrast = rrd_column(rrd, "/photometry/albedo_contrast", "Scalars:scalars")  # measured per frame (test_albedo_contrast)
    assert set(contrast) == set(psf) and all(0.0 < float(np.asarray(v.values)[0]) < 0.3 for v in contrast.values())
    length = rrd_column(rrd, "/photometry/albedo_correlation_px", "Scalars:scalars")  # eq. C3, px on the lit disk
    assert set(length) == set(psf) and all(1.0 < float(np.asarray(v.values)[0]) < 100.0 for v in length.values())


def test_the_limb_profile_fits_diagnostics_are_logged_as_series(tmp_path):
    """A limb placed by the limb-profile fit (the default; the small replay's limbs are clipped and take the offset
    model): its reduced χ², pixels, rejected pixels, iterations, PSF σ's σ, band contrast, mode σs and (a Hapke law)
    the σs of its form term under /photometry/profile_fit, and the clipped sky floor only where it modelled one."""
    from render_fixtures import noise_free

    from opnav.limb import ExtractionConfig
    from opnav.measure.pipeline import Photometry, photometric_extract
    from opnav.photometry import ReflectanceLaw
    from opnav.sim.limb_scenarios import LimbScenario, build
    from opnav.sim.render import SurfaceConfig
    from replay.rerun_columns import ColumnBatcher

    sc = build(LimbScenario("t_log_pf", size=256, radius_px=70.0, center_px=(128.4, 126.9), phase_deg=40.0,
                            surface=SurfaceConfig(reflectance="hapke")))
    fe = photometric_extract(noise_free(sc), sc.camera, ExtractionConfig(), body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                             sun_dir_cam=sc.sun_dir_cam, photometry=Photometry(law=ReflectanceLaw("hapke")))  # H left open
    fit = fe.extraction.limb_offsets.fit
    assert fit is not None, fe.photometry
    rrd = tmp_path / "pf.rrd"
    rec = rerun_log.new_recording("pf")
    rec.save(rrd)
    out = ColumnBatcher(rec, frames=2)
    for k in range(2):
        rerun_log.set_frame_time(out, k, 1_000_000_000 * k)
        rerun_log.log_limb_offsets(out, fe.extraction)
        out.end_frame()
    out.flush()
    rec.flush()
    rec.disconnect()
    want = {"chi2_per_dof": [fit.chi2_per_dof], "pixels": [fit.n_pixels], "rejected_pixels": [fit.n_rejected],
            "iterations": [fit.iterations], "psf_sigma_sd_px": [fit.psf_sigma_sd_px], "mode_sigma_px": np.sqrt(np.diag(fit.cov_px2)),
            "albedo_model": [float(ALBEDO_MODELS.index(fit.model))], "form_sigma_px": np.sqrt(np.diag(fit.form_cov_px2)),
            "band_contrast": [fit.band_contrast]}
    for name, value in want.items():
        got = rrd_column(rrd, f"/photometry/profile_fit/{name}", "Scalars:scalars")
        assert sorted(got) == [0, 1], name
        np.testing.assert_array_equal(got[1].values.to_numpy(), np.asarray(value, dtype=np.float64))
    assert "/photometry/profile_fit/sky_floor_dn" not in rrd_entities(rrd)  # the noise-free sky is not clipped


@pytest.mark.parametrize("kind", ["approach", "flyby"])
def test_the_3d_eye_sees_the_body_and_every_position(kind):
    """:func:`replay.rerun_log.eye_on` on a straight approach leg (the default scenario's: 148,600 → 39,800 km
    towards Mars) and on a curved flyby: every position and the body's limb lie within 25° of the eye's line
    of sight, the eye outside the scene."""
    radius = 3.39619e6
    t = np.linspace(0.0, 1.0, 64)[:, None]
    if kind == "approach":
        p = np.array([0.3e8, -1.45e8, 0.2e8]) * (1 - t) + np.array([0.8e7, -3.9e7, 0.5e7]) * t
    else:
        a = np.pi * (t - 0.5)
        p = np.hstack([2e7 * np.cos(a) + 1e7, 5e7 * np.sin(a), 3e6 * np.sin(a)])
    eye = rerun_log.eye_on(radius, p)
    position = np.asarray(eye.position.as_arrow_array().to_pylist()[0], dtype=float) / rerun_log.KM
    target = np.asarray(eye.look_target.as_arrow_array().to_pylist()[0], dtype=float) / rerun_log.KM
    view = (target - position) / np.linalg.norm(target - position)
    rel = np.vstack([p, np.zeros((1, 3))]) - position
    angles = np.degrees(np.arccos(np.clip(rel @ view / np.linalg.norm(rel, axis=1), -1, 1)))
    body_half_angle = np.degrees(np.arcsin(radius / np.linalg.norm(position)))
    assert angles.max() < 25.0 and angles[-1] + body_half_angle < 25.0
    assert np.all(rel @ view > 0)  # everything is in front of the eye
