"""Ctrl-C and SIGTERM stop a command and its worker processes within a second or two.

Without this, a ``ProcessPoolExecutor`` (``dataset make --jobs N``) answers Ctrl-C by waiting for every
queued job (minutes of label computation), and SIGTERM kills the parent alone, leaving its spawn workers
running. Here either signal kills the command's child processes, then raises ``KeyboardInterrupt`` in
the main thread, which every command already handles by keeping its finished work: rows fsynced by the
runner, label files and scene folders renamed or marked complete only once whole, so a rerun (``--resume``,
or the same ``dataset make``) continues.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import signal
import threading
import time

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def stop_children(grace_s: float = 1.0) -> None:
    """Terminate this process's multiprocessing children; kill those still alive after ``grace_s``."""
    children = multiprocessing.active_children()
    for child in children:
        with contextlib.suppress(Exception):
            child.terminate()
    deadline = time.monotonic() + grace_s
    for child in children:
        with contextlib.suppress(Exception):
            child.join(max(0.0, deadline - time.monotonic()))
            if child.is_alive():
                child.kill()
                child.join(1.0)


def _on_signal(signum, frame) -> None:
    stop_children()
    raise KeyboardInterrupt


@contextlib.contextmanager
def children_stopped_on_interrupt():
    """For the block: Ctrl-C or SIGTERM stops the child processes, then raises KeyboardInterrupt."""
    if threading.current_thread() is not threading.main_thread():  # signal handlers live in the main thread
        yield
        return
    previous = {sig: signal.signal(sig, _on_signal) for sig in STOP_SIGNALS}
    try:
        yield
    except KeyboardInterrupt:
        stop_children()
        raise
    finally:
        for sig, handler in previous.items():
            if handler is not None:  # None: a handler not set from Python, which cannot be put back
                signal.signal(sig, handler)
