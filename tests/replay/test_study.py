"""``opnav study``: study files, in-memory runs, the local and Dask executors (a real scheduler and two worker
processes on loopback), lost workers, failed runs, resuming, the summary."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from opnav.mcap_format import DatasetReader, write_dataset
from opnav.sim.scenario import ScenarioError
from opnav.sim.simulator import simulate

from replay.cli import main
from replay.harness import frame_values, run_replay
from replay.montecarlo import StudyOptions
from replay.stages import build_pipeline
from replay.study.engine import run_study
from replay.study.spec import StudyError, parse_study
from replay.study.summary import rms_ci

REPO = Path(__file__).resolve().parents[2]
STUDY = """\
[study]
name = "t"
scenario = "{scenario}"
runs = {runs}
seed = 70

[study.overrides]
"camera.width" = 96
"camera.height" = 96
"camera.fx" = 656.25
"camera.fy" = 656.25
"time.n_frames" = 3
"sensor.exposure_s" = 5.6e-6
"stars.count" = 800

[factors]
method = ["mortari", "zhang"]
measurement = ["horizon"]

[dispersions]
"optics.psf_sigma_px" = {{ uniform = [0.7, 1.0] }}
"trajectory.periapsis_altitude_m" = {{ normal = [8.0e6, 2.0e5] }}
{extra}"""


def _study(tmp: Path, runs: int = 4, extra: str = "") -> Path:
    path = tmp / "study.toml"
    path.write_text(STUDY.format(scenario=REPO / "datasets" / "default.toml", runs=runs, extra=extra), encoding="utf-8")
    return path


def _spec(tmp: Path, runs: int = 4, extra: str = ""):
    path = _study(tmp, runs, extra)
    return parse_study(path.read_text(), source=str(path))


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The 4-sample study run in this process: the table every executor must reproduce."""
    tmp = tmp_path_factory.mktemp("ref")
    run_study(_spec(tmp), tmp / "out", workers=1)
    return tmp / "out"


def _same_tables(a: Path, b: Path) -> None:
    for name in ("frames", "runs"):
        assert pq.read_table(a / f"{name}.parquet").num_rows > 0
        assert (a / f"{name}.parquet").read_bytes() == (b / f"{name}.parquet").read_bytes(), name


def test_study_file_draws_are_seeded_per_sample_and_key(tmp_path):
    spec = _spec(tmp_path)
    assert spec.cells == [{"method": "mortari", "measurement": "horizon"}, {"method": "zhang", "measurement": "horizon"}]
    d0, d1 = spec.draws(0), spec.draws(1)
    assert d0 == spec.draws(0) and d0 != d1 and 0.7 <= d0["optics.psf_sigma_px"] <= 1.0
    # adding a dispersion leaves the others' draws alone
    more = _spec(tmp_path, extra='"sensor.read_noise_e" = { choice = [5.0, 20.0] }\n')
    assert {k: v for k, v in more.draws(3).items() if k in d0} == spec.draws(3)
    sc = spec.scenario(1)
    assert sc.seed == 71 and sc.optics.psf_sigma_px == d1["optics.psf_sigma_px"] and sc.camera.width == 96
    assert sc.trajectory.periapsis_radius_m == pytest.approx(max(sc.body.radii_m) + d1["trajectory.periapsis_altitude_m"])
    assert sc.time.n_frames == 3 and sc.stars.seed == 1  # the base's fixed sky
    law = _spec(tmp_path, extra='"surface" = { choice = [{ reflectance = "minnaert", minnaert_k = 0.7 }] }\n')
    assert law.scenario(0).surface.reflectance == "minnaert" and law.scenario(0).surface.albedo == 0.17
    for extra, match in (('"sensor.read_noise_e" = { gamma = [1, 2] }\n', "one of uniform, normal, choice"),
                         ('"sensor.read_noise_e" = { uniform = [10.0, 5.0] }\n', "low < high"),
                         ('"optics.nope" = { uniform = [0.5, 1.0] }\n', r"optics.nope = 0.\d+ is not a known key")):
        with pytest.raises(ScenarioError, match=match):
            _spec(tmp_path, extra=extra)
    text, source = _study(tmp_path).read_text(), str(tmp_path / "study.toml")
    for old, new, match in (('"mortari", "zhang"', '"mortari", "sobel"', r'factors.method = "sobel" is not one of'),
                            ("seed = 70", "seed = 70\nrepeats = 2", r"study.repeats = 2 is not a known key"),
                            ('measurement = ["horizon"]', 'measurement = ["horizon"]\nphotometric = [true]', "factors.photometric"),
                            ('runs = 4', 'runs = 0', r"study.runs = 0 must be an integer >= 1")):
        with pytest.raises(StudyError, match=match):
            parse_study(text.replace(old, new), source=source)


