"""Wall-time benchmark of the planner on the paper's problem: medians of real runs.

``planner_benchmark()`` returns the dict that ``scripts/benchmark.py`` stores under ``planner``.
Times are measured with the process pinned to one CPU core (restored afterwards) and after one
warm-up run per backend, so that solver structures are built once, as in use; the build time of
each backend is reported apart.
"""

from __future__ import annotations

import os
import time
from contextlib import contextmanager
from typing import Callable

import numpy as np

from .scp import psd_factor
from .optimizer import Planner
from .paper import paper_problem, paper_settings
from .terms import build_terms

__all__ = ["planner_benchmark", "policy_benchmark", "policy_suite", "DecisionLog", "POLICY_FAMILIES", "BACKENDS"]

# name -> settings overrides on the paper's loop (12 iterations, fixed trust box).
BACKENDS: dict[str, dict] = {
    "clarabel_direct_socp": dict(),
    "cvxpy_clarabel_socp": dict(interface="cvxpy", solver="clarabel"),
    "cvxpy_ecos_socp": dict(interface="cvxpy", solver="ecos"),
    "cvxpy_scs_socp": dict(interface="cvxpy", solver="scs"),
    "clarabel_direct_qp": dict(model="first_order", solver="clarabel"),
    "osqp_direct_qp": dict(model="first_order", solver="osqp", solver_tol=1e-3, proximal_weight=0.1),
    "piqp_direct_qp": dict(model="first_order", solver="piqp"),
}
DEFAULT_BACKEND = "clarabel_direct_socp"


@contextmanager
def _one_core():
    """Pin this process to one CPU core for the duration, if the platform allows it."""
    get = getattr(os, "sched_getaffinity", None)
    if get is None:
        yield None
        return
    before = get(0)
    core = min(before)
    try:
        os.sched_setaffinity(0, {core})
        yield core
    finally:
        os.sched_setaffinity(0, before)


def _median_ms(fn: Callable[[], object], repeats: int) -> tuple[float, list]:
    times, outs = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        outs.append(fn())
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3), outs


def _run_backend(overrides: dict, n_knots: int, repeats: int) -> dict:
    problem = paper_problem(n_knots=n_knots)
    planner = Planner(paper_settings(**overrides))
    t0 = time.perf_counter()
    first = planner.plan(problem)
    build_ms = (time.perf_counter() - t0) * 1e3
    median, results = _median_ms(lambda: planner.plan(problem), repeats)
    hist = [h for r in results for h in r.history]
    last = results[-1]
    return {
        "median_ms": median,
        "first_call_ms": build_ms,
        "convexify_ms_per_iteration": float(np.median([h.convexify_s for h in hist]) * 1e3),
        "solve_ms_per_iteration": float(np.median([h.solve_s for h in hist]) * 1e3),
        "iterations": last.n_iterations,
        "status": last.status.value,
        "feasible": bool(last.feasible),
        "first_feasible_iteration": last.first_feasible_iteration(),
        "true_objective": float(last.true_objective),
        # Interior-point backends repeat themselves; OSQP's warm start changes its path a little.
        "max_difference_from_first_call_rad": float(np.abs(first.trajectory_rad - last.trajectory_rad).max()),
    }


def _convexify_ms(n_knots: int, repeats: int) -> float:
    """Median time to convexify every row of the paper problem at all knots (model + eigen-split)."""
    problem = paper_problem(n_knots=n_knots)
    terms = build_terms(problem)
    theta = problem.initial_guess()

    def once():
        m = terms.model(theta)
        return psd_factor(m.hess)

    once()
    return _median_ms(once, max(repeats, 200))[0]


