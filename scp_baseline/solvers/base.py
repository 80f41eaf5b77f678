"""The convex subproblem of one SCP iteration: its shape, data, solution, and the solver protocol.

Variables: theta (T, n) knots, s (R,) slacks of the rows, and (if the l1 weight is positive)
epigraph variables e (T, n) with |theta - ref| <= e. The subproblem is

    minimise    l1 * sum(e) + w_vel * sum_t |theta_t - theta_{t-1}|^2 + slack * sum(s)
    subject to  lower <= theta <= upper                 (joint limits and trust region)
                theta_T = theta_final                   (if the final configuration is fixed)
                |theta_t - theta_{t-1}| <= max_step      (theta_0 = theta_init)
                -e <= theta - ref <= e,  s >= 0
                c_r + g_r.d_r + |L_r d_r|^2 <= s_r       (second-order model)
                c_r + g_r.d_r <= s_r                     (first-order model)

with d_r = theta_{t_r} - theta_bar_{t_r} for row r at knot t_r.

A back end is a module of this package that declares ``BACKENDS``, a tuple of :class:`Backend`
(the interface and solver names it serves, the models it solves, and a factory). The factory
returns a :class:`SubproblemSolver`. The helpers below (:class:`VariableLayout`,
:class:`CooMatrix`, :func:`objective_hessian`, :func:`linear_cost`) are shared by the back ends
that assemble solver matrices themselves.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Protocol, runtime_checkable

import numpy as np
import scipy.sparse as sp

from ..scp import ConvexSolver

__all__ = [
    "MODELS",
    "SubproblemShape",
    "SubproblemData",
    "SubproblemSolution",
    "SubproblemSolver",
    "SolverFactory",
    "Backend",
    "VariableLayout",
    "CooMatrix",
    "objective_hessian",
    "linear_cost",
    "inactive_rows",
]

# The constraint models a back end may solve (PlannerSettings.model's values).
MODELS = ("second_order", "first_order")


@dataclass(frozen=True)
class SubproblemShape:
    """The structure of a subproblem: what fixes the solver's sparsity pattern (a cache key)."""

    n_knots: int
    n_joints: int
    row_knots: tuple[int, ...]
    fixed_final: bool
    has_step_limit: bool
    use_l1: bool
    velocity_weight: float
    second_order: bool
    proximal_weight: float = 0.0

    @property
    def n_rows(self) -> int:
        return len(self.row_knots)

    @property
    def model(self) -> str:
        """The constraint model, as PlannerSettings.model names it."""
        return "second_order" if self.second_order else "first_order"


@dataclass(eq=False)
class SubproblemData:
    """The values of one subproblem (everything that changes between iterations or calls)."""

    theta_bar: np.ndarray  # (T, n) the current iterate
    lower: np.ndarray  # (T, n) joint limits intersected with the trust region
    upper: np.ndarray  # (T, n)
    theta_init: np.ndarray  # (n,)
    theta_final: Optional[np.ndarray]  # (n,) if the shape has fixed_final
    max_step: Optional[np.ndarray]  # (n,) if the shape has has_step_limit
    reference: np.ndarray  # (T, n)
    l1_weight: float
    slack_weight: np.ndarray  # (R,) slack weight of every row
    row_value: np.ndarray  # (R,) c_r
    row_grad: np.ndarray  # (R, n) g_r
    row_sqrt_hess: Optional[np.ndarray]  # (R, n, n) L_r, second-order model only


@dataclass(eq=False)
class SubproblemSolution:
    """A solver's answer. ``status`` is one of optimal, inaccurate, infeasible, unbounded, failed."""

    status: str
    solver_status: str
    theta: Optional[np.ndarray]
    slack: Optional[np.ndarray]
    certificate: Optional[np.ndarray]
    solve_s: float
    solver_iterations: int = -1


@runtime_checkable
class SubproblemSolver(ConvexSolver, Protocol):
    """A back end: the loop's :class:`scp_baseline.scp.ConvexSolver`, built for one
    :class:`SubproblemShape`, with a name.

    ``solve`` may be called any number of times with data of that shape; a solver may keep its
    structures between calls (values updated in place, warm starts). ``status`` of the answer is
    optimal or inaccurate (then ``theta`` (T, n) and ``slack`` (R,) are set), infeasible or
    unbounded (then ``certificate`` is set if the solver gives one), or failed.
    """

    name: str
    shape: SubproblemShape

    def solve(self, data: SubproblemData) -> SubproblemSolution:
        """Solve the subproblem with these values."""
        ...


class SolverFactory(Protocol):
    """The constructor contract: a solver for a shape, at a tolerance and an iteration limit."""

    def __call__(self, shape: SubproblemShape, tol: float, max_iter: int) -> SubproblemSolver: ...


@dataclass(frozen=True)
class Backend:
    """One (interface, solver) pair a back-end module serves, the models it solves, its factory,
    and whether its answer can depend on what it solved before (``warm_started``: a warm start
    changes the iterates of a method that stops at a tolerance)."""

    interface: str
    solver: str
    models: tuple[str, ...]
    build: SolverFactory
    warm_started: bool = False

    def __post_init__(self) -> None:
        unknown = [m for m in self.models if m not in MODELS]
        if not self.models or unknown:
            raise ValueError(f"models={self.models!r} is not a non-empty subset of {MODELS}")


