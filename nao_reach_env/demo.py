"""The demo run: one episode of NaoReachBox-v0, a picture of the scene and a summary JSON."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from .fileio import atomic_write, atomic_write_json
from .reference_policies import JointSpaceLinePolicy

__all__ = ["EpisodeSummary", "run_episode", "run_demo"]


@dataclass(frozen=True)
class EpisodeSummary:
    """What happened in one episode."""

    steps: int
    success: bool
    collision: bool
    collision_pairs: tuple[str, ...]
    final_distance_m: float
    total_reward: float
    start_rad: tuple[float, ...]
    goal_m: tuple[float, ...]


def run_episode(env: gym.Env, policy: Any, seed: int | None = None, options: dict | None = None,
                frame_every: int = 0) -> tuple[EpisodeSummary, list[np.ndarray]]:
    """Run ``policy`` (SB3 ``predict`` convention) for one episode; keep a frame every ``frame_every`` steps."""
    obs, info = env.reset(seed=seed, options=options)
    frames = [env.render()] if frame_every else []
    total, steps, done = 0.0, 0, False
    pairs: set[str] = set()
    collided = False
    while not done:
        action, _ = policy.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        steps += 1
        collided |= info["collision"]
        pairs |= set(info["collision_pairs"])
        done = terminated or truncated
        if frame_every and (steps % frame_every == 0 or done):
            frames.append(env.render())
    scenario = env.unwrapped.scenario
    summary = EpisodeSummary(steps, bool(info["is_success"]), collided, tuple(sorted(pairs)),
                             float(info["distance_m"]), total, tuple(scenario.start_rad), tuple(scenario.goal_m))
    return summary, frames


def run_demo(out_dir: Path, seed: int = 0, scenario: str | None = None) -> dict:
    """One episode of the straight joint-space line policy (blind to obstacles); writes scene.png and demo.json."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    env = gym.make("NaoReachBox-v0", render_mode="rgb_array")
    try:
        options = {"scenario": scenario} if scenario else None
        summary, frames = run_episode(env, JointSpaceLinePolicy(), seed=seed, options=options, frame_every=10)
    finally:
        env.close()
    picks = [frames[0], frames[len(frames) // 2], frames[-1]]
    strip = np.concatenate(picks, axis=1)
    atomic_write(out_dir / "scene.png", lambda tmp: plt.imsave(tmp, strip, format="png"))
    result = {"env": "NaoReachBox-v0", "seed": seed, "scenario": scenario or "sampled",
              "policy": "joint-space straight line to an IK goal (ignores obstacles)", **asdict(summary)}
    atomic_write_json(out_dir / "demo.json", result)
    return result