def test_in_memory_replay_gives_the_rows_of_the_written_dataset(tmp_path):
    info, frames = simulate(_spec(tmp_path).scenario(0))
    frames = list(frames)
    write_dataset(tmp_path / "d.mcap", info, frames)
    reader = DatasetReader(tmp_path / "d.mcap")
    opts = StudyOptions(method="mortari")
    mem = run_replay(info, frames, build_pipeline(info, opts)[0]).rows
    disk = run_replay(reader.info, reader, build_pipeline(reader.info, opts)[0], skipped=lambda: reader.skipped).rows
    assert len(mem) == 3 and any(r.status == "measured" for r in mem)
    for a, b in zip(mem, disk, strict=True):
        np.testing.assert_array_equal(np.array(frame_values(a)[4:], float), np.array(frame_values(b)[4:], float))
        assert frame_values(a)[:4] == frame_values(b)[:4]


def test_reference_tables_are_keyed_by_run_and_factor_levels(reference):
    runs = pq.read_table(reference / "runs.parquet").to_pylist()
    frames = pq.read_table(reference / "frames.parquet")
    assert [r["run_id"] for r in runs] == [f"s{s:05d}/{m}/horizon" for s in range(4) for m in ("mortari", "zhang")]
    assert all(r["ok"] for r in runs) and {r["seed"] for r in runs} == {70, 71, 72, 73}
    assert frames.num_rows == 8 * 3 and set(frames["run_id"].to_pylist()) == {r["run_id"] for r in runs}
    # one simulation per sample serves both methods: same truth and draws, different estimates
    f = frames.to_pylist()
    a = [r for r in f if r["run_id"] == "s00001/mortari/horizon"]
    b = [r for r in f if r["run_id"] == "s00001/zhang/horizon"]
    assert [r["range_true_m"] for r in a] == [r["range_true_m"] for r in b]
    assert [r["center_u_px"] for r in a] != [r["center_u_px"] for r in b]
    assert runs[2]["disp.optics.psf_sigma_px"] == runs[3]["disp.optics.psf_sigma_px"] != runs[0]["disp.optics.psf_sigma_px"]
    phase = np.array(frames["phase_rad"].to_pylist())
    assert np.all((phase > np.radians(30)) & (phase < np.radians(40)))  # default.toml flies at ~35° phase


