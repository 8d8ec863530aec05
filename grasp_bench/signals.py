"""Ctrl-C around blocks of code: held back while related rows are written, kept out of worker processes."""

from __future__ import annotations

import contextlib
import signal
import threading


def _main_thread_posix() -> bool:
    return hasattr(signal, "pthread_sigmask") and threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def sigint_deferred():
    """Hold a SIGINT that arrives inside the block until the block ends (POSIX, main thread; elsewhere a
    no-op), so that a block writing related rows reaches the file whole or not at all."""
    if not _main_thread_posix():
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


@contextlib.contextmanager
def workers_ignore_sigint():
    """Start worker processes inside this block: they begin with SIGINT ignored (POSIX, main thread).

    A terminal's Ctrl-C goes to the whole process group. A spawn worker still importing has no handler of
    its own yet, so it raised KeyboardInterrupt and printed a traceback before the parent could stop it.
    An ignored disposition survives fork and exec (a blocked mask does not: spawn's exec clears it), and
    Python keeps it, so Ctrl-C is the parent's alone; the parent stops its workers (``cli.interrupt``).
    Keep the block to the calls that start processes: a Ctrl-C inside it is dropped."""
    if not _main_thread_posix():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
