"""The replay frame loop: stream frames, run the stages, score against truth, account for every frame.

Data flow (one frame at a time, constant memory)::

    DatasetReader ──Frame──▶ extract ──ExtractionResult──▶ attitude ──AttitudeUsed | None──▶ measure
          │                                                                                   │
          │                                                  FilterStep ◀── filter ◀──Measurement
          │                                                      │
          │                                  score_frame (every error against Frame.truth)
          │                                                      ▼
          └── SkippedFrame (unreadable) ──▶ FrameRecord (the stage records + FrameRow of scalars)
                                                                 │
                          on_record(record) (Rerun logging) ; row → RowSpool (frames.csv) or kept

The records crossing this boundary are the library's own types (``ExtractionResult``,
``Measurement``, ``filter.ekf.FilterStep``) plus :class:`AttitudeUsed` when the pipeline solves
the attitude from the stars (None: the frame's stored attitude).  Extraction, attitude and
measurement are pure functions of the frame, so with :class:`Workers` they run for
frames k+1, k+2, … (threads or processes, a bounded number in flight) while the calling thread runs
the stateful filter step, scoring and logging of frame k; results are taken back in frame order,
so every output is the same as in-process.  A worker that fails (raises outside the stages,
crashes) costs that frame a ``no_measurement`` row naming the failure, never the replay.

Only the :class:`FrameRow` scalars outlive a frame once it has been handed to ``on_record``; with a
:class:`RowSpool` they are streamed to ``frames.csv``/``timings.csv`` as they come and not kept, so
memory stays flat with sequence length (the report reads the columns back at the end).  Every frame
in the selection ends in exactly one
:data:`STATUSES` bucket:

- ``measured``: a measurement was produced and the filter used it;
- ``no_measurement``: extraction or measurement failed (the filter only predicted) — including a
  stage that raised on this frame, which is named in the reason instead of ending the replay;
- ``gated``: a measurement was produced but the filter's NIS gate rejected it;
- ``unreadable``: the reader could not decode the frame (damaged or truncated file).

Errors are computed against the frame's truth channel (``Frame.truth``) with the exact geometry,
never against another output of the same algorithm.
"""

from __future__ import annotations

import csv
import multiprocessing
import os
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from multiprocessing.shared_memory import SharedMemory
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from filter.ekf import FilterStep
from opnav.failure import Failure
from opnav.frame import DatasetInfo, Frame
from opnav.geometry import conic_to_ellipse
from opnav.limb.result import ExtractionResult
from opnav.measure.measurement import Measurement
from opnav.stars.attitude import StarAttitude, attitude_error_rad
from opnav.stars.detect import StarDetections
from opnav.workers import die_with_parent, worker_forks

F64 = NDArray[np.float64]

STATUSES = ("measured", "no_measurement", "gated", "unreadable")
STAGES = ("decode", "extraction", "measurement", "filter", "logging")
INNOVATION_SLOTS = 3
"""Innovation components kept per row (every measurement model of ``filter.models`` has 3)."""
INNOVATION_COMPONENTS = {
    "los_diameter": (("LOS α", "rad"), ("LOS β", "rad"), ("angular diameter", "rad")),
    "pixel_radius": (("centre u", "px"), ("centre v", "px"), ("apparent radius", "px")),
    "position": (("body centre x_cam", "m"), ("body centre y_cam", "m"), ("body centre z_cam", "m")),
}
"""(name, unit) of each innovation component by ``FilterStep.model`` (``filter.models.ModelKind`` value)."""


@dataclass(frozen=True)
class Selection:
    """Which frames of a dataset to replay.

    ``frames``: half-open index range [A, B) (``None`` ends open); ``start_ns``/``end_ns``: closed
    time window on ``t_ns``; ``every``: keep every N-th frame of what remains, counted by index
    from the first selected index.
    """

    frame_start: int | None = None
    frame_end: int | None = None
    start_ns: int | None = None
    end_ns: int | None = None
    every: int = 1

    def __post_init__(self) -> None:
        if self.every < 1:
            raise ValueError(f"--every must be a positive integer, got {self.every}")
        if self.frame_start is not None and self.frame_end is not None and self.frame_end <= self.frame_start:
            raise ValueError(f"--frames A:B needs B > A, got {self.frame_start}:{self.frame_end}")
        if self.start_ns is not None and self.end_ns is not None and self.end_ns < self.start_ns:
            raise ValueError("--end must not be before --start")

    def expected_count(self, n_frames: int | None) -> int | None:
        """Frames this selection keeps of a dataset of ``n_frames`` indexed frames (for a progress total); None
        when that is unknown or a time window decides."""
        if n_frames is None or self.start_ns is not None or self.end_ns is not None:
            return None
        a = self.frame_start or 0
        b = n_frames if self.frame_end is None else min(self.frame_end, n_frames)
        return len(range(a, b, self.every)) if b > a else 0

    def contains_time(self, t_ns: int) -> bool:
        """True if ``t_ns`` is inside the time window (for frames of unknown index)."""
        return (self.start_ns is None or t_ns >= self.start_ns) and (self.end_ns is None or t_ns <= self.end_ns)

    def contains(self, index: int, t_ns: int | None) -> bool:
        """True if frame ``index`` at ``t_ns`` (``None`` if unknown) is selected."""
        if self.frame_start is not None and index < self.frame_start:
            return False
        if self.frame_end is not None and index >= self.frame_end:
            return False
        if t_ns is not None:
            if self.start_ns is not None and t_ns < self.start_ns:
                return False
            if self.end_ns is not None and t_ns > self.end_ns:
                return False
        first = self.frame_start or 0
        return (index - first) % self.every == 0


