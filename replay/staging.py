"""Outputs written under hidden temporary names next to their targets and moved into place only on success.

A replay writes its report folder and its ``.rrd`` into ``.NAME.XXXX.tmp`` siblings; :meth:`Staged.commit`
swaps the folder into place (Linux ``renameat2(RENAME_EXCHANGE)``: one atomic step, the old folder is
then removed) and renames the recording over the old one.  Until then the previous report and
recording are untouched, and a failed or interrupted run removes its temporary outputs
(:meth:`Staged.discard`); a killed one leaves only hidden ``*.tmp`` siblings, never a mixed folder.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import tempfile
from pathlib import Path

_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths atomically; False where the system cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0


class Staged:
    """Temporary stand-ins for ``report_dir`` and (optionally) ``rrd``: write to :attr:`report` and
    :attr:`rrd`, then :meth:`commit` or :meth:`discard`."""

    def __init__(self, report_dir: Path, rrd: Path | None) -> None:
        self.final_report, self.final_rrd = Path(report_dir), None if rrd is None else Path(rrd)
        self.final_report.parent.mkdir(parents=True, exist_ok=True)
        self.report = Path(tempfile.mkdtemp(prefix=f".{self.final_report.name}.", suffix=".tmp", dir=self.final_report.parent))
        self.rrd: Path | None = None
        if self.final_rrd is not None:
            self.final_rrd.parent.mkdir(parents=True, exist_ok=True)
            fd, name = tempfile.mkstemp(prefix=f".{self.final_rrd.stem}.", suffix=".tmp.rrd", dir=self.final_rrd.parent)
            os.close(fd)
            self.rrd = Path(name)
        self._done = False

    def commit(self) -> None:
        """Move the outputs into place (report folder first, then the recording)."""
        os.chmod(self.report, 0o755)  # mkdtemp makes 0700
        if self.final_report.is_dir() and _exchange(self.report, self.final_report):
            shutil.rmtree(self.report, ignore_errors=True)  # now the previous report
        else:
            if self.final_report.is_dir():
                old = Path(tempfile.mkdtemp(prefix=f".{self.final_report.name}.", suffix=".old", dir=self.final_report.parent))
                os.replace(self.final_report, old / "report")
                os.replace(self.report, self.final_report)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(self.report, self.final_report)
        if self.rrd is not None:
            os.chmod(self.rrd, 0o644)
            os.replace(self.rrd, self.final_rrd)
        self._done = True

    def discard(self) -> None:
        """Remove the temporary outputs (no-op after :meth:`commit`)."""
        if self._done:
            return
        shutil.rmtree(self.report, ignore_errors=True)
        if self.rrd is not None:
            self.rrd.unlink(missing_ok=True)
        self._done = True
