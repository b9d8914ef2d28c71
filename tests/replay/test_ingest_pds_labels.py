"""``opnav ingest pds`` with the geometry from the labels (no kernels): PDS3 and PDS4 products of a simulated pass
give its frames; a partial label exits 2 naming the file and keyword, and nothing is written."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ingest_fixtures import pds3_geometry_lines, simulated_pass, write_pds3, write_pds4

from opnav.mcap_format import DatasetReader
from replay.cli import main


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    p = simulated_pass(tmp_path_factory.mktemp("pass"))
    camera = p.folder / "camera.json"
    camera.write_text(json.dumps(p.frames[0].camera.to_dict()), encoding="utf-8")
    return p, camera


def _args(labels, camera, out):
    return ["ingest", "pds", *map(str, labels), "--camera", str(camera), "--body", "Mars", "-o", str(out), "--no-progress"]


def test_label_geometry_cli_gives_the_simulated_frames(sim, tmp_path, capsys):
    p, camera = sim
    labels = [write_pds3(f, tmp_path, f"img{f.index}", upward=False, doy=False, extra=pds3_geometry_lines(f))
              if f.index % 2 else write_pds4(f, tmp_path, f"img{f.index}") for f in p.frames]
    out = tmp_path / "labels.mcap"
    assert main(_args(labels, camera, out)) == 0, capsys.readouterr().err
    reader = DatasetReader(out)
    assert reader.info.extra["truth.source"] == "PDS label geometry"
    for got, want in zip(reader, p.frames, strict=True):
        assert got.t_ns == want.t_ns
        np.testing.assert_array_equal(got.image, want.image)
        assert np.linalg.norm(got.truth.position_m - want.truth.position_m) < 1e-3


def test_partial_label_geometry_exits_2_and_writes_nothing(sim, tmp_path, capsys):
    p, camera = sim
    good = write_pds3(p.frames[0], tmp_path, "good", upward=False, doy=False, extra=pds3_geometry_lines(p.frames[0]))
    lines = [s for s in pds3_geometry_lines(p.frames[1]) if not s.startswith("QUATERNION")]
    bad = write_pds3(p.frames[1], tmp_path, "bad", upward=False, doy=False, extra=lines)
    out = tmp_path / "o.mcap"
    code = main(_args([good, bad], camera, out))
    err = capsys.readouterr().err
    assert code == 2, err
    assert "bad.lbl: label geometry is partial" in err and "no QUATERNION (or RIGHT_ASCENSION/DECLINATION/TWIST_ANGLE)" in err, err
    assert not out.exists() and not [q for q in tmp_path.iterdir() if q.name.startswith(f".{out.name}.")]


def test_kernels_without_observer_are_named(sim, tmp_path, capsys):
    p, camera = sim
    label = write_pds3(p.frames[0], tmp_path, "k", upward=False, doy=False)
    out = tmp_path / "o.mcap"
    assert main([*_args([label], camera, out), "--kernels", str(tmp_path / "none.tm")]) == 2
    assert "needs --observer, --target, --camera-frame" in capsys.readouterr().err
    assert not out.exists()