@dataclass(frozen=True)
class FrameRow:
    """Scalars kept per frame for the report (all errors are estimate − truth, SI units).

    ``reason`` says why a frame is not ``measured`` and, with ``--attitude stars``, why its stored
    attitude was used (``"stored attitude used — <solve status>: …"``, joined with ``"; "``).
    ``center_*`` are ideal pixels (``center_sigma_px``: the measurement's reported 1σ per axis);
    ``los_error_rad`` is the angle between the measured LOS and the true body-centre direction in
    the camera frame; ``meas_position_error_m`` is the horizon position's error (inertial, through
    the true attitude, so only the image measurement is scored).  Filter position errors and
    one-sigmas are inertial (``position_*``) and along-range / two cross-range
    (``position_*_rtn_m``, axes of :func:`range_frame`); ``nees`` is the position NEES (3 dof),
    ``nis``/``nis_dof`` the filter step's NIS and measurement dimension.  ``center_nees`` (2 dof)
    and ``meas_position_nees`` (3 dof) are the measurement's own normalised errors against its
    reported covariances (≈ dof on average when those are honest).  ``center_crlb_px`` (√tr of the
    truth's centre bound, px) and ``radius_crlb_rad`` (its apparent-radius bound in rad) are the
    simulator's Cramér–Rao bounds (``FrameTruth.crlb_*``).  ``attitude_error_stored_rad`` and
    ``attitude_error_stars_rad`` (3,) are the rotation-vector errors δθ (R_est = R_true exp([δθ]×),
    camera frame, rad) of the stored attitude and of the star solve, scored with ``--attitude stars``
    only (the star one when the solve succeeded); the recording plots them, ``frames.csv`` has no
    columns for them (rows read back from it have NaN there).  ``velocity_*_rtn_mps`` are the filter's
    velocity error and 1σ on the same along/cross-range axes, m/s; ``meas_position_*_rtn_m`` the
    horizon position's error and its reported 1σ there, m; ``innovation`` and ``innovation_sigma``
    the step's innovation z − h(x⁻) and √diag S per measurement component (units of the model:
    :data:`INNOVATION_COMPONENTS`; NaN past its dimension).  NaN where a quantity does not exist
    for the frame (no truth or no bound, no measurement, filter not initialised).
    """

    index: int
    t_ns: int
    status: str
    reason: str
    center_px: F64
    center_true_px: F64
    center_error_px: F64
    center_sigma_px: F64
    radius_error_rad: float
    los_error_rad: float
    range_true_m: float
    meas_position_error_m: F64
    position_error_m: F64
    position_sigma_m: F64
    position_error_rtn_m: F64
    position_sigma_rtn_m: F64
    nees: float
    nis: float
    nis_dof: int
    timings_ms: dict[str, float] = field(default_factory=dict)
    center_nees: float = float("nan")
    meas_position_nees: float = float("nan")
    center_crlb_px: float = float("nan")
    radius_crlb_rad: float = float("nan")
    attitude_error_stored_rad: F64 = field(default_factory=lambda: _nan(3))
    attitude_error_stars_rad: F64 = field(default_factory=lambda: _nan(3))
    velocity_error_rtn_mps: F64 = field(default_factory=lambda: _nan(3))
    velocity_sigma_rtn_mps: F64 = field(default_factory=lambda: _nan(3))
    meas_position_error_rtn_m: F64 = field(default_factory=lambda: _nan(3))
    meas_position_sigma_rtn_m: F64 = field(default_factory=lambda: _nan(3))
    innovation: F64 = field(default_factory=lambda: _nan(INNOVATION_SLOTS))
    innovation_sigma: F64 = field(default_factory=lambda: _nan(INNOVATION_SLOTS))


FRAME_COLUMNS = (
    "index", "t_ns", "status", "reason", "center_u_px", "center_v_px", "true_u_px", "true_v_px",
    "center_sigma_u_px", "center_sigma_v_px", "radius_error_rad", "los_error_rad", "range_true_m",
    "meas_pos_err_x_m", "meas_pos_err_y_m", "meas_pos_err_z_m",
    "pos_err_x_m", "pos_err_y_m", "pos_err_z_m", "sigma_x_m", "sigma_y_m", "sigma_z_m",
    "err_along_m", "err_cross1_m", "err_cross2_m", "sigma_along_m", "sigma_cross1_m", "sigma_cross2_m",
    "nees", "nis", "nis_dof", "center_nees", "meas_position_nees", "center_crlb_px", "radius_crlb_rad",
    "vel_err_along_mps", "vel_err_cross1_mps", "vel_err_cross2_mps",
    "vel_sigma_along_mps", "vel_sigma_cross1_mps", "vel_sigma_cross2_mps",
    "meas_err_along_m", "meas_err_cross1_m", "meas_err_cross2_m",
    "meas_sigma_along_m", "meas_sigma_cross1_m", "meas_sigma_cross2_m",
    "innovation_0", "innovation_1", "innovation_2", "innovation_sigma_0", "innovation_sigma_1", "innovation_sigma_2",
)  # fmt: skip
"""Columns of ``frames.csv``, one line per :class:`FrameRow` (floats written exactly, ``nan`` where absent)."""

_INT_COLUMNS = ("index", "t_ns", "nis_dof")
_STR_COLUMNS = ("status", "reason")


def frame_values(r: FrameRow) -> list:
    """The :data:`FRAME_COLUMNS` values of one row (Python ints, floats and strings)."""
    floats = (
        *r.center_px, *r.center_true_px, *r.center_sigma_px, r.radius_error_rad, r.los_error_rad, r.range_true_m,
        *r.meas_position_error_m, *r.position_error_m, *r.position_sigma_m, *r.position_error_rtn_m,
        *r.position_sigma_rtn_m, r.nees, r.nis,
    )  # fmt: skip
    extra = (*r.velocity_error_rtn_mps, *r.velocity_sigma_rtn_mps, *r.meas_position_error_rtn_m, *r.meas_position_sigma_rtn_m,
             *r.innovation, *r.innovation_sigma)  # fmt: skip
    return [int(r.index), int(r.t_ns), r.status, r.reason, *map(float, floats), int(r.nis_dof),
            float(r.center_nees), float(r.meas_position_nees), float(r.center_crlb_px), float(r.radius_crlb_rad),
            *map(float, extra)]  # fmt: skip


