"""What the planner is asked to solve, and how: frozen, validated configuration dataclasses.

A :class:`PlanningProblem` is a trajectory of ``n_knots`` joint configurations theta_1..theta_T of
the Nao right arm (theta_0 = ``theta_init_rad`` is given), with joint limits, an optional
per-step limit ``|theta_t - theta_{t-1}| <= max_step_rad``, a terminal condition (a fixed final
configuration or a hand target within a tolerance), per-knot boxes that arm points must stay
inside (the paper's corridor), and obstacle boxes that arm points must stay out of.
:class:`PlannerSettings` says how to solve it: the constraint model, the solver, the trust region
and the stopping rules. Lengths are in metres, angles in radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from nao_reach_env.box import Box
from nao_reach_env.robot_spec import JOINT_NAMES, LOWER_RAD, N_JOINTS, UPPER_RAD

from .solvers import MODELS, available_solvers

__all__ = [
    "KnotBoxes",
    "ObstacleBox",
    "Clearance",
    "ObjectiveWeights",
    "PlanningProblem",
    "PlannerSettings",
    "straight_line",
]

def _vector(name: str, value, size: int) -> np.ndarray:
    """A read-only float vector of length ``size``, or ValueError naming ``name``."""
    arr = np.array(value, dtype=float)
    if arr.shape != (size,):
        raise ValueError(f"{name} has shape {arr.shape}; expected ({size},)")
    if np.isnan(arr).any():
        raise ValueError(f"{name}={arr.tolist()} contains NaN")
    arr.setflags(write=False)
    return arr


def _check_in_limits(name: str, theta: np.ndarray, tol: float = 0.0) -> None:
    if not np.isfinite(theta).all():
        raise ValueError(f"{name}={theta.tolist()} is not finite")
    for k, joint in enumerate(JOINT_NAMES):
        if theta[k] < LOWER_RAD[k] - tol:
            raise ValueError(
                f"{name}[{k}]={theta[k]:.6g} is below {joint}'s lower limit {LOWER_RAD[k]:.4f} rad"
            )
        if theta[k] > UPPER_RAD[k] + tol:
            raise ValueError(
                f"{name}[{k}]={theta[k]:.6g} is above {joint}'s upper limit {UPPER_RAD[k]:.4f} rad"
            )


def _check_point(name: str, point: str) -> None:
    from .fastkin import ARM_POINTS

    if point not in ARM_POINTS:
        raise ValueError(f"{name}={point!r} is not an arm point; expected one of {sorted(ARM_POINTS)}")


def _check_weight(name: str, value: float) -> None:
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name}={value} is not positive")


def straight_line(theta_init_rad: np.ndarray, theta_final_rad: np.ndarray, n_knots: int) -> np.ndarray:
    """Knots theta_1..theta_T (shape (T, 4)) evenly spaced from theta_init to theta_final."""
    frac = np.arange(1, n_knots + 1)[:, None] / n_knots
    a = np.asarray(theta_init_rad, dtype=float)
    return a + frac * (np.asarray(theta_final_rad, dtype=float) - a)


@dataclass(frozen=True, eq=False)
class KnotBoxes:
    """Arm point ``point`` inside the box [lower_m[t], upper_m[t]] at knot t (rows t = 1..T).

    Infinite entries leave a coordinate free. This is the paper's "sequence of rectangular prisms".
    ``weight`` scales the slack weight of these rows (a small weight makes a soft attraction, e.g.
    towards a target at every knot). ``soft`` rows count in the merit only, not in the
    feasibility of a plan.
    """

    point: str
    lower_m: np.ndarray
    upper_m: np.ndarray
    weight: float = 1.0
    soft: bool = False

    def __post_init__(self) -> None:
        _check_point("KnotBoxes.point", self.point)
        _check_weight("KnotBoxes.weight", self.weight)
        lo = np.array(self.lower_m, dtype=float)
        hi = np.array(self.upper_m, dtype=float)
        for name, arr in (("lower_m", lo), ("upper_m", hi)):
            if arr.ndim != 2 or arr.shape[1] != 3:
                raise ValueError(f"KnotBoxes.{name} has shape {arr.shape}; expected (T, 3)")
            if np.isnan(arr).any():
                raise ValueError(f"KnotBoxes.{name} contains NaN")
        if lo.shape != hi.shape:
            raise ValueError(f"KnotBoxes.lower_m has shape {lo.shape} but upper_m has shape {hi.shape}")
        bad = np.argwhere(lo > hi)
        if bad.size:
            t, c = bad[0]
            raise ValueError(
                f"KnotBoxes.lower_m[{t}, {c}]={lo[t, c]:.6g} is above upper_m[{t}, {c}]={hi[t, c]:.6g} "
                "(empty or inverted box)"
            )
        if (np.isposinf(lo) | np.isneginf(hi)).any():
            raise ValueError("KnotBoxes has a lower bound of +inf or an upper bound of -inf (empty box)")
        lo.setflags(write=False)
        hi.setflags(write=False)
        object.__setattr__(self, "lower_m", lo)
        object.__setattr__(self, "upper_m", hi)


# The planner's obstacles are the project's one box type (an infinite half extent makes a slab or
# prism, as the paper's obstacle); the name ObstacleBox stays for the planner's users.
ObstacleBox = Box


@dataclass(frozen=True)
class Clearance:
    """Keep arm point ``point`` at least ``margin_m`` outside every obstacle box (per axis).

    ``weight`` scales the slack weight of these rows.
    """

    point: str = "hand"
    margin_m: float = 0.0
    weight: float = 1.0

    def __post_init__(self) -> None:
        _check_point("Clearance.point", self.point)
        _check_weight("Clearance.weight", self.weight)
        if not np.isfinite(self.margin_m) or self.margin_m < 0:
            raise ValueError(f"Clearance.margin_m={self.margin_m} is negative or not finite")


@dataclass(frozen=True)
class ObjectiveWeights:
    """Weights of the objective.

    ``l1_reference`` (the paper's gamma, per rad) multiplies ||theta - theta_ref||_1,
    ``velocity`` (per rad^2) multiplies sum_t ||theta_t - theta_{t-1}||^2, and ``slack_per_m``
    (the paper's delta, per metre) multiplies the sum of position slacks; in the exact-penalty
    merit function it multiplies the true violation.
    """

    l1_reference: float = 1.1
    velocity: float = 0.0
    slack_per_m: float = 15.0

    def __post_init__(self) -> None:
        for name in ("l1_reference", "velocity", "slack_per_m"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"ObjectiveWeights.{name}={v} is negative or not finite")
        if self.l1_reference == 0 and self.velocity == 0 and self.slack_per_m == 0:
            raise ValueError("ObjectiveWeights are all zero")


@dataclass(frozen=True, eq=False)
class PlanningProblem:
    """A trajectory problem over knots theta_1..theta_T; theta_0 = ``theta_init_rad`` is fixed.

    Give either ``theta_final_rad`` (theta_T is fixed) or ``target_m`` (the hand at knot T within
    ``target_tolerance_m`` of it per axis, with a penalised slack scaled by ``target_weight``).
    ``reference_rad`` (T, 4) is the path of the l1 term; by default the straight line to
    ``theta_final_rad``, or theta_init held if there is no final configuration.
    ``max_step_rad`` is the paper's alpha (scalar or per joint); ``None`` means no limit.
    ``obstacle_shifts_m`` (n_obstacles, T, 3) moves the obstacles: obstacle j's rows at knot t
    keep clear of it displaced by ``obstacle_shifts_m[j, t - 1]`` (where a moving box is
    predicted to be then); ``None``: the obstacles stay where they are.
    ``rounded_obstacles``: each point keeps its clearance margin from each obstacle as a Euclidean
    distance (rounded edges and corners, as the arm's capsules need), rather than outside the
    box inflated by the margin along one axis (False: the paper's box constraints).
    ``clear_between_knots``: the clearance rows hold on the straight joint-space steps between
    the knots too, not only at them (``terms.ObstacleRows``, 2T rows per obstacle and point): a
    plan that meets its rows keeps its points clear of the inflated boxes all along its steps,
    but for the first step, from the start, which goes no deeper than the start by more than
    its allowance (the most a point strays from a straight segment over it, under 1 mm at the
    policy's step limit). False: the paper's rows, at the knots only.
    """

    theta_init_rad: np.ndarray
    n_knots: int
    theta_final_rad: Optional[np.ndarray] = None
    target_m: Optional[np.ndarray] = None
    target_tolerance_m: float = 0.005
    target_weight: float = 1.0
    max_step_rad: Optional[np.ndarray] = None
    corridors: tuple[KnotBoxes, ...] = ()
    obstacles: tuple[ObstacleBox, ...] = ()
    clearances: tuple[Clearance, ...] = (Clearance("hand", 0.0),)
    weights: ObjectiveWeights = field(default_factory=ObjectiveWeights)
    reference_rad: Optional[np.ndarray] = None
    obstacle_shifts_m: Optional[np.ndarray] = None
    rounded_obstacles: bool = False
    clear_between_knots: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.n_knots, bool) or not isinstance(self.n_knots, (int, np.integer)):
            raise ValueError(f"n_knots={self.n_knots!r} is not an integer")
        if self.n_knots < 2:
            raise ValueError(f"n_knots={self.n_knots} is below 2")
        T = int(self.n_knots)
        object.__setattr__(self, "n_knots", T)
        init = _vector("theta_init_rad", self.theta_init_rad, N_JOINTS)
        _check_in_limits("theta_init_rad", init)
        object.__setattr__(self, "theta_init_rad", init)
        if self.theta_final_rad is not None:
            fin = _vector("theta_final_rad", self.theta_final_rad, N_JOINTS)
            _check_in_limits("theta_final_rad", fin)
            object.__setattr__(self, "theta_final_rad", fin)
        if self.target_m is not None:
            tgt = _vector("target_m", self.target_m, 3)
            if not np.isfinite(tgt).all():
                raise ValueError(f"target_m={tgt.tolist()} is not finite")
            object.__setattr__(self, "target_m", tgt)
        if (self.theta_final_rad is None) == (self.target_m is None):
            raise ValueError("give exactly one of theta_final_rad and target_m")
        _check_weight("target_weight", self.target_weight)
        tol = self.target_tolerance_m
        if not np.isfinite(tol) or tol < 0:
            raise ValueError(f"target_tolerance_m={tol} is negative or not finite")
        if self.max_step_rad is not None:
            step = (
                np.broadcast_to(np.array(self.max_step_rad, dtype=float), (N_JOINTS,)).copy()
                if np.ndim(self.max_step_rad) == 0
                else _vector("max_step_rad", self.max_step_rad, N_JOINTS).copy()
            )
            if np.isnan(step).any() or (step <= 0).any():
                raise ValueError(f"max_step_rad={step.tolist()} is not positive")
            step.setflags(write=False)
            object.__setattr__(self, "max_step_rad", step)
        object.__setattr__(self, "corridors", tuple(self.corridors))
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        object.__setattr__(self, "clearances", tuple(self.clearances))
        for i, c in enumerate(self.corridors):
            if not isinstance(c, KnotBoxes):
                raise ValueError(f"corridors[{i}] is a {type(c).__name__}, not KnotBoxes")
            if c.lower_m.shape[0] != T:
                raise ValueError(f"corridors[{i}] has {c.lower_m.shape[0]} knots; expected n_knots={T}")
        for i, o in enumerate(self.obstacles):
            if not isinstance(o, ObstacleBox):
                raise ValueError(f"obstacles[{i}] is a {type(o).__name__}, not a nao_reach_env.box.Box")
        for i, c in enumerate(self.clearances):
            if not isinstance(c, Clearance):
                raise ValueError(f"clearances[{i}] is a {type(c).__name__}, not Clearance")
        if self.obstacle_shifts_m is not None:
            shifts = np.array(self.obstacle_shifts_m, dtype=float)
            if shifts.shape != (len(self.obstacles), T, 3):
                raise ValueError(f"obstacle_shifts_m has shape {shifts.shape}; expected "
                                 f"({len(self.obstacles)}, {T}, 3): one shift per obstacle and knot")
            if not np.isfinite(shifts).all():
                raise ValueError("obstacle_shifts_m contains NaN or inf")
            shifts.setflags(write=False)
            object.__setattr__(self, "obstacle_shifts_m", shifts)
        for name in ("rounded_obstacles", "clear_between_knots"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name}={getattr(self, name)!r} is not a bool")
        if not isinstance(self.weights, ObjectiveWeights):
            raise ValueError(f"weights is a {type(self.weights).__name__}, not ObjectiveWeights")
        if self.reference_rad is not None:
            ref = np.array(self.reference_rad, dtype=float)
            if ref.shape != (T, N_JOINTS):
                raise ValueError(f"reference_rad has shape {ref.shape}; expected ({T}, {N_JOINTS})")
            if not np.isfinite(ref).all():
                raise ValueError("reference_rad contains NaN or inf")
        elif self.theta_final_rad is not None:
            ref = straight_line(init, self.theta_final_rad, T)
        else:
            ref = np.tile(init, (T, 1))
        ref.setflags(write=False)
        object.__setattr__(self, "reference_rad", ref)

    @property
    def fixed_final(self) -> bool:
        return self.theta_final_rad is not None

    def initial_guess(self) -> np.ndarray:
        """The paper's initial guess: the straight line to theta_final, else theta_init held."""
        if self.theta_final_rad is not None:
            return straight_line(self.theta_init_rad, self.theta_final_rad, self.n_knots)
        return np.tile(self.theta_init_rad, (self.n_knots, 1))


@dataclass(frozen=True)
class PlannerSettings:
    """How to solve a :class:`PlanningProblem`.

    model: ``"second_order"`` (the paper's convex/concave Taylor split, an SOCP) or
    ``"first_order"`` (linearised, a QP or LP). interface: ``"direct"`` (solver matrices with a
    fixed sparsity pattern, updated in place), ``"cvxpy"`` (a DPP problem built once with
    Parameters, the reference) or ``"cvxpy_rebuild"`` (a new CVXPY problem each iteration, to
    measure what DPP saves). trust_region: ``"fixed"`` (the paper's box theta_t +- radius, every
    step accepted) or ``"adaptive"`` (TrajOpt: accept by the ratio of true to predicted merit
    improvement, grow or shrink). With ``stop_on_convergence`` the loop ends when the predicted
    improvement or the step is below tolerance, else it runs ``max_iterations``.
    ``proximal_weight`` (per rad^2) adds w * |theta - theta_bar|^2 to each subproblem (not to the
    merit): a soft trust region that makes the linearised subproblem a strictly convex QP, on
    which OSQP converges far faster than on the bare LP. ``solver_tol`` is the solver's
    feasibility and gap tolerance (OSQP uses at least 1e-5, then polishes). With
    ``check_between_knots`` the result reports the obstacle penetration between the knots
    (``PlanResult.between_knots_violation_m``, which multistart ranks by); without it that is NaN,
    for callers that check the path themselves and want the milliseconds.
    """

    model: str = "second_order"
    interface: str = "direct"
    solver: str = "clarabel"
    max_iterations: int = 30
    stop_on_convergence: bool = True
    trust_region: str = "fixed"
    trust_radius_rad: float = 0.075
    min_trust_radius_rad: float = 1e-4
    max_trust_radius_rad: float = 0.5
    trust_shrink: float = 0.5
    trust_expand: float = 1.5
    accept_ratio: float = 0.1
    expand_ratio: float = 0.75
    max_rejections: int = 8
    improvement_abs_tol: float = 1e-5
    improvement_rel_tol: float = 1e-4
    step_tol_rad: float = 1e-6
    feasibility_tol_m: float = 1e-5
    limit_tol_rad: float = 1e-6
    proximal_weight: float = 0.0
    solver_tol: float = 1e-6
    solver_max_iter: int = 4000
    check_between_knots: bool = True
    verbose: bool = False

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"model={self.model!r} is not one of {MODELS}")
        interfaces = available_solvers()  # the back ends' modules declare what they serve
        if self.interface not in interfaces:
            raise ValueError(f"interface={self.interface!r} is not one of {tuple(interfaces)}")
        allowed = available_solvers(self.model).get(self.interface, ())
        if self.solver not in allowed:
            raise ValueError(
                f"solver={self.solver!r} cannot solve the {self.model} model through {self.interface!r}; "
                f"choose one of {allowed}"
            )
        if self.trust_region not in ("fixed", "adaptive"):
            raise ValueError(f"trust_region={self.trust_region!r} is not 'fixed' or 'adaptive'")
        if (
            isinstance(self.max_iterations, bool)
            or int(self.max_iterations) != self.max_iterations
            or self.max_iterations < 1
        ):
            raise ValueError(f"max_iterations={self.max_iterations} is not a positive integer")
        for name in ("trust_radius_rad", "min_trust_radius_rad", "max_trust_radius_rad"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"{name}={v} is not positive")
        if not self.min_trust_radius_rad <= self.trust_radius_rad <= self.max_trust_radius_rad:
            raise ValueError(
                f"trust_radius_rad={self.trust_radius_rad} is outside [min_trust_radius_rad="
                f"{self.min_trust_radius_rad}, max_trust_radius_rad={self.max_trust_radius_rad}]"
            )
        if not 0 < self.trust_shrink < 1:
            raise ValueError(f"trust_shrink={self.trust_shrink} is not in (0, 1)")
        if not self.trust_expand >= 1:
            raise ValueError(f"trust_expand={self.trust_expand} is below 1")
        for name in (
            "improvement_abs_tol",
            "improvement_rel_tol",
            "step_tol_rad",
            "feasibility_tol_m",
            "limit_tol_rad",
            "accept_ratio",
            "expand_ratio",
            "proximal_weight",
        ):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"{name}={v} is negative or not finite")
        if not (np.isfinite(self.solver_tol) and self.solver_tol > 0):
            raise ValueError(f"solver_tol={self.solver_tol} is not positive")
        for name, low in (("solver_max_iter", 1), ("max_rejections", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise ValueError(f"{name}={v!r} must be an integer of at least {low}")
        if not self.accept_ratio <= self.expand_ratio:
            raise ValueError(f"accept_ratio={self.accept_ratio} is above expand_ratio={self.expand_ratio}")
        for name in ("stop_on_convergence", "check_between_knots", "verbose"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name}={getattr(self, name)!r} must be a bool")
