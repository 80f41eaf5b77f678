"""Benchmarks of NaoReachBox-v0: throughput, reset time, limit fidelity and holding still.

Every figure is measured, in the calling process, on the registered env; ``sim_options`` replaces
the env's `ArmSimulation` by one built with those options (to compare physics settings).
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["env_benchmark", "hold_drift", "limits_stress", "vec_benchmark", "env_suite", "physics_candidates",
           "PHYSICS_CANDIDATES",
           "HOLD_SPEED_RAD_S", "HOLD_DRIFT_RAD", "SPEED_RATIO_BOUND", "EXCURSION_BOUND_RAD"]

# The documented guarantees (README, "Limits"), checked by tests/test_physics.py.
HOLD_SPEED_RAD_S = 0.002  # after 0.2 s of zero actions, no joint moves faster than this ...
HOLD_DRIFT_RAD = 0.001  # ... and none drifts further than this over the next 2 s
SPEED_RATIO_BOUND = 1.02  # measured joint speed / published limit, collision steps excluded
EXCURSION_BOUND_RAD = 0.005  # measured excursion past a position limit, collision steps excluded


def _make(sim_options: dict | None = None, **kwargs: Any):
    """The unwrapped env, its simulation rebuilt with ``sim_options`` when given."""
    import nao_reach_env  # noqa: F401  (registers the env)
    from .simulation import ArmSimulation

    env = gym.make("NaoReachBox-v0", **kwargs).unwrapped
    if sim_options:
        old = env.sim
        env.sim = ArmSimulation(control_dt_s=old.control_dt_s, substeps=sim_options.get("substeps", old.substeps),
                                **{k: v for k, v in sim_options.items() if k != "substeps"})
        old.close()
    return env


def env_benchmark(steps: int = 5000, repeats: int = 5, seed: int = 0, sim_options: dict | None = None) -> dict:
    """Median env steps/s over ``repeats`` runs of ``steps`` random actions.

    ``steps_per_s`` counts everything a training loop pays for: episodes end at collisions,
    success or the time limit (100 steps) and are reset (scenario sampling included). Also
    reported: the same without resets (one long episode, collisions not terminating), the median
    and mean reset time, and simulated seconds per wall-clock second.
    """
    rates, rates_no_reset, reset_ms, episodes = [], [], [], []
    for r in range(repeats):
        env = _make(sim_options)
        rng = np.random.default_rng(seed + r)
        actions = rng.uniform(-1.0, 1.0, size=(steps, 4)).astype(np.float32)
        env.reset(seed=seed + r)
        n_episodes, t_episode = 0, 0
        t0 = time.perf_counter()
        for a in actions:
            _, _, terminated, _, _ = env.step(a)
            t_episode += 1
            if terminated or t_episode >= 100:
                t1 = time.perf_counter()
                env.reset()
                reset_ms.append((time.perf_counter() - t1) * 1e3)
                n_episodes += 1
                t_episode = 0
        rates.append(steps / (time.perf_counter() - t0))
        episodes.append(n_episodes)
        env.close()
        # Without resets: the raw cost of a step.
        raw = _make(sim_options, terminate_on_collision=False)
        raw.reset(seed=seed + r)
        t0 = time.perf_counter()
        for a in actions:
            raw.step(a)
        rates_no_reset.append(steps / (time.perf_counter() - t0))
        raw.close()
    control_dt_s = 0.02
    median = float(np.median(rates))
    return {
        "steps_per_s": median,
        "steps_per_s_without_resets": float(np.median(rates_no_reset)),
        "reset_ms_median": float(np.median(reset_ms)) if reset_ms else None,
        "reset_ms_mean": float(np.mean(reset_ms)) if reset_ms else None,
        "episodes_per_run_median": float(np.median(episodes)),
        "simulated_s_per_wall_s": median * control_dt_s,
        "steps": steps,
        "repeats": repeats,
        "runs_steps_per_s": [float(v) for v in rates],
        "runs_steps_per_s_without_resets": [float(v) for v in rates_no_reset],
    }


def stress_action(kind: int, k: int, rng: np.random.Generator, sign: np.ndarray) -> np.ndarray:
    """Action ``k`` of a stress block: 0 uniform random, 1 bang-bang (random signs), 2 alternating +-1."""
    if kind == 0:
        return rng.uniform(-1.0, 1.0, 4)
    if kind == 1:
        return np.sign(rng.uniform(-1.0, 1.0, 4))
    return sign * (1.0 if k % 2 else -1.0)


def limits_stress(steps: int = 100_000, seeds: tuple[int, ...] = (1, 2), sim_options: dict | None = None,
                  block: int = 20, episode_steps: int = 100) -> dict:
    """Largest measured joint speed (as a fraction of the limit) and excursion past a position limit.

    Cycles through blocks of ``block`` steps of uniform random actions, bang-bang actions (every
    joint at +-1, random signs) and alternating ones (every joint flipping between +-1 each step),
    resetting every ``episode_steps`` steps, collisions not terminating; steps with a collision
    are counted apart (an impact is not the motors' doing). Also the largest commanded speed
    fraction, and the largest mean speed over a control period (the change of angle over the
    period, over the limit). ``steps`` per seed.
    """
    from .robot_spec import LOWER_RAD, MAX_SPEED_RAD_S, UPPER_RAD

    speed, excursion, speed_hit, excursion_hit, command = 0.0, -np.inf, 0.0, -np.inf, 0.0
    mean_speed = 0.0
    n_free = n_hit = 0
    inv_speed = 1.0 / MAX_SPEED_RAD_S
    for seed in seeds:
        env = _make(sim_options, terminate_on_collision=False)
        rng = np.random.default_rng(seed)
        obs, _ = env.reset(seed=seed)
        q_prev = obs["observation"][:4].astype(float)
        sign = np.ones(4)
        for k in range(steps):
            kind = (k // block) % 3
            if k % block == 0:
                sign = np.sign(rng.uniform(-1.0, 1.0, 4))
            obs, _, _, _, info = env.step(stress_action(kind, k, rng, sign))
            vec = obs["observation"].astype(float)
            q = vec[:4]
            ratio = float(np.max(np.abs(vec[4:8]) * inv_speed))
            past = float(np.max(np.maximum(q - UPPER_RAD, LOWER_RAD - q)))
            command = max(command, float(np.max(np.abs(env.command_rad_s) * inv_speed)))
            if info["collision"]:
                speed_hit, excursion_hit = max(speed_hit, ratio), max(excursion_hit, past)
                n_hit += 1
            else:
                speed, excursion = max(speed, ratio), max(excursion, past)
                mean_speed = max(mean_speed, float(np.max(np.abs(q - q_prev) * inv_speed)) / env.control_dt_s)
                n_free += 1
            q_prev = q
            if k % episode_steps == episode_steps - 1:
                obs, _ = env.reset()
                q_prev = obs["observation"][:4].astype(float)
        env.close()
    return {"max_speed_ratio": speed, "max_excursion_rad": excursion, "max_command_ratio": command,
            "max_mean_speed_ratio": mean_speed,
            "with_collision": {"max_speed_ratio": speed_hit, "max_excursion_rad": excursion_hit, "steps": n_hit},
            "steps": steps * len(seeds), "steps_without_collision": n_free,
            "speed_ratio_bound": SPEED_RATIO_BOUND, "excursion_bound_rad": EXCURSION_BOUND_RAD}


def hold_drift(seeds: tuple[int, ...] = tuple(range(1000)), settle_s: float = 0.2, hold_s: float = 2.0,
               sim_options: dict | None = None) -> dict:
    """How well the servos hold the arm still under zero actions, from each seed's start.

    After ``settle_s`` of zero actions, the fastest joint speed seen over the next ``hold_s`` and
    the furthest any joint moves from where it was at ``settle_s``. A start "drifts" when either
    exceeds its bound (`HOLD_SPEED_RAD_S`, `HOLD_DRIFT_RAD`).
    """
    env = _make(sim_options, terminate_on_collision=False)
    settle = int(round(settle_s / env.control_dt_s))
    hold = int(round(hold_s / env.control_dt_s))
    zero = np.zeros(4)
    speeds, drifts = [], []
    try:
        for seed in seeds:
            env.reset(seed=int(seed))
            for _ in range(settle):
                env.step(zero)
            q_ref = np.asarray(env.sim.joint_state()[0])
            fastest, furthest = 0.0, 0.0
            for _ in range(hold):
                env.step(zero)
                q, qd = env.sim.joint_state()
                fastest = max(fastest, float(np.max(np.abs(qd))))
                furthest = max(furthest, float(np.max(np.abs(np.asarray(q) - q_ref))))
            speeds.append(fastest)
            drifts.append(furthest)
    finally:
        env.close()
    speeds_arr, drifts_arr = np.array(speeds), np.array(drifts)
    bad = (speeds_arr > HOLD_SPEED_RAD_S) | (drifts_arr > HOLD_DRIFT_RAD)
    return {"starts": len(speeds), "drifting": int(bad.sum()),
            "drifting_seeds": [int(s) for s, b in zip(seeds, bad) if b],
            "max_speed_rad_s": float(speeds_arr.max()) if len(speeds) else 0.0,
            "max_drift_rad": float(drifts_arr.max()) if len(drifts) else 0.0,
            "settle_s": settle * env.control_dt_s, "held_s": hold * env.control_dt_s,
            "threshold_rad_s": HOLD_SPEED_RAD_S, "threshold_rad": HOLD_DRIFT_RAD}


def vec_benchmark(steps: int = 2000, num_envs: int = 2, seed: int = 0) -> dict:
    """Steps/s (summed over envs) of ``gym.make_vec("NaoReachBox-v0", num_envs, vectorization_mode="async")``."""
    import nao_reach_env  # noqa: F401

    venv = gym.make_vec("NaoReachBox-v0", num_envs=num_envs, vectorization_mode="async")
    try:
        venv.reset(seed=seed)
        rng = np.random.default_rng(seed)
        actions = rng.uniform(-1.0, 1.0, size=(steps, num_envs, 4)).astype(np.float32)
        t0 = time.perf_counter()
        for a in actions:
            venv.step(a)
        elapsed = time.perf_counter() - t0
    finally:
        venv.close()
    return {"steps_per_s": steps * num_envs / elapsed, "num_envs": num_envs, "steps": steps * num_envs,
            "vectorization_mode": "async"}


# The physics settings compared when the position servos were chosen (`ArmSimulation` options).
PHYSICS_CANDIDATES: tuple[dict, ...] = (
    {"control": "position"},  # the default: servos tracking the integrated command, 100 solver iterations
    {"control": "position", "solver_iterations": 50},
    {"control": "velocity", "solver_iterations": 50},  # PyBullet velocity motors
    {"control": "velocity", "solver_iterations": 200},
    {"control": "velocity", "exact_solver": True},  # Dantzig LCP
    {"control": "velocity", "substeps": 4},
    {"control": "position", "exact_solver": True},
    {"control": "position", "solver_iterations": 20},
    {"control": "position", "substeps": 1},
    {"control": "position", "position_gain": 1.0},
)


def _cpu_steps_per_s(sim_options: dict | None, steps: int = 3000, repeats: int = 3) -> float:
    """Best of ``repeats`` runs: env steps per CPU second (process time), one episode of random actions."""
    best = np.inf
    for r in range(repeats):
        env = _make(sim_options, terminate_on_collision=False)
        env.reset(seed=r)
        actions = np.random.default_rng(r).uniform(-1.0, 1.0, size=(steps, 4)).astype(np.float32)
        t0 = time.process_time()
        for a in actions:
            env.step(a)
        best = min(best, (time.process_time() - t0) / steps)
        env.close()
    return float(1.0 / best)


def physics_candidates(candidates: tuple[dict, ...] = PHYSICS_CANDIDATES, hold_seeds: int = 200,
                       limit_steps: int = 20_000) -> list[dict]:
    """Hold drift, limit fidelity and CPU steps/s of each physics setting (``sim_options``).

    Hold over seeds 0..hold_seeds-1 (`hold_drift`), limits over ``limit_steps`` steps of seed 1
    (`limits_stress`), steps per CPU second without resets (process time, so that a busy
    machine distorts it less than wall-clock time).
    """
    rows = []
    for options in candidates:
        hold = hold_drift(seeds=tuple(range(hold_seeds)), sim_options=options)
        limits = limits_stress(steps=limit_steps, seeds=(1,), sim_options=options)
        rows.append({"sim_options": dict(options), "hold_drifting": hold["drifting"], "hold_starts": hold["starts"],
                     "hold_max_speed_rad_s": hold["max_speed_rad_s"], "hold_max_drift_rad": hold["max_drift_rad"],
                     "max_speed_ratio": limits["max_speed_ratio"], "max_mean_speed_ratio": limits["max_mean_speed_ratio"],
                     "max_excursion_rad": limits["max_excursion_rad"],
                     "limit_steps_without_collision": limits["steps_without_collision"],
                     "cpu_steps_per_s_without_resets": _cpu_steps_per_s(options)})
    return rows


def env_suite(quick: bool = False) -> dict:
    """Every env figure of ``scripts/benchmark.py`` (``quick``: a smoke run, not for reporting)."""
    result = env_benchmark(steps=1000 if quick else 5000, repeats=2 if quick else 5)
    result["limits"] = limits_stress(steps=2000 if quick else 100_000)
    result["hold"] = hold_drift(seeds=tuple(range(20 if quick else 1000)))
    result["vec"] = vec_benchmark(steps=300 if quick else 5000)
    return result
