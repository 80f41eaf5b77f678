"""Bad input raises ValueError naming the field; infeasibility is a status, not an exception."""

import numpy as np
import pytest

from scp_baseline import (
    Clearance,
    KnotBoxes,
    ObjectiveWeights,
    ObstacleBox,
    Planner,
    PlannerSettings,
    PlanningProblem,
)
from scp_baseline.paper import PAPER_THETA_FINAL_RAD, PAPER_THETA_INIT_RAD, paper_corridor

INIT, FINAL = PAPER_THETA_INIT_RAD, PAPER_THETA_FINAL_RAD


def problem(**kw):
    args = dict(theta_init_rad=INIT, theta_final_rad=FINAL, n_knots=10)
    args.update(kw)
    return PlanningProblem(**args)


@pytest.mark.parametrize(
    "kw, match",
    [
        (
            dict(theta_init_rad=[1.0, 0.5, -0.4, 0.6]),
            r"theta_init_rad\[1\]=0.5 is above RShoulderRoll's upper limit 0.3142 rad",
        ),
        (
            dict(theta_init_rad=[1.0, 0.1, -0.4, 0.0]),
            r"theta_init_rad\[3\]=0 is below RElbowRoll's lower limit",
        ),
        (dict(theta_final_rad=[-3.0, 0.1, -0.4, 0.6]), r"theta_final_rad\[0\]=-3 is below RShoulderPitch"),
        (dict(theta_init_rad=[np.nan, 0.1, -0.4, 0.6]), r"theta_init_rad=.*NaN"),
        (dict(theta_final_rad=[0.1, np.nan, 0.0, 0.6]), r"theta_final_rad=.*NaN"),
        (dict(theta_init_rad=[1.0, 0.1, -0.4]), r"theta_init_rad has shape \(3,\)"),
        (dict(theta_final_rad=np.zeros((2, 4))), r"theta_final_rad has shape \(2, 4\)"),
        (dict(n_knots=1), r"n_knots=1 is below 2"),
        (dict(n_knots=2.5), r"n_knots=2.5 is not an integer"),
        (dict(target_m=[0.1, 0.0, 0.1]), r"exactly one of theta_final_rad and target_m"),
        (dict(theta_final_rad=None), r"exactly one of theta_final_rad and target_m"),
        (dict(theta_final_rad=None, target_m=[0.1, np.nan, 0.1]), r"target_m=.*NaN"),
        (
            dict(theta_final_rad=None, target_m=[0.1, 0.0, 0.1], target_tolerance_m=-0.01),
            r"target_tolerance_m=-0.01",
        ),
        (dict(max_step_rad=-0.1), r"max_step_rad=.* is not positive"),
        (
            dict(theta_final_rad=None, target_m=[0.1, 0.0, 0.1], target_weight=-2.0),
            r"target_weight=-2.0 is not positive",
        ),
        (dict(max_step_rad=[0.1, 0.1]), r"max_step_rad has shape \(2,\)"),
        (dict(reference_rad=np.zeros((9, 4))), r"reference_rad has shape \(9, 4\)"),
        (
            dict(corridors=(KnotBoxes("hand", np.full((5, 3), -1.0), np.full((5, 3), 1.0)),)),
            r"corridors\[0\] has 5 knots",
        ),
        (dict(obstacles=("box",)), r"obstacles\[0\] is a str"),
        (
            dict(obstacles=(ObstacleBox([0.1, -0.2, 0.0], [0.02, 0.02, 0.02]),), obstacle_shifts_m=np.zeros((1, 9, 3))),
            r"obstacle_shifts_m has shape \(1, 9, 3\); expected \(1, 10, 3\)",
        ),
        (
            dict(obstacles=(ObstacleBox([0.1, -0.2, 0.0], [0.02, 0.02, 0.02]),),
                 obstacle_shifts_m=np.full((1, 10, 3), np.nan)),
            r"obstacle_shifts_m contains NaN or inf",
        ),
    ],
)
def test_bad_problem(kw, match):
    with pytest.raises(ValueError, match=match):
        problem(**kw)


