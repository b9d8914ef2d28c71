"""Set-up of a forked worker process (the simulator's frame renderers, replay's extraction workers)."""

from __future__ import annotations

import ctypes
import os
import signal


def die_with_parent(parent_pid: int) -> None:
    """Have the kernel kill this worker when its parent dies (Linux ``PR_SET_PDEATHSIG``), so a killed command
    leaves no orphan; exit at once if the parent is already gone.  SIGTERM is the default action again (not the
    command line's clean-up handler, inherited by the fork) and SIGINT is ignored (Ctrl-C is the parent's to
    handle; it then ends the pool)."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:
        os._exit(1)


__all__ = ["die_with_parent"]
