"""The settings of the SCP policy (``SCPPolicyConfig``) and ``override_config``, which sets their
fields from ``FIELD=VALUE`` strings (``scripts/run_scp.py --set``)."""

from __future__ import annotations

import ast
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Optional

import numpy as np

from nao_reach_env.checks import integer, real_number

from .problem import ObjectiveWeights, PlannerSettings

__all__ = ["SCPPolicyConfig", "override_config"]


@dataclass(frozen=True)
class SCPPolicyConfig:
    """Settings of the SCP policy.

    n_knots: knots per plan, one per control step (the horizon is n_knots * control period).
    planned_speed_fraction: the plan's per-knot step limit, as a fraction of the speed limits
        (below 1 so the torque- and acceleration-limited arm can follow it).
    max_planned_speed_fraction, arrival_fraction: a first plan whose straight line at the planned
        speed would not reach the goal within arrival_fraction of the horizon moves faster, up to
        this fraction of the speed limits (long moves would otherwise not fit in the horizon).
    replan_every: replan after this many steps (receding horizon); also when a box moved more
        than ``moved_tolerance_m`` since the plan was made or last checked and the plan's next
        ``replan_knots`` knots no longer keep clear of it.
    retry_every: while holding still for want of a safe plan, or retreating, plan afresh this often
        (a hold does not repeat a search that found nothing while nothing has changed since).
    planning_deadline_s: None (the default) plans each first plan to the end within one decision,
        so that episodes do not depend on the machine's speed. A number of seconds bounds the
        first-plan search of each decision: once this much time has passed it stops at the next
        point between two subproblem solves (inside a planner call too) or between two pieces of
        the search for paths (a roadmap search, the IK of the random seeds, one IK solution's ways
        round the box faces or its via paths, 25 samples of RRT-Connect), so a decision overruns it by one solve or one such
        piece, or by the IK of a new target; the arm holds still, and the next decisions resume
        the search where it stopped, while the arm, the target and the boxes stay as they were
        (standing, or moving and within ``SEARCH_MOVED_TOL_M`` of where they were). Among boxes
        that stand, the plan found is the one the untimed search finds.
    planning_budget_solves: the same bound counted in subproblem solves, not seconds: each
        decision's first-plan search pauses before its solve number ``planning_budget_solves + 1``,
        so that decisions are bounded the same way on every machine and episodes still repeat.
        It bounds the solves only: the search for paths between planner calls is not counted.
        None: no such bound. With both, the search pauses at whichever comes first.
    first_safe_plan: a first plan's SCP loop stops at its first feasible iterate whose capsules
        pass the plan check (anytime: the receding-horizon replans refine it); False: at the optimum.
    first_plan_knot_steps: a first plan is optimised with one knot every this many control steps
        (its rows at those knots), then followed at one knot per step, linearly between them; the
        capsule check is of that path. Fewer knots, smaller subproblems (2 halves the time, but the
        arm then overshoots sharper corners of its plan: kept at 1).
    catch_up_fraction: TRACK aims at the next knot once the arm is within this fraction of a
        step of the present one.
    brake_before_turns: a stage that follows a plan (``_go``: TRACK, and PLAN, CHECK, REPLAN and
        RETREAT as they start one) slows each joint in time to stop at the knot where the plan
        stops it or turns it back (the env changes a joint's commanded speed by at most its
        acceleration limit per step: from 5 rad/s a joint runs on about 0.3 rad).
    coast_only_to_turn: a retreat starts where the arm stops if it brakes now, unless each of its
        moving joints already goes towards the start (a retreat begun again): then straight on.
    retreat_speed_fraction: a retreat goes back at this fraction of the speed limits (a box may be
        coming at the arm), and its last ``retreat_brake_knots`` knots before the start at the
        planned speed.
    evade: when a box comes at the arm held still and no way back is safe, move out of its way:
        of 24 straight moves at ``retreat_speed_fraction`` of the speed limits (each joint alone,
        and all four at once), the one that keeps farthest from the boxes over the next
        ``look_ahead_knots`` steps (``_evade_path``). False: hold still.
    look_ahead_knots: a plan is taken only if its next look_ahead_knots knots keep clear of the
        boxes where they will be (the forecast of ``prediction_steps``).
    prediction_steps: where a moving box will be: it moves on at its velocity over the last step
        for this many control steps, then stays. Plans are made (the planner's rows at each knot)
        and checked (the capsules at each step) against the boxes where they will be then.
    oscillation_forecast: a box seen to turn back twice goes to and fro between the two turning
        points: it is forecast so, at its speed, over any number of steps (False: at its velocity).
    brake_allowance_m: while a box moves, CHECK and REPLAN keep a plan only if the arm, braking
        now from its present speed, would keep the collision margin plus this much from the boxes
        moving on (so that a retreat, which begins by braking, stays possible).
    retreat_allowance_m: a retreat that keeps less than the tracking allowance from the boxes
        where they will be, but more than holding still would, is taken only if it keeps the
        collision margin plus this much (the servos lag a fast retreat by a few millimetres).
    safety_margin_m: the planned points' clearance beyond their link's radius and the env's
        collision margin (per axis, as the planner's box rows are).
    fallback_safety_margin_m: if no first plan is safe, the straight-line guesses are tried once
        more with this smaller margin (the capsule check stays as strict); None: no second try.
    tight_safety_margin_m, tight_tracking_allowance_m: the last tier of first plans with square
        margins (straight lines, paths, then every way round) with these smaller margins, for targets close to a box
        (the paper's final configuration keeps the forearm 1.5 cm from it); None: no such tier.
    tight_face_hints: the tight tier ends with every way round each box (a multistart over the
        boxes' faces, as the first tier does); False: without it.
    torso_safety_margin_m: the planned points' safety margin from the torso (smaller than from
        the boxes: arms start close to it).
    tracking_allowance_m: a plan is followed only if the capsules keep the collision margin plus
        this much from every box along it (room for the arm lagging behind its plan).
    pull_weight: weight of the soft pull of the hand to the target at every knot, which makes
        the arm arrive early rather than at the horizon's end.
    pull_every: the pull is on every pull_every-th knot only (fewer rows, faster subproblems).
    replan_knots: a replan re-optimises this many knots ahead (to a knot of the previous plan,
        the rest kept), a small problem; the whole horizon is replanned only if that fails and
        the previous plan is no longer clear.
    replan_reference_weight: the l1 weight (per rad, the paper's gamma) that keeps a replan near
        the shifted previous plan, its timing included (without it the velocity objective would
        spread what is left of the motion over the whole window at every replan).
    via_plans, via_samples, via_clearance_m, via_max_knots: among the searches (after the lines
        to the other IK solutions), up to via_plans plans (per tier) start from paths through one
        or two via configurations that
        keep via_clearance_m beyond the planner's rows (searched among via_samples seeded random
        configurations and the hand beside each box face), with horizons of up to via_max_knots.
    roadmap_nodes, roadmap_neighbours: a roadmap of roadmap_nodes seeded configurations, each
        joined to its roadmap_neighbours nearest (built once per process, the arm points'
        positions computed then; 0 nodes: none). In each tier, right after the nearest IK
        solution's line, a plan starts from its shortest path that keeps the same clearance as
        the via paths, to the IK solutions of the 16 seeds (``roadmap.Roadmap.search``); among
        the searches, another from its path to the IK solutions of the random seeds too, if it
        differs.
    rrt_samples, rrt_goal_seeds: among the searches, after the roadmap, one plan (per tier)
        starts from a path that RRT-Connect grows, through rrt_samples random configurations at
        most, in the same clearance, to any of the target's IK solutions (those found from the
        IK's 16 seeds and rrt_goal_seeds random ones), its corners cut (``guesses.rrt_connect``);
        0 samples: none. It is grown only where the roadmap left the start or every goal
        unjoined: a roadmap that joins both and has no way between them leaves it little hope.
    rounded_tiers: when every tier fails, the tiers again (without the face hints) with the
        planned points keeping their margins from the boxes and the torso as Euclidean distances
        (``PlanningProblem.rounded_obstacles``), not along one axis: this opens narrow ways past
        a box's edges, but a box's edge can then come between two planned points, so these plans
        fail the capsule check more often and come last; their capsule check keeps the full
        ``tracking_allowance_m`` in every tier (with the tight tier's, a rounded plan let the
        tracking arm come within the collision margin).
    clear_between_knots: the planner's clearance rows hold on the steps between the knots too
        (``PlanningProblem.clear_between_knots``), first plans and replans alike; False: at the
        knots only, as the paper's.
    settings, replan_settings: the planner's settings for a first plan and for a warm-started replan.
        A first plan takes rows met to within 0.5 mm in all (``feasibility_tol_m``), a tenth of
        the tight tier's margin: the capsule check then decides, and the replans refine (at
        1e-5 m the loop spent half its iterations on the last 0.1 mm). The same tolerance says
        which attempts never reached a feasible iterate (``_never_feasible``). A replan is one SCP
        iteration from the plan it refines, its rows met to the same 0.5 mm: two iterations to
        1e-5 m cost a replan that failed twice the time, and a sixth of the windows failed so.
        The capsule check decides, as for a first plan. A first plan's loop gives up once its
        trust region has been cut below 3 mrad (``min_trust_radius_rad``; a step of that size
        moves the hand by a few mm at most): the attempts that get there are stuck in a local
        minimum of the penalty, a few cm short of feasible, and the next attempt is cheaper
        than the rest of their 30 iterations.
    replan_on_motion: the first decision cannot see the boxes' motion (the observation holds
        positions only); when a box is first seen moving, and when a box's two turning points
        are first known, a fresh plan is made for where the boxes are going (if that fails, the
        plan goes on, checked and replanned as before). While holding still or retreating, a
        first plan is tried then too.
    """

    n_knots: int = 50
    planned_speed_fraction: float = 0.35
    max_planned_speed_fraction: float = 0.7
    arrival_fraction: float = 0.6
    replan_every: int = 5
    retry_every: int = 25
    planning_deadline_s: Optional[float] = None
    planning_budget_solves: Optional[int] = None
    first_safe_plan: bool = True
    first_plan_knot_steps: int = 1
    retreat_speed_fraction: float = 0.7
    evade: bool = True
    retreat_brake_knots: int = 4
    look_ahead_knots: int = 15
    prediction_steps: int = 15
    brake_allowance_m: float = 0.005
    retreat_allowance_m: float = 0.003
    moved_tolerance_m: float = 0.003
    safety_margin_m: float = 0.015
    fallback_safety_margin_m: Optional[float] = 0.01
    collision_margin_m: float = 0.005
    target_tolerance_m: float = 0.004
    max_ik_solutions: int = 2
    pull_weight: float = 0.005
    pull_every: int = 5
    replan_knots: int = 15
    replan_reference_weight: float = 1.0
    catch_up_fraction: float = 1.0
    brake_before_turns: bool = True
    coast_only_to_turn: bool = True
    tracking_allowance_m: float = 0.01
    tight_safety_margin_m: Optional[float] = 0.005
    torso_safety_margin_m: float = 0.002
    tight_tracking_allowance_m: float = 0.003
    tight_face_hints: bool = True
    check_samples: int = 4
    roadmap_nodes: int = 2000
    roadmap_neighbours: int = 10
    via_plans: int = 3
    via_samples: int = 400
    via_clearance_m: float = 0.003
    via_max_knots: int = 100
    rrt_samples: int = 1500
    rrt_goal_seeds: int = 64
    rounded_tiers: bool = True
    clear_between_knots: bool = True
    settings: PlannerSettings = field(default_factory=lambda: PlannerSettings(
        model="first_order", solver="piqp", trust_region="adaptive", max_iterations=30,
        feasibility_tol_m=5e-4, min_trust_radius_rad=0.003))
    replan_settings: PlannerSettings = field(default_factory=lambda: PlannerSettings(
        model="first_order", solver="piqp", trust_region="adaptive", max_iterations=1,
        feasibility_tol_m=5e-4, check_between_knots=False))
    replan_on_motion: bool = True
    oscillation_forecast: bool = True
    weights: ObjectiveWeights = field(default_factory=lambda: ObjectiveWeights(
        l1_reference=0.0, velocity=1.0, slack_per_m=100.0))

    def __post_init__(self) -> None:
        """``ValueError`` naming the field and its value on any value of the wrong type or range."""
        n_knots = self.n_knots
        integer("n_knots", n_knots, 2)
        for name, low in (("replan_every", 1), ("retry_every", 1), ("retreat_brake_knots", 0),
                          ("look_ahead_knots", 1), ("prediction_steps", 0), ("max_ik_solutions", 1),
                          ("pull_every", 1), ("replan_knots", 3), ("check_samples", 1), ("roadmap_nodes", 0),
                          ("roadmap_neighbours", 0), ("via_plans", 0), ("via_samples", 0), ("rrt_samples", 0),
                          ("rrt_goal_seeds", 0)):
            integer(name, getattr(self, name), low)
        integer("first_plan_knot_steps", self.first_plan_knot_steps, 1, n_knots)
        integer("via_max_knots", self.via_max_knots, n_knots)
        for name in ("planned_speed_fraction", "max_planned_speed_fraction", "arrival_fraction",
                     "retreat_speed_fraction"):
            real_number(name, getattr(self, name), 0.0, 1.0, low_open=True)
        for name in ("brake_allowance_m", "retreat_allowance_m", "moved_tolerance_m", "safety_margin_m", "collision_margin_m",
                     "pull_weight", "replan_reference_weight", "catch_up_fraction", "tracking_allowance_m",
                     "torso_safety_margin_m", "tight_tracking_allowance_m", "via_clearance_m"):
            real_number(name, getattr(self, name), 0.0)
        real_number("target_tolerance_m", self.target_tolerance_m, 0.0)
        for name in ("fallback_safety_margin_m", "tight_safety_margin_m"):
            if getattr(self, name) is not None:
                real_number(name, getattr(self, name), 0.0)
        if self.planning_deadline_s is not None:
            real_number("planning_deadline_s", self.planning_deadline_s, 0.0, low_open=True)
        if self.planning_budget_solves is not None:
            integer("planning_budget_solves", self.planning_budget_solves, 1)
        for name in ("first_safe_plan", "tight_face_hints", "evade", "brake_before_turns", "coast_only_to_turn", "rounded_tiers",
                     "clear_between_knots", "replan_on_motion", "oscillation_forecast"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name}={getattr(self, name)!r} must be True or False")
        for name, kind in (("settings", PlannerSettings), ("replan_settings", PlannerSettings),
                           ("weights", ObjectiveWeights)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"{name}={getattr(self, name)!r} must be of type {kind.__name__}")
        if self.replan_knots < self.replan_every:
            # A moved box is checked against the next replan_knots knots only: the arm must not
            # get further before the scheduled replan checks the whole plan.
            raise ValueError(f"replan_knots={self.replan_knots} must be >= replan_every={self.replan_every}")
        if self.roadmap_nodes == 1:
            raise ValueError(f"roadmap_nodes={self.roadmap_nodes!r} must be 0 (no roadmap) or at least 2")
        if self.roadmap_nodes != 0 and self.roadmap_neighbours < 2:
            raise ValueError(f"roadmap_neighbours={self.roadmap_neighbours!r} must be at least 2")


