"""The ``opnav`` command line: one sub-command per module, each with ``add_arguments`` and ``run``."""

from __future__ import annotations

import argparse
import importlib
import os
import re
import signal
import sys
import threading

from opnav.workers import in_fork_hook, redeliver_later

COMMANDS = {
    "simulate": ("replay.simulate_cmd", "render a scenario file into an MCAP dataset"),
    "measure": ("replay.measure_cmd", "extract the limb from one image and print the measurement"),
    "replay": ("replay.replay_cmd", "replay a dataset: extraction, measurements, EKF, Rerun and report"),
    "demo": ("replay.demo_cmd", "the main job: simulate the default flyby if needed, then replay it"),
    "montecarlo": ("replay.montecarlo_cmd", "Monte Carlo study: N noisy simulations of a scenario, replayed, ensemble statistics"),
    "export": ("replay.export_cmd", "write dataset frames as 16-bit PNG/TIFF + camera JSON + geometry JSON"),
    "ingest": ("replay.ingest_cmd", "real images with table, SPICE, FITS or PDS geometry into an MCAP dataset"),
    "study": ("replay.study_cmd", "accuracy study: dispersed scenarios × methods × models, local or Dask, resumable, Parquet"),
    "calibrate-bias": ("replay.calibrate_bias_cmd", "fit the filter's limb-offset bias model (τ, constant fraction) on sequences"),
}


class Parser(argparse.ArgumentParser):
    """argparse's parser reading numbers in exponent form (``--sun-dir -1e-05 0 -1``) as values, not options:
    argparse's own test for a negative number accepts only ``-12`` and ``-1.5``."""

    NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = self.NEGATIVE_NUMBER


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The ``opnav`` parser.  With ``argv``, only the sub-command it names gets its arguments (and its module
    imported), so ``opnav --help`` imports none of the pipeline; without, every sub-command does."""
    parser = Parser(prog="opnav", description="Optical-navigation replay and evaluation harness.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    wanted = set(COMMANDS) if argv is None else {a for a in argv if a in COMMANDS}
    for name, (module_name, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name in wanted:
            module = importlib.import_module(module_name)
            module.add_arguments(p)
            p.set_defaults(_run=module.run)
    return parser


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that the commands' clean-up runs as for Ctrl-C."""


def _raising(exception: type[BaseException]):
    """A signal handler that raises ``exception`` in the main thread, or, inside a fork's hook, where the exception
    would be dropped, has the signal sent again (``opnav.workers.in_fork_hook``)."""

    def handler(signum, frame) -> None:
        if in_fork_hook():
            redeliver_later(signum)
            return
        raise exception

    return handler


_on_sigterm = _raising(Terminated)
_on_sigint = _raising(KeyboardInterrupt)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; Ctrl-C ends it quietly with exit code 130, SIGTERM with 143 (each command's
    outputs are written atomically and its temporary files removed, so an interrupted one leaves no
    half-written file and the previous outputs as they were)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    # one BLAS thread per process, set before numpy loads and inherited by worker processes: the stages' matrix
    # products are small, and extra BLAS threads only spin on a machine whose cores the workers already use
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    command = next((a for a in argv if a in COMMANDS), "")
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if main_thread else None
    previous_int = signal.signal(signal.SIGINT, _on_sigint) if main_thread else None
    try:
        args = build_parser(argv).parse_args(argv)  # inside: a signal while the sub-command imports is handled too
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print(f"opnav {command}: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print(f"opnav {command}: terminated", file=sys.stderr)
        return 143
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        if previous_int is not None:
            signal.signal(signal.SIGINT, previous_int)


if __name__ == "__main__":
    sys.exit(main())
