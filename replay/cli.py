"""The ``opnav`` command line: one sub-command per module, each with ``add_arguments`` and ``run``."""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = {
    "simulate": ("replay.simulate_cmd", "render a scenario file into an MCAP dataset"),
    "measure": ("replay.measure_cmd", "extract the limb from one image and print the measurement"),
    "replay": ("replay.replay_cmd", "replay a dataset: extraction, measurements, EKF, Rerun and report"),
    "demo": ("replay.demo_cmd", "the main job: simulate the default flyby if needed, then replay it"),
    "montecarlo": ("replay.montecarlo_cmd", "Monte Carlo study: N noisy simulations of a scenario, replayed, ensemble statistics"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="opnav", description="Optical-navigation replay and evaluation harness.")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module_name, help_text) in COMMANDS.items():
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args._run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
