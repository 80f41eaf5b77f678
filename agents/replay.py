"""SB3's HER replay buffer without a deep copy of the info dicts of every sample.

With ``copy_info_dict=True``, SB3's `HerReplayBuffer` keeps each step's whole info dict and
deep-copies those of the relabelled transitions of every batch it samples, so that
``compute_reward`` may change them. NaoReach's ``compute_reward`` changes nothing, and reads three
numbers of each info (`REWARD_INFO_KEYS`). The copies were a third of a SAC gradient step's time:
a batch of 256 relabels about 205 transitions, and an info with a terminal observation takes tens
of microseconds to copy. `RewardInfoHerReplayBuffer` keeps only those three numbers of each info,
in an array that a deep copy shares: the samples and rewards are SB3's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3 import HerReplayBuffer

from nao_reach_env.env import REWARD_INFO_KEYS

__all__ = ["RewardInfoHerReplayBuffer"]


class _SharedInfos(np.ndarray):
    """The buffer's array of info dicts, which a deep copy (of it, or of rows picked from it) shares."""

    def __deepcopy__(self, memo: dict) -> "_SharedInfos":
        return self


class RewardInfoHerReplayBuffer(HerReplayBuffer):
    """`HerReplayBuffer` that keeps, of each step's info, only what the env's reward reads, uncopied.

    Same arguments and samples as SB3's buffer. With ``copy_info_dict=False`` it is SB3's buffer
    unchanged (the rewards of relabelled goals then see no collision or penalty).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.infos = self.infos.view(_SharedInfos)

    def add(self, obs: dict[str, np.ndarray], next_obs: dict[str, np.ndarray], action: np.ndarray,
            reward: np.ndarray, done: np.ndarray, infos: list[dict[str, Any]]) -> None:
        """Store a transition of each env as SB3's buffer does, keeping only the reward keys of each info."""
        pos = self.pos
        super().add(obs, next_obs, action, reward, done, infos)
        if self.copy_info_dict:
            for env_idx, info in enumerate(infos):
                self.infos[pos, env_idx] = {k: info[k] for k in REWARD_INFO_KEYS if k in info}