class RowSpool:
    """Streams rows to ``<directory>/frames.csv`` (:data:`FRAME_COLUMNS`) and ``timings.csv`` (one line
    ``row, stage, ms`` per stage time, ``row`` the 0-based line of ``frames.csv``) as they come.

    Python's ``csv`` writes floats with ``repr``, so reading back gives the same bits.  Use as a
    context manager or call :meth:`close`.
    """

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.frames_csv = self.directory / "frames.csv"
        self.timings_csv = self.directory / "timings.csv"
        self._frames = open(self.frames_csv, "w", newline="")
        self._timings = open(self.timings_csv, "w", newline="")
        self._fw, self._tw = csv.writer(self._frames), csv.writer(self._timings)
        self._fw.writerow(FRAME_COLUMNS)
        self._tw.writerow(("row", "stage", "ms"))
        self.n_rows = 0

    def write(self, row: FrameRow) -> None:
        self._fw.writerow(frame_values(row))
        self._tw.writerows((self.n_rows, k, float(v)) for k, v in row.timings_ms.items())
        self.n_rows += 1

    def close(self) -> None:
        self._frames.close()
        self._timings.close()

    def __enter__(self) -> RowSpool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _parse(name: str, text: str):
    if name in _STR_COLUMNS:
        return text
    return int(text) if name in _INT_COLUMNS else float(text)


def read_frame_values(frames_csv: str | Path) -> Iterator[list]:
    """The rows of a ``frames.csv`` written by :class:`RowSpool`, parsed, one list per line.

    Raises
    ------
    ValueError
        If the header is not :data:`FRAME_COLUMNS`.
    """
    with open(frames_csv, newline="") as f:
        reader = csv.reader(f)
        header = tuple(next(reader, ()))
        if header != FRAME_COLUMNS:
            raise ValueError(f"{frames_csv}: not a replay frames.csv (header {header[:4]}…)")
        for line in reader:
            yield [_parse(n, t) for n, t in zip(FRAME_COLUMNS, line)]


def read_timings(timings_csv: str | Path) -> Iterator[tuple[int, str, float]]:
    """``(row, stage, ms)`` triples of a ``timings.csv`` written by :class:`RowSpool`, in file order."""
    with open(timings_csv, newline="") as f:
        reader = csv.reader(f)
        next(reader, None)
        for row, stage, ms in reader:
            yield int(row), stage, float(ms)


def row_from_values(values: Sequence, timings_ms: dict[str, float]) -> FrameRow:
    """Inverse of :func:`frame_values` (``center_error_px`` is ``center − true`` as in :func:`score_frame`)."""
    v = dict(zip(FRAME_COLUMNS, values))
    a = lambda *names: np.array([v[n] for n in names], dtype=np.float64)  # noqa: E731
    center, true = a("center_u_px", "center_v_px"), a("true_u_px", "true_v_px")
    return FrameRow(
        v["index"], v["t_ns"], v["status"], v["reason"], center, true, center - true, a("center_sigma_u_px", "center_sigma_v_px"),
        v["radius_error_rad"], v["los_error_rad"], v["range_true_m"], a("meas_pos_err_x_m", "meas_pos_err_y_m", "meas_pos_err_z_m"),
        a("pos_err_x_m", "pos_err_y_m", "pos_err_z_m"), a("sigma_x_m", "sigma_y_m", "sigma_z_m"),
        a("err_along_m", "err_cross1_m", "err_cross2_m"), a("sigma_along_m", "sigma_cross1_m", "sigma_cross2_m"),
        v["nees"], v["nis"], v["nis_dof"], timings_ms, v["center_nees"], v["meas_position_nees"],
        v["center_crlb_px"], v["radius_crlb_rad"],
        velocity_error_rtn_mps=a("vel_err_along_mps", "vel_err_cross1_mps", "vel_err_cross2_mps"),
        velocity_sigma_rtn_mps=a("vel_sigma_along_mps", "vel_sigma_cross1_mps", "vel_sigma_cross2_mps"),
        meas_position_error_rtn_m=a("meas_err_along_m", "meas_err_cross1_m", "meas_err_cross2_m"),
        meas_position_sigma_rtn_m=a("meas_sigma_along_m", "meas_sigma_cross1_m", "meas_sigma_cross2_m"),
        innovation=a(*(f"innovation_{i}" for i in range(INNOVATION_SLOTS))),
        innovation_sigma=a(*(f"innovation_sigma_{i}" for i in range(INNOVATION_SLOTS))),
    )  # fmt: skip


@dataclass(frozen=True)
class AttitudeUsed:
    """The camera attitude a frame's measurement and filter step used when the pipeline solves for it
    (``--attitude stars``), and where it came from.

    ``source``: ``"stars"``, or ``"stored"`` when the solve failed (``fallback`` says why: the solve's
    failure, or no noise estimate for the star detector).  ``q_inertial_from_cam`` (x, y, z, w) and
    ``cov_rad2`` (3, 3), the camera-frame rotation-vector covariance, rad² (the star solve's, or
    diag σ² of the dataset's stored-attitude σ).  ``solve`` and ``detections``: the star solve and the
    detected stars (None when not run).  ``timings_ms``: ``detect`` (star detection) and ``solve``
    (identification and Wahba), ms.
    """

    source: str
    q_inertial_from_cam: F64
    cov_rad2: F64
    fallback: Failure | None
    solve: StarAttitude | None
    detections: StarDetections | None
    timings_ms: dict[str, float] = field(default_factory=dict)

    @property
    def reason(self) -> str:
        """Why the stored attitude was used, ``"code: reason"`` ("" when the stars gave the attitude)."""
        return "" if self.fallback is None else str(self.fallback)


