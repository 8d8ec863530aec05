"""The hooks the protocol loop calls when an episode is recorded, and the recorders by name.

``run_episode`` calls ``start_episode`` after the reset, ``before_step`` with the policy's view and
action, ``after_step`` with the attempt's row and ``end_episode``; during a step a recorder sees the
attempt through the env's observer (``ClutterClearEnv.add_observer``). A recorder only reads, so the
rows of a recorded run are the rows of an unrecorded one (tests/test_recording.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from grasp_bench.errors import ConfigError

__all__ = ["RECORD_KINDS", "EpisodeRecorder", "Recorders", "make_recorder"]

RECORD_KINDS = ("rerun", "video")
"""What ``--record`` accepts: rerun ``.rrd`` files, MP4 videos (one of each per episode)."""


class EpisodeRecorder(Protocol):
    """Something that watches episodes and writes a file per episode."""

    render_mode: str | None
    """The env render mode the recorder needs (None: any)."""

    def start_episode(self, env, name: str, info: dict) -> None:
        """After ``env.reset``: ``name`` names the episode's file, ``info`` is the reset's."""

    def before_step(self, observation, action) -> None:
        """Before ``env.step(action)``: the Observation the policy planned on and what it returned."""

    def after_step(self, row: dict) -> None:
        """After the step: the attempt's row as the runner writes it."""

    def end_episode(self) -> None:
        """The episode is over: finish its file."""


@dataclass
class Recorders:
    """Several recorders as one (the order of ``--record``)."""

    members: list

    @property
    def render_mode(self) -> str | None:
        modes = {m.render_mode for m in self.members} - {None}
        return modes.pop() if modes else None

    def start_episode(self, env, name: str, info: dict) -> None:
        for m in self.members:
            m.start_episode(env, name, info)

    def before_step(self, observation, action) -> None:
        for m in self.members:
            m.before_step(observation, action)

    def after_step(self, row: dict) -> None:
        for m in self.members:
            m.after_step(row)

    def end_episode(self) -> None:
        for m in self.members:
            m.end_episode()


def make_recorder(kinds: Sequence[str], out_dir: Path) -> Recorders | None:
    """The recorder writing ``kinds`` (of ``RECORD_KINDS``) under ``out_dir`` (``rerun/*.rrd``,
    ``videos/*.mp4``); None for no kinds. Raises ConfigError naming an unknown kind or a missing extra."""
    unknown = [k for k in kinds if k not in RECORD_KINDS]
    if unknown:
        raise ConfigError(f"--record takes {', '.join(RECORD_KINDS)}; got {', '.join(unknown)}")
    members = []
    for kind in dict.fromkeys(kinds):
        if kind == "rerun":
            from grasp_bench.recording.rerun_log import RerunRecorder

            members.append(RerunRecorder(Path(out_dir) / "rerun"))
        else:
            from grasp_bench.recording.video import VideoRecorder

            members.append(VideoRecorder(Path(out_dir) / "videos"))
    return Recorders(members) if members else None
