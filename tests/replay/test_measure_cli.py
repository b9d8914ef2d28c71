"""``opnav measure`` on simulated images in every supported format, and its error paths."""

import json

import cv2
import numpy as np
import pytest
import tifffile
from astropy.io import fits

from opnav.limb import METHODS
from opnav.sim.limb_scenarios import LimbScenario, build, noisy_image
from replay.cli import main

KEYS = {"method", "center_px", "semi_axes_px", "angle_rad", "conic", "los_cam", "apparent_radius_rad",
        "n_edge_points", "timings_ms", "status", "reason"}


@pytest.fixture(scope="module")
def scene():
    return build(LimbScenario("cli", size=256, focal_px=3000.0, radius_px=60.0, center_px=(140.3, 110.8), phase_deg=40.0))


@pytest.fixture(scope="module")
def files(scene, tmp_path_factory):
    d = tmp_path_factory.mktemp("measure")
    img = noisy_image(scene, 0)
    out = {}
    out["png16"] = d / "frame16.png"
    cv2.imwrite(str(out["png16"]), img)
    out["tiff16"] = d / "frame.tif"
    tifffile.imwrite(out["tiff16"], img)
    out["fits"] = d / "frame.fits"
    fits.PrimaryHDU(img.astype(np.int32)).writeto(out["fits"])
    img8 = np.clip((img.astype(float) - 100) / 16.0, 0, 255).astype(np.uint8)
    out["png8"] = d / "frame8.png"
    cv2.imwrite(str(out["png8"]), img8)
    out["jpeg"] = d / "frame.jpg"
    cv2.imwrite(str(out["jpeg"]), cv2.cvtColor(img8, cv2.COLOR_GRAY2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
    cam = d / "camera.json"
    cam.write_text(json.dumps(scene.camera.to_dict()))
    out["camera"] = cam
    return out


def _run(capsys, argv):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.parametrize("fmt, tol", [("png16", 0.25), ("tiff16", 0.25), ("fits", 0.25), ("png8", 0.35), ("jpeg", 0.5)])
# tolerances: the gibbous photometric limb bias (docs/results/extraction.md) plus 8-bit quantisation
def test_measure_json_on_each_format(scene, files, capsys, fmt, tol):
    sun = [f"{x:.12f}" for x in scene.sun_dir_cam]
    rc, out, _ = _run(capsys, ["measure", str(files[fmt]), "--camera", str(files["camera"]), "--sun-dir", *sun,
                               "--body", "Moon", "--body-quat", "0", "0", "0", "1", "--json"])
    assert rc == 0
    d = json.loads(out)
    assert KEYS <= set(d) and d["status"] == "ok" and d["method"] == "du"
    np.testing.assert_allclose(d["center_px"], scene.truth.center_px, atol=tol)
    assert np.array(d["conic"]).shape == (3, 3) and d["n_edge_points"] > 100
    np.testing.assert_allclose(d["position_cam_m"], scene.r_cam_m, rtol=0.01)
    assert abs(d["range_m"] / np.linalg.norm(scene.r_cam_m) - 1) < 0.01
    np.testing.assert_allclose(np.linalg.norm(d["los_cam"]), 1.0)
    assert {"segmentation", "edges", "subpixel", "fit"} <= set(d["timings_ms"])


def test_intrinsics_flags_radii_and_methods(scene, files, capsys):
    c = scene.camera
    for method in ("canny", "du-poly", "du-gauss"):
        rc, out, _ = _run(capsys, ["measure", str(files["tiff16"]), "--fx", str(c.fx), "--fy", str(c.fy), "--cx", str(c.cx),
                                   "--cy", str(c.cy), "--body-radii", "1738100", "1738100", "1736000", "--body-quat", "0", "0", "0", "1", "--method", method,
                                   "--json"])
        d = json.loads(out)
        assert rc == 0 and d["method"] == method and "range_m" in d


@pytest.mark.parametrize("method", ["du", "mortari", "zhang", "canny"])
def test_every_method_reports_the_horizon_measurement_with_its_noise_model(scene, files, capsys, method):
    """With a body every method prints position_cam_m, position_cov_cam_m2, los_cov, apparent_radius_sigma_rad
    and range_m; the consider σs are the frame's own after the default photometric correction (at least the
    limb-profile fit's or the offset model's floor, below the raw model's) and the calibrated raw model's (``default_noise_model``)
    for canny, which has no offset model; for the calibrated methods the position error is inside the
    99.9 % χ² ellipse of the reported covariance."""
    from opnav.measure.limb_noise import LimbIllumination, decorrelated_offsets
    from opnav.measure.noise_models import default_noise_model
    from opnav.measure.pipeline import MODEL_FLOOR_LAW_SCALE, PROFILE_FLOOR_LAW_SCALE, model_floor_px
    # the scene's 60 px limb at 40° of phase: the floor of the least of the laws the image could be fitted with, of the
    # limb-profile fit (the default) or, where that fit cannot be made, the offset model
    floor = np.min([model_floor_px(40.0, 61.0, law, profile_fit=fit) for fit, scales in
                    ((True, PROFILE_FLOOR_LAW_SCALE), (False, MODEL_FLOOR_LAW_SCALE)) for law in (None, *scales)], axis=0)

    sun = [f"{x:.12f}" for x in scene.sun_dir_cam]
    rc, out, _ = _run(capsys, ["measure", str(files["tiff16"]), "--camera", str(files["camera"]), "--sun-dir", *sun,
                               "--body", "Moon", "--body-quat", "0", "0", "0", "1", "--method", method, "--json"])
    d = json.loads(out)
    assert rc == 0 and d["method"] == method and d["horizon_status"] == "ok"
    r, P, L = (np.asarray(d[k]) for k in ("position_cam_m", "position_cov_cam_m2", "los_cov"))
    assert r.shape == (3,) and P.shape == (3, 3) and L.shape == (3, 3)
    assert np.allclose(P, P.T) and np.all(np.linalg.eigvalsh(P) > 0)
    assert abs(d["range_m"] / np.linalg.norm(scene.r_cam_m) - 1) < 0.01 and d["range_m"] == pytest.approx(np.linalg.norm(r))
    assert np.allclose(L @ (r / d["range_m"]), 0.0, atol=1e-15) and d["apparent_radius_sigma_rad"] > 0
    model = default_noise_model(method)
    assert d["photometric"] is (method != "canny")
    if d["photometric"]:
        sigma = np.asarray(d["offset_sigma_px"])
        assert np.all(sigma >= floor[[0, 1, 1]] - 1e-12)
        assert 0.3 < d["psf_sigma_px"] < 3.0 and 0.0 <= d["albedo_contrast"] < 0.5
        assert "albedo_correlation_px" in d  # eq. C3 (NaN → None on a disk without a pattern)
        assert np.all(sigma < np.asarray(model.offset_sigmas())), (sigma, model.offset_sigmas())
    elif model.sun_aligned:
        lit = LimbIllumination.from_directions(scene.sun_dir_cam, r, angular_radius_rad=d["apparent_radius_rad"])
        expected = decorrelated_offsets(model.offset_covariance(lit.phase_rad, lit.angular_radius_rad))[1]
    else:
        expected = np.asarray(model.offset_sigmas())
    if not d["photometric"]:
        np.testing.assert_allclose(d["offset_sigma_px"], expected, rtol=0.02)
    err = r - scene.r_cam_m
    if method != "canny":  # canny borrows the du model (pixel-level points, not calibrated for them)
        assert err @ np.linalg.solve(P, err) < 16.27  # χ²(3) 99.9 %


def test_failed_extraction_exits_1_with_status(files, tmp_path, capsys):
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.zeros((64, 64), np.uint16))
    rc, out, err = _run(capsys, ["measure", str(blank), "--fx", "100", "--fy", "100", "--cx", "31.5", "--cy", "31.5", "--json"])
    assert rc == 1 and json.loads(out)["status"] == "no_body" and "no_body" in err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["missing.png", "--fx", "1", "--fy", "1", "--cx", "0", "--cy", "0"], "no such file"),
        (["{junk}", "--fx", "1", "--fy", "1", "--cx", "0", "--cy", "0"], "not a readable PNG"),
        (["{tiff}"], "a camera is needed"),
        (["{tiff}", "--fx", "100"], "a camera is needed"),
        (["{tiff}", "--camera", "{tiff}"], "not valid JSON"),
        (["{tiff}", "--fx", "-5", "--fy", "100", "--cx", "0", "--cy", "0"], "Camera.fx must be in"),
        (["{tiff}", "--fx", "1e-300", "--fy", "100", "--cx", "0", "--cy", "0"], "Camera.fx must be in"),
        (["{tiff}", "--fx", "1e300", "--fy", "100", "--cx", "0", "--cy", "0"], "Camera.fx must be in"),
        (["{tiff}", "--camera", "{cam_null}"], "Camera.fx must be a finite number, got None"),
        (["{tiff}", "--camera", "{cam_dist}"], "Camera.dist must be 5 finite numbers"),
        (["{tiff}", "--camera", "{cam_width}"], "Camera.width must be an integer"),
        (["{tiff}", "--fx", "100", "--fy", "100", "--cx", "0", "--cy", "0", "--body", "Vulcan"], "unknown body"),
        (["{tiff}", "--fx", "100", "--fy", "100", "--cx", "0", "--cy", "0", "--sun-dir", "0", "0", "0"], "--sun-dir"),
        (["{tiff}", "--fx", "100", "--fy", "100", "--cx", "0", "--cy", "0", "--body-rotation",
          "-1", "0", "0", "0", "1", "0", "0", "0", "1"], "is a reflection"),
        (["{txt}", "--fx", "1", "--fy", "1", "--cx", "0", "--cy", "0"], "unsupported image type"),
    ],
)
def test_bad_files_and_flags_exit_2_with_a_message(files, tmp_path, capsys, argv, message):
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image")
    txt = tmp_path / "notes.txt"
    txt.write_text("x")
    cams = {}
    for key, patch in (("cam_null", {"fx": None}), ("cam_dist", {"dist": 5}), ("cam_width", {"width": [256]})):
        cams[key] = tmp_path / f"{key}.json"
        cams[key].write_text(json.dumps({"fx": 500.0, "fy": 500.0, "cx": 100.0, "cy": 100.0, **patch}))
    argv = [a.format(junk=junk, tiff=files["tiff16"], txt=txt, **cams) for a in argv]
    rc, _, err = _run(capsys, ["measure", *argv])
    assert rc == 2 and message in err


