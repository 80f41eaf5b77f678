"""The SCP policy's stages: which stage decides each step, and the hand-overs between them."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import nao_reach_env  # noqa: F401
from nao_reach_env.controller import ServoLimits
from nao_reach_env.kinematics import hand_position
from nao_reach_env.robot_spec import LOWER_RAD, MAX_SPEED_RAD_S, UPPER_RAD
from scp_baseline import PlannerSettings, SCPPolicy, SCPPolicyConfig
from nao_reach_env.geometry import arm_box_clearance
from scp_baseline.policy import Forecast, Observed, PolicyState, Stage

Q0 = np.array([0.3, -0.3, 0.2, 0.5])
Q1 = np.array([-0.4, -0.8, 0.6, 1.0])


def _episode(env, policy, **reset) -> list[tuple[Stage, str, bool]]:
    """(deciding stage, reason, moved) of each step of one episode; fails on a collision."""
    return [step[:3] for step in _episode_with_q(env, policy, **reset)]


def _episode_with_q(env, policy, **reset) -> list[tuple[Stage, str, bool, np.ndarray]]:
    obs, _ = env.reset(**reset)
    state, out = None, []
    for k in range(200):
        action, state = policy.predict(obs, state, episode_start=np.array([k == 0]))
        out.append((state[0].stage, state[0].reason, bool(np.any(action != 0)), obs["observation"][:4].astype(float)))
        obs, _, terminated, truncated, info = env.step(action)
        assert not info["collision"], (k, out[-5:])
        if terminated or truncated:
            break
    return out


def test_plan_then_track_with_a_replan_every_replan_every_steps():
    """On a static scenario: PLAN decides the first step, then TRACK follows the plan, and REPLAN
    decides every replan_every steps (its window replan keeps the plan's reason up to date)."""
    env = gym.make("NaoReachBox-v0")
    policy = SCPPolicy(env)
    steps = _episode(env, policy, seed=100_000)
    env.close()
    assert steps[0][:2] == (Stage.PLAN, "planned")
    n = policy.config.replan_every
    stages = [s for s, _, _ in steps]
    assert set(stages) <= {Stage.PLAN, Stage.TRACK, Stage.REPLAN}, sorted(set(stages))
    # The step a plan is made counts: a replan is due replan_every steps after it.
    assert stages[:n + 1] == [Stage.PLAN] + [Stage.TRACK] * (n - 1) + [Stage.REPLAN], stages[:n + 1]
    # TRACK says why the plan it follows was made: the reason of the stage that made it.
    for (before, why, _), (stage, reason, _) in zip(steps, steps[1:]):
        if stage is Stage.TRACK:
            assert reason == why


def test_no_first_plan_hands_over_to_hold_and_plan_retries_once_something_changed():
    """A planner that cannot clear the box: PLAN finds no plan and holds still; HOLD decides the
    following steps. Every retry_every steps PLAN would try afresh, but while the held arm, the
    target and the box are those of the search that failed, the search is not run again (it is
    deterministic). The step the box is seen moving, PLAN searches for the motion; the next retry,
    the box standing still where no search was made, searches again; the one after does not."""
    env = gym.make("NaoReachBox-v0")
    one = PlannerSettings(model="first_order", max_iterations=1)
    config = SCPPolicyConfig(settings=one, replan_settings=one, max_ik_solutions=1, roadmap_nodes=0, via_plans=0, rrt_samples=0,
                             retry_every=4)
    policy = SCPPolicy(env, config)
    box = {"center": list(hand_position(0.5 * (Q0 + Q1))), "half_extents": [0.02, 0.02, 0.02]}
    obs, _ = env.reset(options={"start": Q0, "goal": hand_position(Q1), "obstacles": [box]})
    slot = slice(policy.layout.boxes.start, policy.layout.boxes.start + 3)  # the box's centre
    state, plans = None, []
    for k in range(18):
        seen = {key: value.copy() for key, value in obs.items()}
        if k >= 10:  # the box as seen moves 5 mm at step 10 and stays there
            seen["observation"][slot] += np.array([0.0, 0.0, 0.005], dtype=np.float32)
        action, state = policy.predict(seen, state, episode_start=np.array([k == 0]))
        st = state[0]
        assert np.all(action == 0.0) and st.holding and st.plan_rad is None
        assert st.stage is (Stage.PLAN if k == 0 else Stage.HOLD), (k, st.stage)
        plans.append(st.n_plans)
        obs, *_ = env.step(action)
    env.close()
    assert state[0].reason.startswith("no safe plan") and state[0].reason.endswith("holding still")
    # Planner calls at the first step, at the step the box moved (10) and at the retry after it
    # (12); none at the retries of steps 4, 8 and 16, and none between.
    grew = [k for k in range(1, 18) if plans[k] > plans[k - 1]]
    assert plans[0] > 0 and grew == [10, 12], plans
    assert state[0].last_status == "no plan from here, and nothing has changed since the search"


def test_check_keeps_the_plan_and_hands_a_box_on_it_over_to_replan():
    """A box moved clear of the plan: CHECK keeps it. A box moved onto its next knots: CHECK hands
    over to REPLAN, and a later stage (REPLAN, RETREAT or HOLD) decides."""
    env = gym.make("NaoReachMovingBox-v0")
    far = {"center": [0.02, -0.3, -0.2], "half_extents": [0.02, 0.02, 0.02]}
    obs, _ = env.reset(options={"start": Q0, "goal": hand_position(Q1), "obstacles": [far],
                                "motion": [{"velocity_m_s": [0.0, 0.0, 0.01], "amplitude_m": 0.01}]})
    env.close()
    policy = SCPPolicy(env, SCPPolicyConfig(replan_on_motion=False))  # CHECK alone: no fresh plan for the motion
    _, (st,) = policy.predict(obs, None, episode_start=np.array([True]))
    assert st.stage is Stage.PLAN
    slot = slice(policy.layout.boxes.start, policy.layout.boxes.start + 3)  # the first box's centre
    clear = {k: v.copy() for k, v in obs.items()}
    clear["observation"][slot] += np.array([0.0, 0.0, -0.01], dtype=np.float32)
    _, (st,) = policy.predict(clear, (st,))
    assert (st.stage, st.reason) == (Stage.CHECK, "box moved; the plan is still clear")
    onto = {k: v.copy() for k, v in obs.items()}
    onto["observation"][slot] = hand_position(st.plan_rad[st.index + 3]).astype(np.float32)
    st.last_boxes = policy._parse(onto["observation"])[1]  # it came to rest there (no motion to predict)
    _, (st,) = policy.predict(onto, (st,))
    assert st.stage in (Stage.REPLAN, Stage.RETREAT, Stage.HOLD), st.stage


def _policy_and_a_box_by_the_hand(env_id: str, dx_m: float):
    """A default policy for ``env_id``, the arm at Q0, its hand, and a 4 cm box ``dx_m`` along x
    from the hand (one row of ``Box.as_array``)."""
    env = gym.make(env_id)
    policy = SCPPolicy(env)
    env.close()
    hand = hand_position(Q0)
    return policy, Q0.copy(), hand, np.array([[hand[0] + dx_m, hand[1], hand[2], 0.02, 0.02, 0.02]])


def test_clearance_ahead_sees_a_box_coming_at_a_still_arm():
    """The look-ahead clearance of a still arm: the clearance now for a box that stays where it
    is, less for one moving at it (by about its travel over the look_ahead_knots steps)."""
    policy, q, hand, box = _policy_and_a_box_by_the_hand("NaoReachBox-v0", 0.06)
    still = np.repeat(q[None], 2, axis=0)
    now = float(arm_box_clearance(q, box[0, :3], box[0, 3:])[0])
    static = Observed(q, hand, box, np.zeros((1, 3)))
    np.testing.assert_allclose(policy._clearance_ahead(still, static), now, atol=1e-12)
    coming = Observed(q, hand, box, np.array([[-0.05, 0.0, 0.0]]))  # 5 cm/s at the hand
    travel_m = 0.05 * policy.config.look_ahead_knots * policy.control_dt_s
    ahead = policy._clearance_ahead(still, coming)
    assert now - travel_m - 1e-3 <= ahead <= now - 0.5 * travel_m, (now, ahead, travel_m)
    leaving = Observed(q, hand, box, np.array([[0.05, 0.0, 0.0]]))
    np.testing.assert_allclose(policy._clearance_ahead(still, leaving), now, atol=1e-12)


def test_with_failing_replans_the_policy_retreats_from_a_moving_box_and_does_not_collide():
    """Seeds 100,031 and 100,148 of NaoReachMovingBox-v0: the box moves onto the plan early on.
    The replans here cannot succeed (one solver iteration: every replan ends in a numerical
    failure), so once the rest of the plan is no longer clear of the box only a retreat is left.
    The policy must go back towards the start and not collide (``_episode`` fails on a
    collision). Without the look-ahead of the box's motion it held still there, and the box ran
    into the wrist in both scenarios."""
    bad = PlannerSettings(model="first_order", trust_region="adaptive", max_iterations=2,
                          check_between_knots=False, solver_max_iter=1)
    env = gym.make("NaoReachMovingBox-v0")
    # The first plan is made before the box's motion is seen, and is not made again once it is.
    policy = SCPPolicy(env, SCPPolicyConfig(replan_settings=bad, replan_on_motion=False))
    for seed in (100_031, 100_148):
        steps = _episode_with_q(env, policy, seed=seed)
        start = steps[0][3]
        reasons = [r for _, r, _, _ in steps]
        assert not any(r.startswith("replanned") for r in reasons), sorted(set(reasons))  # no replan succeeded
        first = next(k for k, (stage, *_) in enumerate(steps) if stage is Stage.RETREAT)
        assert "retreating along the path travelled" in reasons[first]
        # The retreat takes the arm most of the way back to where it started, within 30 steps
        # (a retreat first brakes, at 1 rad/s a step: 5 steps from seed 100,148's 4.6 rad/s, and
        # tracking slows each joint before it turns: that seed gets there in 24).
        away = [float(np.abs(q - start).max()) for *_, q in steps]
        assert min(away[first:first + 30]) < 0.3 * away[first], (seed, away[first:first + 30])
    env.close()


def _held_search(config: SCPPolicyConfig, seed: int, reason: str) -> tuple[list[int], int, PolicyState]:
    """The first-plan search of seed ``seed`` under ``config``'s bound: the solves of each decision
    until one follows a plan, how many held decisions paused inside a planner call, and the final
    state. Every decision before the plan holds the arm still, ``reason`` in its reason."""
    env = gym.make("NaoReachBox-v0")
    policy = SCPPolicy(env, config)
    obs, _ = env.reset(seed=seed)
    state, per_decision, inside = None, [], 0
    for k in range(400):
        action, state = policy.predict(obs, state, episode_start=np.array([k == 0]))
        st = state[0]
        per_decision.append(st.n_solves - sum(per_decision))
        if st.plan_rad is not None:
            break
        assert not np.any(action) and reason in st.reason, st.reason
        inside += st.search.pending is not None  # paused inside a planner call
        obs, *_ = env.step(action)
    env.close()
    return per_decision, inside, st


def test_a_planning_deadline_resumes_the_search_and_finds_the_untimed_plan():
    """Seed 100,013 needs several planner calls for its first plan (the lines fail, a via path
    does). With a deadline too short for more than one piece of work per decision, the arm holds
    still while the search goes on: one subproblem solve a decision (each planner call paused
    between its solves), or one piece of the search for paths (a roadmap search, a candidate's
    via paths). It then follows the very plan the untimed search finds at once, with the same
    planner calls and the same solves."""
    env = gym.make("NaoReachBox-v0")
    untimed = SCPPolicy(env)
    obs, _ = env.reset(seed=100_013)
    _, state = untimed.predict(obs)
    first = state[0].plan_rad.copy()
    calls, solves = state[0].n_plans, state[0].n_solves
    assert calls >= 3 and solves > calls and state[0].stage is Stage.PLAN
    records = [(a.tier, a.source, a.status, a.taken) for a in state[0].attempts]

    env.close()
    per_decision, inside, st = _held_search(SCPPolicyConfig(planning_deadline_s=1e-9), 100_013,
                                            "planning deadline of 1e-09 s")
    assert max(per_decision) == 1 and st.n_solves == solves and st.n_plans == calls
    assert per_decision.count(0) >= 2  # pieces of the search for paths, decisions of their own
    assert inside == solves - calls  # every planner call paused between each two of its solves
    assert [(a.tier, a.source, a.status, a.taken) for a in st.attempts] == records
    np.testing.assert_array_equal(st.plan_rad, first)
    assert st.search is None


def test_a_planning_budget_makes_as_many_solves_a_decision_and_finds_the_untimed_plan():
    """``planning_budget_solves=3`` on seed 100,013: every decision of the search but its last
    makes exactly three subproblem solves, on any machine, and the plan is the untimed one."""
    env = gym.make("NaoReachBox-v0")
    obs, _ = env.reset(seed=100_013)
    _, state = SCPPolicy(env).predict(obs)
    first, solves, calls = state[0].plan_rad.copy(), state[0].n_solves, state[0].n_plans
    records = [(a.tier, a.source, a.status, a.taken) for a in state[0].attempts]
    env.close()
    per_decision, _, st = _held_search(SCPPolicyConfig(planning_budget_solves=3), 100_013, "planning budget of 3 solves")
    assert len(per_decision) == -(-solves // 3) and set(per_decision[:-1]) == {3}
    assert st.n_solves == solves and st.n_plans == calls
    assert [(a.tier, a.source, a.status, a.taken) for a in st.attempts] == records
    np.testing.assert_array_equal(st.plan_rad, first)


def test_a_search_whose_planner_call_raises_is_dropped_and_begun_afresh(monkeypatch):
    """Under a deadline, an exception inside a paused planner call goes up to the caller, and the
    search is dropped, not left paused on a call that can never go on: the next retry of the held
    arm (every step here) begins it afresh, and finds the untimed plan (from where the arm is)."""
    env = gym.make("NaoReachBox-v0")
    obs, _ = env.reset(seed=100_013)
    _, state = SCPPolicy(env).predict(obs)
    first = state[0].plan_rad.copy()
    policy = SCPPolicy(env, SCPPolicyConfig(planning_deadline_s=1e-9, retry_every=1))
    plan_steps, raised = policy.planner.plan_steps, []

    def failing_once(*args, **kwargs):
        steps = plan_steps(*args, **kwargs)
        try:
            first_pause = next(steps)
        except StopIteration as stop:  # a call of one solve
            return stop.value
        yield first_pause
        if not raised:
            raised.append(1)
            raise RuntimeError("a solver failed")
        return (yield from steps)

    monkeypatch.setattr(policy.planner, "plan_steps", failing_once)
    obs, _ = env.reset(seed=100_013)
    state = None
    for k in range(400):
        try:
            action, state = policy.predict(obs, state, episode_start=np.array([k == 0]))
        except RuntimeError:
            assert state[0].search is None and len(raised) == 1
            continue
        if state[0].plan_rad is not None:
            break
        obs, *_ = env.step(action)
    env.close()
    assert raised and state[0].plan_rad is not None
    # Begun afresh from where the held arm is now (it drifts by about 1e-6 rad): the same plan
    # but for that.
    assert state[0].plan_rad.shape == first.shape
    np.testing.assert_allclose(state[0].plan_rad, first, atol=1e-3)


def test_a_search_among_moving_boxes_is_resumed_while_they_stay_near_where_it_planned_them():
    """Moving-box seed 100,044 needs more than a hundred solves for its first plan. Under a budget
    of 10 solves a decision, the search goes on over many decisions while the box moves on (it
    is resumed while the box is within ``SEARCH_MOVED_TOL_M`` of where it planned it), and the
    plan it finds, checked against where the box goes from then on, reaches the target without a
    collision. Begun afresh at each retry instead, no search gets past its first ten solves and
    the episode times out (checked with the tolerance at 0)."""
    import scp_baseline.policy_state as policy_state

    def episode() -> tuple[dict, int, int]:
        env = gym.make("NaoReachMovingBox-v0")
        policy = SCPPolicy(env, SCPPolicyConfig(planning_budget_solves=10))
        obs, _ = env.reset(seed=100_044)
        state, searches, done, k = None, [], False, 0
        while not done:
            action, state = policy.predict(obs, state, episode_start=np.array([k == 0]))
            searches.append(state[0].search)
            obs, _, terminated, truncated, info = env.step(action)
            done, k = terminated or truncated, k + 1
        env.close()
        most = max(s.solves for s in searches if s is not None)  # the solves of one search
        return info, k, most

    info, steps, most = episode()
    assert info["is_success"] and not info["collision"] and steps < 100
    assert most >= 50  # one search, resumed over five decisions and more
    original = policy_state.SEARCH_MOVED_TOL_M
    try:
        policy_state.SEARCH_MOVED_TOL_M = 0.0
        info, steps, most = episode()
    finally:
        policy_state.SEARCH_MOVED_TOL_M = original
    assert not info["is_success"] and steps == 100 and most == 10


def test_a_bad_planning_deadline_is_refused():
    for bad in (0, -0.1, float("nan"), float("inf"), True, "0.3"):
        with pytest.raises(ValueError, match=r"planning_deadline_s="):
            SCPPolicyConfig(planning_deadline_s=bad)
    for bad in (0, -1, 2.5, True, "3"):
        with pytest.raises(ValueError, match=r"planning_budget_solves="):
            SCPPolicyConfig(planning_budget_solves=bad)


def test_a_moving_arm_brakes_at_the_command_acceleration_limit_before_it_can_retreat():
    """``_braking`` is where the arm goes if told to stop now: each joint slows by the env's
    acceleration limit of the command per step, to rest. While a box moves, CHECK and REPLAN keep
    a plan only if that stop keeps clear of the box moving on (``_can_brake``)."""
    from nao_reach_env.controller import ServoLimits

    env = gym.make("NaoReachMovingBox-v0")
    policy = SCPPolicy(env)
    env.close()
    dt = policy.control_dt_s
    accel = ServoLimits().max_acceleration_rad_s2
    q = np.array([0.3, -0.6, 0.4, 0.9])
    hand = hand_position(q)
    no_box = (np.zeros((0, 6)), np.zeros((0, 3)))
    assert policy._braking(Observed(q, hand, *no_box, np.zeros(4))).shape == (0, 4)
    qd = np.array([3.0, -1.0, 0.0, 0.5])
    brake = policy._braking(Observed(q, hand, *no_box, qd))
    assert len(brake) == int(np.ceil(3.0 / (accel * dt) - 1e-9))
    speeds = np.diff(np.vstack([q, brake]), axis=0) / dt  # each step's mean speed
    np.testing.assert_allclose(speeds[0], np.sign(qd) * (np.abs(qd) + np.maximum(np.abs(qd) - accel * dt, 0.0)) / 2,
                               atol=1e-9)
    assert np.all(np.abs(np.diff(speeds, axis=0)) <= accel * dt + 1e-9) and np.all(np.abs(speeds[-1]) <= 0.5 * accel * dt + 1e-9)
    # Each joint goes on the way it moves, at least v^2 / (2 a) (it slows by a dt a step), and
    # no more than half a step at v further.
    travel = (brake[-1] - q) * np.sign(qd)
    assert np.all(travel >= qd ** 2 / (2 * accel) - 1e-12) and np.all(travel <= qd ** 2 / (2 * accel) + np.abs(qd) * dt / 2)
    # A box beside where the braking hand comes to rest, creeping on: an arm at rest keeps clear of
    # it, an arm braking from these speeds does not.
    rest_hand = hand_position(brake[-1])
    ahead = (rest_hand - hand) / np.linalg.norm(rest_hand - hand)  # the way the hand goes (1.7 cm)
    box = np.array([[*(rest_hand + 0.045 * ahead), 0.01, 0.01, 0.01]])
    creeping = -1e-3 * ahead[None]
    margin = policy.config.collision_margin_m + policy.config.brake_allowance_m
    assert arm_box_clearance(q, box[0, :3], box[0, 3:])[0] > margin
    assert arm_box_clearance(brake[-1], box[0, :3], box[0, 3:])[0] < margin
    assert policy._can_brake(Observed(q, hand, box, creeping, np.zeros(4)))
    assert not policy._can_brake(Observed(q, hand, box, creeping, qd))
    assert policy._can_brake(Observed(q, hand, box, np.zeros((1, 3)), qd))  # boxes that stay: nothing to add


def test_escape_moves_the_arm_away_from_a_box_between_it_and_the_start():
    """The last way out of RETREAT: steps along the joint-space direction that gains the capsules'
    clearance from where the boxes will be, at the step limit, then held."""
    env = gym.make("NaoReachMovingBox-v0")
    policy = SCPPolicy(env)
    env.close()
    q = np.array([0.3, -0.6, 0.4, 0.9])
    hand = hand_position(q)
    box = np.array([[*(hand + np.array([0.0, -0.05, 0.0])), 0.01, 0.01, 0.01]])
    coming = np.array([[0.0, 0.02, 0.0]])  # 2 cm/s at the hand
    now = Observed(q, hand, box, coming, np.zeros(4))
    fast = policy.retreat_step_rad
    path = policy._escape(now, fast, q)
    assert path.shape == (7, 4) and np.all(path[0] == q) and np.all(path[-1] == path[-2])
    assert np.all(np.abs(np.diff(path, axis=0)) <= fast + 1e-12)
    assert np.isclose(np.max(np.abs(path[1] - q) / fast), 1.0)  # the fastest joint at its step limit
    later = box[0, :3] + coming[0] * policy.config.look_ahead_knots * policy.control_dt_s
    gained = arm_box_clearance(path, later, box[0, 3:])
    assert np.all(np.diff(gained[:-1]) > 0), gained
    assert policy._escape(Observed(q, hand, np.zeros((0, 6)), np.zeros((0, 3))), fast, q) is None


def test_the_plan_check_sees_a_moving_box_where_it_will_be():
    """``_safe`` with the boxes' velocity: a still arm beside a box's path is clear of it now but
    not once the box arrives; a box that has already moved on from where the arm will pass keeps
    clear of a path that the check against the box now rejects."""
    env = gym.make("NaoReachBox-v0")
    policy = SCPPolicy(env)
    env.close()
    q = Q0.copy()
    hand = hand_position(q)
    still = np.repeat(q[None], 11, axis=0)  # 10 steps at rest
    box = np.array([[hand[0] + 0.08, hand[1], hand[2], 0.02, 0.02, 0.02]])
    coming = np.array([[-0.3, 0.0, 0.0]])  # 6 mm a step towards the hand
    assert policy._safe(still, box)
    assert not policy._safe(still, box, motion=Forecast(coming))
    there = hand_position(Q1)
    on_it = np.array([[there[0], there[1], there[2], 0.02, 0.02, 0.02]])  # where the hand will be
    leaving = np.array([[0.0, 0.0, 0.5]])  # 1 cm a step up, away
    path = np.vstack([np.linspace(q, Q1, 11), np.repeat(Q1[None], 5, axis=0)])  # there in 10 steps
    assert not policy._safe(path, on_it)
    assert policy._safe(path, on_it, motion=Forecast(leaving))


@pytest.mark.parametrize("again", [True, False])
def test_a_box_first_seen_moving_gets_a_fresh_plan_once(again):
    """The first decision cannot see the box's motion; the next one sees it and plans afresh for
    where the box is going (``replan_on_motion``), once; without it the plan goes on."""
    env = gym.make("NaoReachMovingBox-v0")
    box = {"center": [0.02, -0.3, -0.2], "half_extents": [0.02, 0.02, 0.02]}
    policy = SCPPolicy(env, SCPPolicyConfig(replan_on_motion=again))
    steps = _episode(env, policy, options={"start": Q0, "goal": hand_position(Q1), "obstacles": [box],
                                           "motion": [{"velocity_m_s": [0.0, 0.0, 0.05], "amplitude_m": 0.02}]})
    env.close()
    fresh = [k for k, (stage, reason, _) in enumerate(steps) if reason == "planned again for the boxes' motion"
             and stage is Stage.PLAN]
    assert steps[0][:2] == (Stage.PLAN, "planned")
    assert fresh == ([1] if again else []), fresh


@pytest.mark.parametrize("phase_m", [0.004, 0.002, 0.001])
def test_a_box_going_to_and_fro_is_forecast_between_its_turning_points(phase_m):
    """``_turning_points`` finds a box's two turning points from its observed motion (within one
    step's travel of the true ends) and its speed (the greatest seen: a step with a turn in it
    shows less), and ``_predicted`` then forecasts the box bouncing between them as the env moves
    it (`nao_reach_env.motion.box_center_at`); at constant velocity it would fly off. The phases
    put the turns at a step (0.004), and part-way (0.002) and half-way (0.001) through one."""
    from nao_reach_env.box import Box
    from nao_reach_env.motion import BoxMotion, box_center_at
    from scp_baseline.policy import PolicyState

    env = gym.make("NaoReachMovingBox-v0")
    policy = SCPPolicy(env)
    env.close()
    dt = policy.control_dt_s
    box = Box((0.15, -0.1, 0.05), (0.02, 0.02, 0.02))
    direction = np.array([0.6, -0.8, 0.0])
    speed = 0.06
    motion = BoxMotion(tuple(direction), speed, 0.01, phase_m)
    st, ends, k = PolicyState(), None, 0
    while ends is None or not np.isfinite(ends).all():
        assert k < 30, "two turning points within 30 steps of a 1 cm amplitude at 6 cm/s"
        center = box_center_at(box, motion, k * dt)
        velocity = np.zeros((1, 3)) if k == 0 else (center - st.last_boxes[0, :3])[None] / dt
        ends, speeds = policy._turning_points(velocity, st)
        st.last_boxes = np.concatenate([center, box.half_extents])[None]
        k += 1
    true_ends = np.array([box.center - 0.01 * direction, box.center + 0.01 * direction])
    found = ends[0] if np.linalg.norm(ends[0, 0] - true_ends[0]) < np.linalg.norm(ends[0, 0] - true_ends[1]) \
        else ends[0, ::-1]
    np.testing.assert_allclose(found, true_ends, atol=speed * dt + 1e-9)
    np.testing.assert_allclose(speeds, [speed], rtol=1e-9)
    now = st.last_boxes
    steps = np.arange(60)
    truth = np.array([box_center_at(box, motion, (k - 1 + j) * dt) for j in steps])
    forecast = policy._predicted(now, Forecast(velocity, ends, speeds), steps)[:, 0]
    assert np.abs(forecast - truth).max() <= 2 * speed * dt, np.abs(forecast - truth).max()
    exact = policy._predicted(now, Forecast(velocity, true_ends[None], speeds), steps)[:, 0]
    if phase_m == 0.004:  # the last step had no turn in it: from the true ends, the env's motion itself
        np.testing.assert_allclose(exact, truth, atol=1e-9)
    straight = policy._predicted(now, Forecast(velocity), steps)[:, 0]
    assert np.abs(straight - truth).max() > 2 * (2 * speed * dt)


def test_first_plan_attempts_come_in_the_documented_order():
    """The first and fallback tiers' lines to the nearest IK solution (then their roadmap paths),
    then their other lines (then their via and RRT-Connect paths), then the first tier's face
    hints; then the tight tier's lines, paths and face hints; then every tier's lines again with
    rounded margins, each checked with the full tracking allowance. (No roadmap, via or RRT-Connect paths here, so the order is the lines'
    and the hints'.)"""
    from scp_baseline.arm import face_hint_starts
    from scp_baseline.policy import PolicyState

    env = gym.make("NaoReachBox-v0")
    policy = SCPPolicy(env, SCPPolicyConfig(roadmap_nodes=0, via_plans=0, rrt_samples=0))
    obs, _ = env.reset(seed=100_000)
    env.close()
    q, boxes = policy._parse(obs["observation"])
    attempts = list(policy._plan_attempts(q, obs["desired_goal"], boxes, PolicyState()))
    tier = {id(policy.margins): "first", id(policy.fallback_margins): "fallback", id(policy.tight_margins): "tight"}
    seen = [(tier[id(a.margins)], a.source, a.problem.rounded_obstacles) for a in attempts]
    n = policy.config.max_ik_solutions
    lines = lambda name, rounded=False: [(name, "line", rounded)] * n  # noqa: E731
    # The attempts of a multistart: faces chosen freely, then each face of each box (not the torso's).
    m = len(face_hint_starts(next(a for a in attempts if a.source == "faces").problem, hinted=len(boxes)))
    assert m == 1 + 6 * len(boxes)
    nearest = [("first", "line", False), ("fallback", "line", False)]  # the cheap pass
    others = [(tier, "line", False) for tier in ("first", "fallback") for _ in range(n - 1)]  # the searches
    assert seen == (nearest + others + [("first", "faces", False)] * m + lines("tight")
                    + [("tight", "faces", False)] * m
                    + lines("first", True) + lines("fallback", True) + lines("tight", True))
    faces = [a for a in attempts if a.source == "faces"]
    # A multistart of the first and of the tight tier, one attempt per face hint, sharing one key.
    assert [a.how[2] for a in faces] == (face_hint_starts(faces[0].problem, hinted=len(boxes))
                                         + face_hint_starts(faces[m].problem, hinted=len(boxes)))
    assert all(h is None or h[-1] is None for h in (a.how[2] for a in faces))  # none on the torso
    assert len({a.how[1] for a in faces[:m]}) == len({a.how[1] for a in faces[m:]}) == 1
    assert faces[0].how[1] != faces[m].how[1]
    full = policy.config.tracking_allowance_m
    assert all(a.allowance_m == full for a in attempts if a.problem.rounded_obstacles)
    assert {a.allowance_m for a in attempts if a.margins is policy.tight_margins and not a.problem.rounded_obstacles} \
        == {policy.config.tight_tracking_allowance_m}
    without = SCPPolicy(env, SCPPolicyConfig(roadmap_nodes=0, via_plans=0, rrt_samples=0, rounded_tiers=False))
    assert len(list(without._plan_attempts(q, obs["desired_goal"], boxes, PolicyState()))) == 3 * n + 2 * m


def test_a_first_plan_search_skips_an_attempt_that_already_failed_and_finds_the_same_plan(monkeypatch):
    """Two boxes, seed 100,008: the first tier's lines never reach a feasible iterate, and its
    multistart's unhinted start is the same problem and guess as the first line. The search skips
    it (``failed``): one planner call fewer, no call repeated, and the plan the search without the
    skip finds. (Without the roadmap and the searches for paths, which would find a plan before
    the multistart.)"""
    import scp_baseline.policy as policy_module

    env = gym.make("NaoReachBox-v0", n_obstacles=2)
    policy = SCPPolicy(env, SCPPolicyConfig(roadmap_nodes=0, via_plans=0, rrt_samples=0))
    calls = []
    plan_steps = policy.planner.plan_steps

    def counted(problem, guess=None, face_hints=None, accept=None):
        calls.append(policy_module._attempt_key(problem, guess, face_hints))
        return plan_steps(problem, guess, face_hints=face_hints, accept=accept)

    monkeypatch.setattr(policy.planner, "plan_steps", counted)
    runs = []
    for skip in (True, False):
        if not skip:  # every attempt its own key: nothing is ever skipped
            monkeypatch.setattr(policy_module, "_attempt_key", lambda *attempt: object())
        calls.clear()
        obs, _ = env.reset(seed=100_008)
        _, (st,) = policy.predict(obs)
        runs.append((st.plan_rad, st.n_plans, list(calls)))
    env.close()
    (with_skip, n_with, keys), (without, n_without, _) = runs
    assert with_skip is not None and np.array_equal(with_skip, without)
    assert n_with == len(keys) == n_without - 1
    assert len(set(keys)) == len(keys)  # no attempt made twice


def test_tracking_brakes_before_the_knot_where_the_plan_stops_a_joint():
    """The env lowers a joint's commanded speed by at most its acceleration limit per step, so an
    arm sent at speed to the knot where its plan stops overshoots it; with ``brake_before_turns``
    TRACK slows each joint in time (``_braked``), on the real physics. Joints at rest, and moves
    against a joint's direction of travel, are left as they are."""
    from nao_reach_env.robot_spec import MAX_SPEED_RAD_S
    from scp_baseline.policy import Plan, PolicyState
    options = {"start": [0.3, -0.3, -1.0, 0.5], "goal": [0.15, -0.1, 0.05],
               "obstacles": [{"center": [0.5, -0.5, 0.5], "half_extents": [0.01, 0.01, 0.01]}]}
    overshoot = {}
    for brake in (False, True):
        env = gym.make("NaoReachBox-v0")
        obs, _ = env.reset(options=options)
        policy = SCPPolicy(env, config=SCPPolicyConfig(brake_before_turns=brake))
        q0, _, boxes = policy._parse_all(obs["observation"])
        step = np.array([0.0, 0.0, 0.8 * MAX_SPEED_RAD_S[2] * policy.control_dt_s, 0.0])  # elbow yaw
        knots = np.vstack([q0 + step * min(k, 12) for k in range(40)])  # 12 steps on, then stop
        st = PolicyState()
        st.plan = Plan(knots_rad=knots, boxes=boxes)
        path = []
        for _ in range(38):
            q, qd, b = policy._parse_all(obs["observation"])
            decision = policy._go(Observed(q, obs["desired_goal"], b, np.zeros((len(b), 3)), qd), st, Stage.TRACK, "")
            obs, _, terminated, truncated, info = env.step(decision.action)
            assert not (terminated or truncated)
            path.append(float(obs["observation"][2]))
        env.close()
        overshoot[brake] = max(path) - knots[-1, 2]
        assert abs(path[-1] - knots[-1, 2]) < 2e-3  # both arrive
    assert overshoot[False] > 0.02 and overshoot[True] < 0.005, overshoot
    # The bound itself: a joint moving on towards the knot where the plan stops it, with room r
    # left, steps at most v dt with v^2 / 2a + v dt / 2 = r; the others keep their moves.
    from scp_baseline.policy import _BRAKE_RAD_S2
    dt = policy.control_dt_s
    q = np.array([0.0, 0.0, 0.0, 0.0])
    knots = np.array([[0.02, 0.05, -0.05, 0.0], [0.04, 0.1, -0.1, 0.0], [0.04, 0.2, -0.1, 0.0]])
    plan = Plan(knots_rad=knots, boxes=np.zeros((0, 6)))
    qd = np.array([4.0, 4.0, 4.0, 0.0])  # joint 2 moves against its plan, joint 3 is at rest
    move = np.array([0.05, 0.05, -0.05, 0.01])
    got = policy._braked(move, plan, Observed(q, np.zeros(3), np.zeros((0, 6)), np.zeros((0, 3)), qd))
    room = 0.04  # joint 0 stops at the second knot; joint 1 goes on to 0.2
    v = -0.5 * _BRAKE_RAD_S2 * dt + np.sqrt((0.5 * _BRAKE_RAD_S2 * dt) ** 2 + 2 * _BRAKE_RAD_S2 * room)
    assert got[0] == pytest.approx(min(0.05, v * dt)) and got[0] < 0.05
    v1 = -0.5 * _BRAKE_RAD_S2 * dt + np.sqrt((0.5 * _BRAKE_RAD_S2 * dt) ** 2 + 2 * _BRAKE_RAD_S2 * 0.2)
    assert got[1] == pytest.approx(min(0.05, v1 * dt))
    assert got[2] == -0.05 and got[3] == 0.01


def test_a_retreat_brakes_first_only_an_arm_that_must_turn_back():
    """A retreat goes back along the path travelled from where the arm stops if it brakes now
    (``_braking``): an arm moving away from the start must stop before it can turn. An arm whose
    moving joints already go towards the start (a retreat begun again as the box comes on) goes
    straight on back (``coast_only_to_turn``): braking it first would let the box catch up."""
    from scp_baseline.policy import PolicyState
    env = gym.make("NaoReachMovingBox-v0")
    policies = {flag: SCPPolicy(env, SCPPolicyConfig(coast_only_to_turn=flag)) for flag in (True, False)}
    env.close()
    start = np.array([0.3, -0.6, 0.4, 0.9])
    q = start + np.array([0.4, 0.0, -0.3, 0.1])
    st = PolicyState()
    st.visited = [start + a * (q - start) for a in np.linspace(0.0, 1.0, 9)]
    far = np.array([[0.5, -0.5, 0.5, 0.01, 0.01, 0.01]])
    paths = {}
    for name, qd in (("toward", -2.0 * np.sign(q - start)), ("away", 2.0 * np.sign(q - start))):
        now = Observed(q, hand_position(q), far, np.zeros((1, 3)), qd)
        coast = policies[True]._braking(now)
        for flag, policy in policies.items():
            path, _, way = policy._retreat_path(now, st)
            assert way == "along the path travelled"
            paths[name, flag] = path
        # Away from the start: both brake first (the first knots are the braking's).
        if name == "away":
            np.testing.assert_allclose(paths[name, True][1:1 + len(coast)], coast)
            np.testing.assert_array_equal(paths[name, True], paths[name, False])
    arrive = {flag: int(np.argmax(np.all(np.abs(paths["toward", flag] - start) < 1e-9, axis=1))) for flag in (True, False)}
    assert 0 < arrive[True] < arrive[False], arrive  # on its way back, it gets there sooner unbraked


def test_a_still_arm_with_no_way_back_moves_out_of_the_way_of_a_box_coming_at_it():
    """HOLD taking over with no way back (``_hold``, the arm not yet held), a box coming at the
    still hand at 0.2 m/s from 3 cm: it commands the way out (``_evade_path``), one of the
    candidate moves at the retreat speed, whose clearance from the box over the look-ahead beats
    holding still's by more than 1 mm and which keeps clear of the torso. A box moving away, or
    one that stays, leaves the arm held still; so does ``evade=False``."""
    policy, q, hand, box = _policy_and_a_box_by_the_hand("NaoReachMovingBox-v0", 0.05)
    coming = Observed(q, hand, box, np.array([[-0.2, 0.0, 0.0]]), qd_rad_s=np.zeros(4))
    hold = policy._clearance_ahead(policy._hold_path(coming), coming)
    way = policy._evade_path(coming, policy._hold_path(coming))
    assert way is not None
    speed = policy.config.retreat_speed_fraction * MAX_SPEED_RAD_S
    assert np.allclose(np.abs(way), speed * np.abs(np.sign(way))), way
    decision = policy._hold(coming, PolicyState())
    assert decision.stage is Stage.HOLD and decision.reason.endswith("moving out of its way")
    np.testing.assert_array_equal(decision.action, np.clip(way / policy.speed_scale, -1, 1).astype(np.float32))
    # Where the arm goes at that command (the env's acceleration limit from rest): clearer.
    dt, accel = policy.control_dt_s, ServoLimits().max_acceleration_rad_s2
    v, path, qk = np.zeros(4), [q], q.copy()
    for _ in range(policy.config.look_ahead_knots):
        v_next = v + np.clip(way - v, -accel * dt, accel * dt)
        qk = np.clip(qk + 0.5 * (v + v_next) * dt, LOWER_RAD, UPPER_RAD)
        v = v_next
        path.append(qk)
    path = np.array(path)
    assert policy._clearance_ahead(path, coming) > hold + 1e-3
    assert policy._safe(path, np.zeros((0, 6)))
    for velocity in ([[0.2, 0.0, 0.0]], np.zeros((1, 3))):  # leaving, staying
        other = Observed(q, hand, box, np.array(velocity), qd_rad_s=np.zeros(4))
        decision = policy._hold(other, PolicyState())
        assert not np.any(decision.action) and decision.reason.endswith("holding still"), decision
    env = gym.make("NaoReachMovingBox-v0")
    still = SCPPolicy(env, SCPPolicyConfig(evade=False))
    env.close()
    decision = still._hold(coming, PolicyState())
    assert not np.any(decision.action) and decision.reason.endswith("holding still"), decision


def test_seed_100214_the_arm_moves_out_of_the_way_of_the_box_and_does_not_collide():
    """Seed 100,214 of NaoReachMovingBox-v0: while a box comes at the arm and no way back is safe,
    the arm moves out of its way rather than hold still in it (holding still there, the box hit
    the upper arm, step 18, before ``evade``), and ``_episode`` fails on a collision."""
    env = gym.make("NaoReachMovingBox-v0")
    steps = _episode(env, SCPPolicy(env), seed=100_214)
    env.close()
    evading = [moved for _, reason, moved in steps if reason.endswith("moving out of its way")]
    assert evading and all(evading), evading  # it moves, and a still decision does not say it evades


def test_seeds_100214_and_100283_retreats_keep_the_retreat_allowance_and_do_not_collide():
    """Seeds 100,214 and 100,283 of NaoReachMovingBox-v0: the arm retreats from the box. With
    a first version of the clearance rows between knots, retreats forecast to keep only 1-3 mm beyond the collision
    margin (more than holding still) were taken in both and met the box (the servos lag a fast
    retreat); such a retreat must keep ``retreat_allowance_m`` (3 mm) too. ``_episode`` fails
    on a collision."""
    env = gym.make("NaoReachMovingBox-v0")
    for seed in (100_214, 100_283):
        steps = _episode(env, SCPPolicy(env), seed=seed)
        assert any(stage is Stage.RETREAT for stage, _, _ in steps), seed
    env.close()


def test_under_a_deadline_a_search_made_for_moving_boxes_is_not_resumed_once_they_stand():
    """With a deadline (one planner call a decision), the box seen moving at step 10 starts a
    search for its motion; once it stands (step 11 on), that search no longer matches, and the
    retry at step 12 begins one for the box standing. Only that one, run out, is recorded as not
    to be made again; the retries after it make no planner call."""
    env = gym.make("NaoReachBox-v0")
    one = PlannerSettings(model="first_order", max_iterations=1)
    config = SCPPolicyConfig(settings=one, replan_settings=one, max_ik_solutions=1, roadmap_nodes=0, via_plans=0, rrt_samples=0,
                             retry_every=4, planning_deadline_s=1e-9)
    policy = SCPPolicy(env, config)
    box = {"center": list(hand_position(0.5 * (Q0 + Q1))), "half_extents": [0.02, 0.02, 0.02]}
    obs, _ = env.reset(options={"start": Q0, "goal": hand_position(Q1), "obstacles": [box]})
    slot = slice(policy.layout.boxes.start, policy.layout.boxes.start + 3)
    state, searches, plans = None, {}, []
    for k in range(50):
        seen = {key: value.copy() for key, value in obs.items()}
        if k >= 10:
            seen["observation"][slot] += np.array([0.0, 0.0, 0.005], dtype=np.float32)
        action, state = policy.predict(seen, state, episode_start=np.array([k == 0]))
        searches[k], plans = state[0].search, plans + [state[0].n_plans]
        obs, *_ = env.step(action)
    env.close()
    st = state[0]
    assert searches[10] is not None and searches[10].motion.moving
    assert searches[12] is not None and searches[12] is not searches[10] and not searches[12].motion.moving
    assert st.futile is not None and st.futile.q_rad is searches[12].q_rad
    ran_out = next(k for k in range(13, 50) if searches[k] is None)
    assert plans[-1] == plans[ran_out], plans  # no planner call after the static search ran out
