"""Structure-aware fuzzing of the dataset reader: targeted corruptions of a small valid dataset and
the oracle that classifies what the reader made of each one.

Used by tests/opnav/mcap_format/test_reader_fuzz.py (a bounded budget) and scripts/fuzz.py (long runs).
A corruption is a plain tuple, so hypothesis can draw and shrink it; :func:`apply` turns it into bytes.

Oracle classes (:func:`classify`):
``ok``           every exposure of the original file is a Frame identical to the original or a
                 SkippedFrame naming its time or index, or lies after a named truncation;
``refused``      DatasetError at open, with a message naming the file;
``uncaught``     any other exception;
``vanished``     an original exposure is neither read nor reported;
``invented``     a Frame that differs from every original one, one read twice, or metadata
                 that differ from what was written, without a refusal;
``nameless``     a refusal or skip whose message does not name the file.
"""

from __future__ import annotations

import struct
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

from hypothesis import strategies as st
from mcap_synth import synthetic_frames, synthetic_info

from opnav.mcap_format import DatasetError, DatasetReader, write_dataset

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER, OP_DATA_END, OP_CHUNK = 0x02, 0x0F, 0x06
HUGE = (1 << 31, 1 << 40, (1 << 63) - 1, (1 << 64) - 1)


@dataclass(frozen=True)
class Record:
    offset: int
    opcode: int
    length: int

    @property
    def end(self) -> int:
        return self.offset + 9 + self.length


@dataclass(frozen=True)
class Base:
    """A valid dataset: its bytes, top-level records and the frames it holds."""

    data: bytes
    records: tuple[Record, ...]
    frames: tuple
    data_end: int  # index of the DataEnd record

    @property
    def data_section(self) -> range:
        """Indices of the records between the Header and DataEnd."""
        return range(1, self.data_end)


def records_of(data: bytes) -> tuple[Record, ...]:
    out, offset = [], len(MAGIC)
    while offset + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, offset)
        out.append(Record(offset, opcode, length))
        if opcode == OP_FOOTER:
            break
        offset += 9 + length
    return tuple(out)


def make_base(directory: Path, *, n: int = 6, chunk_size: int = 2048) -> Base:
    """Six 16x12 frames, each in its own chunk from frame 2 on."""
    frames = tuple(synthetic_frames(n, seed=3, width=16, height=12))
    path = directory / "base.mcap"
    write_dataset(path, synthetic_info(), frames, chunk_size=chunk_size)
    data = path.read_bytes()
    records = records_of(data)
    data_end = next(i for i, r in enumerate(records) if r.opcode == OP_DATA_END)
    return Base(data, records, frames, data_end)


# ---------------------------------------------------------------- corruptions
def corruptions(base: Base) -> st.SearchStrategy[tuple]:
    """Targeted corruptions of ``base``: byte flips by region, truncation, deleted, duplicated and
    moved records, huge declared lengths (record, chunk body and chunk's uncompressed size)."""
    n = len(base.records)
    inner = base.data_section
    record = st.integers(0, n - 1)
    data_record = st.integers(inner.start, inner.stop - 1)
    chunk = st.sampled_from([i for i, r in enumerate(base.records) if r.opcode == OP_CHUNK])
    return st.one_of(
        st.tuples(st.just("flip"), record, st.integers(0, 1 << 30), st.integers(1, 255)),
        st.tuples(st.just("flip_n"), record, st.lists(st.tuples(st.integers(0, 1 << 30), st.integers(1, 255)), min_size=2, max_size=8)),
        st.tuples(st.just("truncate"), st.integers(0, len(base.data) - 1)),
        st.tuples(st.just("delete"), data_record),
        st.tuples(st.just("duplicate"), data_record, st.integers(inner.start, inner.stop)),
        st.tuples(st.just("move"), data_record, st.integers(inner.start, inner.stop - 1)),
        st.tuples(st.just("length"), record, st.sampled_from(HUGE + (0, 1, 7))),
        st.tuples(st.just("chunk_field"), chunk, st.sampled_from((16, 24)), st.sampled_from(HUGE + (0, 1))),
        st.tuples(st.just("swap_chunks"), chunk, chunk),
        st.tuples(st.just("reverse_chunks")),
    )


