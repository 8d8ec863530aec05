"""A grounder in its own process, so that a ``ground()`` running past its time limit (a hung VLM) costs
its trial, not the run: ``protocol.worker``'s machinery, hosting a grounder.

``GroundedGraspEnv`` builds one when given ``grounder_timeout_s`` (``evaluate --grounder-timeout``). A
call past the limit raises :class:`GrounderTimeout`, which the env records as a grounding failure; the
worker is then restarted and reset with the episode's grounder seed before its next call.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from grasp_bench.protocol.worker import ProcessWorker, WorkerFault, WorkerRole, WorkerTimeout

__all__ = ["BUILD_TIMEOUT_MIN_S", "GROUNDER_TIMEOUT_HINT", "GrounderFault", "GrounderSpec", "GrounderTimeout",
           "GrounderWorker"]

GROUNDER_TIMEOUT_HINT = "--grounder-timeout, env keyword grounder_timeout_s"
"""Where a user raises the grounder's limit: named by every timeout message."""
BUILD_TIMEOUT_MIN_S = 600.0
"""The least time a grounder's build (in its worker, at start and after each restart) gets, whatever
the per-call limit: loading a VLM's weights (Sa2VA-4B: ~8 GB) takes far longer than one ``ground()``,
so a limit sized for calls would refuse every real model at start."""


@dataclass(frozen=True)
class GrounderSpec:
    """A registered grounder by name, built by ``make_grounder`` wherever it is called (here: in the worker)."""

    name: str
    options: dict = field(default_factory=dict)
    """``--grounder-arg`` values, as ``make_grounder`` takes them."""

    def __call__(self):
        from grasp_bench.grounding.registry import make_grounder

        return make_grounder(self.name, dict(self.options))


class GrounderTimeout(WorkerTimeout):
    """A grounder call ran past ``grounder_timeout_s``."""


class GrounderFault(WorkerFault):
    """A grounder call raised (or its process died) in the worker."""


class GrounderWorker(ProcessWorker):
    """The grounder behind a process boundary; quacks like a ``Grounder`` (``name``,
    ``requires_privileged``, ``reset``, ``ground``) with a time limit on every call."""

    role = WorkerRole("grounder", GROUNDER_TIMEOUT_HINT, GrounderTimeout, GrounderFault)

    def __init__(self, factory, timeout_s: float, name: str | None = None):
        """``timeout_s``: the limit of each call (s); the build gets at least ``BUILD_TIMEOUT_MIN_S``."""
        super().__init__(factory, timeout_s, name=name, build_timeout_s=max(float(timeout_s), BUILD_TIMEOUT_MIN_S))

    def ground(self, prompt, observation):
        """The grounder's ``ground(prompt, observation)`` (a ``GroundingResult``), within the time limit."""
        return self._call("ground", prompt, observation)
