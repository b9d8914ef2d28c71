import numpy as np
import pytest
from scenario_fixtures import TINY_TOML, write_tiny

import opnav.sim.simulator
from opnav.mcap_format import DatasetReader
from opnav.sim.scenario import load_scenario
from opnav.sim.simulator import simulate
from replay.cli import main


def _listing(directory):
    return sorted(p.name for p in directory.iterdir())


def test_simulate_writes_a_dataset_the_reader_opens(tmp_path, capsys):
    scenario = write_tiny(tmp_path)
    out = tmp_path / "tiny.mcap"
    assert main(["simulate", str(scenario), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "3/3" in err and "wrote 3 frames" in err  # the progress bar is on stderr
    reader = DatasetReader(out)
    frames = list(reader)
    assert reader.info.seed == 11 and reader.info.scenario == "tiny" and reader.info.body == "Mars"
    assert reader.info.extra["scenario_toml"] == TINY_TOML
    expected = list(simulate(load_scenario(scenario))[1])
    assert [f.index for f in frames] == [0, 1, 2]
    for got, want in zip(frames, expected):
        assert got.t_ns == want.t_ns
        np.testing.assert_array_equal(got.image, want.image)
        np.testing.assert_allclose(got.q_inertial_from_cam, want.q_inertial_from_cam, rtol=0, atol=1e-15)
        np.testing.assert_allclose(got.truth.center_px, want.truth.center_px, rtol=0, atol=1e-12)


def test_same_seed_same_bytes_and_overrides(tmp_path):
    scenario = write_tiny(tmp_path)
    a, b, c = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    assert main(["simulate", str(scenario), "-o", str(a), "--no-progress"]) == 0
    assert main(["simulate", str(scenario), "-o", str(b), "--no-progress"]) == 0
    assert a.read_bytes() == b.read_bytes()
    assert main(["simulate", str(scenario), "-o", str(c), "--frames", "2", "--seed", "5", "--no-progress"]) == 0
    reader = DatasetReader(c)
    frames = list(reader)
    assert len(frames) == 2 and reader.info.seed == 5


@pytest.mark.parametrize(
    "old, new, message",
    [
        ("fx = 200.0", "fx = -3", "tiny.toml: camera.fx = -3 must be > 0"),
        ("[sensor]", "[sensor]\nexposure = 1", "tiny.toml: sensor.exposure = 1 is not a known key"),
    ],
)
def test_bad_scenario_exits_2_and_writes_nothing(tmp_path, capsys, old, new, message):
    scenario = write_tiny(tmp_path, TINY_TOML.replace(old, new))
    out = tmp_path / "out.mcap"
    before = _listing(tmp_path)
    assert main(["simulate", str(scenario), "-o", str(out), "--no-progress"]) == 2
    assert message in capsys.readouterr().err
    assert _listing(tmp_path) == before


def test_bad_frames_option_exits_2(tmp_path, capsys):
    scenario = write_tiny(tmp_path)
    assert main(["simulate", str(scenario), "-o", str(tmp_path / "o.mcap"), "--frames", "0", "--no-progress"]) == 2
    assert "--frames = 0 must be an integer >= 1" in capsys.readouterr().err
    assert not (tmp_path / "o.mcap").exists()


def test_failure_while_rendering_leaves_no_partial_file(tmp_path, capsys, monkeypatch):
    scenario = write_tiny(tmp_path)
    out = tmp_path / "out.mcap"
    out_before = _listing(tmp_path)
    real = opnav.sim.simulator.render_frame
    calls = []

    def flaky(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise ValueError("sensor exploded")
        return real(*args, **kwargs)

    monkeypatch.setattr(opnav.sim.simulator, "render_frame", flaky)
    assert main(["simulate", str(scenario), "-o", str(out), "--no-progress", "--workers", "0"]) == 2  # counted here
    assert "sensor exploded" in capsys.readouterr().err
    assert len(calls) == 3  # two frames were already written to the temporary file
    assert _listing(tmp_path) == out_before


def test_geometric_failure_exits_2_before_writing(tmp_path, capsys):
    text = TINY_TOML.replace("offset_rad = [0.02, -0.01]", "offset_rad = [0.02, -0.01]\noffset_rate_radps = [0.002, 0.0]")
    scenario = write_tiny(tmp_path, text)
    out = tmp_path / "out.mcap"
    assert main(["simulate", str(scenario), "-o", str(out), "--no-progress"]) == 2
    assert "frame 2" in capsys.readouterr().err
    assert not out.exists()


def test_missing_output_directory(tmp_path, capsys):
    scenario = write_tiny(tmp_path)
    assert main(["simulate", str(scenario), "-o", str(tmp_path / "no" / "x.mcap"), "--no-progress"]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_a_failure_while_simulating_names_the_scenario_and_the_key(tmp_path, capsys):
    """Stars with no PSF fail in the renderer, after the scenario loaded: the message still names the file and the
    scenario keys to set (the long fuzz run classed it as a refusal naming nothing)."""
    scenario = write_tiny(tmp_path, TINY_TOML.replace("[optics]\n", "[optics]\npsf_sigma_px = 0.0\n"))
    out = tmp_path / "out.mcap"
    before = _listing(tmp_path)
    assert main(["simulate", str(scenario), "-o", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "tiny.toml: simulation failed" in err and "optics.psf_sigma_px" in err, err
    assert _listing(tmp_path) == before