def planner_benchmark(repeats: int = 20) -> dict:
    """Median wall times (ms) of the paper problem per backend, at T = 50, and a naive CVXPY loop.

    Keys: ``paper`` {median_ms, convexify_ms_per_iteration, solve_ms_per_iteration, backends
    {name: median_ms}, details}, ``T50`` {median_ms, backends}, ``naive_rebuild`` {median_ms},
    ``adaptive_trust_region`` (the same problems solved to convergence with the adaptive trust
    region), ``convexify_15_knots_ms``, ``goals_ms`` and the conditions of the measurement.
    """
    if repeats < 1:
        raise ValueError(f"repeats={repeats} is below 1")
    with _one_core() as core:
        paper = {name: _run_backend(kw, 15, repeats) for name, kw in BACKENDS.items()}
        t50 = {
            name: _run_backend(BACKENDS[name], 50, repeats)
            for name in ("clarabel_direct_socp", "clarabel_direct_qp", "osqp_direct_qp", "piqp_direct_qp")
        }
        adaptive = dict(trust_region="adaptive", stop_on_convergence=True, max_iterations=30)
        adapt = {
            f"{name}_T{T}": _run_backend({**BACKENDS[name], **adaptive}, T, repeats)
            for T in (15, 50)
            for name in ("clarabel_direct_socp", "clarabel_direct_qp", "piqp_direct_qp")
        }
        naive = _run_backend(dict(interface="cvxpy_rebuild", solver="clarabel"), 15, max(1, min(repeats, 5)))
        conv15 = _convexify_ms(15, repeats)
    d = paper[DEFAULT_BACKEND]
    return {
        "paper": {
            "backend": DEFAULT_BACKEND,
            "median_ms": d["median_ms"],
            "convexify_ms_per_iteration": d["convexify_ms_per_iteration"],
            "solve_ms_per_iteration": d["solve_ms_per_iteration"],
            "iterations": d["iterations"],
            "first_feasible_iteration": d["first_feasible_iteration"],
            "backends": {k: v["median_ms"] for k, v in paper.items()},
            "details": paper,
        },
        "T50": {
            "backend": DEFAULT_BACKEND,
            "median_ms": t50[DEFAULT_BACKEND]["median_ms"],
            "backends": {k: v["median_ms"] for k, v in t50.items()},
            "details": t50,
        },
        "naive_rebuild": {
            "backend": "cvxpy_rebuild_clarabel_socp",
            "median_ms": naive["median_ms"],
            "details": naive,
        },
        "adaptive_trust_region": {
            "note": "the same problems with the adaptive trust region and the convergence test, "
            "not 12 fixed iterations",
            "median_ms": {k: v["median_ms"] for k, v in adapt.items()},
            "iterations": {k: v["iterations"] for k, v in adapt.items()},
            "details": adapt,
        },
        "convexify_15_knots_ms": conv15,
        "goals_ms": {"paper": 10.0, "T50": 20.0, "convexify_15_knots": 0.05},  # the present goals
        "repeats": repeats,
        "pinned_core": core,
        "statistic": "median over repeats after one warm-up call",
    }


class DecisionLog:
    """An SCP policy that records the stage and the wall time of every decision.

    Wraps an ``SCPPolicy`` for one env at a time (SB3's ``predict``, as ``run_episode`` calls it);
    ``episodes`` holds, per episode, the (stage, milliseconds) of each decision, the first being
    the episode's first plan; ``attempts``, per episode, the planner calls of its first-plan
    searches (``AttemptRecord``).
    """

    def __init__(self, policy) -> None:
        self.policy = policy
        self.episodes: list[list[tuple[str, float]]] = []
        self.attempts: list[list] = []

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The wrapped policy's ``predict``; an episode starts where ``state`` is None or ``episode_start`` says so."""
        starting = state is None or (episode_start is not None and bool(np.atleast_1d(episode_start)[0]))
        action, state = self.policy.predict(observation, state=state, episode_start=episode_start,
                                            deterministic=deterministic)
        if starting:
            self.episodes.append([])
            self.attempts.append([])
        st = state[0]
        self.episodes[-1].append((st.stage.value, st.decision_s[-1] * 1e3))
        self.attempts[-1] = st.attempts  # the episode's state's own list, which grows with it
        return action, state

    def attempt_table(self) -> dict[str, dict]:
        """The first-plan searches' planner calls by tier and source (``"first/line"``,
        ``"tight/faces/rounded"``): calls, plans taken and milliseconds in all, in the order first met."""
        table: dict[str, dict] = {}
        for record in (r for episode in self.attempts for r in episode):
            key = f"{record.tier}/{record.source}" + ("/rounded" if record.rounded else "")
            row = table.setdefault(key, {"calls": 0, "taken": 0, "ms": 0.0})
            row["calls"] += 1
            row["taken"] += int(record.taken)
            row["ms"] += record.ms
        return table

    def between_knots(self, tolerance_m: float) -> dict:
        """The first-plan searches' successful planner calls (their rows met, to the planner's
        tolerance): how many, how many of them let a planned point into an inflated box between
        the knots by more than ``tolerance_m`` (the planner's ``between_knots_violation_m``, summed
        over its samples), and the most any did."""
        cut = np.array([r.between_knots_m for episode in self.attempts for r in episode
                        if r.success and np.isfinite(r.between_knots_m)])
        return {"successful_calls": int(cut.size), "cut_between_knots": int((cut > tolerance_m).sum()),
                "max_between_knots_m": float(cut.max()) if cut.size else 0.0}

    def first_plan_ms(self) -> np.ndarray:
        """The first decision of each episode (its first plan, or the search that found none), ms."""
        return np.array([e[0][1] for e in self.episodes if e])

    def replan_ms(self) -> np.ndarray:
        """Every decision a replan made (stage ``replan``), ms."""
        return np.array([ms for e in self.episodes for stage, ms in e if stage == "replan"])

    def timing(self) -> dict:
        """``first_plan_ms`` {median, p95, max} and ``replan_ms`` {median, p95, max, count}."""
        def stats(a: np.ndarray) -> dict:
            if a.size == 0:
                return {"count": 0}
            return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max()),
                    "count": int(a.size)}
        return {"first_plan_ms": stats(self.first_plan_ms()), "replan_ms": stats(self.replan_ms())}