def test_argparse_rejects_unknown_method(files):
    with pytest.raises(SystemExit) as exc:
        main(["measure", str(files["tiff16"]), "--fx", "1", "--fy", "1", "--cx", "0", "--cy", "0", "--method", "sobel"])
    assert exc.value.code == 2


@pytest.mark.parametrize("law", [[], ["--reflectance", "lunar_lambert"]], ids=["estimated", "given"])
def test_photometric_correction_is_on_by_default_and_removes_the_limb_offset(scene, files, capsys, law):
    """The lunar-Lambert rim puts the raw limb outside the geometric limb (range too short); the default
    correction (law estimated from the disk, or given) removes most of it, and its covariance covers the error."""
    sun = [f"{x:.12f}" for x in scene.sun_dir_cam]
    base = ["measure", str(files["tiff16"]), "--camera", str(files["camera"]), "--sun-dir", *sun, "--body", "Moon",
            "--body-quat", "0", "0", "0", "1", "--json"]
    rc_raw, out_raw, _ = _run(capsys, [*base, "--no-photometric"])
    rc, out, _ = _run(capsys, [*base, *law])
    assert rc_raw == 0 and rc == 0
    raw, cor = json.loads(out_raw), json.loads(out)
    assert cor["photometric"] is True and raw["photometric"] is False
    assert cor["photometric_note"] == ("given" if law else "estimated") and raw["photometric_note"] == "off"
    assert cor["reflectance"]["law"] == "lunar_lambert" and raw["reflectance"] is None
    rng = np.linalg.norm(scene.r_cam_m)
    err_raw = np.linalg.norm(np.subtract(raw["position_cam_m"], scene.r_cam_m)) / rng
    err = np.subtract(cor["position_cam_m"], scene.r_cam_m)
    assert np.linalg.norm(err) / rng < err_raw / 3, (np.linalg.norm(err) / rng, err_raw)
    assert err @ np.linalg.solve(np.asarray(cor["position_cov_cam_m2"]), err) < 16.27  # χ²(3) 99.9 %
    assert cor["offset_sigma_px"][0] < raw["offset_sigma_px"][0]


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--no-photometric", "--psf-sigma", "0.8", "--body", "Moon"], "--psf-sigma do not apply with --no-photometric"),
        (["--no-photometric", "--reflectance", "lambert"], "--reflectance do not apply with --no-photometric"),
        (["--sun-dir", "1", "0", "0", "--body", "Moon", "--reflectance", "lunar_lambert", "--lunar-lambert-l", "2"],
         "--reflectance lunar_lambert: "),
        (["--sun-dir", "1", "0", "0", "--body", "Moon", "--reflectance", "lambert", "--lunar-lambert-l", "0.5"],
         "--lunar-lambert-l applies to --reflectance lunar_lambert"),
        (["--sun-dir", "1", "0", "0", "--body", "Moon", "--minnaert-k", "0.5"], "--minnaert-k applies to --reflectance minnaert"),
        (["--sun-dir", "1", "0", "0", "--body", "Moon", "--psf-sigma", "-1"], "--psf-sigma must be a number of px in (0, 50]"),
    ],
)
def test_photometric_flag_errors_name_the_missing_input(files, capsys, extra, message):
    rc, _, err = _run(capsys, ["measure", str(files["tiff16"]), "--camera", str(files["camera"]), *extra])
    assert rc == 2 and message in err, err


