"""Start-up cost: the command line and the modules that do not log or plot import neither rerun nor matplotlib
(≈ 0.7 s each here); checked in a fresh interpreter's ``sys.modules``."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("rerun", "matplotlib")


def loaded_after(code: str) -> set[str]:
    """The HEAVY top-level packages in ``sys.modules`` after running ``code`` in a fresh interpreter."""
    probe = f"{code}\nimport sys\nprint('\\n' + ' '.join(sorted({{m.partition('.')[0] for m in sys.modules}} & set({HEAVY!r}))))"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    return set(done.stdout.splitlines()[-1].split())  # the last line: the probe's own


@pytest.mark.parametrize("module", ["opnav.mcap_format", "replay.simulate_cmd", "replay.replay_cmd", "replay.report"])
def test_modules_without_logging_or_plots_import_neither(module):
    assert loaded_after(f"import {module}") == set()


def test_opnav_help_imports_neither():
    code = "from replay.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass"
    assert loaded_after(code) == set()


def test_the_probe_sees_them_when_they_are_imported():
    assert loaded_after("import replay.rerun_log, replay.report_plots") == set(HEAVY)
