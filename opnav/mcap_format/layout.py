"""What an MCAP file holds, found by walking its records with bounded reads: the first pass of the reader.

Every length a record declares is checked against the bytes that hold it before anything is
allocated; every record is parsed to exactly its declared length; chunks are decompressed only
up to their declared size (itself capped) and their CRCs checked.  Damage never raises: it
becomes a :class:`Damage` naming the byte offset, the record and, where known, the exposure
times it cost.  After a record whose framing is damaged the walk resynchronises on the next
chunk that passes its CRC, so one damaged length cannot hide the rest of the file.
"""

from __future__ import annotations

import io
import mmap
import re
import struct
import zlib
from array import array
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Metadata, Schema, Statistics

MAGIC = b"\x89MCAP0\r\n"
MAX_CHUNK_BYTES = 1 << 30  # largest uncompressed chunk the reader allocates
_HEAD = struct.Struct("<BQ")
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel, sequence, log time, publish time
_FOOTER_BYTES = 9 + 20
_KNOWN = {int(o) for o in Opcode}
_RESYNC = re.compile(rb"[\x06\x0c\x0f]")  # chunk, metadata, data end: records a resync can verify


class Damaged(Exception):
    """A record that cannot be used; the message says why."""


@dataclass
class Damage:
    """Lost or suspect file content.  ``times``: exposure times it cost (empty: unknown);
    ``to_end``: nothing after it could be read."""

    reason: str
    times: set[int] = field(default_factory=set)
    to_end: bool = False
    hint: int | None = None  # a damaged chunk's own (unprotected) time, used when no message index names its times


@dataclass
class Layout:
    """What the data section holds.  Sources (chunks, or messages outside chunks) by byte offset;
    ``pair_time[k]`` is an exposure time held by source ``pair_source[k]`` (compact arrays: the
    reader keeps these for the whole file)."""

    offsets: array = field(default_factory=lambda: array("q"))
    pair_time: array = field(default_factory=lambda: array("Q"))
    pair_source: array = field(default_factory=lambda: array("q"))
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    message_counts: dict[int, int] = field(default_factory=dict)  # messages seen per channel
    damage: list[Damage] = field(default_factory=list)


@dataclass(frozen=True)
class Summary:
    """The summary section, when it passes its CRC: schemas, channels, per-channel message counts."""

    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    message_counts: dict[int, int] | None


def parse(reader: Callable[[ReadDataStream], Any], body: bytes) -> Any:
    """Parse one record body with an mcap ``read``; it must consume exactly the body."""
    stream = ReadDataStream(io.BytesIO(bytes(body)))
    try:
        record = reader(stream)
    except (ValueError, KeyError, IndexError, EOFError, EndOfFile, McapError, OverflowError, struct.error) as exc:
        raise Damaged(f"{type(exc).__name__}: {exc}") from None
    if stream.count != len(body):
        raise Damaged(f"fields fill {stream.count} of its {len(body)} bytes")
    return record


def open_file(f: Any) -> mmap.mmap:
    return mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)


def chunk_records(body: bytes, *, check_crc: bool = True) -> tuple[int, int, list[tuple[int, memoryview]]]:
    """(message start, message end, inner records as views of the decompressed data) of a chunk
    record body; Damaged if unusable (``check_crc=False`` for a chunk already checked)."""
    if len(body) < _CHUNK_HEAD.size:
        raise Damaged(f"{len(body)} bytes, shorter than a chunk header")
    start, end, size, crc, clen = _CHUNK_HEAD.unpack_from(body)
    pos = _CHUNK_HEAD.size
    if clen > 64 or pos + clen + 8 > len(body):
        raise Damaged(f"compression name of {clen} bytes does not fit")
    compression = body[pos : pos + clen].decode("utf-8", "replace")
    (dlen,) = struct.unpack_from("<Q", body, pos + clen)
    data = body[pos + clen + 8 :]
    if dlen != len(data):
        raise Damaged(f"declares {dlen} data bytes, the record holds {len(data)}")
    if size > MAX_CHUNK_BYTES:
        raise Damaged(f"declares {size} uncompressed bytes, more than the reader's limit of {MAX_CHUNK_BYTES}")
    out = _decompress(compression, data, size)
    if len(out) != size:
        raise Damaged(f"decompresses to {len(out)} bytes, declared {size}")
    if check_crc and crc and zlib.crc32(out) != crc:
        raise Damaged(f"CRC mismatch (stored {crc:08x}, computed {zlib.crc32(out):08x})")
    return start, end, list(inner_records(memoryview(out)))


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        try:
            declared = zstandard.frame_content_size(data)
            if declared >= 0 and declared != size:
                raise Damaged(f"zstd frame holds {declared} bytes, the chunk declares {size}")
            return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        except zstandard.ZstdError as exc:
            raise Damaged(f"zstd: {exc}") from None
    if compression == "lz4":
        try:
            import lz4.frame
        except ImportError:
            raise Damaged("lz4-compressed; install the lz4 package to read it") from None
        try:
            out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size)
        except RuntimeError as exc:
            raise Damaged(f"lz4: {exc}") from None
        return out
    raise Damaged(f"unknown compression {compression!r}")