@dataclass(frozen=True)
class FrameRecord:
    """Everything known about one frame after the stages ran: the stage records for logging and its row.

    ``frame`` is ``None`` for an unreadable frame (as received: with its stored attitude); the stage
    records are ``None`` when the stage did not run, ``attitude`` also when the pipeline uses the
    stored attitude (:attr:`Pipeline.attitude`).
    """

    row: FrameRow
    frame: Frame | None
    extraction: ExtractionResult | None
    attitude: AttitudeUsed | None
    measurement: Measurement | None
    step: FilterStep | None


@dataclass(frozen=True)
class ReplayResult:
    """Outcome of a replay: dataset metadata, the rows kept in memory (``kept_rows``, empty when they
    were spooled), the counts and notes of file damage that could not be tied to a frame.

    ``spool`` is the directory of the :class:`RowSpool` the rows were streamed to (None: kept);
    :attr:`rows` gives one row per selected frame (time order) either way.
    """

    info: DatasetInfo
    kept_rows: tuple[FrameRow, ...]
    counts: dict[str, int]
    damage: tuple[str, ...]
    wall_s: float
    filter_summary: dict
    spool: Path | None = None

    @property
    def rows(self) -> tuple[FrameRow, ...]:
        """Every row in time order (read back from the spool when there is one: O(frames) memory;
        :meth:`iter_rows` streams them)."""
        return self.kept_rows if self.spool is None else tuple(self.iter_rows())

    def iter_rows(self) -> Iterator[FrameRow]:
        """The rows one at a time, in time order (from the spool without holding them all)."""
        if self.spool is None:
            yield from self.kept_rows
            return
        timings = read_timings(self.spool / "timings.csv")
        pending = next(timings, None)
        for i, values in enumerate(read_frame_values(self.spool / "frames.csv")):
            row_timings: dict[str, float] = {}
            while pending is not None and pending[0] == i:
                row_timings[pending[1]] = pending[2]
                pending = next(timings, None)
            yield row_from_values(values, row_timings)

    @property
    def usable(self) -> bool:
        """True if at least one frame was read."""
        return self.counts["total"] > self.counts["unreadable"]


def stored_attitude(frame: Frame, extraction: ExtractionResult) -> None:
    """The attitude stage of a pipeline that uses each frame's stored attitude (and the filter's configured σ): None."""


@dataclass(frozen=True)
class Pipeline:
    """The stages as callables on one frame; built by :func:`replay.stages.build_pipeline`.

    ``extract(frame) -> ExtractionResult``; ``attitude(frame, extraction) -> AttitudeUsed | None``
    (None: the frame's stored attitude, :func:`stored_attitude`);
    ``measure(frame, extraction, attitude) -> Measurement``; ``step(frame, measurement or None,
    attitude) -> FilterStep``; ``summary() -> dict`` of the filter.  ``frame`` is always the frame as
    read (stored attitude); the stages that take ``attitude`` apply it.
    """

    extract: Callable[[Frame], ExtractionResult]
    measure: Callable[[Frame, ExtractionResult, AttitudeUsed | None], Measurement]
    step: Callable[[Frame, Measurement | None, AttitudeUsed | None], FilterStep]
    summary: Callable[[], dict]
    attitude: Callable[[Frame, ExtractionResult], AttitudeUsed | None] = stored_attitude


@dataclass(frozen=True)
class Analysis:
    """The pure per-frame stages' output (extraction → attitude → measurement), wherever they ran.

    ``error`` names a stage that raised (its record and the later ones are then None); times are
    wall ms and CPU ms (``time.thread_time``) of the thread that ran the stage, the attitude solve
    counted with the extraction.
    """

    extraction: ExtractionResult | None
    attitude: AttitudeUsed | None
    measurement: Measurement | None
    error: str
    extraction_ms: float
    measurement_ms: float
    extraction_cpu_ms: float = float("nan")
    measurement_cpu_ms: float = float("nan")


def analyse(pipeline: Pipeline, frame: Frame) -> Analysis:
    """Run ``pipeline.extract``, ``pipeline.attitude`` then ``pipeline.measure`` on one frame; a stage that
    raises is named, not raised, and the stages after it do not run."""
    error = ""
    extraction = attitude = measurement = None
    t0, c0 = time.perf_counter(), time.thread_time()
    try:
        extraction = pipeline.extract(frame)
    except Exception as exc:  # a stage bug on one frame must not cost the whole replay: counted and named
        error = f"extraction raised {type(exc).__name__}: {exc}"
    if extraction is not None:
        try:
            attitude = pipeline.attitude(frame, extraction)
        except Exception as exc:
            error = f"attitude raised {type(exc).__name__}: {exc}"
    t1, c1 = time.perf_counter(), time.thread_time()
    if extraction is not None and not error:
        try:
            measurement = pipeline.measure(frame, extraction, attitude)
        except Exception as exc:
            error = f"measurement raised {type(exc).__name__}: {exc}"
    t2, c2 = time.perf_counter(), time.thread_time()
    return Analysis(extraction, attitude, measurement, error, 1e3 * (t1 - t0), 1e3 * (t2 - t1), 1e3 * (c1 - c0), 1e3 * (c2 - c1))


WORKER_KINDS = ("thread", "process")


@dataclass(frozen=True)
class Workers:
    """Where :func:`analyse` runs: ``n = 0`` in the calling thread, else ``n`` threads or processes.

    Threads share the pipeline but run Python under one GIL (the Du extraction holds it most of the
    time: 2 threads gave 1.12× here); processes are forked from the caller (Linux), so they run the
    caller's ``pipeline.extract``/``measure`` with its warm caches and nothing has to be pickled but
    the frames and the results.  At most ``in_flight`` frames (default ``2 n``) are handed out ahead
    of the calling thread, which bounds memory.
    """

    n: int = 0
    kind: str = "process"
    in_flight: int | None = None

    def __post_init__(self) -> None:
        if self.n < 0:
            raise ValueError(f"--workers must be 0 (in-process) or a positive integer, got {self.n}")
        if self.kind not in WORKER_KINDS:
            raise ValueError(f"worker kind {self.kind!r} is unknown; choose one of {', '.join(WORKER_KINDS)}")
        if self.kind == "process" and self.n and "fork" not in multiprocessing.get_all_start_methods():
            raise ValueError("process workers are forked from the replay and this platform cannot fork; use thread workers")
        if self.in_flight is not None and self.in_flight < 1:
            raise ValueError(f"in_flight must be a positive integer, got {self.in_flight}")

    @property
    def max_in_flight(self) -> int:
        """Frames submitted but not yet taken back (0 in-process)."""
        return 0 if self.n == 0 else (2 * self.n if self.in_flight is None else self.in_flight)


