"""Forked workers: a SIGTERM at any moment after the fork ends the worker, never the parent's handler in it."""

import os
import signal
import threading
import time

import pytest

from opnav import workers
from opnav.workers import worker_forks


def _fork(child) -> int:
    """Fork, run ``child()`` in the child (its return value is the exit code; it never returns to the caller), and
    return the raw wait status."""
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            code = child()
        finally:
            os._exit(code)
    return os.waitpid(pid, 0)[1]


def test_a_worker_fork_has_the_default_sigterm_before_it_runs_any_code(tmp_path):
    marker = tmp_path / "handler-ran"

    def handler(signum, frame):  # the command line's clean-up handler, as a forked child would inherit it
        marker.write_text(str(os.getpid()))

    def child():
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert signal.SIGTERM not in signal.pthread_sigmask(signal.SIG_BLOCK, set())
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5.0)
        return 0

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        with worker_forks():
            status = _fork(child)
        assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGTERM, status
        assert not marker.exists()
        assert signal.SIGTERM not in signal.pthread_sigmask(signal.SIG_BLOCK, set())  # the parent's mask restored

        def keeps_handler():
            return 0 if signal.getsignal(signal.SIGTERM) is handler else 3

        outside = _fork(keeps_handler)  # forks outside the block are left alone
        assert os.WIFEXITED(outside) and os.WEXITSTATUS(outside) == 0, outside
    finally:
        signal.signal(signal.SIGTERM, previous)


class _Ended(Exception):
    """What the command line's SIGTERM handler raises (``replay.cli.Terminated``), here."""


def test_a_sigterm_that_reaches_the_parent_during_a_fork_is_handled_after_it_not_lost():
    """The signals are blocked across the fork; one that arrives then is pending when the parent unblocks them.  Its
    handler must not run inside the after-fork hook, where Python drops a handler's exception (the command line's
    ``Terminated``: a killed ``opnav simulate`` printed "Exception ignored" and wrote its dataset anyway), but after the
    hook has returned, once.  The hooks ``os.fork`` calls are called here in its order."""
    calls = []
    hook_returned = []

    def handler(signum, frame):
        calls.append((signum, bool(hook_returned)))
        raise _Ended

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        with worker_forks():
            workers._before_fork()
            # arrives during the fork, at the main thread (os.kill may hand it to another of the test process's threads)
            signal.pthread_kill(threading.main_thread().ident, signal.SIGTERM)
            try:
                workers._after_fork_in_parent()
                hook_returned.append(True)
                time.sleep(2.0)
            except _Ended:
                pass
        assert calls == [(signal.SIGTERM, True)]
        assert signal.SIGTERM not in signal.pthread_sigmask(signal.SIG_BLOCK, set())
    finally:
        signal.signal(signal.SIGTERM, previous)


@pytest.mark.parametrize(("signum", "raised"), [(signal.SIGTERM, "Terminated"), (signal.SIGINT, "KeyboardInterrupt")])
def test_the_command_lines_handlers_redeliver_a_signal_that_lands_inside_the_after_fork_hook(monkeypatch, signum, raised):
    """A signal that arrives in the instant between the hook's taking pending signals off and its unblocking runs its
    handler inside the hook (a killed ``opnav replay`` printed "Exception ignored … Terminated" and ran on): there the
    command line's handlers have it sent again instead of raising; elsewhere they raise."""
    from replay import cli

    sent = []
    monkeypatch.setattr(cli, "redeliver_later", sent.append)
    handler = {signal.SIGTERM: cli._on_sigterm, signal.SIGINT: cli._on_sigint}[signum]
    monkeypatch.setattr(workers, "_in_hook", True)
    assert cli.in_fork_hook()
    handler(signum, None)  # no exception: redelivered
    assert sent == [signum]
    monkeypatch.setattr(workers, "_in_hook", False)
    with pytest.raises(BaseException) as caught:
        handler(signum, None)
    assert type(caught.value).__name__ == raised and sent == [signum]
