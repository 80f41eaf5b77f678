"""The demo run: one episode of NaoReachBox-v0, a picture of the scene and a summary JSON."""

from __future__ import annotations

import os
from dataclasses import asdict
from pathlib import Path

import gymnasium as gym
import numpy as np

from .fileio import atomic_write, atomic_write_json
from .reference_policies import JointSpaceLinePolicy

__all__ = ["run_demo"]


def run_demo(out_dir: Path, seed: int = 0, scenario: str | None = None) -> dict:
    """One episode of the straight joint-space line policy (blind to obstacles); writes scene.png and demo.json.

    ``ValueError`` (before anything is written) unless ``out_dir`` is a path, ``seed`` a
    non-negative int and ``scenario`` None, "paper" or "random".
    """
    if not isinstance(out_dir, (str, os.PathLike)):
        raise ValueError(f"out_dir={out_dir!r} must be a path")
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed={seed!r} must be a non-negative int")
    if not isinstance(scenario, (str, type(None))) or scenario not in (None, "paper", "random"):
        raise ValueError(f"scenario={scenario!r} must be None, 'paper' or 'random'")
    seed = int(seed)
    import matplotlib

    from .evaluation import run_episode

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
    result.pop("decision_ms")
    atomic_write_json(out_dir / "demo.json", result)
    return result