def test_argparse_rejects_unknown_reflectance(files):
    with pytest.raises(SystemExit) as exc:
        main(["measure", str(files["tiff16"]), "--camera", str(files["camera"]), "--reflectance", "phong"])
    assert exc.value.code == 2


def test_vector_arguments_take_numbers_in_exponent_form():
    """``--sun-dir -1e-05 0 -1``: argparse alone reads -1e-05 as an option (issue 13)."""
    from replay.cli import build_parser

    args = build_parser().parse_args(["measure", "x.png", "--fx", "1", "--fy", "1", "--cx", "0", "--cy", "0",
                                      "--sun-dir", "-1e-05", "0", "-1", "--body-radii", "1.7E6", "1.7e+6", "1736000"])
    assert args.sun_dir == [-1e-05, 0.0, -1.0] and args.body_radii == [1.7e6, 1.7e6, 1736000.0]
    with pytest.raises(SystemExit):  # an option is still an option
        build_parser().parse_args(["measure", "x.png", "--sun-dir", "-1e-05", "0", "-x"])


def test_a_non_spherical_body_needs_its_orientation_and_the_sun_is_a_body(files, capsys):
    """Identity by default moved the centre 0.8 px on a Mars frame (issue 13): without --body-quat/--body-rotation
    a triaxial or oblate body is refused, naming the flags; a sphere (the Sun) needs none."""
    base = ["measure", str(files["tiff16"]), "--camera", str(files["camera"])]
    rc, _, err = _run(capsys, [*base, "--body", "Moon"])
    assert rc == 2 and "Moon is not a sphere" in err and "--body-quat" in err
    rc, _, err = _run(capsys, [*base, "--body-radii", "2", "2", "1"])
    assert rc == 2 and "not a sphere" in err
    from opnav.bodies import get_body

    sun = get_body("Sun")
    assert len(set(sun.radii_m)) == 1 and sun.radii_m[0] == 695700e3
    rc, out, err = _run(capsys, [*base, "--body", "Sun", "--json"])
    assert "not a sphere" not in err and rc in (0, 1)


