"""A study's output directory: the manifest, each sample's tables written atomically, the joined tables.

Layout of ``DIR``::

    manifest.json                    study name and identity, samples done (rewritten atomically after each)
    parts/sample_XXXXX.{frames,runs,timings}.parquet   one sample's tables (temp file + os.replace)
    frames.parquet, runs.parquet     all samples 0…runs−1 in sample order (reproducible bytes)
    timings.parquet                  simulate/replay seconds per run (wall-clock: not reproducible)

A sample counts as done when the manifest lists it and its parts exist; re-running the study runs only
the others (so a study can be interrupted at any time, or grown with a larger ``--runs``).  A sample is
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


def _part(out: Path, sample: int, table: str) -> Path:
    return out / "parts" / f"sample_{sample:05d}.{table}.parquet"


class Manifest:
    """The samples of the study in ``out`` that are done (``manifest.json``)."""

    def __init__(self, out: Path, spec: StudySpec) -> None:
        self.path = out / "manifest.json"
        self.data = {"version": MANIFEST_VERSION, "study": spec.name, "identity": spec.identity(), "samples": {}}
        if self.path.exists():
            old = json.loads(self.path.read_text())
            if old.get("identity") != spec.identity():
                raise StudyError(f"{out}: holds the results of another study ({old.get('study')!r}, identity "
                                 f"{old.get('identity')}; this one is {spec.identity()}): use another --out")
            self.data["samples"] = old["samples"]

    def done(self, sample: int) -> bool:
        return str(sample) in self.data["samples"] and all(_part(self.path.parent, sample, t).exists() for t in TABLES)

    def record(self, result: SampleResult) -> None:
        runs = result.runs
        self.data["samples"][str(result.sample)] = {"runs": runs.num_rows, "failed": runs.num_rows - sum(runs["ok"].to_pylist())}
        text = json.dumps(self.data, indent=1, sort_keys=True) + "\n"
        atomic_write(self.path, lambda p: p.write_text(text))


def run_study(spec: StudySpec, out_dir: str | Path, *, workers: int = 2, scheduler: str | None = None,
              progress: Callable[[SampleResult], None] | None = None) -> dict[str, pa.Table]:
    """Run the samples of ``spec`` not yet done in ``out_dir`` and return the joined tables (also written there).

    ``scheduler``: a Dask scheduler address (``workers`` is then the cluster's business); otherwise ``workers``
    local processes.  ``progress`` is called with each sample's result as it is stored.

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
    todo = [s for s in range(spec.runs) if not manifest.done(s)]
    if todo:
        results = run_dask(spec, todo, scheduler) if scheduler else run_local(spec, todo, workers)
        for result in results:
            for name in TABLES:
                write_table(getattr(result, name), _part(out, result.sample, name))
            manifest.record(result)
            if progress is not None:
                progress(result)
    tables = {name: pa.concat_tables([pq.read_table(_part(out, s, name)) for s in range(spec.runs)]) for name in TABLES}
    for name, table in tables.items():
        write_table(table, out / f"{name}.parquet")
    return tables