def inner_records(data: memoryview) -> Iterator[tuple[int, memoryview]]:
    pos = 0
    while pos < len(data):
        if pos + 9 > len(data):
            raise Damaged(f"inner record at byte {pos} has a cut header")
        opcode, length = _HEAD.unpack_from(data, pos)
        if length > len(data) - pos - 9:
            raise Damaged(f"inner record at byte {pos} declares {length} bytes, more than the chunk holds")
        yield opcode, data[pos + 9 : pos + 9 + length]
        pos += 9 + length


def message_head(body: bytes | memoryview) -> tuple[int, int, int, bytes | memoryview]:
    """(channel id, log time, publish time, data) of a message record body."""
    if len(body) < _MESSAGE_HEAD.size:
        raise Damaged(f"message of {len(body)} bytes, shorter than its header")
    channel, _, log_time, publish_time = _MESSAGE_HEAD.unpack_from(body)
    return channel, log_time, publish_time, body[_MESSAGE_HEAD.size :]


def _plausible(mm: mmap.mmap, pos: int, stop: int) -> bool:
    """Whether a record that verifies itself starts at ``pos`` (used to resynchronise)."""
    if pos + 9 > stop:
        return False
    opcode, length = _HEAD.unpack_from(mm, pos)
    if length > stop - pos - 9:
        return False
    body = mm[pos + 9 : pos + 9 + length]
    try:
        if opcode == Opcode.CHUNK:
            chunk_records(body)
        elif opcode == Opcode.METADATA:
            parse(Metadata.read, body)
        elif opcode == Opcode.DATA_END:
            return length == 4
        else:
            return False
    except Damaged:
        return False
    return True


_FIXED = {Opcode.DATA_END: 4, Opcode.FOOTER: 20}
_PARSED = {Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read, Opcode.METADATA: Metadata.read, Opcode.STATISTICS: Statistics.read}


def _well_formed(mm: mmap.mmap, pos: int, opcode: int, length: int) -> bool:
    """Whether a record's fields agree with its declared length (chunks are checked when opened)."""
    if opcode in _FIXED:
        return length == _FIXED[opcode]
    if opcode == Opcode.MESSAGE_INDEX:
        if length < 6:
            return False
        (n,) = struct.unpack_from("<I", mm, pos + 9 + 2)
        return n % 16 == 0 and 6 + n == length
    if opcode == Opcode.MESSAGE:
        return length >= _MESSAGE_HEAD.size
    if opcode in _PARSED:
        try:
            parse(_PARSED[opcode], mm[pos + 9 : pos + 9 + length])
        except Damaged:
            return False
    return True


_CHECKED = {Opcode.CHUNK, Opcode.MESSAGE_INDEX, Opcode.DATA_END, Opcode.FOOTER, *_PARSED}  # verified by their own fields


def _name(opcode: int) -> str:
    return Opcode(opcode).name.lower() if opcode in _KNOWN else f"opcode 0x{opcode:02x}"


def _header_fits(mm: mmap.mmap, pos: int, stop: int) -> bool:
    """Whether a plausible record header (known or user opcode, length within the file) is at ``pos``."""
    if pos >= stop:
        return pos == stop
    if pos + 9 > stop:
        return False
    opcode, length = _HEAD.unpack_from(mm, pos)
    return (opcode in _KNOWN or opcode >= 0x80) and length <= stop - pos - 9


def resync_point(mm: mmap.mmap, start: int, stop: int) -> int | None:
    """Offset of the first record at or after ``start`` that verifies itself (a chunk passing its
    CRC, a metadata record, DataEnd), or None."""
    return next((m.start() for m in _RESYNC.finditer(mm, start, stop) if _plausible(mm, m.start(), stop)), None)


def _chain_reaches(mm: mmap.mmap, pos: int, target: int | None) -> bool:
    """Whether the message-index records starting at ``pos`` lead exactly to ``target`` (the
    end of the file when None): then a damaged chunk's declared length can be trusted."""
    stop = len(mm) if target is None else target
    while pos < stop:
        if pos + 9 > len(mm):
            return target is None
        opcode, length = _HEAD.unpack_from(mm, pos)
        if opcode != Opcode.MESSAGE_INDEX or length > len(mm) - pos - 9:
            return target is None and opcode not in _KNOWN
        pos += 9 + length
    return pos == stop


