"""A plug-in (a policy, a grounder) in its own process, so that a call running past its time limit can be
stopped.

The worker builds the plug-in itself (from a :class:`PolicySpec`, a ``GrounderSpec``, or any picklable
zero-argument callable that returns one), so nothing about it lives in the caller's process. The caller
sends ``reset(seed)`` and the plug-in's own calls (``plan(observation)``, ``ground(prompt, observation)``)
over a pipe and waits at most ``timeout_s``; past that, the worker is killed, a fresh one is built and
reset with the episode's seed, and the role's :class:`WorkerTimeout` is raised for the caller to record.
A fault inside the plug-in (any exception, ``sys.exit()``, even the process dying) comes back as the
role's :class:`WorkerFault` with the plug-in's own traceback. Ctrl-C is the caller's: the worker ignores
SIGINT and is killed when the caller stops.

:class:`ProcessWorker` is the machinery; :class:`PolicyWorker` and ``GrounderWorker`` (grounding) name
what they host (a :class:`WorkerRole`) and the calls they forward.
"""

from __future__ import annotations

import multiprocessing
import signal
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from grasp_bench.errors import GraspBenchError, PolicyError
from grasp_bench.signals import workers_ignore_sigint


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


class WorkerTimeout(Exception):
    """A call ran past the worker's time limit; the worker was replaced."""


class WorkerFault(Exception):
    """A call raised (or the process died) in the worker; ``type_name`` and ``remote_traceback`` are the
    plug-in's own."""

    def __init__(self, type_name: str, message: str, remote_traceback: str = ""):
        super().__init__(message)
        self.type_name, self.remote_traceback = type_name, remote_traceback


class PolicyTimeout(WorkerTimeout):
    """A policy call ran past ``--plan-timeout``."""


class PolicyFault(WorkerFault):
    """A policy call raised (or its process died) in the worker."""


@dataclass(frozen=True)
class WorkerRole:
    """What a worker hosts, as its errors name it."""

    noun: str
    """The plug-in's kind in messages: "policy", "grounder"."""
    limit_hint: str
    """Where the user raises the limit, e.g. "--plan-timeout"."""
    timeout: type[WorkerTimeout]
    fault: type[WorkerFault]


def _fault_reply(exc: BaseException) -> tuple:
    return ("fault", type(exc).__name__, str(exc), traceback.format_exc(limit=3))


