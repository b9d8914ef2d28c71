"""The report's plots drawn by forked processes: the same files as drawn in-process, listed in report.md, errors raised."""

from __future__ import annotations

import pytest
from replay_fixtures import make_dataset

from replay import report_plots
from replay.harness import Workers
from replay.replay_cmd import ReplayOptions, replay_dataset
from replay.report import _table, compute_metrics


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("plots")
    dataset = make_dataset(tmp / "small.mcap", 4)
    out = replay_dataset(dataset, ReplayOptions(), rrd=tmp / "r.rrd", report_dir=tmp / "report", progress=False,
                         workers=Workers(0))  # fmt: skip
    metrics = compute_metrics(out.result)
    metrics["options"] = ReplayOptions().as_dict()
    return out, _table(out.result), metrics


def test_forked_plots_are_the_in_process_plots_byte_for_byte(replayed, tmp_path, monkeypatch):
    out, table, metrics = replayed
    report_md = (out.report_dir / "report.md").read_text()
    listed = [line[2:].split("]")[0] for line in report_md.splitlines() if line.startswith("![")]
    assert listed == [n for n in (f.__name__ + ".png" for f in report_plots.FIGURES) if (out.report_dir / n).is_file()]
    assert {"measurement_errors.png", "position_error.png", "consistency.png", "timing.png"} <= set(listed)
    three = (report_plots.measurement_errors, report_plots.consistency, report_plots.timing)  # (matplotlib is slow)
    monkeypatch.setattr(report_plots, "FIGURES", three)
    serial, forked = tmp_path / "serial", tmp_path / "forked"
    serial.mkdir()
    forked.mkdir()
    names = report_plots.write_plots(table, serial, metrics, workers=0)
    assert names == ["measurement_errors.png", "consistency.png", "timing.png"]
    assert report_plots.write_plots(table, forked, metrics, workers=2) == names
    assert sorted(p.name for p in forked.iterdir()) == sorted(names)
    for name in names:
        assert (forked / name).read_bytes() == (serial / name).read_bytes(), name


def test_a_figure_that_fails_in_a_worker_fails_the_report(replayed, tmp_path, monkeypatch):
    _, table, metrics = replayed

    def broken(d, out):
        raise RuntimeError("figure failed")

    monkeypatch.setattr(report_plots, "FIGURES", (*report_plots.FIGURES[:2], broken))
    with pytest.raises(RuntimeError, match="figure failed"):
        report_plots.write_plots(table, tmp_path, metrics, workers=2)
