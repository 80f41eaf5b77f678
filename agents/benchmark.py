"""Training's costs, for ``scripts/benchmark.py --only training``: a HER batch and a SAC gradient step.

The buffer holds ``steps`` transitions of random actions in the env of the shipped demo agent's
file (the sparse reward with a proximity penalty, behind `ArmFeatures`), with the infos SB3 keeps
(``copy_info_dict=True``). Each figure is the median over ``repeats`` timings of ``number`` calls.
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

__all__ = ["training_suite"]

_ENV_KWARGS = {"reward_type": "sparse", "collision_penalty": 50.0, "proximity_penalty": 2.0,
               "proximity_distance_m": 0.03}


def _median_ms(call, repeats: int, number: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            call()
        times.append((time.perf_counter() - t0) / number * 1e3)
    return float(np.median(times))


def training_suite(quick: bool = False, steps: int = 5000, batch_size: int = 256) -> dict:
    """``her_sample_ms`` of SB3's `HerReplayBuffer` and of the training's `RewardInfoHerReplayBuffer`
    (one batch of ``batch_size``), and ``sac_gradient_step_ms``: one SAC update of [64, 64]
    networks on batches from the latter, one torch thread."""
    import torch
    from stable_baselines3 import SAC, HerReplayBuffer
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import DummyVecEnv

    import nao_reach_env  # noqa: F401  (registers the envs)
    from nao_reach_env.features import ArmFeatures

    from .replay import RewardInfoHerReplayBuffer

    torch.set_num_threads(1)
    steps = 600 if quick else steps
    repeats, number = (2, 5) if quick else (5, 100)
    venv = DummyVecEnv([lambda: ArmFeatures(gym.make("NaoReachBox-v0", **_ENV_KWARGS))])
    her = dict(goal_selection_strategy="future", n_sampled_goal=4, copy_info_dict=True)
    buffers = {name: cls(steps, venv.observation_space, venv.action_space, venv, **her)
               for name, cls in (("sb3", HerReplayBuffer), ("reward_info", RewardInfoHerReplayBuffer))}
    rng = np.random.default_rng(0)
    venv.seed(0)
    obs = venv.reset()
    for _ in range(steps):
        action = rng.uniform(-1.0, 1.0, size=(1, venv.action_space.shape[0])).astype(np.float32)
        nxt, reward, done, infos = venv.step(action)
        for buffer in buffers.values():
            buffer.add(obs, nxt, action, reward, done, infos)
        obs = nxt
    result: dict = {"buffer_transitions": steps, "batch_size": batch_size,
                    "her_sample_ms": {name: _median_ms(lambda b=b: b.sample(batch_size), repeats, number)
                                      for name, b in buffers.items()}}
    model = SAC("MultiInputPolicy", venv, batch_size=batch_size, policy_kwargs={"net_arch": [64, 64]},
                replay_buffer_class=RewardInfoHerReplayBuffer, replay_buffer_kwargs=her, buffer_size=steps,
                learning_starts=0, device="cpu", seed=0)
    model.replay_buffer = buffers["reward_info"]
    model.set_logger(configure(None, []))  # train() records its losses to a logger that writes nothing
    result["sac_gradient_step_ms"] = _median_ms(lambda: model.train(gradient_steps=1, batch_size=batch_size),
                                                repeats, number)
    venv.close()
    return result
