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


@pytest.mark.parametrize("field, value", [
    ("n_knots", 50.0), ("n_knots", np.nan), ("n_knots", np.inf), ("replan_every", True), ("look_ahead_knots", True),
    ("max_ik_solutions", 0), ("check_samples", -1), ("max_planned_speed_fraction", -5.0),
    ("max_planned_speed_fraction", np.nan), ("arrival_fraction", -1.0), ("tracking_allowance_m", -1.0),
    ("torso_safety_margin_m", -0.5), ("fallback_safety_margin_m", -1.0), ("catch_up_fraction", np.inf),
    ("pull_weight", np.nan), ("planned_speed_fraction", "0.3"), ("safety_margin_m", "0.1"),
    ("target_tolerance_m", -0.001), ("evade", 1), ("settings", None), ("replan_settings", "piqp"), ("weights", None),
    ("pull_weight", None), ("tracking_allowance_m", None),
])
def test_policy_config_refuses_values_of_the_wrong_type_or_range_by_name(field, value):
    from scp_baseline import SCPPolicyConfig
    with pytest.raises(ValueError, match=rf"^{field}="):
        SCPPolicyConfig(**{field: value})


@pytest.mark.parametrize("item", ["settings=None", "pull_weight=None", "weights=None", "max_ik_solutions=0",
                                  "tracking_allowance_m=None"])
def test_override_config_refuses_none_for_fields_that_need_a_value(item):
    from scp_baseline import SCPPolicyConfig
    from scp_baseline.policy import override_config
    field = item.partition("=")[0]
    with pytest.raises(ValueError, match=rf"'{item}': {field}="):
        override_config(SCPPolicyConfig(), [item])


@pytest.mark.parametrize("kw, match", [
    (dict(control_dt_s=-0.02, n_obstacles=1), "control_dt_s=-0.02"),
    (dict(control_dt_s=np.nan, n_obstacles=1), "control_dt_s=nan"),
    (dict(control_dt_s=0.02, n_obstacles=0), "n_obstacles=0"),
    (dict(control_dt_s=0.02, n_obstacles=2.7), "n_obstacles=2.7"),
    (dict(control_dt_s=0.02), "both control_dt_s and n_obstacles"),
    (dict(config="fast", control_dt_s=0.02, n_obstacles=1), "config must be an SCPPolicyConfig"),
])
def test_policy_refuses_a_bad_control_period_box_count_or_config(kw, match):
    from scp_baseline import SCPPolicy
    with pytest.raises(ValueError, match=match):
        SCPPolicy(None, **kw)


def test_a_rejected_batch_or_state_leaves_every_env_state_as_it_was():
    import gymnasium as gym

    import nao_reach_env  # noqa: F401
    from scp_baseline import SCPPolicy
    from scp_baseline.policy import PolicyState

    with pytest.raises(ValueError, match="NaoReach env"):
        SCPPolicy(gym.make("CartPole-v1"))
    env = gym.make("NaoReachBox-v0")
    policy = SCPPolicy(env)
    obs, _ = env.reset(seed=100_000)
    _, (first,) = policy.predict(obs)
    before = (len(first.decision_s), first.stage, first.n_plans, len(first.visited))
    batch = {k: np.stack([v, v]) for k, v in obs.items()}
    batch["observation"][1, -3:] = -0.1  # the second env's box has negative half extents
    with pytest.raises(ValueError, match=r"half_extents_m\[0\]=-0.1"):
        policy.predict(batch, state=(first, None))
    assert (len(first.decision_s), first.stage, first.n_plans, len(first.visited)) == before
    for state, match in (((5,), r"state\[0\] is a int"), ("x", "state must be a tuple")):
        with pytest.raises(ValueError, match=match):
            policy.predict(obs, state=state)
    with pytest.raises(ValueError, match="episode_start must hold booleans"):
        policy.predict(obs, state=(first,), episode_start="yes")
    for key, bad in (("observation", obs["observation"] + 0j), ("desired_goal", obs["desired_goal"].astype(str)),
                     ("observation", obs["observation"] > 0)):
        with pytest.raises(ValueError, match=rf"observation\['{key}'\] has dtype"):
            policy.predict({**obs, key: bad})
    assert (len(first.decision_s), first.stage, first.n_plans, len(first.visited)) == before
    action, (again,) = policy.predict(obs, state=(first,), episode_start=np.array([1]))  # a new episode
    assert isinstance(again, PolicyState) and again is not first and np.isfinite(action).all()
    env.close()
