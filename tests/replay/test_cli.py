"""The ``opnav`` command line itself: ``--help`` imports none of the pipeline (issue 13: it took 3–6 s)."""

from __future__ import annotations

import os
import subprocess
import sys


def test_top_level_help_imports_no_command_module():
    code = ("import sys; from replay.cli import build_parser\n"
            "try:\n    build_parser(['--help']).parse_args(['--help'])\nexcept SystemExit:\n    pass\n"
            "heavy = [m for m in ('opnav.limb', 'opnav.sim', 'filter', 'rerun', 'replay.replay_cmd') if m in sys.modules]\n"
            "print('HEAVY', heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "HEAVY []" in out.stdout, out.stdout
    assert "simulate,measure,replay,demo,montecarlo" in out.stdout


def test_a_sub_command_gets_its_own_arguments_only():
    from replay.cli import build_parser

    args = build_parser(["measure", "x.png"]).parse_args(["measure", "x.png", "--fx", "1", "--fy", "1", "--cx", "0",
                                                          "--cy", "0"])
    assert args.command == "measure" and args.fx == 1.0 and callable(args._run)


def test_ctrl_c_ends_quietly_with_130(monkeypatch, capsys):
    """issue 16: SIGINT printed a KeyboardInterrupt traceback."""
    from replay import cli, simulate_cmd

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(simulate_cmd, "run", interrupted)
    assert cli.main(["simulate", "datasets/default.toml", "-o", "/nonexistent/x.mcap"]) == 130
    err = capsys.readouterr().err
    assert "opnav simulate: interrupted" in err and "Traceback" not in err


def test_one_blas_thread_is_set_before_numpy_loads(tmp_path):
    """The stages' matrix products are small: the command line asks for one BLAS thread per process (inherited by
    its workers) before any command module imports numpy, unless the user chose a number."""
    (tmp_path / "probe_cmd.py").write_text(
        "import os, sys\n"
        "def add_arguments(p):\n    pass\n"
        "def run(args):\n    print('BLAS', os.environ.get('OPENBLAS_NUM_THREADS'), 'numpy' in sys.modules)\n")
    code = ("import sys; from replay import cli\n"
            "assert 'numpy' not in sys.modules\n"
            "cli.COMMANDS['probe'] = ('probe_cmd', 'a probe')\n"
            "sys.exit(cli.main(['probe']))")
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    env["PYTHONPATH"] = f"{tmp_path}:{env.get('PYTHONPATH', '')}".rstrip(":")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env)
    assert out.returncode == 0, out.stderr
    assert "BLAS 1 False" in out.stdout
    env["OPENBLAS_NUM_THREADS"] = "2"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env)
    assert "BLAS 2 False" in out.stdout, out.stdout + out.stderr
