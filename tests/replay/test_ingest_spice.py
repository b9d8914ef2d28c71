"""``opnav ingest spice``: kernels written from a simulated pass, ingested back, replay exactly as the simulated
dataset; missing kernels, times outside coverage and an unknown target exit 2 naming file, frame and what."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from ingest_fixtures import simulated_pass, write_pds3
from spice_fixtures import CAM_FRAME, SC_NAME, write_kernels

from opnav.mcap_format import DatasetReader
from replay.cli import main
from replay.harness import Workers
from replay.replay_cmd import ReplayOptions, replay_dataset

SCORE_FREE = ("crlb",)
"""frames.csv columns that differ by design: the simulator's Cramér–Rao bound is not in an ingested truth."""


@pytest.fixture(scope="module")
def kernels(tmp_path_factory):
    p = simulated_pass(tmp_path_factory.mktemp("pass"))
    return p, write_kernels(p, p.folder / "kernels")


def _args(p, k, out, *extra):
    s = p.scenario.sensor
    return ["ingest", "spice", str(k.frames_csv), "--kernels", str(k.meta), "--observer", SC_NAME, "--target", "MARS",
            "--camera-frame", CAM_FRAME, "--gain", repr(s.gain_e_per_dn), "--bias", repr(s.bias_dn),
            "--reflectance", p.scenario.surface.law.name, "-o", str(out), "--no-progress", *extra]