def top_records(mm: mmap.mmap, start: int, stop: int) -> Iterator[tuple[int, int, int] | Damage]:
    """(offset, opcode, length) of the records in ``[start, stop)``, or a Damage where the framing
    breaks (then the walk resumes at the next record that verifies itself, or ends)."""
    pos = start
    while pos < stop:
        problem = ""
        if pos + 9 > stop:
            problem = f"file ends inside the record header at byte {pos} (file truncated?)"
        else:
            opcode, length = _HEAD.unpack_from(mm, pos)
            if opcode not in _KNOWN and opcode < 0x80:
                problem = f"byte {pos}: opcode 0x{opcode:02x} is no MCAP record"
            elif length > stop - pos - 9:
                problem = f"record at byte {pos} declares {length} bytes, more than the file holds (file truncated?)"
            elif not _well_formed(mm, pos, opcode, length):
                problem = f"{_name(opcode)} record at byte {pos} is malformed (its fields do not fill its {length} bytes)"
            elif opcode not in _CHECKED and not _header_fits(mm, pos + 9 + length, stop):
                problem = f"{_name(opcode)} record at byte {pos}: no record where its length of {length} bytes ends"
        if not problem:
            yield pos, opcode, length
            if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                return
            pos += 9 + length
            continue
        resume = resync_point(mm, pos + 1, stop)
        if resume is None:
            yield Damage(f"{problem}; nothing after it could be read", to_end=True)
            return
        yield Damage(f"{problem}; bytes {pos}..{resume} skipped, reading resumed at the next intact record")
        pos = resume


def data_crc(mm: mmap.mmap, stop: int) -> int:
    crc = 0
    for a in range(0, stop, 1 << 16):
        crc = zlib.crc32(mm[a : min(stop, a + (1 << 16))], crc)
    return crc


def read_summary(mm: mmap.mmap) -> tuple[Summary | None, str]:
    """The summary section if the footer points at one that passes its CRC, else None and why
    ("" when the file simply has none)."""
    size = len(mm)
    footer_at = size - len(MAGIC) - _FOOTER_BYTES
    if footer_at < len(MAGIC) or mm[size - len(MAGIC) :] != MAGIC:
        return None, "no closing MCAP magic (file truncated?)"
    opcode, length = _HEAD.unpack_from(mm, footer_at)
    if opcode != Opcode.FOOTER or length != 20:
        return None, f"no footer record at byte {footer_at}"
    summary_start, _, crc = struct.unpack_from("<QQI", mm, footer_at + 9)
    if summary_start == 0:
        return None, ""
    if not len(MAGIC) <= summary_start <= footer_at:
        return None, f"footer points at a summary section at byte {summary_start}, outside the file"
    computed = zlib.crc32(mm[summary_start : footer_at + 9 + 16])
    if crc and computed != crc:
        return None, f"summary section fails its CRC (stored {crc:08x}, computed {computed:08x})"
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] | None = None
    for item in top_records(mm, summary_start, footer_at):
        if isinstance(item, Damage):
            return None, f"summary section: {item.reason}"
        pos, opcode, length = item
        body = mm[pos + 9 : pos + 9 + length]
        try:
            if opcode == Opcode.SCHEMA:
                r = parse(Schema.read, body)
                schemas[r.id] = r
            elif opcode == Opcode.CHANNEL:
                r = parse(Channel.read, body)
                channels[r.id] = r
            elif opcode == Opcode.STATISTICS:
                counts = dict(parse(Statistics.read, body).channel_message_counts)
        except Damaged as exc:
            return None, f"summary record at byte {pos} is damaged ({exc})"
    return Summary(schemas, channels, counts), ""


def metadata(mm: mmap.mmap) -> tuple[list[tuple[str, dict[str, str]]], list[str]]:
    """Every metadata record of the data section, in file order, and the damage met on the way."""
    records: list[tuple[str, dict[str, str]]] = []
    problems: list[str] = []
    for item in top_records(mm, len(MAGIC), len(mm)):
        if isinstance(item, Damage):
            problems.append(item.reason)
            continue
        pos, opcode, length = item
        if opcode == Opcode.METADATA:
            try:
                r = parse(Metadata.read, mm[pos + 9 : pos + 9 + length])
            except Damaged as exc:
                problems.append(f"metadata record at byte {pos} is damaged ({exc})")
                continue
            records.append((r.name, dict(r.metadata)))
    return records, problems