def test_a_sun_direction_of_any_length_is_a_direction(scene, files, capsys):
    """A huge --sun-dir (issue 16: a traceback with --photometric) measures as its unit vector."""
    sun = np.asarray(scene.sun_dir_cam)
    base = ["measure", str(files["tiff16"]), "--camera", str(files["camera"]), "--body", "Moon", "--body-quat", "0", "0",
            "0", "1", "--json", "--sun-dir"]
    rc1, out1, _ = _run(capsys, [*base, *(f"{x:.12f}" for x in sun)])
    rc2, out2, _ = _run(capsys, [*base, *(f"{x * 1e305:.12e}" for x in sun)])
    assert rc1 == rc2 == 0
    assert np.allclose(json.loads(out1)["position_cam_m"], json.loads(out2)["position_cam_m"], rtol=1e-9)


@pytest.fixture(scope="module")
def replayed_dataset(tmp_path_factory):
    from replay_fixtures import make_dataset

    from replay.replay_cmd import ReplayOptions, replay_dataset

    d = tmp_path_factory.mktemp("measure_ds")
    dataset = make_dataset(d / "ds.mcap", 3)
    out = replay_dataset(dataset, ReplayOptions(), rrd=d / "ds.rrd", report_dir=d / "rep", progress=False, plots=False)
    return dataset, {r.index: r for r in out.result.iter_rows()}