def test_killed_study_resumes_to_the_same_table(reference, tmp_path):
    """A study killed (SIGKILL) after its first sample is stored, then re-run: the same bytes as in one go."""
    study, out = _study(tmp_path), tmp_path / "out"
    cmd = [sys.executable, "-m", "replay.cli", "study", str(study), "--out", str(out), "--workers", "1", "--no-progress"]
    proc = subprocess.Popen(cmd, env=_env(), cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    t0, deadline = time.perf_counter(), time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / "manifest.json").exists() and json.loads((out / "manifest.json").read_text())["samples"]:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    print(f"first sample stored after {time.perf_counter() - t0:.1f} s")
    done = json.loads((out / "manifest.json").read_text())["samples"]
    assert 1 <= len(done) < 4 and not (out / "runs.parquet").exists(), done
    t0 = time.perf_counter()
    assert main(["study", str(study), "--out", str(out), "--workers", "1", "--record-worst", "1", "--no-progress"]) == 0
    print(f"killed after {len(done)} samples; resumed in {time.perf_counter() - t0:.1f} s")
    _same_tables(reference, out)
    # the recording of the worst run replays that very run: same final error as its row
    runs = pq.read_table(out / "runs.parquet").to_pylist()
    worst = max(runs, key=lambda r: r["final_error_frac_range"])
    name = worst["run_id"].replace("/", "_")
    assert (out / "worst" / f"{name}.rrd").stat().st_size > 0 and not list((out / "worst").glob("*.mcap"))
    metrics = json.loads((out / "worst" / f"{name}_report" / "metrics.json").read_text())
    assert metrics["position_error_m"]["final"] == pytest.approx(worst["final_error_m"], rel=1e-9)
    md = (out / "summary.md").read_text()
    assert "| mortari | horizon | 4/4 |" in md and ("inside" in md or "OUTSIDE" in md)
    assert re.search(r"\| zhang \| \d+ \| [\d.]+ \[[\d.]+, [\d.]+\] \|", md), md
    for p in ("error_vs_range.png", "error_vs_phase.png", "nees.png"):
        assert (out / p).stat().st_size > 0
    # another study in the same directory is refused, not mixed in
    other = _study(tmp_path).read_text().replace("seed = 70", "seed = 71")
    (tmp_path / "other.toml").write_text(other)
    assert main(["study", str(tmp_path / "other.toml"), "--out", str(out), "--workers", "1", "--no-progress"]) == 2


def test_a_failed_run_is_recorded_and_the_study_goes_on(tmp_path):
    spec = _spec(tmp_path, runs=4, extra='"surface.albedo" = { choice = [0.17, -1.0] }\n')
    bad = [s for s in range(4) if spec.draws(s)["surface.albedo"] < 0]
    assert 0 < len(bad) < 4  # the seed gives both kinds
    tables = run_study(spec, tmp_path / "out", workers=1)
    runs = tables["runs"].to_pylist()
    for r in runs:
        assert r["ok"] == (r["sample"] not in bad)
        if r["sample"] in bad:
            assert r["reason"].startswith("simulation failed: ScenarioError") and "surface.albedo" in r["reason"]
    assert set(tables["frames"]["sample"].to_pylist()) == set(range(4)) - set(bad)
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert {int(s) for s in manifest["samples"]} == {0, 1, 2, 3} and all(manifest["samples"][str(s)]["failed"] == 2 for s in bad)
    mtime = (tmp_path / "out" / "parts" / "sample_00000.runs.parquet").stat().st_mtime_ns
    run_study(spec, tmp_path / "out", workers=1)  # nothing re-run
    assert (tmp_path / "out" / "parts" / "sample_00000.runs.parquet").stat().st_mtime_ns == mtime


def test_rms_interval_resamples_runs():
    v, lo, hi = rms_ci(np.array([1.0, 4.0, 9.0, 16.0]), np.ones(4))
    assert v == pytest.approx(np.sqrt(7.5)) and 1.0 <= lo < v < hi <= 4.0
    assert rms_ci(np.array([4.0]), np.array([1]))[1:] == pytest.approx([np.nan, np.nan], nan_ok=True)


@pytest.fixture()
def dask_cluster(tmp_path):
    """A ``dask scheduler`` and two ``dask worker`` processes (one thread each, no nanny) on loopback (``python -m dask``:
    whatever is on PATH)."""
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file",
                               str(sched_file)], env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        for _ in range(2):
            procs.append(subprocess.Popen([sys.executable, "-m", "dask", "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard"],
                                          env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))  # fmt: skip
        from distributed import Client

        with Client(address, timeout=60, set_as_default=False) as client:  # the study must bring its own
            client.wait_for_workers(2, timeout=120)
            yield address, client, procs[1:]
    finally:
        for p in procs:
            p.kill()
            p.wait()


