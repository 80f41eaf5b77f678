"""Throughput of NaoReachBox-v0: env steps per second with random actions, in one process."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

__all__ = ["env_benchmark"]


def env_benchmark(steps: int = 5000, repeats: int = 5, seed: int = 0) -> dict:
    """Median env steps/s over ``repeats`` runs of ``steps`` random actions.

    ``steps_per_s`` counts everything a training loop pays for: episodes end at collisions,
    success or the time limit and are reset (scenario sampling included). Also reported: the
    same without resets (one long episode, collisions not terminating), the median reset time,
    and simulated seconds per wall-clock second.
    """
    import nao_reach_env  # noqa: F401  (registers the env)

    rates, rates_no_reset, reset_ms, episodes = [], [], [], []
    for r in range(repeats):
        env = gym.make("NaoReachBox-v0")
        rng = np.random.default_rng(seed + r)
        actions = rng.uniform(-1.0, 1.0, size=(steps, 4)).astype(np.float32)
        env.reset(seed=seed + r)
        n_episodes = 0
        t0 = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                t1 = time.perf_counter()
                env.reset()
                reset_ms.append((time.perf_counter() - t1) * 1e3)
                n_episodes += 1
        rates.append(steps / (time.perf_counter() - t0))
        episodes.append(n_episodes)
        env.close()
        # Without resets: the raw cost of a step.
        raw = gym.make("NaoReachBox-v0", terminate_on_collision=False, max_episode_steps=steps + 1).unwrapped
        raw.reset(seed=seed + r)
        t0 = time.perf_counter()
        for k, a in enumerate(actions):
            raw.step(a)
        rates_no_reset.append(steps / (time.perf_counter() - t0))
        raw.close()
    control_dt_s = 0.02
    median = float(np.median(rates))
    return {
        "steps_per_s": median,
        "steps_per_s_without_resets": float(np.median(rates_no_reset)),
        "reset_ms_median": float(np.median(reset_ms)) if reset_ms else None,
        "episodes_per_run_median": float(np.median(episodes)),
        "simulated_s_per_wall_s": median * control_dt_s,
        "steps": steps,
        "repeats": repeats,
        "runs_steps_per_s": [float(v) for v in rates],
    }