_WORKER_PIPELINE: Pipeline | None = None  # set once per worker process by _init_worker


def _init_worker(pipeline: Pipeline, parent_pid: int) -> None:
    global _WORKER_PIPELINE
    _WORKER_PIPELINE = pipeline
    die_with_parent(parent_pid)


def _analyse_in_worker(frame: Frame) -> Analysis:
    if isinstance(frame.image, _SharedImage):
        frame = replace(frame, image=frame.image.view())
    return _packed(analyse(_WORKER_PIPELINE, frame))


_ATTACHED: dict[str, SharedMemory] = {}  # a worker's open shared-memory slots, by name


@dataclass(frozen=True)
class _SharedImage:
    """A frame image parked in a shared-memory slot: what is sent to a worker instead of the pixels."""

    name: str
    shape: tuple[int, ...]
    dtype: str

    def view(self) -> NDArray:
        shm = _ATTACHED.get(self.name)
        if shm is None:  # (a forked worker shares the replay's resource tracker, which the replay's unlink updates)
            shm = _ATTACHED[self.name] = SharedMemory(self.name)
        return np.ndarray(self.shape, np.dtype(self.dtype), buffer=shm.buf)


class _ImageSlots:
    """Round-robin shared-memory slots for the images of the frames in flight to worker processes.

    Pickling a 1024² frame through the pool's pipe cost 4.5 ms of the replay's CPU and 2.7 ms of
    the worker's (measured); a copy into shared memory costs one memcpy.  ``n`` must exceed the
    frames in flight: slot ``i`` is reused ``n`` submissions later, after its frame was taken back.
    """

    def __init__(self, n: int) -> None:
        self._slots: list[SharedMemory | None] = [None] * n
        self._next = 0

    def put(self, image: NDArray) -> _SharedImage:
        image = np.ascontiguousarray(image)
        i, self._next = self._next, (self._next + 1) % len(self._slots)
        shm = self._slots[i]
        if shm is None or shm.size < image.nbytes:
            self._release(i)
            shm = self._slots[i] = SharedMemory(create=True, size=max(image.nbytes, 1))
        np.ndarray(image.shape, image.dtype, buffer=shm.buf)[...] = image
        return _SharedImage(shm.name, image.shape, image.dtype.str)

    def _release(self, i: int) -> None:
        shm = self._slots[i]
        if shm is not None:
            shm.close()
            shm.unlink()
            self._slots[i] = None

    def close(self) -> None:
        for i in range(len(self._slots)):
            self._release(i)


def _packed(a: Analysis) -> Analysis:
    """The analysis with the segmentation's full-image boolean masks bit-packed (8× less to send back)."""
    seg = None if a.extraction is None else a.extraction.segmentation
    if seg is None:
        return a
    seg = replace(seg, mask=_PackedBool.of(seg.mask), hull=_PackedBool.of(seg.hull))
    return replace(a, extraction=replace(a.extraction, segmentation=seg))


def _unpacked(a: Analysis) -> Analysis:
    """Inverse of :func:`_packed` (bit-exact)."""
    seg = None if a.extraction is None else a.extraction.segmentation
    if seg is None or not isinstance(seg.mask, _PackedBool):
        return a
    seg = replace(seg, mask=seg.mask.array(), hull=seg.hull.array())
    return replace(a, extraction=replace(a.extraction, segmentation=seg))


@dataclass(frozen=True)
class _PackedBool:
    bits: NDArray[np.uint8]
    shape: tuple[int, ...]

    @staticmethod
    def of(mask: NDArray[np.bool_]) -> _PackedBool:
        return _PackedBool(np.packbits(mask, axis=None), mask.shape)

    def array(self) -> NDArray[np.bool_]:
        return np.unpackbits(self.bits, count=int(np.prod(self.shape))).view(np.bool_).reshape(self.shape)  # 0/1 bytes


def _executor(workers: Workers, pipeline: Pipeline) -> Executor | None:
    if workers.n == 0:
        return None
    if workers.kind == "thread":
        return ThreadPoolExecutor(workers.n, thread_name_prefix="replay-analyse")
    # fork, not spawn: a spawned worker re-imports numpy/scipy/OpenCV and rebuilds the Zernike tables
    # (2–8 s here, longer than a short replay) and needs a picklable pipeline; a forked one starts in
    # 0.04 s with the caller's pipeline (closures and all, never pickled) and its warm caches.  The
    # child runs only the opnav stages, never Rerun or the reader, so the parent's other threads
    # (Rerun's batcher and sink) being copied mid-work do not concern it.
    return ProcessPoolExecutor(workers.n, mp_context=multiprocessing.get_context("fork"), initializer=_init_worker, initargs=(pipeline, os.getpid()))


def _ready(value: Analysis) -> Future:
    future: Future = Future()
    future.set_result(value)
    return future