def test_measure_a_dataset_frame_gives_replays_numbers_and_scores_them_against_truth(replayed_dataset, capsys):
    dataset, rows = replayed_dataset
    rc, out, err = _run(capsys, ["measure", str(dataset), "--frame", "2", "--json"])
    assert rc == 0, err
    d = json.loads(out)
    row = rows[2]
    assert d["frame"] == 2 and d["t_ns"] == row.t_ns and d["status"] == "ok" and d["horizon_status"] == "ok"
    assert d["horizon_center_px"] == row.center_px.tolist()  # replay's own stages on the same frame: the same bits
    assert d["truth"]["center_error_px"] == row.center_error_px.tolist()
    assert d["truth"]["center_px"] == row.center_true_px.tolist()
    assert d["truth"]["los_error_rad"] == row.los_error_rad
    assert d["truth"]["position_nees"] == row.meas_position_nees
    np.testing.assert_allclose(d["truth"]["horizon_position_error_m"], row.meas_position_error_m, rtol=0, atol=0)
    assert d["photometric"] is True


@pytest.mark.parametrize("argv, message", [
    (["--frame", "9"], "no frame 9 (its frames are 0–2)"),
    ([], "name the frame to measure with --frame N"),
    (["--frame", "0", "--fx", "100", "--body", "Mars"], "--fx, --body do not apply to a dataset frame"),
    (["--frame", "0", "--reflectance", "dataset", "--no-photometric"], "does not apply with --no-photometric"),
])  # fmt: skip
def test_measure_a_dataset_frame_refuses_what_does_not_apply(replayed_dataset, capsys, argv, message):
    dataset, _ = replayed_dataset
    rc, out, err = _run(capsys, ["measure", str(dataset), *argv])
    assert rc == 2 and message in err and out == "", err


def test_frame_needs_a_dataset(files, capsys):
    rc, _, err = _run(capsys, ["measure", str(files["png16"]), "--frame", "1", "--camera", str(files["camera"])])
    assert rc == 2 and "--frame applies to a dataset MCAP" in err


