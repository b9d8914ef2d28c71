"""Columnar Rerun logging: per-frame ``log`` calls collected and sent as one chunk per entity per batch.

Why (measured in ``docs/results/replay.md``): a ``.rrd`` file keeps one footer-manifest entry per
chunk in memory until it is closed, and Rerun's row batcher cuts one chunk per entity per flush tick,
so a 10,000-frame replay grew by ~2.9 KiB per frame in the manifest alone, plus the batcher's
per-row overhead.  :class:`ColumnBatcher` stands in for the ``rr.RecordingStream`` that the
``replay.rerun_log`` functions log to: ``set_time`` and ``log`` record rows (archetype → arrow
component arrays at the current times) grouped by entity path and component set, and every
``frames`` frames :meth:`ColumnBatcher.flush` sends each group with one ``rr.send_columns`` call,
i.e. one chunk holding ``frames`` rows.  Static data and large payloads (images) go out at once.

What a reader of the recording sees is the same as with ``rec.log``: the same entities,
components and ``frame``/``time`` values (without Rerun's automatic ``log_tick``/``log_time``
timelines, which ``send_columns`` does not add).
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass, field
from functools import cache

import attrs
import numpy as np
import pyarrow as pa
import rerun as rr

DEFAULT_FRAMES = 500
"""Frames per chunk for file sinks: at the 128² long-stream benchmark ≈ 30 chunks per 500 frames."""

COMPACT_ROWS = 32
"""A group's per-row arrow arrays are concatenated every this many rows: one small arrow array per
row and component costs ~1 KiB of allocations, which for 500 frames × ~30 entities is ~15 MiB."""


@dataclass
class _Group:
    """Rows of one entity with one component set and one set of timelines.

    ``parts[i]``: arrow arrays of component ``i`` (concatenated every :data:`COMPACT_ROWS` rows);
    ``lengths[i]``: its length in every row; ``times``: the timeline values, row-major.
    """

    descriptors: tuple
    timelines: tuple[tuple[str, str], ...]
    times: array = field(default_factory=lambda: array("q"))
    parts: list[list[pa.Array]] = field(default_factory=list)
    lengths: list[array] = field(default_factory=list)
    n_rows: int = 0

    def append(self, times: tuple[int, ...], arrays: list[pa.Array]) -> None:
        if not self.parts:
            self.parts = [[] for _ in arrays]
            self.lengths = [array("i") for _ in arrays]
        self.times.extend(times)
        for parts, lengths, a in zip(self.parts, self.lengths, arrays):
            parts.append(a)
            lengths.append(len(a))
        self.n_rows += 1
        if self.parts and len(self.parts[0]) >= COMPACT_ROWS:
            self.parts = [[pa.concat_arrays(parts)] for parts in self.parts]


class _Values:
    """A concatenated arrow array in the ``ComponentBatchLike`` shape ``rr.ComponentColumn`` takes."""

    def __init__(self, array: pa.Array) -> None:
        self._array = array

    def as_arrow_array(self) -> pa.Array:
        return self._array


_DESCRIPTORS: dict[tuple[type, str], rr.ComponentDescriptor] = {}
_FIELDS: dict[type, tuple[str, ...]] = {}


def _components(entities) -> list[tuple[rr.ComponentDescriptor, pa.Array]]:
    """(descriptor, arrow array) of every component of archetypes and/or component batches, in order.

    Same descriptors as ``Archetype.as_component_batches`` (which rebuilds them on every call, 47 µs
    for a ``Points2D``); here they are built once per archetype class and field.
    """
    out = []
    for e in entities:
        cls = type(e)
        if not (attrs.has(cls) and hasattr(cls, "archetype_short_name")):  # not an archetype: a component batch or AnyValues
            out.extend((b.component_descriptor(), b.as_arrow_array()) for b in (e.as_component_batches() if hasattr(e, "as_component_batches") else [e]))
            continue
        names = _FIELDS.get(cls)
        if names is None:
            names = _FIELDS[cls] = tuple(f.name for f in attrs.fields(cls) if "component" in f.metadata)
        for name in names:
            comp = getattr(e, name)
            if comp is None:
                continue
            descriptor = _DESCRIPTORS.get((cls, name))
            if descriptor is None:
                descriptor = _DESCRIPTORS[(cls, name)] = rr.ComponentDescriptor(
                    f"{e.archetype_short_name()}:{name}", component_type=comp._COMPONENT_TYPE, archetype=e.archetype()
                )
            out.append((descriptor, comp.as_arrow_array()))
    return out


@cache
def _scalars_descriptor() -> rr.ComponentDescriptor:
    """The descriptor of ``rr.Scalars``'s one component, as :func:`_components` builds it."""
    return _components([rr.Scalars(0.0)])[0][0]