def range_frame(position_m: F64) -> F64:
    """Rows: unit along-range (body→spacecraft), and two cross-range axes (3, 3), inertial frame.

    Cross axis 1 is perpendicular to the range and to inertial +z (or +x when range ∥ z); axis 2
    completes the right-handed triad.
    """
    r = np.asarray(position_m, dtype=np.float64)
    e_r = r / np.linalg.norm(r)
    ref = np.array([0.0, 0.0, 1.0]) if abs(e_r[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e_1 = np.cross(ref, e_r)
    e_1 /= np.linalg.norm(e_1)
    return np.stack([e_r, e_1, np.cross(e_r, e_1)])


def _nan(n: int) -> F64:
    return np.full(n, np.nan)


def _normalised_error(e: F64, cov) -> float:
    """eᵀ Σ⁻¹ e, or NaN when Σ is missing or singular."""
    cov = np.asarray(cov, dtype=np.float64)
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(cov))):
        return float("nan")
    try:
        return float(e @ np.linalg.solve(cov, e))
    except np.linalg.LinAlgError:
        return float("nan")


def crlb_of(truth) -> tuple[float, float]:
    """(√tr of the centre bound, px; apparent-radius bound, rad) of a frame's truth, NaN without a bound.

    The radius bound σ_R (px, on the limb ellipse's √(ab) = R) is relative, σ_R / R, and so in rad
    ``apparent_radius_rad · σ_R / R``.
    """
    if truth is None or truth.crlb_center_cov_px2 is None:
        return float("nan"), float("nan")
    center = float(np.sqrt(np.trace(np.asarray(truth.crlb_center_cov_px2, dtype=np.float64))))
    radius_px = float(np.sqrt(np.prod(conic_to_ellipse(truth.limb_conic).semi_axes_px)))
    return center, float(truth.apparent_radius_rad * truth.crlb_radius_sigma_px / radius_px)


def score_frame(
    frame: Frame,
    measurement: Measurement | None,
    step: FilterStep | None,
    *,
    attitude: AttitudeUsed | None = None,
    status: str,
    reason: str,
    timings_ms: dict[str, float],
) -> FrameRow:
    """Compare one frame's measurement, attitude and filter state with its truth channel: the one place
    replay scores against truth (the report and the recording both read the row).

    Parameters
    ----------
    frame : Frame
        As read (stored attitude), with ``truth`` (rows get NaN errors without it).
    measurement : Measurement or None
        In the (physical) camera frame; ``center_px`` in ideal pixels.
    step : FilterStep or None
        ``x_post`` (n,) starts with position/velocity in the inertial frame, m, m/s; ``P_post`` (n, n).
    attitude : AttitudeUsed or None
        The solved attitude (``--attitude stars``); None scores no attitude.

    Returns
    -------
    FrameRow
        Centre error (px), apparent-radius error (rad), LOS angle error (rad), the horizon
        position's error rotated to inertial, the filter position error (inertial and
        along/cross-range) with one-sigmas, NEES of the position (3 dof), the step's NIS and the
        attitude errors.
    """
    truth = frame.truth
    center = center_sig = _nan(2)
    center_true = _nan(2) if truth is None else np.asarray(truth.center_px, dtype=np.float64)
    radius_err = los_err = float("nan")
    meas_pos_err = _nan(3)
    center_nees = meas_pos_nees = float("nan")
    meas_rtn_err = meas_rtn_sig = _nan(3)
    if measurement:
        center = np.asarray(measurement.center_px, dtype=np.float64)
        center_sig = np.sqrt(np.diag(np.asarray(measurement.center_cov_px2, dtype=np.float64)))
        if truth is not None:
            r_true = np.asarray(truth.body_center_cam_m, dtype=np.float64)
            radius_err = float(measurement.apparent_radius_rad - truth.apparent_radius_rad)
            los = np.asarray(measurement.los_cam, dtype=np.float64)
            los_err = float(np.arctan2(np.linalg.norm(np.cross(los, r_true)), los @ r_true))
            center_nees = _normalised_error(center - center_true, measurement.center_cov_px2)
            pos_cam = np.asarray(measurement.position_cam_m, dtype=np.float64)
            if np.all(np.isfinite(pos_cam)):
                # horizon position is the body centre in the true camera frame; spacecraft = −R_i←c r_c
                R_i_from_true_cam = Rotation.from_quat(truth.q_inertial_from_cam).as_matrix()
                meas_pos_err = -R_i_from_true_cam @ pos_cam - truth.position_m
                meas_pos_nees = _normalised_error(pos_cam - r_true, measurement.position_cov_cam_m2)
                T_meas = range_frame(truth.position_m) @ R_i_from_true_cam
                meas_rtn_err = range_frame(truth.position_m) @ meas_pos_err
                meas_rtn_sig = np.sqrt(np.diag(T_meas @ np.asarray(measurement.position_cov_cam_m2, dtype=np.float64) @ T_meas.T))
    pos_err = pos_sig = rtn_err = rtn_sig = vel_err = vel_sig = _nan(3)
    nees = float("nan")
    if step is not None and truth is not None:
        x = np.asarray(step.x_post, dtype=np.float64)
        P_all = np.asarray(step.P_post, dtype=np.float64)
        P = P_all[:3, :3]
        if np.all(np.isfinite(x[:3])):
            pos_err = x[:3] - np.asarray(truth.position_m, dtype=np.float64)
            pos_sig = np.sqrt(np.diag(P))
            T = range_frame(truth.position_m)
            rtn_err = T @ pos_err
            rtn_sig = np.sqrt(np.diag(T @ P @ T.T))
            nees = float(pos_err @ np.linalg.solve(P, pos_err))
        if np.all(np.isfinite(x[3:6])):
            T = range_frame(truth.position_m)
            vel_err = T @ (x[3:6] - np.asarray(truth.velocity_mps, dtype=np.float64))
            vel_sig = np.sqrt(np.diag(T @ P_all[3:6, 3:6] @ T.T))
    att_stored = att_stars = _nan(3)
    if attitude is not None and truth is not None:
        att_stored = attitude_error_rad(frame.q_inertial_from_cam, truth.q_inertial_from_cam)
        if attitude.source == "stars":
            att_stars = attitude_error_rad(attitude.q_inertial_from_cam, truth.q_inertial_from_cam)
    center_crlb, radius_crlb = crlb_of(truth)
    nis = float("nan") if step is None else float(step.nis)
    nis_dof = 0 if step is None or not np.isfinite(nis) else int(np.size(step.innovation))
    innovation = innovation_sigma = _nan(INNOVATION_SLOTS)
    if step is not None and 0 < np.size(step.innovation) <= INNOVATION_SLOTS:
        m = np.size(step.innovation)
        innovation = np.concatenate([np.asarray(step.innovation, dtype=np.float64), _nan(INNOVATION_SLOTS - m)])
        s_diag = np.diag(np.asarray(step.S, dtype=np.float64))
        innovation_sigma = np.concatenate([np.sqrt(np.where(s_diag >= 0, s_diag, np.nan)), _nan(INNOVATION_SLOTS - m)])
    return FrameRow(
        index=frame.index,
        t_ns=frame.t_ns,
        status=status,
        reason=reason,
        center_px=center,
        center_true_px=center_true,
        center_error_px=center - center_true,
        center_sigma_px=center_sig,
        radius_error_rad=radius_err,
        los_error_rad=los_err,
        range_true_m=float("nan") if truth is None else float(np.linalg.norm(truth.position_m)),
        meas_position_error_m=meas_pos_err,
        position_error_m=pos_err,
        position_sigma_m=pos_sig,
        position_error_rtn_m=rtn_err,
        position_sigma_rtn_m=rtn_sig,
        nees=nees,
        nis=nis,
        nis_dof=nis_dof,
        timings_ms=timings_ms,
        center_nees=center_nees,
        meas_position_nees=meas_pos_nees,
        center_crlb_px=center_crlb,
        radius_crlb_rad=radius_crlb,
        attitude_error_stored_rad=att_stored,
        attitude_error_stars_rad=att_stars,
        velocity_error_rtn_mps=vel_err,
        velocity_sigma_rtn_mps=vel_sig,
        meas_position_error_rtn_m=meas_rtn_err,
        meas_position_sigma_rtn_m=meas_rtn_sig,
        innovation=innovation,
        innovation_sigma=innovation_sigma,
    )


