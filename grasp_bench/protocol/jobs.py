"""Episodes across local worker processes (``grasp-bench evaluate --jobs N``), rows as a serial run's.

Each worker (a spawned process, like the policy's) builds its own env and its own policy worker, so
``--plan-timeout`` applies there as in a serial run, and plays whole episodes handed out one at a time.
Episodes are independent (each ``reset`` rebuilds the scene from its seed and reseeds the policy), so
a worker's rows are the serial run's rows. The parent writes them through the serial run's writer,
whole episodes in the serial order (scene-major, then seed): an episode that finished early waits in
memory for the ones before it. The file is therefore the serial run's file, timings aside, and
``--resume`` and Ctrl-C keep their guarantees: what is on disk is always a prefix of whole episodes
(a Ctrl-C loses at most the finished episodes still waiting for an earlier one; ``--resume`` reruns them).
"""

from __future__ import annotations

import multiprocessing
import signal
import traceback
from collections.abc import Callable
from multiprocessing.connection import wait
from pathlib import Path

from grasp_bench.errors import GraspBenchError
from grasp_bench.protocol.runner import (RunConfig, _open_rows, _suite_scenes, make_env, prepare_policy, run_episode,
                                         write_summary)
from grasp_bench.protocol.worker import PolicyWorker
from grasp_bench.signals import sigint_deferred, workers_ignore_sigint

__all__ = ["run_suite_jobs"]


def _raise_system_exit(signum, frame):
    raise SystemExit(0)


def _play(conn, policy_spec, config: RunConfig) -> None:
    """A worker: build env and policy, then play each (scene, seed) received until the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's; it then stops this process
    signal.signal(signal.SIGTERM, _raise_system_exit)  # so that the policy's own worker is closed too
    policy = env = None
    try:
        policy = PolicyWorker(policy_spec, config.bench.protocol.plan_timeout_s, name=config.policy)
        prepare_policy(policy, config)
        env = make_env(config, privileged=bool(policy.requires_privileged))
        conn.send(("ready", None))
        while True:
            try:
                scene, seed = conn.recv()
            except (EOFError, OSError):
                return
            conn.send(("episode", (scene, seed, list(run_episode(env, policy, config, scene, seed)))))
    except GraspBenchError as exc:  # a typed error (unknown policy, bad option) reaches the user unchanged
        conn.send(("error", exc))
    except Exception as exc:  # noqa: BLE001 - anything else ends the run, with the worker's traceback
        conn.send(("error", RuntimeError(f"an evaluation worker failed:\n{traceback.format_exc()}")))
    finally:
        if env is not None:
            env.close()
        if policy is not None:
            policy.close()


def _stop(processes) -> None:
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(5.0)
        if process.is_alive():
            process.kill()
            process.join()


def run_suite_jobs(policy_spec, config: RunConfig, out_dir: Path, jobs: int, *, resume: bool = False,
                   overwrite: bool = False, on_attempt: Callable[[dict], None] | None = None,
                   on_episode: Callable[[dict], None] | None = None) -> dict:
    """``run_suite`` with the episodes spread over ``jobs`` worker processes; the same files and rows.

    ``policy_spec`` is a ``PolicySpec`` (or any picklable zero-argument callable returning a policy):
    every worker builds its own. Returns the summary dict."""
    if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
        raise GraspBenchError(f"jobs must be a whole number >= 1, got {jobs!r}")
    out_dir = Path(out_dir)
    scenes = _suite_scenes(config)
    writer, done = _open_rows(out_dir, config, scenes, resume, overwrite)
    planned = [(scene, seed) for scene in scenes for seed in config.seeds if (scene, seed) not in done]
    context = multiprocessing.get_context("spawn")
    workers, processes = [], []
    try:
        for _ in range(min(jobs, len(planned))):
            parent, child = context.Pipe()
            process = context.Process(target=_play, args=(child, policy_spec, config))
            with workers_ignore_sigint():  # Ctrl-C is the parent's, even while the worker still imports
                process.start()
            child.close()
            workers.append(parent)
            processes.append(process)
        finished: dict[tuple[int, int], list[dict]] = {}
        queue = iter(planned)
        written = 0
        busy = set()
        idle = list(workers)
        while written < len(planned):
            for conn in idle:
                episode = next(queue, None)
                if episode is not None:
                    conn.send(episode)
                    busy.add(conn)
            idle = []
            for conn in wait(list(busy)):
                try:
                    kind, payload = conn.recv()
                except (EOFError, OSError):
                    raise RuntimeError("an evaluation worker died (see its output above); rerun with "
                                       "--resume to finish the run") from None
                if kind == "error":
                    raise payload
                if kind == "ready":  # built; its first episode is already waiting in the pipe
                    continue
                busy.discard(conn)
                idle.append(conn)
                if kind == "episode":
                    scene, seed, rows = payload
                    finished[(scene, seed)] = rows
            while written < len(planned) and planned[written] in finished:
                with sigint_deferred():  # an episode's rows reach the file whole, or not at all
                    for row in finished.pop(planned[written]):
                        writer.write(row)
                        callback = on_attempt if row["kind"] == "attempt" else on_episode
                        if callback is not None:
                            callback(row)
                written += 1
    finally:
        writer.close()
        for conn in workers:
            conn.close()
        _stop(processes)
    return write_summary(out_dir, config)