def _rows(report_dir):
    with open(report_dir / "frames.csv", newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


REL = 1e-5
"""Relative tolerance of replayed numbers: the two datasets' attitudes differ by ~1e-16 (one from SPICE's C-matrix,
one from the simulator's rotation), which the iterative solves (PSF width, reflectance fit) carry to their stopping
tolerance, ~1e-7 relative in the σs; the truth projections must agree to 1e-9 px."""


def _equal_cells(a: str, b: str, column: str, row: dict[str, str]) -> bool:
    """Equal within REL of the value or, for an innovation (a difference of two large numbers, often near zero), of its
    σ (``innovation_sigma_k``)."""
    try:
        x, y = float(a), float(b)
    except ValueError:
        return a == b
    if column.startswith("true_"):
        return abs(x - y) < 1e-9
    sigma = column.replace("innovation_", "innovation_sigma_")
    scale = abs(float(row[sigma])) if column.startswith("innovation_") and sigma in row else 0.0
    return (np.isnan(x) and np.isnan(y)) or x == pytest.approx(y, rel=REL, abs=max(1e-9, REL * scale))


def test_ingested_kernels_replay_like_the_simulation(kernels, tmp_path, capsys):
    p, k = kernels
    out = tmp_path / "spice.mcap"
    assert main(_args(p, k, out, "--abcorr", "NONE")) == 0, capsys.readouterr().err
    outcomes = [replay_dataset(path, ReplayOptions(), rrd=tmp_path / f"{path.stem}.rrd", report_dir=tmp_path / path.stem,
                               progress=False, plots=False, workers=Workers(0))
                for path in (p.dataset, out)]
    sim, ingested = (_rows(o.report_dir) for o in outcomes)
    assert len(sim) == len(ingested) == len(p.frames)
    assert [r["status"] for r in sim] == ["measured"] * len(p.frames)
    compared = [c for c in sim[0] if not any(w in c for w in SCORE_FREE) and not c.endswith("_ms") and "time" not in c]
    assert len(compared) > 20 and {"true_u_px", "center_u_px", "center_sigma_u_px"} <= set(compared)
    for a, b in zip(sim, ingested):
        different = [c for c in compared if not _equal_cells(a[c], b[c], c, a)]
        assert not different, {c: (a[c], b[c]) for c in different}
    labels = [o.metrics["dataset"]["truth"] for o in outcomes]
    assert labels == ["simulator truth", "reconstructed reference (SPICE kernels sim.tm, abcorr NONE; uncertainty unstated)"]
    for outcome, label in zip(outcomes, labels):
        assert f"## Measurement errors against {label}" in (outcome.report_dir / "report.md").read_text(encoding="utf-8")
        assert f"- errors are against: {label}" in _dataset_document(tmp_path / f"{outcome.report_dir.name}.rrd")


def _dataset_document(rrd) -> str:
    """The text of the recording's static ``/dataset`` document."""
    import rerun as rr

    for chunk in rr.chunk.RrdReader(rrd).stream().filter(content="/dataset").to_chunks():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.endswith(":text"):
                return str(batch.column(name)[0][0])
    return ""


def _refused(args, out, capsys, *needles):
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2, err
    for needle in needles:
        assert needle in err, err
    assert not out.exists() and not [q for q in out.parent.iterdir() if q.name.startswith(f".{out.name}.")]


def _args_with_meta(p, k, out, meta, old, new):
    """The ingest arguments with the meta-kernel replaced by a copy at ``meta`` in which ``old`` became ``new``."""
    text = k.meta.read_text(encoding="ascii")
    assert old in text
    meta.write_text(text.replace(old, new), encoding="ascii")
    args = _args(p, k, out)
    args[args.index("--kernels") + 1] = str(meta)
    return args


def test_missing_kernel_is_named(kernels, tmp_path, capsys):
    p, k = kernels
    out = tmp_path / "o.mcap"
    args = _args_with_meta(p, k, out, tmp_path / "broken.tm", "sim.bc", "absent.bc")
    _refused(args, out, capsys, "broken.tm: the kernels could not be loaded", "absent.bc")


def test_time_outside_the_kernels_is_named(kernels, tmp_path, capsys):
    p, k = kernels
    frames = tmp_path / "late.csv"
    lines = k.frames_csv.read_text(encoding="ascii").splitlines()
    name, t_ns, exposure = lines[-1].split(",")
    lines.append(f"{name},{int(t_ns) + 86_400_000_000_000},{exposure}")
    frames.write_text("\n".join(lines) + "\n", encoding="ascii")
    (tmp_path / name).write_bytes((p.folder / name).read_bytes())
    for other in p.images:
        (tmp_path / other).write_bytes((p.folder / other).read_bytes())
    out = tmp_path / "o.mcap"
    args = _args(p, k, out, "--abcorr", "NONE")
    args[2] = str(frames)
    _refused(args, out, capsys, f"late.csv: row {len(p.frames) + 1} (image '{name}')", "camera position (SPK",
             "SPKINSUFFDATA")


def test_unknown_target_is_named(kernels, tmp_path, capsys):
    p, k = kernels
    out = tmp_path / "o.mcap"
    args = _args(p, k, out)
    args[args.index("--target") + 1] = "VULCAN"
    _refused(args, out, capsys, "unknown target 'VULCAN'")


def test_camera_not_matching_the_images_is_named(kernels, tmp_path, capsys):
    p, k = kernels
    camera = tmp_path / "camera.json"
    camera.write_text('{"fx": 875.0, "fy": 875.0, "cx": 99.5, "cy": 99.5, "width": 200, "height": 200}', encoding="utf-8")
    out = tmp_path / "o.mcap"
    _refused(_args(p, k, out, "--camera", str(camera)), out, capsys, "row 1 (image 'frame_000.png')",
             "image is 128x128 px (W x H) but the camera is 200x200")


def test_ingest_pds_cli(kernels, tmp_path, capsys):
    p, k = kernels
    labels = [str(write_pds3(f, tmp_path, f"img{f.index}", upward=False, doy=False)) for f in p.frames]
    out = tmp_path / "pds.mcap"
    args = ["ingest", "pds", *labels, "--kernels", str(k.meta), "--observer", SC_NAME, "--target", "MARS",
            "--camera-frame", CAM_FRAME, "-o", str(out), "--no-progress"]
    assert main(args) == 0, capsys.readouterr().err
    frames = list(DatasetReader(out))
    assert [f.t_ns for f in frames] == [f.t_ns for f in p.frames]
    args[args.index("--camera-frame") + 1] = "NO_SUCH_FRAME"
    out = tmp_path / "o.mcap"
    args[args.index("-o") + 1] = str(out)
    _refused(args, out, capsys, "unknown camera frame 'NO_SUCH_FRAME'")


def test_kernels_without_the_ck_name_the_attitude(kernels, tmp_path, capsys):
    p, k = kernels
    out = tmp_path / "o.mcap"
    args = _args_with_meta(p, k, out, tmp_path / "nock.tm", "'$K/sim.bc'", "")
    _refused(args, out, capsys, "row 1 (image 'frame_000.png')", "camera attitude (CK + SCLK + FK: J2000 → OPNAV_SIM_CAM)")
