"""Where a study's samples run: this process, a local process pool, or a Dask distributed cluster.

Each executor yields one :class:`~replay.study.run.SampleResult` per sample asked for (a
:attr:`~replay.study.spec.StudySpec.units` name), in completion
order, never two for the same sample.  A worker process that dies takes its samples with it: the local
pool is rebuilt and they are resubmitted, Dask's scheduler reschedules them on another worker
(``distributed.scheduler.allowed-failures``, :data:`ALLOWED_FAILURES`); a sample lost more often than
that comes back as failed runs naming the loss.  Results are pure functions of (spec, sample), so the
tables are the same whichever executor ran them.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from replay.study.run import SampleResult, failed_unit, run_unit
from replay.study.spec import StudySpec

ALLOWED_FAILURES = 3
"""How many times a sample's worker may die before the sample is recorded as failed."""


def run_local(spec: StudySpec, samples: Sequence[str], workers: int) -> Iterator[SampleResult]:
    """``workers`` spawned processes (1: this process)."""
    if workers == 1:
        for s in samples:
            yield run_unit(spec, s)
        return
    losses = {s: 0 for s in samples}
    todo = list(samples)
    while todo:
        with ProcessPoolExecutor(min(workers, len(todo)), mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {pool.submit(run_unit, spec, s): s for s in todo}
            pending, todo = set(futures), []
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in sorted(done, key=futures.get):
                    s = futures[fut]
                    try:
                        yield fut.result()
                    except BrokenProcessPool as exc:  # a worker died: every unfinished sample is resubmitted
                        losses[s] += 1
                        if losses[s] > ALLOWED_FAILURES:
                            yield failed_unit(spec, s, f"worker lost {losses[s]} times: {exc}")
                        else:
                            todo.append(s)


def run_dask(spec: StudySpec, samples: Sequence[str], scheduler: str) -> Iterator[SampleResult]:
    """The cluster of the Dask scheduler at ``scheduler`` (``tcp://HOST:PORT``); one task per sample, keyed by the
    study's identity and the sample, so resubmitting a sample is the same task."""
    from distributed import Client, as_completed

    with Client(scheduler, set_as_default=False) as client:
        futures = {client.submit(run_unit, spec, s, key=f"opnav-study-{spec.identity()}-{s}", retries=0): s for s in samples}
        for fut in as_completed(list(futures), loop=client.loop):
            s = futures[fut]
            try:
                yield fut.result()
            except Exception as exc:  # KilledWorker: lost on more than allowed-failures workers
                yield failed_unit(spec, s, f"dask task failed: {type(exc).__name__}: {exc}")
            fut.release()
