"""``opnav calibrate-bias DATASET.mcap [DATASET.mcap …]``: fit the filter's limb-offset bias model on sequences.

Measures every frame of each dataset once with replay's stages, then scores a grid of Gauss–Markov correlation
times τ (``--taus``) and constant fractions f (``--fractions``) by the innovations' likelihood over all sequences
(:mod:`replay.bias_calibration`); prints the table (best first, with each sequence's mean position NEES where it has
truth) and the ``opnav replay`` flags of the best pair.  Calibrate on sequences other than those the result will be
judged on.  Exit codes: 0 success, 2 bad arguments or an unreadable dataset (the message names the file).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from replay.bias_calibration import FRACTION_GRID, TAU_GRID_S, BiasScore, calibrate, measure_sequence
from replay.replay_cmd import MEASUREMENTS, ReplayOptions


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("datasets", type=Path, nargs="+", help="dataset MCAP files (sequences of one kind of pass)")
    parser.add_argument("--method", default="du", help="limb extraction method (default du)")
    parser.add_argument("--measurement", choices=MEASUREMENTS, default="horizon", help="EKF measurement model (default horizon)")
    parser.add_argument("--taus", type=float, nargs="+", default=list(TAU_GRID_S), help="τ grid, s (inf allowed)")
    parser.add_argument("--fractions", type=float, nargs="+", default=list(FRACTION_GRID), help="constant-fraction grid, [0, 1)")
    parser.add_argument("--top", type=int, default=10, help="rows of the table to print (default 10)")


def table(scores: list[BiasScore], names: list[str], top: int) -> str:
    """Markdown table of the best ``top`` scores."""
    head = "| τ, s | f | −log L | Δ | updates | " + " | ".join(f"NEES {n}" for n in names) + " |"
    rows = [head, "|" + "---|" * (5 + len(names))]
    best = scores[0].neg_log_likelihood
    for s in scores[:top]:
        nees = " | ".join(f"{n:.2f}" if np.isfinite(n) else "—" for n in s.mean_nees)
        rows.append(f"| {s.tau_s:g} | {s.constant_fraction:g} | {s.neg_log_likelihood:.1f} | "
                    f"{s.neg_log_likelihood - best:.1f} | {s.n_updates} | {nees} |")
    return "\n".join(rows)


def run(args: argparse.Namespace) -> int:
    bad = [t for t in args.taus if not t > 0] + [f for f in args.fractions if not 0.0 <= f < 1.0]
    if bad:
        print(f"opnav calibrate-bias: error: --taus must be > 0 and --fractions in [0, 1); got {bad}", file=sys.stderr)
        return 2
    options = ReplayOptions(method=args.method, measurement=args.measurement)
    try:
        sequences = [measure_sequence(path, options) for path in args.datasets]
    except ValueError as exc:
        print(f"opnav calibrate-bias: error: {exc}", file=sys.stderr)
        return 2
    scores = calibrate(sequences, args.taus, args.fractions)
    print(table(scores, [p.stem for p in args.datasets], args.top))
    best = scores[0]
    print(f"\nbest: opnav replay DATASET --bias-tau {best.tau_s:g} --bias-constant-fraction {best.constant_fraction:g}")
    return 0