def test_dask_study_equals_the_local_one_though_a_worker_is_killed(dask_cluster, reference, tmp_path):
    """``opnav study --scheduler``: the worker running a study task is SIGKILLed; the scheduler reruns its task on the
    other worker, the study finishes with every run once, and the tables are the local executor's bytes."""
    address, client, workers = dask_cluster
    pids = client.run(os.getpid)
    out, box = tmp_path / "out", {}
    argv = ["study", str(_study(tmp_path)), "--out", str(out), "--scheduler", address, "--no-progress"]
    thread = threading.Thread(target=lambda: box.setdefault("code", main(argv)))
    thread.start()
    victim, deadline = None, time.monotonic() + 120
    while victim is None and time.monotonic() < deadline:
        busy = [w for w, keys in client.processing().items() if any(str(k).startswith("opnav-study-") for k in keys)]
        victim = busy[0] if busy else None
        time.sleep(0.02)
    assert victim is not None
    os.kill(pids[victim], signal.SIGKILL)
    next(p for p in workers if p.pid == pids[victim]).wait()
    thread.join(300)
    assert not thread.is_alive() and box["code"] == 0 and len(client.scheduler_info()["workers"]) == 1
    runs = pq.read_table(out / "runs.parquet").to_pylist()
    assert len({r["run_id"] for r in runs}) == len(runs) == 8 and all(r["ok"] for r in runs)
    manifest = json.loads((out / "manifest.json").read_text())["samples"]
    assert sorted(manifest, key=int) == ["0", "1", "2", "3"] and all(m == {"runs": 2, "failed": 0} for m in manifest.values())
    _same_tables(reference, out)


def test_local_pool_resubmits_the_samples_of_a_killed_worker(reference, tmp_path):
    """A worker of the local pool SIGKILLed mid-study: the pool is rebuilt, its unfinished samples run again, and the
    tables are the in-process ones (no sample lost or stored twice)."""
    import multiprocessing

    out, box = tmp_path / "out", {}
    thread = threading.Thread(target=lambda: box.setdefault("t", run_study(_spec(tmp_path), out, workers=2)))
    thread.start()
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and not ((out / "manifest.json").exists() and json.loads((out / "manifest.json").read_text())["samples"]):
        time.sleep(0.02)
    victim = multiprocessing.active_children()[0]
    os.kill(victim.pid, signal.SIGKILL)
    pending = 4 - len(json.loads((out / "manifest.json").read_text())["samples"])
    thread.join(300)
    assert not thread.is_alive() and pending >= 1
    runs = box["t"]["runs"].to_pylist()
    assert [r["run_id"] for r in runs] == [f"s{s:05d}/{m}/horizon" for s in range(4) for m in ("mortari", "zhang")]
    assert all(r["ok"] for r in runs), [r["reason"] for r in runs]
    _same_tables(reference, out)


# ---------------------------------------------------------------- given datasets (study.datasets)
GIVEN = """\
[study]
name = "g"
datasets = [{datasets}]

[factors]
method = ["mortari", "zhang"]
measurement = ["horizon"]
{extra}"""


def _same_rows(a: list[dict], b: list[dict]) -> bool:
    """Equal row dicts, NaN equal to NaN."""
    same = lambda x, y: x == y or (isinstance(x, float) and isinstance(y, float) and np.isnan(x) and np.isnan(y))  # noqa: E731
    return len(a) == len(b) and all(r.keys() == q.keys() and all(same(r[k], q[k]) for k in r) for r, q in zip(a, b))


def _write_sample(spec, sample: int, path: Path, *, truth: bool = True) -> None:
    import dataclasses

    info, frames = simulate(spec.scenario(sample))
    write_dataset(path, info, [f if truth else dataclasses.replace(f, truth=None) for f in frames])


@pytest.fixture(scope="module")
def given(tmp_path_factory):
    """Samples 0 and 1 of the reference study written as ``data/a.mcap`` and ``data/b.mcap``, and a study file
    ``given.toml`` replaying them (glob ``data/*.mcap``)."""
    tmp = tmp_path_factory.mktemp("given")
    spec = _spec(tmp)
    (tmp / "data").mkdir()
    for sample, name in ((0, "a"), (1, "b")):
        _write_sample(spec, sample, tmp / "data" / f"{name}.mcap")
    (tmp / "given.toml").write_text(GIVEN.format(datasets='"data/*.mcap"', extra=""))
    return tmp


def _given_spec(folder: Path, datasets: str = '"data/*.mcap"', extra: str = "", name: str = "given.toml"):
    path = folder / name
    path.write_text(GIVEN.format(datasets=datasets, extra=extra))
    return parse_study(path.read_text(), source=str(path))


