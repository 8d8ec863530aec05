"""What the terminal shows while a command runs: progress, and the noise of the libraries kept out of it.

- ``pybullet_banner_filtered``: PyBullet's C code prints ``argv[0]=`` on every ``connect`` (two per env
  reset) straight to file descriptor 1, past Python's ``sys.stdout``, and ``pybullet build time: ...``
  to fd 2 on import. The filter puts a pipe on fd 1 and forwards every other line, so a command's own
  output (and a plug-in's prints, in its worker process too) still reaches the user; pybullet is
  imported once up front with fd 2 muted. (A ``dataset make --jobs N`` worker imports it anew: one
  build-time line per worker on stderr.)
- ``quiet_torch_logs``: torch 2.13 logs a warning about ``is_fx_tracing`` the first time spconv asks it
  (once per process), which says nothing to a benchmark user.
- ``EpisodeProgress``: a bar with a total on a terminal, one line per episode without one (a log file or
  CI shows the run advancing).
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import sys
import threading
import time

from grasp_bench.sim.quiet_import import import_pybullet_muted

PYBULLET_NOISE = (b"argv[0]=", b"pybullet build time:")
"""Prefixes of the lines PyBullet's C code writes to stdout (``examples/pybullet/pybullet.c`` and
``SharedMemory/PhysicsDirect``); nothing of ours starts with them."""

_TORCH_NOISE_LOGGERS = ("torch.fx._symbolic_trace",)
"""Where the ``is_fx_tracing`` warning is logged (``torch/fx/_symbolic_trace.py``, ``is_fx_tracing_warning``)."""


def quiet_torch_logs() -> None:
    """Keep torch's ``is_fx_tracing`` warning out of the output (errors still show)."""
    for name in _TORCH_NOISE_LOGGERS:
        logging.getLogger(name).setLevel(logging.ERROR)


@contextlib.contextmanager
def pybullet_banner_filtered():
    """Drop PyBullet's banner lines from file descriptor 1 for the duration of the block.

    Child processes started inside the block inherit the filtered descriptor, so their banners go too.
    Where fd 1 cannot be duplicated (no real stdout), the block runs unfiltered."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):
        yield
        return
    read_end, write_end = os.pipe()
    os.dup2(write_end, 1)
    os.close(write_end)

    finishing = threading.Event()

    def pump() -> None:
        pending = b""
        while True:
            # Poll rather than wait for the end of the pipe: a process that outlives the block (the
            # multiprocessing resource tracker, a killed worker not yet reaped) may hold it open.
            # ``finishing`` is read before the poll: whatever the block wrote was in the pipe before it was
            # set, so an empty poll after seeing it set means all of it is out. (Tested after the poll, a
            # poll that timed out just before the block's last flush ended the pump with that output unread.)
            done = finishing.is_set()
            if not select.select([read_end], [], [], 0.0 if done else 0.05)[0]:
                if done:
                    break
                continue
            try:
                chunk = os.read(read_end, 65536)
            except OSError:
                return
            if not chunk:
                break
            pending += chunk
            *lines, pending = pending.split(b"\n")
            kept = b"".join(line + b"\n" for line in lines if not line.startswith(PYBULLET_NOISE))
            if kept and not _write_all(saved, kept):
                return
        if pending and not pending.startswith(PYBULLET_NOISE):
            _write_all(saved, pending)

    thread = threading.Thread(target=pump, name="stdout-filter", daemon=True)
    thread.start()
    try:
        import_pybullet_muted()
        yield
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
        os.dup2(saved, 1)  # fd 1 back to the terminal; the pump forwards what is still in the pipe
        finishing.set()
        thread.join(timeout=2.0)
        if not thread.is_alive():
            os.close(read_end)
            os.close(saved)


def _write_all(fd: int, data: bytes) -> bool:
    try:
        while data:
            data = data[os.write(fd, data):]
    except OSError:
        return False
    return True


class EpisodeProgress:
    """Progress of an ``evaluate`` run, fed the runner's rows (``on_attempt`` / ``on_episode``).

    On a terminal: a tqdm bar over the episodes, with the total, and the last attempt as its postfix.
    Otherwise: one line per finished episode on stderr (``[3/25] scene 2 seed 0: 5/6 successes,
    cleared, 12 s``), so a log shows the run advancing. ``quiet`` shows neither."""

    def __init__(self, total: int, desc: str, *, quiet: bool = False, tty: bool | None = None, stream=None):
        self.total, self.desc, self.quiet = total, desc, quiet
        self.stream = stream if stream is not None else sys.stderr
        self.tty = tty if tty is not None else bool(getattr(self.stream, "isatty", lambda: False)())
        self.done, self.successes = 0, 0
        self._t0 = self._episode_t0 = time.monotonic()
        self._bar = None
        if self.tty and not quiet:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=desc, unit="episode", file=self.stream, dynamic_ncols=True)

    def on_attempt(self, row: dict) -> None:
        self.successes += row["outcome"] == "success"
        if self._bar is not None:
            self._bar.set_postfix_str(f"scene {row['scene']} seed {row['seed']} attempt {row['attempt']}: "
                                      f"{row['outcome']}; {self.successes} successes", refresh=True)

    def on_episode(self, row: dict) -> None:
        self.done += 1
        now = time.monotonic()
        if self._bar is not None:
            self._bar.update(1)
        elif not self.quiet:
            width = len(str(self.total))
            print(f"[{self.done:{width}d}/{self.total}] {self.desc}: scene {row['scene']} seed {row['seed']}: "
                  f"{row['successes']}/{row['attempts']} successes, {row['end_reason']}, {now - self._episode_t0:.0f} s",
                  file=self.stream, flush=True)
        self._episode_t0 = now

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
