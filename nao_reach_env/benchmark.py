"""Throughput of NaoReachBox-v0: env steps per second with random actions, in one process."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

__all__ = ["env_benchmark", "hold_drift", "limits_stress"]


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


def limits_stress(steps: int = 50000, seeds: tuple[int, ...] = (1, 2)) -> dict:
    """Largest measured joint speed (as a fraction of the limit) and excursion past a position limit.

    Alternates 20 steps of uniform random actions with 20 of bang-bang ones (every joint at +-1),
    resetting every 100 steps, collisions not terminating; steps with a collision are counted
    apart (an impact is not the motors' doing). Also the largest commanded speed fraction.
    """
    import nao_reach_env  # noqa: F401
    from .robot_spec import LOWER_RAD, MAX_SPEED_RAD_S, UPPER_RAD

    speed, excursion, speed_hit, excursion_hit, command = 0.0, -np.inf, 0.0, -np.inf, 0.0
    for seed in seeds:
        env = gym.make("NaoReachBox-v0", terminate_on_collision=False).unwrapped
        rng = np.random.default_rng(seed)
        env.reset(seed=seed)
        for k in range(steps):
            a = np.sign(rng.uniform(-1, 1, 4)) if (k // 20) % 2 else rng.uniform(-1, 1, 4)
            obs, _, _, _, info = env.step(a)
            q = obs["observation"][:4].astype(float)
            ratio = float(np.max(np.abs(obs["observation"][4:8]) / MAX_SPEED_RAD_S))
            past = float(np.max(np.maximum(q - UPPER_RAD, LOWER_RAD - q)))
            command = max(command, float(np.max(np.abs(env.command_rad_s) / MAX_SPEED_RAD_S)))
            if info["collision"]:
                speed_hit, excursion_hit = max(speed_hit, ratio), max(excursion_hit, past)
            else:
                speed, excursion = max(speed, ratio), max(excursion, past)
            if k % 100 == 99:
                env.reset()
        env.close()
    return {"max_speed_ratio": speed, "max_excursion_rad": excursion, "max_command_ratio": command,
            "with_collision": {"max_speed_ratio": speed_hit, "max_excursion_rad": excursion_hit},
            "steps": steps * len(seeds)}


def hold_drift(seeds: tuple[int, ...] = tuple(range(200)), steps: int = 10, threshold_rad_s: float = 0.05,
               solver_iterations: int | None = None) -> dict:
    """How well the motors hold the arm still: zero velocity commands from each sampled start.

    After ``steps`` control periods of zero command from the start of each seed's scenario, the
    fastest joint's speed; a start "drifts" when it exceeds ``threshold_rad_s``.
    ``solver_iterations`` overrides the simulation's constraint-solver iterations.
    """
    import pybullet as p

    import nao_reach_env  # noqa: F401
    from .robot_spec import N_JOINTS

    env = gym.make("NaoReachBox-v0").unwrapped
    sim = env.sim
    if solver_iterations is not None:
        p.setPhysicsEngineParameter(numSolverIterations=int(solver_iterations), physicsClientId=sim.client)
    speeds = []
    try:
        for seed in seeds:
            env.reset(seed=int(seed))
            for _ in range(steps):
                sim.step([0.0] * N_JOINTS, env.collision_margin_m)
            speeds.append(float(np.max(np.abs(sim.joint_state()[1]))))
    finally:
        env.close()
    speeds_arr = np.array(speeds)
    drifting = [int(s) for s, v in zip(seeds, speeds_arr) if v > threshold_rad_s]
    return {"starts": len(speeds), "drifting": len(drifting), "drifting_seeds": drifting,
            "max_speed_rad_s": float(speeds_arr.max()) if len(speeds) else 0.0,
            "held_s": steps * env.control_dt_s, "threshold_rad_s": threshold_rad_s,
            "solver_iterations": int(solver_iterations if solver_iterations is not None else sim.solver_iterations)}


def env_suite(quick: bool = False) -> dict:
    """Every env figure of ``scripts/benchmark.py``: speed, limit fidelity and hold drift (``quick``: a smoke run)."""
    result = env_benchmark(steps=1000 if quick else 5000, repeats=2 if quick else 5)
    result["limits"] = limits_stress(steps=2000 if quick else 50000)
    result["hold"] = hold_drift(seeds=tuple(range(20 if quick else 200)))
    return result
