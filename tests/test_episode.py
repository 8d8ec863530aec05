"""The episode rules on their own (no physics): tallies, the stop rules and their precedence."""

from dataclasses import replace

import pytest

from grasp_bench.envs.episode import EndReason, EpisodeCounts, default_attempt_cap, episode_status


def test_a_fresh_scene_counts_its_size_classes():
    c = EpisodeCounts.start(["small", "small", "medium"])
    assert (c.objects_initial, c.objects_remaining) == (3, 3)
    assert c.size_classes_present == {"small": 2, "medium": 1, "large": 0}
    assert c.size_classes_removed == {"small": 0, "medium": 0, "large": 0}
    assert episode_status(c, default_attempt_cap(3)).end_reason is None


def test_only_a_success_removes_a_size_class_and_resets_the_failure_run():
    c = EpisodeCounts.start(["small", "medium"])
    c = c.after_attempt(False, "small", objects_remaining=2)  # slipped: the object stays
    assert c.consecutive_failures == 1 and c.size_classes_removed["small"] == 0
    c = c.after_attempt(True, "small", objects_remaining=1)
    assert (c.attempts, c.successes, c.consecutive_failures) == (2, 1, 0)
    assert c.size_classes_removed == {"small": 1, "medium": 0, "large": 0}


@pytest.mark.parametrize(
    "outcomes, remaining, cap, expected",
    [
        ([True, True], 0, 10, (True, False, EndReason.CLEARED)),
        ([False, False], 2, 10, (False, True, EndReason.TWO_CONSECUTIVE_FAILURES)),
        # two failures on the attempt that also clears the table: the clear table wins
        ([False, False], 0, 10, (True, False, EndReason.CLEARED)),
        # failures at the cap: two in a row is the reason given
        ([True, False, False], 1, 3, (False, True, EndReason.TWO_CONSECUTIVE_FAILURES)),
        ([False, True, False], 1, 3, (False, True, EndReason.ATTEMPT_CAP)),
        ([False, True], 1, 10, (False, False, None)),
    ],
)
def test_stop_rules_and_their_precedence(outcomes, remaining, cap, expected):
    c = EpisodeCounts.start(["small"] * 3)
    for success in outcomes:
        c = c.after_attempt(success, "small" if success else None, objects_remaining=3)
    c = replace(c, objects_remaining=remaining)
    status = episode_status(c, cap)
    assert (status.terminated, status.truncated, status.end_reason) == expected


def test_the_default_cap_is_two_per_object_plus_two():
    assert default_attempt_cap(6) == 14