def _copy_given(given: Path, tmp: Path) -> Path:
    import shutil

    shutil.copytree(given / "data", tmp / "data")
    return tmp


def test_study_file_names_given_datasets_by_path_or_glob(given, tmp_path):
    import hashlib

    spec = _given_spec(given)
    assert [d.label for d in spec.datasets] == ["data/a.mcap", "data/b.mcap"] and spec.units == ["d00000", "d00001"]
    assert spec.datasets[1].sha256 == hashlib.sha256((given / "data" / "b.mcap").read_bytes()).hexdigest()
    both = _given_spec(given, '"data/b.mcap", "data/*.mcap", "missing.mcap"', name="both.toml")
    assert [d.label for d in both.datasets] == ["data/b.mcap", "data/a.mcap", "missing.mcap"]  # each once, in file order
    assert both.datasets[2].sha256 == "" and "missing.mcap: cannot be read" in both.datasets[2].error
    with pytest.raises(StudyError, match=r'dispersions."optics.psf_sigma_px" = .* needs re-simulation'):
        _given_spec(given, extra='[dispersions]\n"optics.psf_sigma_px" = { uniform = [0.7, 1.0] }\n', name="x.toml")
    with pytest.raises(StudyError, match=r'study.datasets = "nope/\*.mcap" matches no file'):
        _given_spec(given, '"nope/*.mcap"', name="x.toml")
    with pytest.raises(StudyError, match=r"study.datasets = \[\] must be a non-empty list"):
        _given_spec(given, "", name="x.toml")
    with pytest.raises(StudyError, match=r"study.runs = 3 needs a scenario"):
        parse_study(GIVEN.format(datasets='"data/a.mcap"', extra="").replace('name = "g"', "runs = 3"), source=str(given / "x.toml"))
    with pytest.raises(StudyError, match=r"--runs needs a scenario"):
        spec.with_runs(2)
    # a scenario and given datasets: the simulated samples first, then the files
    import dataclasses

    assert dataclasses.replace(_spec(tmp_path, runs=1), datasets=spec.datasets[:1]).units == ["s00000", "d00000"]