def override_config(config: SCPPolicyConfig, assignments: list[str] | tuple[str, ...]) -> SCPPolicyConfig:
    """``config`` with each ``FIELD=VALUE`` of ``assignments`` set, in order: a field of
    ``SCPPolicyConfig``, or one of its settings' (``settings.trust_radius_rad=0.15``,
    ``replan_settings.solver=clarabel``, ``weights.velocity=2``). VALUE is a Python literal
    (``2``, ``5e-4``, ``False``, ``None``), else taken as a string. ``ValueError`` naming the
    assignment on a malformed one, an unknown field, a value of the wrong type, or one the
    settings refuse; ``config`` is left as it was."""
    for item in assignments:
        name, eq, text = str(item).partition("=")
        name = name.strip()
        if not eq or not name:
            raise ValueError(f"{item!r} is not FIELD=VALUE")
        try:
            value = ast.literal_eval(text.strip())
        except (ValueError, SyntaxError):
            value = {"true": True, "false": False, "none": None}.get(text.strip().lower(), text.strip())
        *outer, last = name.split(".")
        if len(outer) > 1:
            raise ValueError(f"{item!r}: {name!r} is nested too deep (FIELD or SETTINGS.FIELD)")
        owner = config if not outer else getattr(config, outer[0], None)
        names = {f.name for f in fields(owner)} if is_dataclass(owner) else set()
        if not names or last not in names:
            where = type(config).__name__ if not outer else f"{type(config).__name__}.{outer[0]}"
            raise ValueError(f"{item!r}: {where} has no field {last!r}"
                             + (f" (fields: {', '.join(sorted(names))})" if names else ""))
        current = getattr(owner, last)
        if isinstance(current, bool) or isinstance(value, bool):
            ok = isinstance(current, bool) == isinstance(value, bool) or current is None or value is None
        elif isinstance(current, float) and isinstance(value, int):
            value, ok = float(value), True
        else:
            ok = current is None or value is None or isinstance(value, type(current))
        if not ok:
            raise ValueError(f"{item!r}: {name} takes {type(current).__name__} values, not {value!r}")
        try:
            changed = replace(owner, **{last: value})
            config = changed if not outer else replace(config, **{outer[0]: changed})
        except (TypeError, ValueError) as err:
            raise ValueError(f"{item!r}: {err}") from None
    return config