@pytest.mark.parametrize(
    "make, match",
    [
        (
            lambda: KnotBoxes("hand", np.zeros((4, 3)), -np.ones((4, 3))),
            r"lower_m\[0, 0\]=0 is above upper_m\[0, 0\]=-1",
        ),
        (
            lambda: KnotBoxes("hand", np.zeros((4, 2)), np.ones((4, 2))),
            r"KnotBoxes.lower_m has shape \(4, 2\)",
        ),
        (lambda: KnotBoxes("hand", np.full((4, 3), np.inf), np.full((4, 3), np.inf)), r"empty box"),
        (lambda: KnotBoxes("knee", np.zeros((4, 3)), np.ones((4, 3))), r"KnotBoxes.point='knee'"),
        (lambda: ObstacleBox([0.1, 0.0, 0.1], [0.05, 0.0, 0.05]), r"half_extents_m\[1\]=0 is not positive"),
        (lambda: ObstacleBox([0.1, 0.0, 0.1], [0.05, -0.1, 0.05]), r"half_extents_m\[1\]=-0.1"),
        (lambda: ObstacleBox([0.1, np.nan, 0.1], [0.05, 0.05, 0.05]), r"Box.center_m=.*NaN"),
        (lambda: ObstacleBox([0.1, 0.0], [0.05, 0.05, 0.05]), r"Box.center_m=.* has shape \(2,\)"),
        (lambda: Clearance("hand", -0.01), r"Clearance.margin_m=-0.01"),
        (lambda: Clearance("hand", 0.01, weight=-1.0), r"Clearance.weight=-1.0 is not positive"),
        (
            lambda: KnotBoxes("hand", np.zeros((4, 3)), np.ones((4, 3)), weight=0.0),
            r"KnotBoxes.weight=0.0 is not positive",
        ),
        (lambda: ObjectiveWeights(l1_reference=-1.0), r"ObjectiveWeights.l1_reference=-1.0"),
        (lambda: ObjectiveWeights(slack_per_m=-15.0), r"ObjectiveWeights.slack_per_m=-15.0"),
        (lambda: ObjectiveWeights(velocity=np.nan), r"ObjectiveWeights.velocity=nan"),
        (lambda: PlannerSettings(trust_radius_rad=-0.075), r"trust_radius_rad=-0.075 is not positive"),
        (lambda: PlannerSettings(trust_radius_rad=0.0), r"trust_radius_rad=0.0 is not positive"),
        (lambda: PlannerSettings(max_iterations=0), r"max_iterations=0"),
        (lambda: PlannerSettings(model="third_order"), r"model='third_order'"),
        (lambda: PlannerSettings(solver="osqp"), r"solver='osqp' cannot solve the second_order model"),
        (lambda: PlannerSettings(trust_region="elastic"), r"trust_region='elastic'"),
        (lambda: PlannerSettings(proximal_weight=-1.0), r"proximal_weight=-1.0"),
        (
            lambda: paper_corridor(np.array([0.0, 0.2, -0.45, 0.65]), 15),
            r"theta_init_rad puts the hand .* inside the inflated obstacle",
        ),
    ],
)
def test_bad_parts(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_bad_initial_guess():
    planner = Planner()
    with pytest.raises(ValueError, match=r"initial_guess has shape \(9, 4\); expected \(10, 4\)"):
        planner.plan(problem(), initial_guess=np.zeros((9, 4)))
    guess = np.zeros((10, 4))
    guess[3, 2] = np.nan
    with pytest.raises(ValueError, match=r"initial_guess contains NaN"):
        planner.plan(problem(), initial_guess=guess)
    with pytest.raises(ValueError, match=r"problem is a dict"):
        planner.plan({})


@pytest.mark.parametrize("field, value", [("solver_max_iter", 0), ("solver_max_iter", -1), ("solver_max_iter", 2.5),
                                          ("max_rejections", -1), ("max_rejections", True),
                                          ("check_between_knots", "yes")])
def test_planner_settings_refuse_bad_counts_and_switches(field, value):
    with pytest.raises(ValueError, match=field):
        PlannerSettings(**{field: value})


def test_policy_refuses_malformed_observations():
    import gymnasium as gym

    import nao_reach_env  # noqa: F401
    from scp_baseline import SCPPolicy

    env = gym.make("NaoReachBox-v0")
    policy = SCPPolicy(env)
    obs, _ = env.reset(seed=100_000)
    bad_half = {**obs, "observation": obs["observation"].copy()}
    bad_half["observation"][14] = np.nan
    negative = {**obs, "observation": obs["observation"].copy()}
    negative["observation"][15] = -0.02
    for bad, message in [({"observation": obs["observation"]}, "desired_goal"),
                         (obs["observation"], "must be a dict"),
                         ({**obs, "observation": obs["observation"][:-1]}, "shape"),
                         (bad_half, "NaN"),
                         (negative, r"half_extents_m\[1\]=-0.02"),
                         ({**obs, "desired_goal": np.zeros(2)}, "shape")]:
        with pytest.raises(ValueError, match=message):
            policy.predict(bad)
    action, _ = policy.predict(obs)  # the policy is still usable
    assert action.shape == (4,) and np.isfinite(action).all()
    env.close()


def test_override_config_sets_fields_and_refuses_bad_ones_by_name():
    from scp_baseline import SCPPolicyConfig
    from scp_baseline.policy import override_config
    base = SCPPolicyConfig()
    c = override_config(base, ["first_plan_knot_steps=2", "settings.trust_radius_rad=0.15",
                               "replan_settings.solver=clarabel", "brake_before_turns=false",
                               "weights.velocity=2", "tight_safety_margin_m=None"])
    assert (c.first_plan_knot_steps, c.settings.trust_radius_rad, c.replan_settings.solver) == (2, 0.15, "clarabel")
    assert c.brake_before_turns is False and c.weights.velocity == 2.0 and c.tight_safety_margin_m is None
    assert c.settings.solver == base.settings.solver and base.first_plan_knot_steps == 1  # the rest, and base, as they were
    assert override_config(base, []) == base
    for item, names in (("nosuch=1", ("nosuch", "SCPPolicyConfig")), ("settings.nosuch=1", ("nosuch", "settings")),
                        ("first_plan_knot_steps=abc", ("first_plan_knot_steps", "abc")),
                        ("brake_before_turns=2", ("brake_before_turns", "2")),
                        ("settings.trust_radius_rad=-1", ("trust_radius_rad", "-1")),
                        ("settings.solver=nosuch", ("solver", "nosuch")), ("n_knots=1", ("n_knots",)),
                        ("a.b.c=1", ("a.b.c",)), ("noequals", ("noequals",))):
        with pytest.raises(ValueError) as info:
            override_config(base, ["n_knots=20", item])
        for name in names:
            assert name in str(info.value), (item, str(info.value))
