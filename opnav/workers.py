"""Set-up of a forked worker process (the simulator's frame renderers, replay's extraction workers).

A forked worker starts with its parent's signal handlers: a SIGTERM that reaches it before its initializer has
reset them would run the command line's clean-up handler inside the child, whose exception then escapes the
fork's bootstrap and leaves the child running a copy of the parent's program.  Within :func:`worker_forks` every
fork therefore blocks SIGTERM and SIGINT across the fork; the child sets SIGTERM to its default action and ignores
SIGINT before it unblocks them (``os.register_at_fork``), so a signal sent at any moment ends the worker cleanly.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import threading
from collections.abc import Iterator

_SIGNALS = {signal.SIGTERM, signal.SIGINT}
_lock = threading.Lock()
_armed = 0
_saved_mask: set[signal.Signals] | None = None
_in_hook = False


def _before_fork() -> None:
    global _saved_mask
    if _armed:
        _saved_mask = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)


REDELIVER_DELAY_S = 0.01
"""A SIGTERM or SIGINT that arrived while a fork had them blocked is sent again by another thread this long after the
hook unblocked them: long enough for the hook to have returned (sent at once, it reached the main thread while the hook
still waited for the thread to start), short against any command's run after its workers' fork."""


def _after_fork_in_parent() -> None:
    """Unblock the signals in the parent.  One that arrived during the fork is pending: unblocked here, its handler
    would run inside this hook, where Python prints and drops the handler's exception (the command line's clean-up
    ``Terminated``), and the command went on as if never signalled.  So it is taken off first and sent again from
    another thread (:func:`redeliver_later`); one that arrives in the instant between that and the unblocking runs its
    handler inside the hook, which :func:`in_fork_hook` tells it (the command line's handlers then redeliver it too)."""
    global _saved_mask, _in_hook
    if _saved_mask is None:
        return
    mask, _saved_mask = _saved_mask, None
    arrived = sorted(_SIGNALS & signal.sigpending())
    for sig in arrived:
        signal.sigtimedwait([sig], 0)
    _in_hook = True
    try:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    finally:
        _in_hook = False
    for sig in arrived:
        redeliver_later(sig)


def in_fork_hook() -> bool:
    """Whether the parent's after-fork hook is unblocking the signals now: a signal handler that finds so must not
    raise (the exception would be dropped) but :func:`redeliver_later` its signal."""
    return _in_hook


def redeliver_later(sig: int) -> None:
    """Send ``sig`` to this process again from another thread after :data:`REDELIVER_DELAY_S`."""
    threading.Timer(REDELIVER_DELAY_S, os.kill, (os.getpid(), sig)).start()


def _after_fork_in_child() -> None:
    global _saved_mask, _armed
    if _saved_mask is not None:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        mask, _saved_mask, _armed = _saved_mask, None, 0
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)


os.register_at_fork(before=_before_fork, after_in_parent=_after_fork_in_parent, after_in_child=_after_fork_in_child)


@contextlib.contextmanager
def worker_forks() -> Iterator[None]:
    """Within this block, forked children get SIGTERM's default action and ignore SIGINT before either can reach
    them (module note); forks elsewhere are left alone."""
    global _armed
    with _lock:
        _armed += 1
    try:
        yield
    finally:
        with _lock:
            _armed -= 1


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


__all__ = ["die_with_parent", "worker_forks"]
