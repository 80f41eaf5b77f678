"""Running a policy (SB3's ``predict`` convention) for episodes and measuring what happened."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Iterable

import gymnasium as gym
import numpy as np

__all__ = ["EpisodeMetrics", "run_episode", "run_episodes", "summarise"]


@dataclass(frozen=True)
class EpisodeMetrics:
    """One episode: outcome, paths and the policy's decision times."""

    seed: int | None
    steps: int
    success: bool
    collision: bool
    collision_pairs: tuple[str, ...]
    final_distance_m: float
    total_reward: float
    hand_path_m: float  # length of the hand's path
    joint_path_rad: float  # sum over steps of |delta q|_1 (the paper's l1 measure of motion)
    decision_ms: tuple[float, ...]  # wall time of each predict call
    start_rad: tuple[float, ...]
    goal_m: tuple[float, ...]


def run_episode(env: gym.Env, policy: Any, seed: int | None = None, options: dict | None = None,
                frame_every: int = 0) -> tuple[EpisodeMetrics, list[np.ndarray]]:
    """Run ``policy`` for one episode; keep a rendered frame every ``frame_every`` steps (0: none)."""
    obs, info = env.reset(seed=seed, options=options)
    frames = [env.render()] if frame_every else []
    state, start, done = None, True, False
    total, steps, hand_path, joint_path = 0.0, 0, 0.0, 0.0
    pairs: set[str] = set()
    collided = False
    decisions = []
    while not done:
        t0 = time.perf_counter()
        action, state = policy.predict(obs, state=state, episode_start=np.array([start]), deterministic=True)
        decisions.append((time.perf_counter() - t0) * 1e3)
        start = False
        next_obs, reward, terminated, truncated, info = env.step(action)
        hand_path += float(np.linalg.norm(next_obs["achieved_goal"] - obs["achieved_goal"]))
        joint_path += float(np.abs(next_obs["observation"][:4] - obs["observation"][:4]).sum())
        obs = next_obs
        total += float(reward)
        steps += 1
        collided |= info["collision"]
        pairs |= set(info["collision_pairs"])
        done = terminated or truncated
        if frame_every and (steps % frame_every == 0 or done):
            frames.append(env.render())
    scenario = env.unwrapped.scenario
    metrics = EpisodeMetrics(seed, steps, bool(info["is_success"]), collided, tuple(sorted(pairs)),
                             float(info["distance_m"]), total, hand_path, joint_path, tuple(decisions),
                             tuple(scenario.start_rad), tuple(scenario.goal_m))
    return metrics, frames


def run_episodes(env: gym.Env, policy: Any, seeds: Iterable[int]) -> list[EpisodeMetrics]:
    """One episode per seed."""
    return [run_episode(env, policy, seed=s)[0] for s in seeds]


def summarise(episodes: list[EpisodeMetrics]) -> dict[str, float]:
    """Rates, means and decision-time percentiles over episodes."""
    decisions = np.concatenate([np.asarray(e.decision_ms) for e in episodes]) if episodes else np.zeros(0)
    return {
        "episodes": len(episodes),
        "success_rate": float(np.mean([e.success for e in episodes])),
        "collision_rate": float(np.mean([e.collision for e in episodes])),
        "final_distance_m_mean": float(np.mean([e.final_distance_m for e in episodes])),
        "hand_path_m_mean": float(np.mean([e.hand_path_m for e in episodes])),
        "joint_path_rad_mean": float(np.mean([e.joint_path_rad for e in episodes])),
        "steps_mean": float(np.mean([e.steps for e in episodes])),
        "decision_ms_median": float(np.median(decisions)),
        "decision_ms_p95": float(np.percentile(decisions, 95)),
        "decision_ms_max": float(decisions.max()),
    }