def objective_hessian(shape: SubproblemShape, n_var: int) -> sp.csc_matrix:
    """Upper triangle of P: 0.5 theta^T P theta = w_vel sum_t |theta_t - theta_{t-1}|^2 + w_prox |theta|^2
    (the linear parts are in :func:`linear_cost`)."""
    T, n = shape.n_knots, shape.n_joints
    diag = np.full(T, 2.0)
    diag[-1] = 1.0
    D = sp.diags([diag, -np.ones(T - 1)], [0, 1], shape=(T, T))
    P = 2.0 * shape.velocity_weight * sp.kron(D, sp.identity(n)) + 2.0 * shape.proximal_weight * sp.identity(
        T * n
    )
    P = sp.triu(sp.csc_matrix(P)).tocoo()
    keep = P.data != 0
    return sp.csc_matrix((P.data[keep], (P.row[keep], P.col[keep])), shape=(n_var, n_var))


class VariableLayout:
    """Variable indices: theta (T*n), then slacks (R), then l1 epigraph variables (T*n)."""

    def __init__(self, shape: SubproblemShape) -> None:
        T, n, R = shape.n_knots, shape.n_joints, shape.n_rows
        self.N = T * n
        self.theta = np.arange(self.N).reshape(T, n)
        self.slack = self.N + np.arange(R)
        self.epi = self.N + R + np.arange(self.N).reshape(T, n) if shape.use_l1 else None
        self.n_var = self.N + R + (self.N if shape.use_l1 else 0)


def inactive_rows(shape: SubproblemShape, data: SubproblemData, margin: float = 1e-9) -> np.ndarray:
    """(R,) bool: the rows that cannot bind in this subproblem.

    Over the subproblem's box ``lower <= theta <= upper`` (rows at a pinned final knot at
    ``theta_final``), row r's model is bounded above by its linear part's largest value, at one of
    the box's corners, plus, for the second-order model, ``(sum_j m_j |L_r[:, j]|)^2 >= |L_r d|^2``
    with ``m_j`` the box's largest ``|d_j|``. Where that bound is below ``-margin``, the row holds
    with a zero slack for every feasible theta, so with a non-negative slack weight leaving it and
    its slack out does not change the optimum. The first-order bound is exact (the worst corner);
    the second-order one is conservative, so it keeps some rows that cannot bind.
    """
    if not margin >= 0:
        raise ValueError(f"margin={margin!r} must be >= 0: a negative one would drop rows that can bind")
    knots = np.asarray(shape.row_knots, dtype=int)
    lo = data.lower[knots] - data.theta_bar[knots]
    hi = data.upper[knots] - data.theta_bar[knots]
    if shape.fixed_final:
        last = knots == shape.n_knots - 1
        lo[last] = hi[last] = (data.theta_final - data.theta_bar[-1])
    g = data.row_grad
    with np.errstate(invalid="ignore"):  # a zero gradient times an open bound adds nothing
        worst = data.row_value + np.where(g > 0, g * hi, np.where(g < 0, g * lo, 0.0)).sum(axis=1)
        if shape.second_order:
            reach = np.maximum(np.abs(lo), np.abs(hi))  # (R, n) the largest |d_j| in the box
            columns = np.sqrt(np.einsum("rij,rij->rj", data.row_sqrt_hess, data.row_sqrt_hess))
            worst = worst + np.where(columns > 0, columns * reach, 0.0).sum(axis=1) ** 2
    return worst < -margin


def linear_cost(shape: SubproblemShape, lay: VariableLayout, data: SubproblemData) -> np.ndarray:
    """The linear term q of the objective 0.5 x^T P x + q^T x over the layout's variables."""
    q = np.zeros(lay.n_var)
    if shape.velocity_weight > 0:
        q[lay.theta[0]] = -2.0 * shape.velocity_weight * data.theta_init
    if shape.proximal_weight > 0:
        q[lay.theta.ravel()] -= 2.0 * shape.proximal_weight * data.theta_bar.ravel()
    q[lay.slack] = data.slack_weight
    if shape.use_l1:
        q[lay.epi.ravel()] = data.l1_weight
    return q


class CooMatrix:
    """Rows of a sparse matrix in COO form, with a fixed entry order."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.vals: list[np.ndarray] = []
        self.n = 0
        self._n_entries = 0

    def add(self, rows, cols, vals) -> None:
        """Append entries (broadcast together)."""
        rows, cols, vals = np.broadcast_arrays(
            np.asarray(rows), np.asarray(cols), np.asarray(vals, dtype=float)
        )
        self.rows.append(rows.ravel())
        self.cols.append(cols.ravel())
        self.vals.append(vals.ravel())
        self._n_entries += vals.size

    def block(self, n_rows: int) -> np.ndarray:
        """Indices of ``n_rows`` new rows."""
        idx = self.n + np.arange(n_rows)
        self.n += n_rows
        return idx

    def n_entries(self) -> int:
        """How many entries have been added so far (the COO position of the next one)."""
        return self._n_entries

    def to_csc(self, n_cols: int) -> tuple[sp.csc_matrix, np.ndarray, int]:
        """The CSC matrix with explicit zeros kept, and the CSC position of every COO entry."""
        rows = np.concatenate(self.rows)
        cols = np.concatenate(self.cols)
        vals = np.concatenate(self.vals)
        order = np.lexsort((rows, cols))
        if np.any((np.diff(cols[order]) == 0) & (np.diff(rows[order]) == 0)):
            raise AssertionError("duplicate sparse entries")
        indptr = np.zeros(n_cols + 1, dtype=np.int64)
        np.add.at(indptr, cols + 1, 1)
        indptr = np.cumsum(indptr)
        pos = np.empty(order.size, dtype=np.int64)
        pos[order] = np.arange(order.size)
        mat = sp.csc_matrix((vals[order], rows[order], indptr), shape=(self.n, n_cols))
        return mat, pos, vals.size
