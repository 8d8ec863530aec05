"""What one grasp attempt ended as: plain data shared by the executor, the env and the metrics."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field


class Outcome(str, enum.Enum):
    """Every attempt ends in exactly one of these."""

    SUCCESS = "success"
    NO_GRASP = "no_grasp_proposed"
    """The policy returned an empty GraspSet."""
    POLICY_ERROR = "policy_error"
    """The policy raised or returned a malformed / non-finite GraspSet."""
    POLICY_TIMEOUT = "policy_timeout"
    """The policy's call ran past the plan time limit (``protocol.plan_timeout_s``) and was stopped."""
    UNREACHABLE = "none_reachable"
    """No proposed grasp passed the table-clearance and FR3 reachability filters."""
    COLLISION = "collision_on_approach"
    """The robot hit the table or pushed something harder than the collision threshold before closing."""
    EMPTY_CLOSE = "empty_close"
    """The fingers closed without any object between both pads."""
    SLIPPED = "slipped_during_lift"
    """An object was between the pads after closing but did not come up with the hand."""
    DROPPED = "dropped_during_hold"
    """The object was lifted but left the fingers during the hold."""
    DOUBLE = "two_objects_lifted"
    """More than one object came off the table."""
    WRONG_OBJECT = "wrong_object"
    """Grounded grasping: an object other than the prompt's was lifted and held."""
    WRONG_PART = "wrong_part"
    """Part grounding: the named object was lifted and held, but not both fingers touched the named part."""
    GROUNDING_FAILED = "grounding_failed"
    """The grounder found no mask for the prompt, raised, returned an unusable mask or the mask of
    something else; the trial is excluded from the success rate and counted (the FineGrasp protocol)."""
    NO_GRASP_IN_MASK = "no_grasp_in_mask"
    """Grounded grasping: none of the policy's grasps fell inside the prompt's mask (and the fallback
    executes nothing); a failed trial."""

    @property
    def is_success(self) -> bool:
        return self is Outcome.SUCCESS


@dataclass(frozen=True)
class AttemptResult:
    """The outcome of one attempt, with the facts a reader needs to see why (all JSON-able)."""

    outcome: Outcome
    object_index: int | None = None
    """Scene index of the object that was lifted (or, on failure, the one between the pads), if any."""
    object_name: str | None = None
    grasp_rank: int | None = None
    """Position, in the policy's ranked GraspSet, of the grasp that was executed."""
    n_proposed: int = 0
    n_feasible: int = 0
    """How many of the examined top-ranked grasps passed the clearance and reachability filters."""
    grasp_width_m: float | None = None
    removed: tuple[int, ...] = ()
    """Scene indices of the objects that left the table (the env then removes them from the scene)."""
    detail: str = ""
    extra: dict = field(default_factory=dict)
    record: dict = field(default_factory=dict)
    """What a replay and a viewer need (``grasp_bench.recording.attempt_record``): the examined
    proposals, the executed grasp, the failing phase and the physical facts; row keys of their own."""

    def to_dict(self) -> dict:
        return {
            "outcome": self.outcome.value,
            "object_index": self.object_index,
            "object_name": self.object_name,
            "grasp_rank": self.grasp_rank,
            "n_proposed": self.n_proposed,
            "n_feasible": self.n_feasible,
            "grasp_width_m": None if self.grasp_width_m is None else round(float(self.grasp_width_m), 6),
            "removed": list(self.removed),
            "detail": self.detail,
            **({"extra": self.extra} if self.extra else {}),
            **self.record,
        }