# The policy benchmark's scenario families: name -> (env id, env kwargs).
POLICY_FAMILIES: dict[str, tuple[str, dict]] = {
    "1_box": ("NaoReachBox-v0", {"n_obstacles": 1}),
    "2_boxes": ("NaoReachBox-v0", {"n_obstacles": 2}),
    "3_boxes": ("NaoReachBox-v0", {"n_obstacles": 3}),
    "moving": ("NaoReachMovingBox-v0", {}),
}


def policy_benchmark(episodes: int = 20, env_id: str = "NaoReachBox-v0", seed_start: int = 100_000,
                     env_kwargs: dict | None = None) -> dict:
    """The SCP policy on seeded episodes: outcome rates, decision time per step (median, p95),
    and the first plans' and replans' times (``DecisionLog.timing``).

    A decision is one ``predict`` call: a plan or replan when one is due, plus tracking.
    """
    import gymnasium as gym

    import nao_reach_env  # noqa: F401
    from nao_reach_env.evaluation import run_episode, summarise

    from .policy import SCPPolicy

    env = gym.make(env_id, **(env_kwargs or {}))
    log = DecisionLog(SCPPolicy(env))
    runs = [run_episode(env, log, seed=s)[0] for s in range(seed_start, seed_start + episodes)]
    env.close()
    return {"env": env_id, **(env_kwargs or {}), "seed_start": seed_start, **summarise(runs), **log.timing()}


def kinematics_benchmark(n_knots: int = 50, repeats: int = 5, number: int = 200) -> dict:
    """Microseconds for the elbow, wrist and hand's positions, Jacobians and Hessians at ``n_knots``
    configurations: ``nao_reach_env.kinematics.point_derivatives`` point by point against the
    planner's closed forms (``fastkin.arm_point_derivatives``, all points at once); best of ``repeats``."""
    import timeit

    from nao_reach_env.kinematics import ARM_POINTS, point_derivatives

    from .fastkin import arm_point_derivatives

    q = np.random.default_rng(0).uniform(-1.0, 1.0, (n_knots, 4))
    names = ("elbow", "wrist", "hand")
    points = [ARM_POINTS[n] for n in names]
    env_us = min(timeit.repeat(lambda: [point_derivatives(q, p) for p in points], number=number,
                               repeat=repeats)) / number * 1e6
    fast_us = min(timeit.repeat(lambda: arm_point_derivatives(q, names), number=number, repeat=repeats)) / number * 1e6
    return {"n_knots": n_knots, "points": len(names), "kinematics_us": env_us, "fastkin_us": fast_us}


def planner_suite(quick: bool = False) -> dict:
    """Every planner figure of ``scripts/benchmark.py`` (``quick``: a smoke run)."""
    result = planner_benchmark(repeats=3 if quick else 20)
    result["kinematics"] = kinematics_benchmark(repeats=2 if quick else 5, number=20 if quick else 200)
    return result


def policy_suite(quick: bool = False, episodes: int = 20) -> dict:
    """Every SCP-policy figure of ``scripts/benchmark.py`` (``quick``: two episodes a family): the
    one-box env's outcomes and decision times, ``first_plan_ms`` {median, p95, max} for one, two
    and three boxes and for moving boxes, and ``replan_ms_p95`` on static and moving boxes."""
    n = 2 if quick else episodes
    runs = {name: policy_benchmark(n, env_id, env_kwargs=kwargs) for name, (env_id, kwargs) in POLICY_FAMILIES.items()}
    result = dict(runs["1_box"])
    result["first_plan_ms"] = {name: {k: r["first_plan_ms"].get(k) for k in ("median", "p95", "max")}
                               for name, r in runs.items()}
    result["replan_ms_p95"] = {"static": runs["1_box"]["replan_ms"].get("p95"),
                               "moving": runs["moving"]["replan_ms"].get("p95")}
    result["families"] = {name: {k: r[k] for k in ("env", "episodes", "success_rate", "collision_rate")}
                          for name, r in runs.items()}
    return result
