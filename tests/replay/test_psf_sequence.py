"""With the offset model (``--no-profile-fit``), replay solves the PSF of the photometric correction once, from the
first frames, and uses it for every frame; the limb-profile fit solves it with each frame's limb."""

import json
import warnings

import numpy as np
import pytest

from opnav.mcap_format import DatasetReader
from opnav.measure.psf_calibration import PsfCalibration
from replay.replay_cmd import ReplayOptions, replay_dataset
from replay.stages import build_pipeline, calibrate_psf

TRUE_PSF_PX = 0.8  # datasets/default.toml, which the small scenario shrinks
TILES = {"profile_fit": False}  # the offset model, whose PSF the sequence calibration solves


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The small scenario with a 16× shorter exposure: at 256² each pixel sees 16× the solid angle of the 1024²
    camera the exposure was set for, and the disk would sit at full well (a clipped limb looks sharper than its PSF)."""
    import re

    from replay_fixtures import make_dataset, small_scenario_text

    text = re.sub(r"(?m)^exposure_s = \S+", "exposure_s = 1.0e-5", small_scenario_text(6))
    path = make_dataset(tmp_path_factory.mktemp("psf") / "ds.mcap", text=text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(path)
        return path, reader.info, list(reader)


def test_the_sequence_psf_comes_from_the_first_frames_and_is_close_to_the_camera_s(small):
    _, info, frames = small
    cal = calibrate_psf(iter(frames), info, ReplayOptions(**TILES))
    assert cal.frames == (0, 1, 2, 3)
    assert cal.sigma_px in cal.per_frame_px
    own, _ = build_pipeline(info, ReplayOptions(**TILES))
    # each frame's share is the σ the frame's own correction solves
    assert cal.per_frame_px == tuple(own.extract(f).limb_offsets.psf_sigma_px for f in frames[:4])
    assert abs(cal.sigma_px - TRUE_PSF_PX) < 0.08, cal


def test_every_frame_is_corrected_with_the_sequence_psf(small):
    _, info, frames = small
    cal = calibrate_psf(iter(frames), info, ReplayOptions(**TILES))
    fixed, _ = build_pipeline(info, ReplayOptions(**TILES), psf=cal)
    own, _ = build_pipeline(info, ReplayOptions(**TILES))
    for frame in frames[4:]:  # frames the calibration did not use
        assert fixed.extract(frame).limb_offsets.psf_sigma_px == cal.sigma_px
        assert own.extract(frame).limb_offsets.psf_sigma_px != cal.sigma_px  # solved on the frame itself


@pytest.mark.parametrize("reflectance", ["dataset", "estimate"])
def test_a_frame_corrected_with_its_own_solve_as_the_sequence_psf_is_the_per_frame_result(small, reflectance):
    """The sequence PSF replaces the frame's own PSF solve and nothing else (with the law estimated, the law fit
    keeps the frame's edge width)."""
    _, info, frames = small
    options = ReplayOptions(reflectance=reflectance, **TILES)
    own, _ = build_pipeline(info, options)
    frame = frames[5]
    per_frame = own.extract(frame)
    fixed, _ = build_pipeline(info, options, psf=PsfCalibration(per_frame.limb_offsets.psf_sigma_px, (5,), (), ()))
    again = fixed.extract(frame)
    assert np.array_equal(again.limb_points.uv_px, per_frame.limb_points.uv_px)
    assert again.limb_offsets.sigma_px == per_frame.limb_offsets.sigma_px


@pytest.mark.parametrize("options", [ReplayOptions(photometric=False), ReplayOptions(method="canny"), ReplayOptions()])
def test_no_calibration_without_a_correction(small, options):
    _, info, frames = small
    assert calibrate_psf(iter(frames), info, options) is None


@pytest.mark.parametrize("per_frame", [False, True, None])
def test_the_report_says_where_the_psf_came_from(small, tmp_path, per_frame):
    """None: the limb-profile fit (the default), which fits the PSF with each frame's limb."""
    path, _, _ = small
    options = ReplayOptions() if per_frame is None else ReplayOptions(psf_per_frame=per_frame, **TILES)
    out = replay_dataset(path, options, rrd=tmp_path / "r.rrd", report_dir=tmp_path / "rep", progress=False, plots=False)
    psf = json.loads((tmp_path / "rep" / "metrics.json").read_text())["filter"]["psf"]
    assert out.metrics["frames"]["measured"] == 6
    if per_frame is None:
        assert psf == {"source": "fitted with each frame's limb"}
    elif per_frame:
        assert psf == {"source": "per frame"}
    else:
        assert psf["source"] == "sequence" and psf["frames"] == [0, 1, 2, 3] and psf["sigma_px"] in psf["per_frame_px"]
