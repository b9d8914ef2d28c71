"""A study's output directory: the manifest, each sample's tables written atomically, the joined tables.

Layout of ``DIR``::

    manifest.json                    study name and identity, samples done (rewritten atomically after each)
    parts/sample_XXXXX.{frames,runs,timings}.parquet   one simulated sample's tables (temp file + os.replace)
    parts/dataset_XXXXX.{frames,runs,timings}.parquet  one given dataset's tables
    frames.parquet, runs.parquet     all samples 0…runs−1, then the given datasets (reproducible bytes)
    timings.parquet                  simulate/replay seconds per run (wall-clock: not reproducible)

A sample counts as done when the manifest lists it and its parts exist; re-running the study runs only
the others (so a study can be interrupted at any time, or grown with a larger ``--runs``).  A given
dataset is done when the manifest lists it with the SHA-256 the file has now: a file changed since its
runs were stored is run again, and ``notify`` says so.  A sample is
written under its own name, so a result that arrives twice replaces itself and no run counts twice.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from replay.study.executors import run_dask, run_local
from replay.study.run import SampleResult
from replay.study.spec import StudyError, StudySpec

MANIFEST_VERSION = 1
TABLES = ("frames", "runs", "timings")


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """``write(tmp)`` to a temporary file beside ``path``, then rename it to ``path`` (no half-written file)."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_table(table: pa.Table, path: Path) -> None:
    """``table`` to Parquet at ``path`` atomically."""
    atomic_write(path, lambda p: pq.write_table(table, p))


def _part(out: Path, unit: str, table: str) -> Path:
    return out / "parts" / f"{'sample' if unit[0] == 's' else 'dataset'}_{unit[1:]}.{table}.parquet"


class Manifest:
    """The samples of the study in ``out`` that are done (``manifest.json``)."""

    def __init__(self, out: Path, spec: StudySpec) -> None:
        self.path = out / "manifest.json"
        self.data = {"version": MANIFEST_VERSION, "study": spec.name, "identity": spec.identity(), "samples": {}, "datasets": {}}
        if self.path.exists():
            old = json.loads(self.path.read_text())
            if old.get("identity") != spec.identity():
                raise StudyError(f"{out}: holds the results of another study ({old.get('study')!r}, identity "
                                 f"{old.get('identity')}; this one is {spec.identity()}): use another --out")
            self.data["samples"], self.data["datasets"] = old["samples"], old.get("datasets", {})

    def stale(self, spec: StudySpec, unit: str) -> str:
        """Why given dataset ``unit``'s stored runs no longer stand (its file changed since), or ``""``."""
        entry, given = self.data["datasets"].get(unit), spec.datasets[int(unit[1:])]
        if entry is None or entry["sha256"] == given.sha256:
            return ""
        return (f"{given.label}: changed since its runs were stored (sha256 {entry['sha256'][:12]}… → "
                f"{given.sha256[:12] or 'unreadable'}…): its runs are run again")

    def done(self, spec: StudySpec, unit: str) -> bool:
        listed = str(int(unit[1:])) in self.data["samples"] if unit[0] == "s" else unit in self.data["datasets"] and not self.stale(spec, unit)
        return listed and all(_part(self.path.parent, unit, t).exists() for t in TABLES)

    def record(self, spec: StudySpec, result: SampleResult) -> None:
        runs = result.runs
        entry = {"runs": runs.num_rows, "failed": runs.num_rows - sum(runs["ok"].to_pylist())}
        if result.unit[0] == "s":
            self.data["samples"][str(result.sample)] = entry
        else:
            given = spec.datasets[result.sample]
            self.data["datasets"][result.unit] = {**entry, "path": given.label, "sha256": given.sha256}
        text = json.dumps(self.data, indent=1, sort_keys=True) + "\n"
        atomic_write(self.path, lambda p: p.write_text(text))


def run_study(spec: StudySpec, out_dir: str | Path, *, workers: int = 2, scheduler: str | None = None,
              progress: Callable[[SampleResult], None] | None = None,
              notify: Callable[[str], None] | None = None) -> dict[str, pa.Table]:
    """Run the samples of ``spec`` not yet done in ``out_dir`` and return the joined tables (also written there).

    ``scheduler``: a Dask scheduler address (``workers`` is then the cluster's business); otherwise ``workers``
    local processes.  ``progress`` is called with each sample's result as it is stored, ``notify`` with a message for
each given dataset whose file changed since its runs were stored (they are run again).

    Raises
    ------
    StudyError
        ``out_dir`` holds another study, or ``workers`` < 1.
    """
    if workers < 1:
        raise StudyError(f"--workers must be >= 1, got {workers}")
    out = Path(out_dir)
    (out / "parts").mkdir(parents=True, exist_ok=True)
    manifest = Manifest(out, spec)
    for unit in spec.units:
        if unit[0] == "d" and (why := manifest.stale(spec, unit)) and notify is not None:
            notify(why)
    todo = [u for u in spec.units if not manifest.done(spec, u)]
    if todo:
        results = run_dask(spec, todo, scheduler) if scheduler else run_local(spec, todo, workers)
        for result in results:
            for name in TABLES:
                write_table(getattr(result, name), _part(out, result.unit, name))
            manifest.record(spec, result)
            if progress is not None:
                progress(result)
    tables = {name: pa.concat_tables([pq.read_table(_part(out, u, name)) for u in spec.units]) for name in TABLES}
    for name, table in tables.items():
        write_table(table, out / f"{name}.parquet")
    return tables
