"""A policy in its own process, so that a ``plan()`` running past its time limit can be stopped.

The worker builds the policy itself (from a :class:`PolicySpec`, or any picklable zero-argument
callable that returns a policy), so nothing about it lives in the runner's process. The runner sends
``reset(seed)`` and ``plan(observation)`` over a pipe and waits at most ``timeout_s``; past that, the
worker is killed, a fresh one is built and reset with the episode's seed, and :class:`PolicyTimeout`
is raised for the runner to record. A fault inside the policy (any exception, ``sys.exit()``, even the
process dying) comes back as :class:`PolicyFault` with the policy's own traceback. Ctrl-C is the
runner's: the worker ignores SIGINT and is killed when the runner stops.
"""

from __future__ import annotations

import multiprocessing
import signal
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from grasp_bench.errors import GraspBenchError, PolicyError


@dataclass(frozen=True)
class PolicySpec:
    """A registered policy by name, built by ``make_policy`` wherever it is called (here: in the worker)."""

    name: str
    options: dict = field(default_factory=dict)
    """``--policy-arg`` values, as ``make_policy`` takes them."""
    checkpoint: str | None = None

    def __call__(self):
        from grasp_bench.policies.registry import make_policy

        return make_policy(self.name, dict(self.options), checkpoint=Path(self.checkpoint) if self.checkpoint else None)


class PolicyTimeout(Exception):
    """A policy call ran past the time limit; the worker was replaced."""


class PolicyFault(Exception):
    """A policy call raised (or its process died) in the worker; ``type_name`` and ``remote_traceback``
    are the policy's own."""

    def __init__(self, type_name: str, message: str, remote_traceback: str = ""):
        super().__init__(message)
        self.type_name, self.remote_traceback = type_name, remote_traceback


def _fault_reply(exc: BaseException) -> tuple:
    return ("fault", type(exc).__name__, str(exc), traceback.format_exc(limit=3))


def _serve(conn, factory) -> None:
    """The worker's loop: build the policy, then answer (method, argument) requests until the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the runner handles Ctrl-C and then kills this process
    try:
        policy = factory()
    except GraspBenchError as exc:  # a typed error (unknown policy, bad option) reaches the user unchanged
        conn.send(("refused", exc))
        return
    except (Exception, SystemExit) as exc:
        conn.send(_fault_reply(exc))
        return
    conn.send(("ready", bool(getattr(policy, "requires_privileged", False))))
    while True:
        try:
            method, argument = conn.recv()
        except (EOFError, OSError):
            return
        try:
            reply = ("ok", getattr(policy, method)(argument))
        except (Exception, SystemExit) as exc:
            reply = _fault_reply(exc)
        try:
            conn.send(reply)
        except Exception as exc:  # noqa: BLE001 - a result that cannot be pickled is the policy's fault
            conn.send(_fault_reply(exc))


class PolicyWorker:
    """The policy behind a process boundary; quacks like a policy (``reset``, ``plan``,
    ``requires_privileged``) with a time limit on every call."""

    def __init__(self, factory, timeout_s: float, name: str | None = None):
        self._factory, self.timeout_s = factory, float(timeout_s)
        self.name = name or getattr(factory, "name", "policy")
        self._process = self._conn = None
        self._seed = None
        self.requires_privileged = self._start()

    def _start(self) -> bool:
        # spawn, not fork: the runner's process holds a physics client and torch state a fork would copy
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        self._process = context.Process(target=_serve, args=(child, self._factory), daemon=True)
        self._process.start()
        child.close()
        try:
            kind, *payload = self._receive("building the policy")
        except PolicyTimeout:
            raise PolicyError(f"policy {self.name!r} took over {self.timeout_s:g} s to build; raise "
                              f"--plan-timeout if it needs longer") from None
        except PolicyFault as fault:
            raise PolicyError(f"policy {self.name!r} could not be built: {fault.type_name}: {fault}") from None
        if kind == "refused":
            raise payload[0]
        return payload[0]

    def _receive(self, doing: str):
        """The worker's next reply within the time limit; PolicyTimeout / PolicyFault otherwise
        (the worker is then stopped)."""
        try:
            ready = self._conn.poll(self.timeout_s)
            reply = self._conn.recv() if ready else None
        except (EOFError, OSError):
            reply = None
            ready = True
        if reply is None:
            exitcode = self._stop(grace_s=0 if not ready else 1.0)
            if not ready:
                raise PolicyTimeout(f"{doing} ran past the {self.timeout_s:g} s limit (--plan-timeout); "
                                    "the policy's process was stopped and restarted")
            raise PolicyFault("PolicyProcessDied", f"the policy's process died while {doing} (exit code {exitcode})")
        if reply[0] == "fault":
            raise PolicyFault(*reply[1:])
        return reply

    def _call(self, method: str, argument):
        if self._process is None:  # stopped by a timeout or a crash: a fresh policy, at the episode's seed
            self._start()
            if self._seed is not None and method != "reset":
                self._conn.send(("reset", self._seed))
                self._receive("reset()")
        self._conn.send((method, argument))
        return self._receive(f"{method}()")[1]

    def reset(self, seed: int) -> None:
        self._seed = seed
        self._call("reset", seed)

    def plan(self, observation):
        return self._call("plan", observation)

    def _stop(self, grace_s: float = 0) -> int | None:
        """Kill the worker (if any) after ``grace_s`` to exit by itself; its exit code."""
        if self._process is None:
            return None
        self._conn.close()
        self._process.join(grace_s)
        self._process.kill()
        self._process.join()
        exitcode, self._process = self._process.exitcode, None
        return exitcode

    def close(self) -> None:
        self._stop()
