"""SB3's HER replay buffer without a deep copy of the info dicts of every sample.

With ``copy_info_dict=True``, SB3's `HerReplayBuffer` keeps each step's whole info dict and
deep-copies those of the relabelled transitions of every batch it samples, so that
``compute_reward`` may change them. NaoReach's ``compute_reward`` changes nothing, and reads three
numbers of each info (`REWARD_INFO_KEYS`). A batch of 256 relabels 204 transitions, and an info
with a terminal observation takes tens of microseconds to copy. `RewardInfoHerReplayBuffer` keeps only those three numbers of each info,
in an array that a deep copy shares: the samples and rewards are SB3's.

`DemoMixHerReplayBuffer` keeps demonstrations in a buffer of their own and draws a fixed fraction
of every batch from it, the rest from the agent's own transitions: RLPD's symmetric sampling
(Ball et al. 2023, half and half), where one shared buffer lets the demos' share of a batch fall
as the agent's transitions pile up.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from nao_reach_env.env import REWARD_INFO_KEYS

__all__ = ["RewardInfoHerReplayBuffer", "DemoMixHerReplayBuffer"]


class _SharedInfos(np.ndarray):
    """The buffer's array of info dicts, which a deep copy (of it, or of rows picked from it) shares.

    So a deep copy of the whole buffer shares its infos too: they are written once, by ``add``.
    """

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


class DemoMixHerReplayBuffer(RewardInfoHerReplayBuffer):
    """The agent's transitions here, demonstrations in ``self.demos``; a batch draws ``demo_fraction``
    of its transitions from the demos (all of them until the agent has a whole episode, none
    while there are no demos), each part with HER's relabelling.

    ``demo_buffer_size``: how many demo transitions it holds; the other arguments are
    `RewardInfoHerReplayBuffer`'s, for both buffers. Demos go in through ``self.demos.add``.
    """

    def __init__(self, buffer_size: int, observation_space: Any, action_space: Any, env: VecEnv, *args: Any,
                 demo_fraction: float = 0.5, demo_buffer_size: int = 1, **kwargs: Any) -> None:
        if not 0.0 < float(demo_fraction) < 1.0:
            raise ValueError(f"demo_fraction={demo_fraction!r} must lie strictly between 0 and 1")
        if int(demo_buffer_size) < 1:
            raise ValueError(f"demo_buffer_size={demo_buffer_size!r} must be at least 1")
        super().__init__(buffer_size, observation_space, action_space, env, *args, **kwargs)
        self.demo_fraction = float(demo_fraction)
        # One slot more than the demos: SB3 measures an episode that ends where the buffer wraps, at
        # the slot it began in, as empty, so a buffer filled by exactly one episode could never sample.
        self.demos = RewardInfoHerReplayBuffer(int(demo_buffer_size) + 1, observation_space, action_space, env,
                                               *args, **kwargs)

    def set_env(self, env: VecEnv) -> None:
        """Set the env of both buffers (after unpickling)."""
        super().set_env(env)
        self.demos.set_env(env)

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> DictReplayBufferSamples:  # type: ignore[override]
        """``round(demo_fraction * batch_size)`` demo transitions (at least one, and one short of the
        batch), then the agent's."""
        self.demos.device = self.device  # SB3's load_replay_buffer moves the outer buffer only
        with_demos, with_own = bool((self.demos.ep_length > 0).any()), bool((self.ep_length > 0).any())
        if not with_demos:
            return super().sample(batch_size, env)
        n_demos = batch_size if not with_own else min(batch_size - 1, max(1, round(self.demo_fraction * batch_size)))
        demos = self.demos.sample(n_demos, env)
        if n_demos == batch_size:
            return demos
        own = super().sample(batch_size - n_demos, env)
        return DictReplayBufferSamples(
            observations={k: th.cat([demos.observations[k], own.observations[k]]) for k in own.observations},
            actions=th.cat([demos.actions, own.actions]),
            next_observations={k: th.cat([demos.next_observations[k], own.next_observations[k]])
                               for k in own.next_observations},
            dones=th.cat([demos.dones, own.dones]),
            rewards=th.cat([demos.rewards, own.rewards]))
