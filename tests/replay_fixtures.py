"""Small simulated datasets for the replay, report and recording tests (256², a few frames, seconds to make)."""

from __future__ import annotations

import re
from pathlib import Path

from mcap.reader import make_reader

from opnav.mcap_format import write_dataset
from opnav.sim.scenario import parse_scenario
from opnav.sim.simulator import simulate

REPO = Path(__file__).resolve().parent.parent


def small_scenario_text(n_frames: int = 6, *, width: int = 256, fx: float = 1750.0) -> str:
    """``datasets/default.toml`` shrunk to a width² camera with the same field of view per pixel ratio
    (fx scaled so the body keeps ~40 px radius at 256²) and ``n_frames`` frames."""
    text = (REPO / "datasets" / "default.toml").read_text(encoding="utf-8")
    text = re.sub(r"(?m)^width = .*$", f"width = {width}", text)
    text = re.sub(r"(?m)^height = .*$", f"height = {width}", text)
    text = re.sub(r"(?m)^fx = .*$", f"fx = {fx}", text)
    text = re.sub(r"(?m)^fy = .*$", f"fy = {fx}", text)
    text = re.sub(r"(?m)^n_frames = .*$", f"n_frames = {n_frames}", text)
    return text


def make_dataset(path: Path, n_frames: int = 6, *, chunk_size: int = 1 << 20, text: str | None = None) -> Path:
    """Simulate the small scenario (or the scenario ``text``) into ``path`` (an MCAP file)."""
    info, frames = simulate(parse_scenario(small_scenario_text(n_frames) if text is None else text, source="small-default"))
    write_dataset(path, info, frames, chunk_size=chunk_size)
    return path


def chunks_of_frame(path: Path, t_ns: int) -> list:
    """Chunk indexes whose messages all have log time ``t_ns`` (the chunks holding only that frame)."""
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    return [c for c in chunks if c.message_start_time == c.message_end_time == t_ns]


def corrupt_chunk(data: bytearray, chunk) -> None:
    """Flip 8 bytes in the middle of a chunk (its CRC or decompression then fails)."""
    mid = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[mid : mid + 8] = bytes(b ^ 0xFF for b in data[mid : mid + 8])


def rrd_entities(rrd: Path) -> dict[str, set[str]]:
    """Entity path → timelines it has data on (empty for static-only entities), read with ``RrdReader``."""
    import rerun as rr

    out: dict[str, set[str]] = {}
    for chunk in rr.chunk.RrdReader(rrd).stream().to_chunks():
        out.setdefault(chunk.entity_path, set()).update(chunk.timeline_names)
    return out


def rrd_column(rrd: Path, entity: str, component: str) -> dict[int, object]:
    """``frame`` sequence → the pyarrow value of ``component`` (e.g. ``"Points2D:positions"``) on ``entity``."""
    import rerun as rr

    values: dict[int, object] = {}
    for chunk in rr.chunk.RrdReader(rrd).stream().filter(content=entity).to_chunks():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names or "frame" not in batch.schema.names:
            continue
        for frame, value in zip(batch.column("frame").to_pylist(), batch.column(component)):
            values[int(frame)] = value
    return values
