"""Running a policy (SB3's ``predict`` convention) for episodes and measuring what happened."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Iterable

import gymnasium as gym
import numpy as np

from .observation import ObservationLayout
from .robot_spec import N_JOINTS

__all__ = ["EpisodeMetrics", "run_episode", "run_episodes", "summarise", "rms_jerk_rad_s3"]


@dataclass(frozen=True)
class EpisodeMetrics:
    """One episode: outcome, paths and the policy's decision times.

    ``steps_to_success`` is the step count of a successful episode (None otherwise);
    ``jerk_rms_rad_s3`` is :func:`rms_jerk_rad_s3` of the joint angles observed at every step;
    ``obstacle_half_extent_m`` is the mean half extent of the scenario's boxes (over boxes and
    axes); ``hand_positions_m`` and ``boxes_m`` (per step, each box's centre and half extents as in
    the observation) are filled only when ``run_episode(record_path=True)``.
    """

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
    steps_to_success: int | None = None
    jerk_rms_rad_s3: float = math.nan
    obstacle_half_extent_m: float = math.nan
    hand_positions_m: tuple[tuple[float, ...], ...] = ()
    boxes_m: tuple[tuple[float, ...], ...] = ()


def rms_jerk_rad_s3(joint_rad: np.ndarray, dt_s: float) -> float:
    """Root mean square joint jerk of a sampled joint path, in rad/s^3.

    ``joint_rad`` is (N + 1, n): the angles at reset and after each of N control steps of
    ``dt_s``. Jerk is the third finite difference q[k+3] - 3 q[k+2] + 3 q[k+1] - q[k] divided by
    dt^3; the result is the square root of its mean square over every k and joint. NaN when fewer
    than four samples exist (an episode of under three steps).
    """
    q = np.asarray(joint_rad, dtype=float)
    if q.ndim != 2 or q.shape[0] < 4:
        return math.nan
    third = np.diff(q, n=3, axis=0) / dt_s ** 3
    return float(np.sqrt(np.mean(third ** 2)))


def run_episode(env: gym.Env, policy: Any, seed: int | None = None, options: dict | None = None,
                frame_every: int = 0, record_path: bool = False) -> tuple[EpisodeMetrics, list[np.ndarray]]:
    """Run ``policy`` for one episode; keep a rendered frame every ``frame_every`` steps (0: none).

    With ``record_path`` the metrics carry the hand position and the boxes at every step.
    """
    obs, info = env.reset(seed=seed, options=options)
    box_slots = ObservationLayout.for_size(len(obs["observation"])).boxes
    frames = [env.render()] if frame_every else []
    state, start, done = None, True, False
    total, steps, hand_path = 0.0, 0, 0.0
    pairs: set[str] = set()
    collided = False
    decisions = []
    joints = [np.array(obs["observation"][:N_JOINTS], dtype=float)]
    hands = [tuple(float(v) for v in obs["achieved_goal"])] if record_path else []
    boxes = [tuple(float(v) for v in obs["observation"][box_slots])] if record_path else []
    while not done:
        t0 = time.perf_counter()
        action, state = policy.predict(obs, state=state, episode_start=np.array([start]), deterministic=True)
        decisions.append((time.perf_counter() - t0) * 1e3)
        start = False
        next_obs, reward, terminated, truncated, info = env.step(action)
        hand_path += float(np.linalg.norm(next_obs["achieved_goal"] - obs["achieved_goal"]))
        obs = next_obs
        joints.append(np.array(obs["observation"][:N_JOINTS], dtype=float))
        if record_path:
            hands.append(tuple(float(v) for v in obs["achieved_goal"]))
            boxes.append(tuple(float(v) for v in obs["observation"][box_slots]))
        total += float(reward)
        steps += 1
        collided |= info["collision"]
        pairs |= set(info["collision_pairs"])
        done = terminated or truncated
        if frame_every and (steps % frame_every == 0 or done):
            frames.append(env.render())
    base = env.unwrapped
    scenario = base.scenario
    success = bool(info["is_success"])
    halves = [h for box in scenario.obstacles for h in box.half_extents_m]
    dt_s = float(getattr(base, "control_dt_s", 0.02))
    joint_rad = np.array(joints)
    joint_path = float(np.abs(np.diff(joint_rad, axis=0)).sum())
    metrics = EpisodeMetrics(seed, steps, success, collided, tuple(sorted(pairs)),
                             float(info["distance_m"]), total, hand_path, joint_path, tuple(decisions),
                             tuple(scenario.start_rad), tuple(scenario.goal_m),
                             steps_to_success=steps if success else None,
                             jerk_rms_rad_s3=rms_jerk_rad_s3(joint_rad, dt_s),
                             obstacle_half_extent_m=float(np.mean(halves)) if halves else math.nan,
                             hand_positions_m=tuple(hands), boxes_m=tuple(boxes))
    return metrics, frames


def run_episodes(env: gym.Env, policy: Any, seeds: Iterable[int]) -> list[EpisodeMetrics]:
    """One episode per seed (``seeds`` may be a progress-reporting iterator, see ``nao_reach_env.cli.progress``)."""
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
