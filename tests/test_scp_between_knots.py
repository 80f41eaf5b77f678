"""Clearance between the knots, by construction: the rows over the straight steps (terms.py)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import nao_reach_env  # noqa: F401  (registers the envs)
from nao_reach_env.robot_spec import LOWER_RAD, UPPER_RAD
from scp_baseline import SCPPolicy, SCPPolicyConfig
from scp_baseline.fastkin import ARM_POINTS, arm_point_positions, interpolation_bound_m
from scp_baseline.terms import build_terms


def _search_plans(n_obstacles: int, seeds: range, clear: bool) -> list[tuple]:
    """(problem, plan) of every successful planner call of the policy's first-plan searches on
    seeded scenarios (every tier and source of guesses), its rows over the steps on or off."""
    env = gym.make("NaoReachBox-v0", n_obstacles=n_obstacles)
    policy = SCPPolicy(env, SCPPolicyConfig(clear_between_knots=clear))
    plan_steps, out = policy.planner.plan_steps, []

    def recorded(problem, initial_guess=None, **kwargs):
        result = yield from plan_steps(problem, initial_guess, **kwargs)
        if result.success:
            out.append((problem, result))
        return result

    policy.planner.plan_steps = recorded
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        policy.predict(obs, None, episode_start=np.array([True]))
    env.close()
    return out


def _deepest_m(problem, theta: np.ndarray) -> float:
    """The deepest any planned point goes into an inflated box between the knots (15 samples a
    step; the first step's below the start's own depth: the start is no variable)."""
    return float(build_terms(problem).deepest_between_knots(problem.theta_init_rad, theta).max())


@pytest.mark.parametrize("n_obstacles, seeds", [(1, range(100_000, 100_010)), (3, range(100_000, 100_004))])
def test_successful_plans_keep_clear_between_knots(n_obstacles, seeds):
    """Every successful plan keeps every planned point outside every inflated box (the boxes and
    the torso) all along its steps, to the planner's feasibility tolerance; with the rows at the
    knots only, successful plans cut through between them. Seeded scenarios of the env's sampler."""
    tol = SCPPolicy(gym.make("NaoReachBox-v0")).planner.settings.feasibility_tol_m
    plans = _search_plans(n_obstacles, seeds, clear=True)
    assert len(plans) >= 4
    depths = [_deepest_m(p, r.trajectory_rad) for p, r in plans]
    assert max(depths) <= tol, depths
    knots_only = [_deepest_m(p, r.trajectory_rad)
                  for p, r in _search_plans(n_obstacles, seeds, clear=False)]
    assert max(knots_only) > 4 * tol, knots_only  # the check can fail: the knots' rows alone let plans cut


def test_the_interpolation_bound_holds_on_random_steps():
    """No arm point strays further from the straight segment between its ends than
    ``interpolation_bound_m`` says, over random steps at the step limit in every joint."""
    rng = np.random.default_rng(3)
    step = np.array([0.06, 0.05, 0.06, 0.05])
    s = np.linspace(0.0, 1.0, 41)
    start = rng.uniform(LOWER_RAD, UPPER_RAD, (3000, 4))
    d = rng.choice([-1.0, 1.0], (3000, 4)) * step
    theta = start[:, None] + s[None, :, None] * d[:, None]
    for point in ARM_POINTS:
        pos = arm_point_positions(theta.reshape(-1, 4), (point,))[0].reshape(3000, len(s), 3)
        chord = pos[:, :1] + s[None, :, None] * (pos[:, -1:] - pos[:, :1])
        off = np.abs(pos - chord).max()  # each coordinate: the box faces' normals
        bound = interpolation_bound_m(point, step)
        assert 0.2 * bound < off <= bound, point
    with pytest.raises(ValueError, match="step_rad"):
        interpolation_bound_m("hand", np.inf)