def _serve(conn, factory) -> None:
    """The worker's loop: build the plug-in, then answer (method, arguments) requests until the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the caller handles Ctrl-C and then kills this process
    try:
        plugin = factory()
    except GraspBenchError as exc:  # a typed error (unknown plug-in, bad option) reaches the user unchanged
        conn.send(("refused", exc))
        return
    except (Exception, SystemExit) as exc:
        conn.send(_fault_reply(exc))
        return
    conn.send(("ready", (bool(getattr(plugin, "requires_privileged", False)), callable(getattr(plugin, "prepare", None)))))
    while True:
        try:
            method, arguments = conn.recv()
        except (EOFError, OSError):
            return
        try:
            reply = ("ok", getattr(plugin, method)(*arguments))
        except (Exception, SystemExit) as exc:
            reply = _fault_reply(exc)
        try:
            conn.send(reply)
        except Exception as exc:  # noqa: BLE001 - a result that cannot be pickled is the plug-in's fault
            conn.send(_fault_reply(exc))


class ProcessWorker:
    """A plug-in behind a process boundary, with a time limit on every call; subclasses set ``role`` and
    forward the plug-in's calls through ``_call``. ``requires_privileged`` is the plug-in's own."""

    role: ClassVar[WorkerRole]

    def __init__(self, factory, timeout_s: float, name: str | None = None, build_timeout_s: float | None = None):
        """``timeout_s``: the limit of each call (s); ``build_timeout_s``: of building the plug-in (s;
        None: ``timeout_s``)."""
        self._factory, self.timeout_s = factory, float(timeout_s)
        self.build_timeout_s = self.timeout_s if build_timeout_s is None else float(build_timeout_s)
        self.name = name or getattr(factory, "name", self.role.noun)
        self._process = self._conn = None
        self._seed = None
        self.requires_privileged, self.can_prepare = self._start()

    def _start(self) -> tuple[bool, bool]:
        # spawn, not fork: the caller's process holds a physics client and torch state a fork would copy
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        self._process = context.Process(target=_serve, args=(child, self._factory), daemon=True)
        with workers_ignore_sigint():  # Ctrl-C is the caller's, even while the worker still imports
            self._process.start()
        child.close()
        noun = self.role.noun
        try:
            kind, *payload = self._receive(f"building the {noun}", self.build_timeout_s)
        except WorkerTimeout:
            raise PolicyError(f"{noun} {self.name!r} took over {self.build_timeout_s:g} s to build; raise "
                              f"{self.role.limit_hint} if it needs longer") from None
        except WorkerFault as fault:
            raise PolicyError(f"{noun} {self.name!r} could not be built: {fault.type_name}: {fault}") from None
        if kind == "refused":
            raise payload[0]
        return payload[0]  # (requires_privileged, has a prepare method)

    def _receive(self, doing: str, timeout_s: float | None = None):
        """The worker's next reply within ``timeout_s`` (None: the call limit); the role's timeout or
        fault otherwise (the worker is then stopped)."""
        limit_s = self.timeout_s if timeout_s is None else timeout_s
        try:
            ready = self._conn.poll(limit_s)
            reply = self._conn.recv() if ready else None
        except (EOFError, OSError):
            reply = None
            ready = True
        if reply is None:
            exitcode = self._stop(grace_s=0 if not ready else 1.0)
            noun = self.role.noun
            if not ready:
                raise self.role.timeout(f"{doing} ran past the {limit_s:g} s limit ({self.role.limit_hint}); "
                                        f"the {noun}'s process was stopped and restarted")
            raise self.role.fault(f"{noun.capitalize()}ProcessDied",
                                  f"the {noun}'s process died while {doing} (exit code {exitcode})")
        if reply[0] == "fault":
            raise self.role.fault(*reply[1:])
        return reply

    def _call(self, method: str, *arguments, timeout_s: float | None = None):
        """``method(*arguments)`` in the worker within ``timeout_s`` (None: the call limit)."""
        if self._process is None:  # stopped by a timeout or a crash: a fresh plug-in, at the episode's seed
            self._start()
            if self._seed is not None and method != "reset":
                self._conn.send(("reset", (self._seed,)))
                self._receive("reset()")
        self._conn.send((method, arguments))
        return self._receive(f"{method}()", timeout_s)[1]

    def reset(self, seed: int | None) -> None:
        """Reset the plug-in with ``seed`` (kept: a restarted worker is reset with it again)."""
        self._seed = seed
        self._call("reset", seed)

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
        """Stop the worker's process (idempotent)."""
        self._stop()


POLICY_BUILD_TIMEOUT_MIN_S = 120.0
"""The least time a policy's build (in its worker, at start and after each restart) gets, whatever
``--plan-timeout`` says: a fresh worker imports torch and loads weights before its first plan, which on a
loaded 2-core machine took over the 1 s a plan limit may be, and refused a policy that never planned."""


class PolicyWorker(ProcessWorker):
    """The policy behind a process boundary; quacks like a policy (``reset``, ``plan``,
    ``requires_privileged``) with ``--plan-timeout`` on every call."""

    role = WorkerRole("policy", "--plan-timeout", PolicyTimeout, PolicyFault)

    def __init__(self, factory, timeout_s: float, name: str | None = None):
        """``timeout_s``: the limit of each call (s); the build gets at least ``POLICY_BUILD_TIMEOUT_MIN_S``."""
        super().__init__(factory, timeout_s, name=name,
                         build_timeout_s=max(float(timeout_s), POLICY_BUILD_TIMEOUT_MIN_S))

    def plan(self, observation):
        """The policy's ``plan(observation)``, within the time limit."""
        return self._call("plan", observation)

    def prepare(self, mesh_paths: tuple[str, ...], timeout_s: float = 3600.0) -> None:
        """The policy's optional ``prepare(mesh_paths)``, within ``timeout_s`` (s), not the plan limit;
        nothing when the policy has none. A timeout or fault here is a PolicyError: the run cannot start."""
        if not self.can_prepare:
            return
        try:
            self._call("prepare", tuple(mesh_paths), timeout_s=timeout_s)
        except PolicyTimeout:
            raise PolicyError(f"policy {self.name!r} took over {timeout_s:g} s to prepare its "
                              f"{len(mesh_paths)} objects and was stopped; what it cached on disk is kept, "
                              f"so rerun the same command to go on") from None
        except PolicyFault as fault:
            raise PolicyError(f"policy {self.name!r} could not prepare its objects: {fault.type_name}: "
                              f"{fault}") from None
