"""Ctrl-C during `dataset make --jobs 2` stops the pool without a thread traceback, however loaded the machine.

The subprocess test in test_cli.py shows the user's view but meets the race only when the machine is loaded;
this one forces it in-process. The pool's manager thread, which fails the queued futures once the interrupt
handler has stopped the workers, is made late, as on a loaded machine: no queued future may have been
cancelled by then, or that thread dies with InvalidStateError and prints a traceback."""

import concurrent.futures
import concurrent.futures.process
import multiprocessing
import os
import signal
import threading
import time

import pytest

from grasp_bench.cli.interrupt import children_stopped_on_interrupt
from grasp_bench.simgraspnet.scenes import SceneDataConfig, make_dataset


def test_interrupted_pool_cancels_no_queued_future_and_no_thread_dies(tmp_path, monkeypatch):
    cancelled, thread_errors = [], []
    real_cancel = concurrent.futures.Future.cancel

    def recording_cancel(self):
        done = real_cancel(self)
        if done:
            cancelled.append(self)
        return done

    monkeypatch.setattr(concurrent.futures.Future, "cancel", recording_cancel)
    monkeypatch.setattr(threading, "excepthook", lambda args: thread_errors.append(args.exc_value))
    manager = concurrent.futures.process._ExecutorManagerThread
    real_terminate_broken = manager.terminate_broken

    def late_terminate_broken(self, cause):
        time.sleep(1.5)  # the main thread has handled its KeyboardInterrupt by now
        real_terminate_broken(self, cause)

    monkeypatch.setattr(manager, "terminate_broken", late_terminate_broken)

    def interrupt_once_workers_run():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(multiprocessing.active_children()) < 2:
            time.sleep(0.2)
        time.sleep(1.0)  # both workers are inside their first label job (tens of seconds each)
        os.kill(os.getpid(), signal.SIGINT)

    # Four piles of five objects: a dozen or more label jobs, so most wait in the pool's queue when Ctrl-C comes.
    config = SceneDataConfig(num_scenes=4, num_views=1, objects_per_scene=5)
    timer = threading.Thread(target=interrupt_once_workers_run, daemon=True)
    timer.start()
    with pytest.raises(KeyboardInterrupt), children_stopped_on_interrupt():
        make_dataset(tmp_path / "data", config, jobs=2)
    timer.join(5)
    assert multiprocessing.active_children() == []
    assert cancelled == [], f"{len(cancelled)} queued futures were cancelled, racing the manager thread"
    assert thread_errors == []
    assert not (tmp_path / "data" / "dataset.json").exists()  # an interrupted make is not marked complete
