"""A wrapper that keeps a ClutterClear env usable after a ``reset()`` that raised.

Gymnasium 1.4's ``PassiveEnvChecker`` marks its first reset as checked before calling the env, so
when that reset raises (say ``options={"scene": 99}``) it keeps no reset data, and the first
``step()`` after the next, valid reset fails inside the checker with ``TypeError: cannot unpack
non-iterable NoneType object`` (``env_data_reuse_passive_checker``). This wrapper, registered as the
envs' ``additional_wrappers``, re-arms the checker's reset check when a reset raises, so the next
reset is checked (and its data kept) as if it were the first. The env itself stays consistent: a
failed reset leaves it needing a reset (``step()`` raises ``ResetNeeded``).
"""

from __future__ import annotations

import gymnasium as gym
from gymnasium.wrappers import PassiveEnvChecker


class ResetFailureGuard(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Re-arms the inner ``PassiveEnvChecker`` after a reset that raised (see the module docstring)."""

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def reset(self, **kwargs):
        try:
            return self.env.reset(**kwargs)
        except BaseException:
            inner = self.env
            while isinstance(inner, gym.Wrapper):
                if isinstance(inner, PassiveEnvChecker) and getattr(inner, "_previous_data", True) is None:
                    inner.checked_reset = False
                inner = inner.env
            raise