def test_given_datasets_replay_as_their_simulated_samples(given, reference, tmp_path):
    """Each file is one sample replayed for every cell, keyed by its path and hash; its rows are those of the same
    sample simulated in memory (the reference study's samples 0 and 1); a corrupted file and one without truth are
    failed runs naming them; a second run redoes nothing; a changed file is run again, with a message."""
    import hashlib

    folder = _copy_given(given, tmp_path)
    (folder / "data" / "c.mcap").write_bytes(b"\x89MCAP0\r\n" + b"garbage" * 100)  # corrupted: magic, no records
    _write_sample(_spec(tmp_path), 2, folder / "data" / "d.mcap", truth=False)
    spec = _given_spec(folder)
    out, notes = tmp_path / "out", []
    tables = run_study(spec, out, workers=1, notify=notes.append)
    runs = tables["runs"].to_pylist()
    assert [r["run_id"] for r in runs] == [f"d{j:05d}/{m}/horizon" for j in range(4) for m in ("mortari", "zhang")]
    assert [r["dataset"] for r in runs[::2]] == ["data/a.mcap", "data/b.mcap", "data/c.mcap", "data/d.mcap"]
    for r in runs:
        assert r["dataset_sha256"] == hashlib.sha256((folder / r["dataset"]).read_bytes()).hexdigest()
    assert [r["ok"] for r in runs] == [True] * 4 + [False] * 4 and [r["seed"] for r in runs[:4]] == [70, 70, 71, 71]
    assert all(r["reason"].startswith("data/c.mcap: dataset unreadable") for r in runs[4:6]), runs[4]["reason"]
    assert all(r["reason"] == "data/d.mcap: no frame has truth (a study scores against it)" for r in runs[6:]), runs[6]
    frames, ref = tables["frames"].to_pylist(), pq.read_table(reference / "frames.parquet").to_pylist()
    assert {f["dataset"] for f in frames} == {"data/a.mcap", "data/b.mcap"}
    for j in range(2):
        for m in ("mortari", "zhang"):
            mine = [{k: v for k, v in f.items() if k not in ("run_id", "dataset")} for f in frames if f["run_id"] == f"d{j:05d}/{m}/horizon"]
            theirs = [{k: v for k, v in f.items() if k != "run_id"} for f in ref if f["run_id"] == f"s{j:05d}/{m}/horizon"]
            assert len(mine) == 3 and _same_rows(mine, theirs)
    manifest = json.loads((out / "manifest.json").read_text())["datasets"]
    assert manifest["d00002"] == {"runs": 2, "failed": 2, "path": "data/c.mcap", "sha256": runs[4]["dataset_sha256"]}
    parts = {p.name: p.stat().st_mtime_ns for p in (out / "parts").iterdir()}
    assert run_study(spec, out, workers=1, notify=notes.append)["runs"] == tables["runs"] and not notes
    assert {p.name: p.stat().st_mtime_ns for p in (out / "parts").iterdir()} == parts  # nothing re-run
    # b.mcap replaced by sample 3: noticed, only its runs redone, now sample 3's rows
    _write_sample(_spec(tmp_path), 3, folder / "data" / "b.mcap")
    again = run_study(_given_spec(folder), out, workers=1, notify=notes.append)
    assert len(notes) == 1 and notes[0].startswith("data/b.mcap: changed since its runs were stored") and "run again" in notes[0]
    changed = {n for n, t in parts.items() if (out / "parts" / n).stat().st_mtime_ns != t}
    assert changed == {f"dataset_00001.{t}.parquet" for t in ("frames", "runs", "timings")}
    assert again["runs"].to_pylist()[2]["seed"] == 73 and again["runs"].to_pylist()[2]["dataset_sha256"] != runs[2]["dataset_sha256"]
    summary = main(["study", str(folder / "given.toml"), "--out", str(out), "--workers", "1", "--no-progress"])
    assert summary == 0 and "4 given datasets (`data/a.mcap`" in (out / "summary.md").read_text()


def test_given_datasets_on_the_local_pool_and_dask_give_the_same_tables(given, dask_cluster, tmp_path):
    address, _, _ = dask_cluster
    spec = _given_spec(given)
    run_study(spec, tmp_path / "pool", workers=2)
    run_study(spec, tmp_path / "dask", scheduler=address)
    _same_tables(tmp_path / "pool", tmp_path / "dask")  # and in-process: the rows of the simulated samples (above)
    assert pq.read_table(tmp_path / "dask" / "runs.parquet")["ok"].to_pylist() == [True] * 4


def test_a_study_may_simulate_and_read_given_datasets(given, tmp_path):
    """A scenario with a dispersion and a given file: the file's draws are nulls of the draws' type, the simulated
    sample's dataset key is empty."""
    path = _study(tmp_path, runs=1)
    path.write_text(path.read_text().replace("seed = 70", f'seed = 70\ndatasets = ["{given / "data" / "a.mcap"}"]'))
    tables = run_study(parse_study(path.read_text(), source=str(path)), tmp_path / "out", workers=1)
    runs = tables["runs"].to_pylist()
    assert [r["run_id"][:6] for r in runs] == ["s00000", "s00000", "d00000", "d00000"] and all(r["ok"] for r in runs)
    assert [r["dataset"] for r in runs] == ["", "", str(given / "data" / "a.mcap"), str(given / "data" / "a.mcap")]  # as written
    assert runs[2]["disp.optics.psf_sigma_px"] is None and isinstance(runs[0]["disp.optics.psf_sigma_px"], float)
    assert tables["runs"].schema.field("disp.optics.psf_sigma_px").type == "double"
    # the file is sample 0 of this study: same rows as the simulated sample
    f = tables["frames"].to_pylist()
    strip = lambda rid: [{k: v for k, v in r.items() if k not in ("run_id", "dataset")} for r in f if r["run_id"] == rid]  # noqa: E731
    assert len(strip("s00000/mortari/horizon")) == 3 and _same_rows(strip("s00000/mortari/horizon"), strip("d00000/mortari/horizon"))