def unreadable_row(index: int, t_ns: int, reason: str) -> FrameRow:
    """Row for a frame the reader could not decode (all numbers NaN)."""
    n2, n3 = _nan(2), _nan(3)
    return FrameRow(index, int(t_ns), "unreadable", reason, n2, n2, n2, n2, np.nan, np.nan, np.nan, n3, n3, n3, n3, n3, np.nan, np.nan, 0, {})


def _classify(measurement: Measurement | None, step: FilterStep) -> tuple[str, str]:
    """Status bucket of a processed frame.

    A measurement that the filter's model could not use (step status ``predicted``) counts as
    ``no_measurement``; one the filter rejected (``rejected``: NIS gate or impossible geometry)
    as ``gated``; one used for initialisation or an update as ``measured``.
    """
    if not measurement:
        return "no_measurement", "" if measurement is None else f"{measurement.status}: {measurement.reason}"
    if step.status == "rejected":
        return "gated", f"{step.code}: {step.reason}"
    if step.status == "predicted":
        return "no_measurement", f"{step.code}: {step.reason}"
    return "measured", ""


def _attitude_note(attitude: AttitudeUsed | None) -> str:
    """Why a frame replayed with ``--attitude stars`` used the stored attitude ("" otherwise)."""
    return "" if attitude is None or attitude.fallback is None else f"stored attitude used — {attitude.fallback}"


def _timed(stream: Iterator[Frame]) -> Iterator[tuple[Frame, dict[str, float]]]:
    """Yield frames with the time spent decoding each one: ``{"decode": wall ms, "cpu.decode": CPU ms}``."""
    while True:
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            frame = next(stream)
        except StopIteration:
            return
        yield frame, {"decode": 1e3 * (time.perf_counter() - t0), "cpu.decode": 1e3 * (time.thread_time() - c0)}


