"""``ColumnBatcher.log_scalars`` writes what ``log(path, rr.Scalars(values))`` writes, without the archetype."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import rerun as rr
from replay_fixtures import rrd_column

from replay import rerun_log
from replay.rerun_columns import ColumnBatcher


def _record(path, log) -> None:
    rec = rerun_log.new_recording("scalars")
    rec.save(path)
    out = ColumnBatcher(rec, frames=3)
    for k in range(7):
        rerun_log.set_frame_time(out, k, 1_000_000_000 * k)
        log(out, k)
        out.end_frame()
    out.flush()
    rec.flush()
    rec.disconnect()


def _values(k: int):
    return [np.float64(0.1 * k), np.array([k, -2.5 * k, 1e300]), float(k) / 3.0, np.float32(1.5 + k)][k % 4]


def test_the_same_series_as_logging_the_archetype(tmp_path):
    _record(tmp_path / "archetype.rrd", lambda out, k: out.log("/s", rr.Scalars(_values(k))))
    _record(tmp_path / "direct.rrd", lambda out, k: out.log_scalars("/s", _values(k)))
    want = rrd_column(tmp_path / "archetype.rrd", "/s", "Scalars:scalars")
    got = rrd_column(tmp_path / "direct.rrd", "/s", "Scalars:scalars")
    assert sorted(got) == sorted(want) == list(range(7))
    for k in range(7):
        assert got[k].values.type == want[k].values.type == pa.float64()
        np.testing.assert_array_equal(got[k].values.to_numpy(), want[k].values.to_numpy())
        np.testing.assert_array_equal(got[k].values.to_numpy(), np.atleast_1d(np.asarray(_values(k), dtype=np.float64)))


def test_mixed_calls_share_one_chunk_per_batch(tmp_path):
    def log(out, k):
        if k % 2:
            out.log("/s", rr.Scalars(_values(k)))
        else:
            out.log_scalars("/s", _values(k))

    _record(tmp_path / "mixed.rrd", log)
    chunks = [c for c in rr.chunk.RrdReader(tmp_path / "mixed.rrd").stream().to_chunks() if c.entity_path == "/s"]
    assert len(chunks) == 3  # frames 0–2, 3–5, 6: one component set, one group
