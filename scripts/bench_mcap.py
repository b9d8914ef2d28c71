"""Benchmark the opnav MCAP format: file size, write and read throughput, reader memory.

Prints markdown tables.  Baseline, timed in the same run: writing/reading the same images as raw
bytes with numpy (``ndarray.tofile`` / ``np.fromfile``), i.e. no container and no compression.

    python scripts/bench_mcap.py --frames 50 --size 1024 --repeats 3 --memory-sweep 20 200 2000
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from opnav.camera import Camera
from opnav.frame import DatasetInfo, Frame
from opnav.mcap_format import DatasetReader, write_dataset


def make_frames(n: int, size: int, seed: int) -> list[Frame]:
    """A noisy 12-bit disk on a dark sky: bias 100 DN, shot + read noise (not compressible to nothing)."""
    rng = np.random.default_rng(seed)
    camera = Camera.from_fov(np.radians(10.0), size)
    yy, xx = np.mgrid[0:size, 0:size]
    r2 = (xx - size / 2) ** 2 + (yy - size / 2) ** 2
    frames = []
    for i in range(n):
        disk = np.where(r2 < (0.3 * size) ** 2 * (1 + 0.01 * i), 3000.0, 0.0)
        image = np.clip(rng.poisson(disk + 100.0) + rng.normal(0, 3, disk.shape), 0, 4095).astype(np.uint16)
        frames.append(
            Frame(
                index=i,
                t_ns=1_800_000_000_000_000_000 + i * 1_000_000_000,
                image=image,
                camera=camera,
                exposure_s=0.01,
                q_inertial_from_cam=Rotation.random(random_state=i).as_quat(),
                q_inertial_from_body=np.array([0.0, 0.0, 0.0, 1.0]),
                sun_dir_inertial=np.array([1.0, 0.0, 0.0]),
            )
        )
    return frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=50)
    parser.add_argument("--size", type=int, default=1024, help="image width = height, px")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--memory-sweep", type=int, nargs="+", default=[20, 200, 2000], help="frame counts")
    args = parser.parse_args()

    frames = make_frames(args.frames, args.size, args.seed)
    info = DatasetInfo(body="Moon", radii_m=(1738.1e3, 1738.1e3, 1736.0e3), gm=4.9028e12, seed=args.seed)
    raw_mib = args.frames * args.size * args.size * 2 / 2**20
    times: dict[str, list[float]] = {"mcap write": [], "mcap read": [], "raw write": [], "raw read": []}
    with tempfile.TemporaryDirectory() as tmp:
        mcap, raw = Path(tmp) / "bench.mcap", Path(tmp) / "bench.raw"
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            write_dataset(mcap, info, frames)
            t1 = time.perf_counter()
            n_read = sum(1 for _ in DatasetReader(mcap))
            t2 = time.perf_counter()
            with open(raw, "wb") as f:
                for frame in frames:
                    frame.image.tofile(f)
            t3 = time.perf_counter()
            stack = np.fromfile(raw, dtype=np.uint16).reshape(-1, args.size, args.size)
            t4 = time.perf_counter()
            assert n_read == args.frames and stack.shape[0] == args.frames
            for key, dt in zip(times, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                times[key].append(dt)
        size_mib = mcap.stat().st_size / 2**20

        tracemalloc.start()
        for _ in DatasetReader(mcap):
            pass
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()

    print(f"### {args.frames} frames of {args.size}x{args.size} mono16 (raw {raw_mib:.1f} MiB), median of {args.repeats}\n")
    print("| operation | median s | frames/s | MiB/s (raw image bytes) | ratio to raw baseline |")
    print("|---|---|---|---|---|")
    for key in times:
        med = statistics.median(times[key])
        base = statistics.median(times["raw " + key.split()[1]])
        print(f"| {key} | {med:.3f} | {args.frames / med:.1f} | {raw_mib / med:.0f} | {med / base:.1f}x |")
    print(f"\n| file | MiB | ratio to raw |\n|---|---|---|\n| opnav MCAP (zstd chunks) | {size_mib:.1f} | {size_mib / raw_mib:.2f} |")
    frame_mib = args.size * args.size * 2 / 2**20
    print(f"\nreader peak traced memory while iterating: {peak / 2**20:.1f} MiB ({peak / 2**20 / frame_mib:.1f} images)")
    print("\n| frames (128x128, 16 KiB chunks) | file MiB | reader peak KiB | peak growth per extra frame, bytes |")
    print("|---|---|---|---|")
    base_n = base_peak = None
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.memory_sweep:
            path = Path(tmp) / f"m{n}.mcap"
            write_dataset(path, info, make_frames(n, 128, args.seed), chunk_size=16384)
            tracemalloc.start()
            reader = DatasetReader(path)
            for _ in reader:
                pass
            _, peak_n = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            growth = "" if base_n is None else f"{(peak_n - base_peak) / (n - base_n):.0f}"
            base_n, base_peak = (n, peak_n) if base_n is None else (base_n, base_peak)
            print(f"| {n} | {path.stat().st_size / 2**20:.1f} | {peak_n / 1024:.0f} | {growth} |")


if __name__ == "__main__":
    main()