def run_replay(
    info: DatasetInfo,
    frames: Iterable[Frame],
    pipeline: Pipeline,
    *,
    selection: Selection = Selection(),
    skipped: Callable[[], Sequence] | None = None,
    on_record: Callable[[FrameRecord], float] | None = None,
    on_damage: Callable[[str], None] | None = None,
    progress: Callable[[FrameRow], None] | None = None,
    spool: RowSpool | None = None,
    workers: Workers = Workers(),
) -> ReplayResult:
    """Replay frames through the pipeline in time order.

    Parameters
    ----------
    info : DatasetInfo
    frames : iterable of Frame
        In time order (a ``DatasetReader``); consumed lazily (up to ``workers.max_in_flight``
        frames ahead of the filter).
    pipeline : Pipeline
    selection : Selection
        Frames outside it are neither run nor counted.
    skipped : callable returning a list of SkippedFrame, optional
        Returns the reader's live ``skipped`` list (``lambda: reader.skipped``: the reader replaces
        the list when iteration starts).  Entries with a time become ``unreadable`` rows at their
        place in the sequence (index −1 when unknown); entries without one are damage to the file
        (a truncated tail, a damaged chunk of unknown content), kept in ``ReplayResult.damage``.
    on_damage : callable, optional
        Called with the reason of each file-damage note, in stream order.
    on_record : callable, optional
        Called with each :class:`FrameRecord` (e.g. Rerun logging); returns the time it took, ms
        (kept as the ``logging`` stage time of that frame's row).
    progress : callable, optional
        Called with each finished row (progress bar).
    spool : RowSpool, optional
        Rows are written to it as they come instead of being kept (flat memory on long sequences);
        it is closed at the end and ``ReplayResult.spool`` names its directory.
    workers : Workers
        Where extraction and measurement run (default: in the calling thread).  The filter, the
        scoring, ``on_record`` and the row order are the same for every choice.

    Returns
    -------
    ReplayResult
    """
    skipped = skipped or (lambda: ())
    n_seen_skipped = 0
    damage: list[str] = []
    rows: list[FrameRow] = []
    counts = {s: 0 for s in STATUSES} | {"total": 0}
    wall0 = time.perf_counter()
    # in stream order: ("record", FrameRecord) unreadable, ("damage", reason), ("frame", frame, decode_ms, Future)
    queue: deque[tuple] = deque()
    n_queued_frames = 0
    executor = _executor(workers, pipeline)
    processes = executor is not None and workers.kind == "process"
    slots = _ImageSlots(workers.max_in_flight + 1) if processes else None
    analyse_fn = _analyse_in_worker if processes else (lambda frame: analyse(pipeline, frame))

    def emit(record: FrameRecord) -> None:
        row = record.row
        if on_record is not None:
            c0 = time.thread_time()
            log_ms = float(on_record(record))
            log_cpu_ms = 1e3 * (time.thread_time() - c0)
            row = FrameRow(**{**row.__dict__, "timings_ms": {**row.timings_ms, "logging": log_ms, "cpu.logging": log_cpu_ms}})
        if spool is None:
            rows.append(row)
        else:
            spool.write(row)
        counts["total"] += 1
        counts[row.status] += 1
        if progress is not None:
            progress(row)

    def queue_skipped() -> None:
        nonlocal n_seen_skipped
        entries = skipped()
        for s in entries[n_seen_skipped:]:
            if s.t_ns is None and s.index is None:
                # damage to the file itself (e.g. a truncated tail): not a frame, reported as a note
                queue.append(("damage", str(s.reason)))
                continue
            index = -1 if s.index is None else int(s.index)
            t = None if s.t_ns is None else int(s.t_ns)
            if selection.contains(index, t) if s.index is not None else selection.contains_time(t):
                # a time outside int64 ns (the reader refuses it) is stored as unknown (-1); the reason names it
                row = unreadable_row(index, t if t is not None and 0 <= t < 2**63 else -1, str(s.reason))
                queue.append(("record", FrameRecord(row, frame=None, extraction=None, attitude=None, measurement=None, step=None)))
        n_seen_skipped = len(entries)

    def submit(frame: Frame) -> Future:
        nonlocal executor
        if executor is not None:
            try:
                return executor.submit(analyse_fn, frame if slots is None else replace(frame, image=slots.put(frame.image)))
            except RuntimeError:  # a broken pool (a worker process died): the rest runs in-process
                executor.shutdown(wait=False, cancel_futures=True)
                executor = None
        return _ready(analyse(pipeline, frame))

    def finish(frame: Frame, decode: dict[str, float], future: Future) -> None:
        try:
            a = _unpacked(future.result())
        except Exception as exc:  # the worker itself failed (crashed, could not send the result): this frame only
            a = Analysis(None, None, None, f"extraction worker failed on frame {frame.index}: {type(exc).__name__}: {exc}", np.nan, np.nan)
        extraction, attitude, measurement = a.extraction, a.attitude, a.measurement
        t0, c0 = time.perf_counter(), time.thread_time()
        step_error = ""
        try:
            step = pipeline.step(frame, measurement if measurement else None, attitude)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:  # e.g. a time the filter cannot propagate to
            step, step_error = None, f"filter could not process this frame, not propagated ({type(exc).__name__}: {exc})"
        filter_ms, filter_cpu_ms = 1e3 * (time.perf_counter() - t0), 1e3 * (time.thread_time() - c0)
        timings = {"decode": decode["decode"], "extraction": a.extraction_ms, "measurement": a.measurement_ms, "filter": filter_ms}
        timings |= {"cpu.decode": decode["cpu.decode"], "cpu.extraction": a.extraction_cpu_ms, "cpu.measurement": a.measurement_cpu_ms,
                    "cpu.filter": filter_cpu_ms}  # fmt: skip
        timings = {k: v for k, v in timings.items() if np.isfinite(v)}  # a failed worker measured nothing
        if extraction is not None:
            timings |= {f"extraction.{name}": float(ms) for name, ms in extraction.timings_ms.items()}
        if attitude is not None:
            timings |= {f"extraction.stars_{name}": float(ms) for name, ms in attitude.timings_ms.items()}
        status, reason = ("no_measurement", step_error) if step is None else _classify(measurement, step)
        if a.error:
            reason = a.error
        elif status == "no_measurement" and not reason and extraction is not None:
            reason = f"{extraction.status}: {extraction.reason}"
        reason = "; ".join(filter(None, (reason, _attitude_note(attitude))))
        row = score_frame(frame, measurement, step, attitude=attitude, status=status, reason=reason, timings_ms=timings)
        emit(FrameRecord(row, frame, extraction, attitude, measurement, step))

    def drain(limit: int) -> None:
        """Take back queue items in order while more than ``limit`` frames are in flight."""
        nonlocal n_queued_frames
        while queue and (queue[0][0] != "frame" or n_queued_frames > limit):
            item = queue.popleft()
            if item[0] == "frame":
                n_queued_frames -= 1
                finish(*item[1:])
            elif item[0] == "record":
                emit(item[1])
            else:
                damage.append(item[1])
                if on_damage is not None:
                    on_damage(item[1])

    with worker_forks():  # the executor forks its workers on demand, during the submits
        try:
            for frame, decode in _timed(iter(frames)):
                queue_skipped()
                if selection.contains(frame.index, frame.t_ns):
                    queue.append(("frame", frame, decode, submit(frame)))
                    n_queued_frames += 1
                drain(workers.max_in_flight)
            queue_skipped()
            drain(0)
        finally:
            if executor is not None:
                executor.shutdown(wait=True, cancel_futures=True)
            if slots is not None:
                slots.close()
    if spool is not None:
        spool.close()
    wall_s = time.perf_counter() - wall0
    return ReplayResult(info, tuple(rows), counts, tuple(damage), wall_s, pipeline.summary(), None if spool is None else spool.directory)