def survey(mm: mmap.mmap, summary: Summary | None) -> Layout:
    """Walk the data section: every source's exposure times, schemas, channels, and the damage."""
    layout = Layout()
    pending: Damage | None = None  # a damaged chunk, collecting times from the message indexes after it

    def register(kind: str, table: dict[int, Any], record: Any, pos: int) -> None:
        old = table.setdefault(record.id, record)
        if old != record:
            layout.damage.append(Damage(f"{kind} record at byte {pos} redefines {kind} {record.id} differently; the first kept"))

    def settle() -> None:
        nonlocal pending
        if pending is not None:
            if not pending.times and pending.hint is not None:
                pending.times.add(pending.hint)
            layout.damage.append(pending)
            pending = None

    last_t = 0
    walk = top_records(mm, len(MAGIC), len(mm))
    while (item := next(walk, None)) is not None:
        if isinstance(item, Damage):
            settle()
            if item.to_end:
                item.reason += f"; exposures after log_time {last_t} ns are lost"
            layout.damage.append(item)
            continue
        pos, opcode, length = item
        if opcode == Opcode.MESSAGE_INDEX and pending is not None:
            try:
                body = mm[pos + 9 : pos + 9 + length]
                (n,) = struct.unpack_from("<I", body, 2)
                if n % 16 == 0 and 6 + n == len(body):
                    pending.times.update(t for t, _ in struct.iter_unpack("<QQ", body[6:]))
            except struct.error:
                pass
            continue
        settle()
        if opcode == Opcode.DATA_END:
            (stored,) = struct.unpack_from("<I", mm, pos + 9) if length == 4 else (0,)
            if stored and not layout.damage and data_crc(mm, pos) != stored:
                layout.damage.append(Damage(f"data section fails its CRC (DataEnd at byte {pos}): damage outside the chunks"))
            break
        if opcode not in (Opcode.CHUNK, Opcode.MESSAGE, Opcode.SCHEMA, Opcode.CHANNEL):
            continue
        body = mm[pos + 9 : pos + 9 + length]
        name = Opcode(opcode).name.lower()
        try:
            times: set[int] = set()
            inner = _chunk_inner(body, pos) if opcode == Opcode.CHUNK else [(opcode, body)]
            for op, rec in inner:
                if op == Opcode.SCHEMA:
                    register("schema", layout.schemas, parse(Schema.read, rec), pos)
                elif op == Opcode.CHANNEL:
                    register("channel", layout.channels, parse(Channel.read, rec), pos)
                elif op == Opcode.MESSAGE:
                    channel, log_time, _, _ = message_head(rec)
                    times.add(log_time)
                    layout.message_counts[channel] = layout.message_counts.get(channel, 0) + 1
        except _ChunkLost as lost:
            pending = lost.damage
            resume = resync_point(mm, pos + 1, len(mm))
            if not _chain_reaches(mm, pos + 9 + length, resume):  # its length is damaged too: do not jump by it
                pending.reason += "; its length is not trusted"
                settle()
                if resume is None:
                    layout.damage.append(Damage(f"nothing after byte {pos} could be read; exposures after log_time {last_t} ns are lost", to_end=True))
                    break
                layout.damage.append(Damage(f"bytes {pos}..{resume} skipped, reading resumed at the next intact record"))
                walk = top_records(mm, resume, len(mm))
            continue
        except Damaged as exc:
            pending = Damage(f"{name} record at byte {pos} is damaged ({exc}); its content is lost")
            continue
        if times:
            layout.pair_source.extend([len(layout.offsets)] * len(times))
            layout.pair_time.extend(sorted(times))
            layout.offsets.append(pos)
            last_t = max(last_t, *times)
    else:  # the walk ended without the DataEnd record
        settle()
        if not any(d.to_end for d in layout.damage):
            layout.damage.append(Damage(f"file ends at byte {len(mm)} without the DataEnd record (file truncated?); "
                                        f"exposures after log_time {last_t} ns are lost", to_end=True))
    settle()
    if summary is not None:  # schemas and channels of a chunk that was lost are repeated in the summary
        for table, extra in ((layout.schemas, summary.schemas), (layout.channels, summary.channels)):
            for key, value in extra.items():
                table.setdefault(key, value)
    return layout


class _ChunkLost(Exception):
    def __init__(self, damage: Damage) -> None:
        self.damage = damage


def _chunk_inner(body: bytes, pos: int) -> list[tuple[int, bytes]]:
    try:
        return chunk_records(body)[2]
    except Damaged as exc:
        damage = Damage(f"chunk record at byte {pos} is damaged ({exc}); its messages are lost")
        if len(body) >= 16:
            start, end = struct.unpack_from("<QQ", body)
            if start == end:
                damage.hint = start
        raise _ChunkLost(damage) from None