class ColumnBatcher:
    """Drop-in for the ``rr.RecordingStream`` methods the logging functions use: ``set_time`` and ``log``.

    Parameters
    ----------
    rec : rr.RecordingStream
        Where the chunks go.
    frames : int
        Flush (one chunk per entity and component set) after this many calls to :meth:`end_frame`;
        1 sends every frame at once (live viewers).
    max_bytes : int
        Also flush when this many bytes of component data are buffered (bounds memory at large images).
    direct_bytes : int
        A ``log`` call with more component data than this (a raw image) is sent at once as its own
        one-row chunk instead of being buffered.
    """

    def __init__(self, rec: rr.RecordingStream, *, frames: int = DEFAULT_FRAMES, max_bytes: int = 16 << 20, direct_bytes: int = 256 << 10) -> None:
        if frames < 1:
            raise ValueError(f"frames per chunk must be a positive integer, got {frames}")
        self.rec = rec
        self.frames = frames
        self.max_bytes = max_bytes
        self.direct_bytes = direct_bytes
        self._time: dict[str, tuple[str, int]] = {}
        self._groups: dict[tuple, _Group] = {}
        self._n_frames = 0
        self._n_bytes = 0
        self.n_chunks = 0
        """Chunks sent so far (``send_columns`` calls)."""

    def set_time(self, timeline: str, *, sequence: int | None = None, timestamp=None) -> None:
        """Current time of ``timeline`` for the rows that follow: a ``sequence`` int or a ``timestamp``
        (``np.datetime64`` or int ns since the epoch)."""
        if (sequence is None) == (timestamp is None):
            raise ValueError(f"set_time({timeline!r}) needs exactly one of sequence= or timestamp=")
        if sequence is not None:
            self._time[timeline] = ("sequence", int(sequence))
        else:
            self._time[timeline] = ("timestamp", int(np.datetime64(timestamp, "ns").astype(np.int64)))

    def log(self, entity_path: str, *entities, static: bool = False) -> None:
        """Record one row on ``entity_path`` at the current times (static data is sent at once)."""
        if static:
            self.rec.log(entity_path, *entities, static=True)
            return
        components = _components(entities)
        self._append(entity_path, tuple(d for d, _ in components), [a for _, a in components])

    def log_scalars(self, entity_path: str, values) -> None:
        """``log(entity_path, rr.Scalars(values))`` without building the archetype (≈ 0.15 ms a row, most of the
        per-frame logging's CPU): the values as one float64 arrow array under the descriptor ``rr.Scalars`` has."""
        self._append(entity_path, (_scalars_descriptor(),), [pa.array(np.asarray(values, dtype=np.float64).ravel())])

    def _append(self, entity_path: str, descriptors: tuple, arrays: list[pa.Array]) -> None:
        timelines = tuple(sorted((name, kind) for name, (kind, _) in self._time.items()))
        times = tuple(self._time[name][1] for name, _ in timelines)
        n_bytes = sum(a.get_total_buffer_size() for a in arrays)  # (Array.nbytes is 10× slower)
        if n_bytes > self.direct_bytes:
            # its own one-row chunk at once: for a 1024² image 9–11 ms of process CPU against 13–19 ms
            # through rec.log, whose batcher copies the images of a flush into one chunk (measured)
            single = _Group(descriptors, timelines)
            single.append(times, arrays)
            self._send(entity_path, single)
            return
        key = (entity_path, descriptors, timelines)
        group = self._groups.get(key)
        if group is None:
            group = self._groups[key] = _Group(descriptors, timelines)
        group.append(times, arrays)
        self._n_bytes += n_bytes

    def end_frame(self) -> None:
        """One frame's rows are in: flush if ``frames`` frames or ``max_bytes`` bytes are buffered."""
        self._n_frames += 1
        if self._n_frames >= self.frames or self._n_bytes >= self.max_bytes:
            self.flush()

    def flush(self) -> None:
        """Send every buffered group as one chunk (``rr.send_columns``), then forget it."""
        for (path, _, _), group in self._groups.items():
            self._send(path, group)
        self._groups.clear()
        self._n_frames = 0
        self._n_bytes = 0

    def _send(self, path: str, group: _Group) -> None:
        times = np.frombuffer(group.times, dtype=np.int64).reshape(group.n_rows, len(group.timelines))
        indexes = [
            rr.TimeColumn(name, sequence=times[:, i]) if kind == "sequence" else rr.TimeColumn(name, timestamp=times[:, i].astype("datetime64[ns]"))
            for i, (name, kind) in enumerate(group.timelines)
        ]  # fmt: skip
        columns = []
        for descriptor, parts, lengths in zip(group.descriptors, group.parts, group.lengths):
            values = pa.concat_arrays(parts) if len(parts) > 1 else parts[0]
            columns.append(rr.ComponentColumn(descriptor, _Values(values), lengths=np.frombuffer(lengths, dtype=np.int32)))
        rr.send_columns(path, indexes=indexes, columns=columns, recording=self.rec)
        self.n_chunks += 1