@pytest.fixture(scope="module")
def tiny_images(tmp_path_factory):
    """A 96² gibbous Moon (25 px radius, 40° phase) as an 8-bit JPEG whose sky is exactly 0 (78 % of the pixels)
    and as a noise-free 16-bit PNG, with its camera and Sun direction."""
    d = tmp_path_factory.mktemp("matrix")
    scene = build(LimbScenario("matrix", size=96, focal_px=1200.0, radius_px=25.0, center_px=(50.3, 44.8), phase_deg=40.0))
    img = noisy_image(scene, 0).astype(float)
    zero = np.clip((img - np.median(img) - 5) / 16.0, 0, 255).astype(np.uint8)
    assert (zero == 0).mean() > 0.7
    cv2.imwrite(str(d / "zero.jpg"), cv2.cvtColor(zero, cv2.COLOR_GRAY2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
    cv2.imwrite(str(d / "clean.png"), np.round(scene.signal_e / 8.0).astype(np.uint16))
    (d / "cam.json").write_text(json.dumps(scene.camera.to_dict()))
    return d, scene


BODY_OPTIONS = {"none": [], "Moon": ["--body", "Moon", "--body-quat", "0", "0", "0", "1"],
                "radii": ["--body-radii", "1737400", "1737400", "1737400"]}  # fmt: skip


@pytest.mark.parametrize("image", ["zero.jpg", "clean.png"])
@pytest.mark.parametrize("method", METHODS)
def test_every_method_and_option_works_or_refuses_and_its_status_matches_its_outputs(tiny_images, capsys, image, method):
    """Method × photometric on/off × body options on a zero-floor JPEG and a noise-free PNG: never a traceback;
    exit 0 exactly when ``status`` is ``ok``; ``ok`` with a body always carries the range and position, within
    1 % of the truth (4 % for ``canny``, whose fit takes in the terminator)."""
    d, scene = tiny_images
    sun = [f"{x:.12f}" for x in scene.sun_dir_cam]
    true_range = float(np.linalg.norm(scene.r_cam_m))
    for photometric in ([], ["--no-photometric"]):
        for body, flags in BODY_OPTIONS.items():
            argv = ["measure", str(d / image), "--camera", str(d / "cam.json"), "--sun-dir", *sun, "--method", method, *photometric, *flags, "--json"]
            rc, out, err = _run(capsys, argv)
            case = f"{image} {method} {photometric} {body}: rc {rc}, {err.strip()[-200:]}"
            fields = json.loads(out)
            assert (rc == 0) == (fields["status"] == "ok"), case
            if rc == 1:
                assert fields["reason"] and "failed" in err, case
                continue
            assert rc == 0 and fields["center_px"] is not None, case
            if body == "none":
                assert fields.get("range_m") is None and fields["photometric"] is False, case
                continue
            tol = 0.04 if method == "canny" else 0.01
            assert fields["range_m"] == pytest.approx(true_range, rel=tol), case
            assert all(np.isfinite(fields["position_cam_m"])) and fields["horizon_status"] == "ok", case
            if not photometric and method in ("du", "mortari", "zhang"):
                assert fields["photometric"] is True, case  # the correction ran (the offset model covers these)
    # on the zero-floor image every method measures the range (it once was dropped for a zero noise estimate)
    rc, out, _ = _run(capsys, ["measure", str(d / "zero.jpg"), "--camera", str(d / "cam.json"), "--sun-dir", *sun,
                               "--method", method, *BODY_OPTIONS["Moon"], "--json"])
    assert rc == 0 and json.loads(out)["range_m"] is not None


def test_an_oblate_body_without_orientation_and_options_that_do_not_apply_are_refused(tiny_images, capsys):
    d, _ = tiny_images
    base = ["measure", str(d / "zero.jpg"), "--camera", str(d / "cam.json")]
    rc, out, err = _run(capsys, [*base, "--body", "Mars"])
    assert rc == 2 and out == "" and "Mars is not a sphere" in err and "--body-quat" in err
    rc, out, err = _run(capsys, [*base, "--body", "Moon", "--no-photometric", "--psf-sigma", "0.8"])
    assert rc == 2 and out == "" and "--psf-sigma do not apply with --no-photometric" in err
    rc, out, err = _run(capsys, [*base, "--reflectance", "dataset"])
    assert rc == 2 and "applies to a dataset frame" in err