def apply(base: Base, case: tuple) -> bytes:
    data, recs = base.data, base.records
    kind = case[0]

    def body(i: int) -> bytes:
        return data[recs[i].offset : recs[i].end]

    def rebuild(order: list[int]) -> bytes:
        return data[: recs[0].offset] + b"".join(body(i) for i in order) + data[recs[-1].end :]

    order = list(range(len(recs)))
    if kind in ("flip", "flip_n"):
        r = recs[case[1]]
        out = bytearray(data)
        for pos, xor in [case[2:]] if kind == "flip" else case[2]:
            out[r.offset + pos % (r.end - r.offset)] ^= xor
        return bytes(out)
    if kind == "truncate":
        return data[: case[1]]
    if kind == "delete":
        order.remove(case[1])
        return rebuild(order)
    if kind == "duplicate":
        order.insert(case[2], case[1])
        return rebuild(order)
    if kind == "move":
        order.remove(case[1])
        order.insert(case[2], case[1])
        return rebuild(order)
    if kind == "length":
        out = bytearray(data)
        struct.pack_into("<Q", out, recs[case[1]].offset + 1, case[2])
        return bytes(out)
    if kind == "chunk_field":
        out = bytearray(data)
        struct.pack_into("<Q", out, recs[case[1]].offset + 9 + case[2], case[3])
        return bytes(out)
    chunks = [i for i, r in enumerate(recs) if r.opcode == OP_CHUNK]
    if kind == "swap_chunks":
        a, b = order.index(case[1]), order.index(case[2])
        order[a], order[b] = order[b], order[a]
        return rebuild(order)
    if kind == "reverse_chunks":
        # each chunk keeps the message indexes that follow it
        groups, current = [], []
        for i in range(1, base.data_end):
            if recs[i].opcode == OP_CHUNK and current:
                groups.append(current)
                current = []
            current.append(i)
        groups.append(current)
        head = groups[0] if recs[groups[0][0]].opcode != OP_CHUNK else []
        rest = [g for g in groups if g is not head]
        lead = [g for g in rest if recs[g[0]].opcode == OP_CHUNK and g[0] <= chunks[1]]
        tail = [g for g in rest if g not in lead]
        flat = [0] + head + [i for g in lead + tail[::-1] for i in g] + list(range(base.data_end, len(recs)))
        return rebuild(flat)
    raise ValueError(f"unknown corruption {kind!r}")


# ---------------------------------------------------------------- oracle
def _same(a, b) -> bool:
    from mcap_synth import assert_frames_equal

    try:
        assert_frames_equal(a, b)
    except AssertionError:
        return False
    return True


def read_all(path: Path) -> tuple[list, list, Exception | None, object]:
    """(frames, skipped, exception, info) of reading ``path`` in full; warnings silenced."""
    frames: list = []
    reader = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            reader = DatasetReader(path)
            frames.extend(reader)
            reader.summary()
        except Exception as exc:  # noqa: BLE001 - the oracle classifies every exception
            return frames, list(reader.skipped) if reader else [], exc, None
    return frames, list(reader.skipped), None, reader.info


def classify(base: Base, path: Path, frames: list, skipped: list, exc: Exception | None, info: object = None) -> tuple[str, str]:
    """(class, detail) of one read; see the module docstring."""
    if exc is not None:
        if isinstance(exc, DatasetError):
            return ("refused", "") if str(path) in str(exc) else ("nameless", str(exc))
        return "uncaught", f"{type(exc).__name__}: {exc}"
    if info is not None and info != synthetic_info():
        return "invented", f"metadata read as {info!r} without notice"
    for k in skipped:
        if str(path) not in k.reason:
            return "nameless", k.reason
    originals = {f.t_ns: f for f in base.frames}
    seen: set[int] = set()
    for frame in frames:
        original = originals.get(frame.t_ns)
        if original is None or not _same(original, frame) or frame.t_ns in seen:
            return "invented", f"frame {frame.index} at {frame.t_ns}"
        seen.add(frame.t_ns)
    named_t = {k.t_ns for k in skipped if k.t_ns is not None}
    named_i = {k.index for k in skipped if k.t_ns is None and k.index is not None}
    if seen & named_t:
        return "invented", f"exposures both read and skipped: {sorted(seen & named_t)}"
    missing = [f for f in base.frames if f.t_ns not in seen and f.t_ns not in named_t and f.index not in named_i]
    if missing:
        truncated = [k for k in skipped if k.t_ns is None and k.index is None and "truncat" in k.reason]
        last = max(seen | named_t, default=-1)
        if not (truncated and all(f.t_ns > last for f in missing)):
            return "vanished", f"exposures {[f.index for f in missing]} neither read nor reported"
    return "ok", ""


def run_case(base: Base, case: tuple, directory: Path, *, hang_s: float = 10.0) -> tuple[str, str]:
    path = directory / "case.mcap"
    path.write_bytes(apply(base, case))
    t0 = time.perf_counter()
    frames, skipped, exc, info = read_all(path)
    if time.perf_counter() - t0 > hang_s:
        return "hang", f"{time.perf_counter() - t0:.1f} s"
    return classify(base, path, frames, skipped, exc, info)


def fresh_dir() -> Path:
    return Path(tempfile.mkdtemp(prefix="opnav-fuzz-"))


__all__ = ["Base", "apply", "classify", "corruptions", "fresh_dir", "make_base", "read_all", "run_case"]
