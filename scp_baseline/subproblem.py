"""The convex subproblem of one SCP iteration and its solvers.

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

Three interfaces solve it: :class:`ClarabelSolver` and :class:`OsqpSolver` assemble the solver's
matrices once with a fixed sparsity pattern and update their values in place each iteration;
:class:`CvxpySolver` is the reference, a CVXPY problem built once with Parameters (DPP), or
rebuilt from constants every call (``rebuild=True``, the naive loop).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Optional

import numpy as np
import scipy.sparse as sp

__all__ = [
    "SubproblemShape",
    "SubproblemData",
    "SubproblemSolution",
    "ClarabelSolver",
    "OsqpSolver",
    "CvxpySolver",
    "make_solver",
    "problem_size",
]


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


def _objective_hessian(shape: SubproblemShape, n_var: int) -> sp.csc_matrix:
    """Upper triangle of P: 0.5 theta^T P theta = w_vel sum_t |theta_t - theta_{t-1}|^2 + w_prox "
    "|theta|^2 (+ linear)."""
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


class _Layout:
    """Variable indices: theta (T*n), then slacks (R), then l1 epigraph variables (T*n)."""

    def __init__(self, shape: SubproblemShape) -> None:
        T, n, R = shape.n_knots, shape.n_joints, shape.n_rows
        self.N = T * n
        self.theta = np.arange(self.N).reshape(T, n)
        self.slack = self.N + np.arange(R)
        self.epi = self.N + R + np.arange(self.N).reshape(T, n) if shape.use_l1 else None
        self.n_var = self.N + R + (self.N if shape.use_l1 else 0)


def _linear_q(shape: SubproblemShape, lay: _Layout, data: SubproblemData) -> np.ndarray:
    q = np.zeros(lay.n_var)
    if shape.velocity_weight > 0:
        q[lay.theta[0]] = -2.0 * shape.velocity_weight * data.theta_init
    if shape.proximal_weight > 0:
        q[lay.theta.ravel()] -= 2.0 * shape.proximal_weight * data.theta_bar.ravel()
    q[lay.slack] = data.slack_weight
    if shape.use_l1:
        q[lay.epi.ravel()] = data.l1_weight
    return q


class _Coo:
    """Rows of a sparse matrix in COO form, with a fixed entry order."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.vals: list[np.ndarray] = []
        self.n = 0

    def add(self, rows, cols, vals) -> None:
        rows, cols, vals = np.broadcast_arrays(
            np.asarray(rows), np.asarray(cols), np.asarray(vals, dtype=float)
        )
        self.rows.append(rows.ravel())
        self.cols.append(cols.ravel())
        self.vals.append(vals.ravel())

    def block(self, n_rows: int) -> np.ndarray:
        idx = self.n + np.arange(n_rows)
        self.n += n_rows
        return idx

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


class _RowBlock:
    """Where a row model's gradient and factor entries sit in the COO value vector."""

    def __init__(self) -> None:
        self.grad_pos: Optional[np.ndarray] = None
        self.grad2_pos: Optional[np.ndarray] = None
        self.fac_pos: Optional[np.ndarray] = None


class ClarabelSolver:
    """The subproblem on Clarabel, matrices assembled once and updated in place.

    Second-order rows become 6-dimensional second-order cones
    ``|(2 L d, w - 1)| <= w + 1`` with ``w = s - c - g.d``, which is ``|L d|^2 <= w``.
    """

    name = "clarabel"

    def __init__(self, shape: SubproblemShape, tol: float = 1e-7, max_iter: int = 200) -> None:
        import clarabel

        self._clarabel = clarabel
        self.shape = shape
        T, n, R = shape.n_knots, shape.n_joints, shape.n_rows
        lay = self.lay = _Layout(shape)
        knots = np.asarray(shape.row_knots, dtype=int)
        coo = _Coo()
        cones = []
        # Zero cone: theta_T = theta_final.
        free_knots = np.arange(T - 1) if shape.fixed_final else np.arange(T)
        if shape.fixed_final:
            r = coo.block(n)
            coo.add(r, lay.theta[T - 1], 1.0)
            self._zero_rows = r
            cones.append(clarabel.ZeroConeT(n))
        n_nonneg_start = coo.n
        th_free = lay.theta[free_knots].ravel()
        r = coo.block(th_free.size)
        coo.add(r, th_free, 1.0)
        self._upper_rows = r
        r = coo.block(th_free.size)
        coo.add(r, th_free, -1.0)
        self._lower_rows = r
        self._free_knots = free_knots
        if shape.has_step_limit:
            for sign, attr in ((1.0, "_step_up"), (-1.0, "_step_lo")):
                r = coo.block(T * n)
                coo.add(r, lay.theta.ravel(), sign)
                coo.add(r[n:], lay.theta[:-1].ravel(), -sign)
                setattr(self, attr, r)
        r = coo.block(R)
        coo.add(r, lay.slack, -1.0)
        self._slack_rows = r
        if shape.use_l1:
            r = coo.block(T * n)
            coo.add(r, lay.theta.ravel(), 1.0)
            coo.add(r, lay.epi.ravel(), -1.0)
            self._l1_up = r
            r = coo.block(T * n)
            coo.add(r, lay.theta.ravel(), -1.0)
            coo.add(r, lay.epi.ravel(), -1.0)
            self._l1_lo = r

        # Entries that change: count COO entries so far to locate them.
        def n_entries() -> int:
            return int(sum(v.size for v in coo.vals))

        theta_cols = lay.theta[knots]  # (R, n)
        if not shape.second_order:
            r = coo.block(R)
            self._lin_rows = r
            self._grad_pos = n_entries() + np.arange(R * n)
            coo.add(np.repeat(r, n), theta_cols.ravel(), 0.0)
            coo.add(r, lay.slack, -1.0)
            cones.append(clarabel.NonnegativeConeT(coo.n - n_nonneg_start))
        else:
            cones.append(clarabel.NonnegativeConeT(coo.n - n_nonneg_start))
            self._soc_rows = np.empty((R, 6), dtype=int)
            grad_pos = np.empty((R, 2, n), dtype=int)
            fac_pos = np.empty((R, n, n), dtype=int)
            for k in range(R):
                r = coo.block(6)
                self._soc_rows[k] = r
                for j in (0, 1):
                    grad_pos[k, j] = n_entries() + np.arange(n)
                    coo.add(np.full(n, r[j]), theta_cols[k], 0.0)
                    coo.add(r[j], lay.slack[k], -1.0)
                fac_pos[k] = n_entries() + np.arange(n * n).reshape(n, n)
                coo.add(np.repeat(r[2:], n), np.tile(theta_cols[k], n), 0.0)
                cones.append(clarabel.SecondOrderConeT(6))
            self._grad_pos = grad_pos
            self._fac_pos = fac_pos
        self.A, self._pos, _ = coo.to_csc(lay.n_var)
        self._coo_vals = np.concatenate(coo.vals)
        self.b = np.zeros(coo.n)
        self.cones = cones
        self.P = _objective_hessian(shape, lay.n_var)
        self.settings = clarabel.DefaultSettings()
        self.settings.verbose = False
        self.settings.presolve_enable = False
        # Equilibration costs more than it saves on these small, well-scaled subproblems (13 -> 10
        # interior-point iterations on the paper problem).
        self.settings.equilibrate_enable = False
        self.settings.tol_gap_abs = tol
        self.settings.tol_gap_rel = tol
        self.settings.tol_feas = tol
        self.settings.max_iter = max_iter
        self._solver = None
        self._retry_settings = None
        self.retries = 0
        self.n_soc = R if shape.second_order else 0
        self.n_linear = int(coo.n - (n if shape.fixed_final else 0) - 6 * self.n_soc)
        self.n_equalities = n if shape.fixed_final else 0

    def _fill(self, data: SubproblemData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        shape, lay = self.shape, self.lay
        knots = np.asarray(shape.row_knots, dtype=int)
        n = shape.n_joints
        vals = self._coo_vals
        b = self.b
        g = data.row_grad
        gtb = np.einsum("rj,rj->r", g, data.theta_bar[knots])
        if shape.fixed_final:
            b[self._zero_rows] = data.theta_final
        b[self._upper_rows] = data.upper[self._free_knots].ravel()
        b[self._lower_rows] = -data.lower[self._free_knots].ravel()
        if shape.has_step_limit:
            step = np.tile(data.max_step, shape.n_knots)
            b[self._step_up] = step
            b[self._step_lo] = step
            b[self._step_up[:n]] += data.theta_init
            b[self._step_lo[:n]] -= data.theta_init
        b[self._slack_rows] = 0.0
        if shape.use_l1:
            b[self._l1_up] = data.reference.ravel()
            b[self._l1_lo] = -data.reference.ravel()
        if not shape.second_order:
            vals[self._grad_pos] = g.ravel()
            b[self._lin_rows] = gtb - data.row_value
        else:
            L = data.row_sqrt_hess
            vals[self._grad_pos] = g[:, None, :]
            vals[self._fac_pos] = -2.0 * L
            rows = self._soc_rows
            base = gtb - data.row_value
            b[rows[:, 0]] = 1.0 + base
            b[rows[:, 1]] = -1.0 + base
            b[rows[:, 2:]] = -2.0 * np.einsum("rij,rj->ri", L, data.theta_bar[knots])
        a_data = np.empty_like(vals)
        a_data[self._pos] = vals
        return a_data, b, _linear_q(shape, lay, data)

    def solve(self, data: SubproblemData) -> SubproblemSolution:
        a_data, b, q = self._fill(data)
        t0 = time.perf_counter()
        if self._solver is None:
            self.A.data[:] = a_data
            self._solver = self._clarabel.DefaultSolver(self.P, q, self.A, b, self.cones, self.settings)
        else:
            self._solver.update(q=q, A=a_data, b=b)
        sol = self._solver.solve()
        raw = str(sol.status)
        if raw in ("InsufficientProgress", "NumericalError"):
            # Rare on these small problems; equilibration usually cures it. Solve once more with it.
            if self._retry_settings is None:
                self._retry_settings = self._clarabel.DefaultSettings()
                for name in (
                    "verbose",
                    "presolve_enable",
                    "tol_gap_abs",
                    "tol_gap_rel",
                    "tol_feas",
                    "max_iter",
                ):
                    setattr(self._retry_settings, name, getattr(self.settings, name))
                self._retry_settings.equilibrate_enable = True
            A = self.A.copy()
            A.data[:] = a_data
            sol = self._clarabel.DefaultSolver(self.P, q, A, b, self.cones, self._retry_settings).solve()
            raw = f"{sol.status} (after {raw}, retried with equilibration)"
            self.retries += 1
        dt = time.perf_counter() - t0
        x = np.asarray(sol.x)
        status = {
            "Solved": "optimal",
            "AlmostSolved": "inaccurate",
            "PrimalInfeasible": "infeasible",
            "AlmostPrimalInfeasible": "infeasible",
            "DualInfeasible": "unbounded",
            "AlmostDualInfeasible": "unbounded",
        }.get(str(sol.status), "failed")
        if status in ("optimal", "inaccurate"):
            return SubproblemSolution(
                status, raw, x[self.lay.theta], x[self.lay.slack], None, dt, sol.iterations
            )
        cert = np.asarray(sol.z) if status == "infeasible" else (x if status == "unbounded" else None)
        return SubproblemSolution(status, raw, None, None, cert, dt, sol.iterations)


class OsqpSolver:
    """The first-order (linearised) subproblem as a QP on OSQP, warm-started from its last solution."""

    name = "osqp"

    def __init__(self, shape: SubproblemShape, tol: float = 1e-7, max_iter: int = 4000) -> None:
        import osqp

        if shape.second_order:
            raise ValueError("OsqpSolver solves the first-order model only")
        self._osqp = osqp
        self.shape = shape
        T, n, R = shape.n_knots, shape.n_joints, shape.n_rows
        lay = self.lay = _Layout(shape)
        knots = np.asarray(shape.row_knots, dtype=int)
        coo = _Coo()
        self._box = r = coo.block(T * n)
        coo.add(r, lay.theta.ravel(), 1.0)
        if shape.has_step_limit:
            self._step = r = coo.block(T * n)
            coo.add(r, lay.theta.ravel(), 1.0)
            coo.add(r[n:], lay.theta[:-1].ravel(), -1.0)
        self._slack_rows = r = coo.block(R)
        coo.add(r, lay.slack, 1.0)
        self._lin_rows = r = coo.block(R)
        self._grad_pos = int(sum(v.size for v in coo.vals)) + np.arange(R * n)
        coo.add(np.repeat(r, n), lay.theta[knots].ravel(), 0.0)
        coo.add(r, lay.slack, -1.0)
        if shape.use_l1:
            self._l1_up = r = coo.block(T * n)
            coo.add(r, lay.theta.ravel(), 1.0)
            coo.add(r, lay.epi.ravel(), -1.0)
            self._l1_lo = r = coo.block(T * n)
            coo.add(r, lay.theta.ravel(), 1.0)
            coo.add(r, lay.epi.ravel(), 1.0)
        self.A, self._pos, _ = coo.to_csc(lay.n_var)
        self._coo_vals = np.concatenate(coo.vals)
        self.l = np.full(coo.n, -np.inf)
        self.u = np.full(coo.n, np.inf)
        self.P = _objective_hessian(shape, lay.n_var)
        self.tol = tol
        self.max_iter = max_iter
        self._solver = None
        self.n_soc = 0
        self.n_linear = int(coo.n)
        self.n_equalities = 0

    def _fill(self, data: SubproblemData):
        shape = self.shape
        n = shape.n_joints
        knots = np.asarray(shape.row_knots, dtype=int)
        l, u = self.l, self.u
        l[self._box] = data.lower.ravel()
        u[self._box] = data.upper.ravel()
        if shape.fixed_final:
            l[self._box[-n:]] = data.theta_final
            u[self._box[-n:]] = data.theta_final
        if shape.has_step_limit:
            step = np.tile(data.max_step, shape.n_knots)
            l[self._step] = -step
            u[self._step] = step
            l[self._step[:n]] += data.theta_init
            u[self._step[:n]] += data.theta_init
        l[self._slack_rows] = 0.0
        g = data.row_grad
        u[self._lin_rows] = np.einsum("rj,rj->r", g, data.theta_bar[knots]) - data.row_value
        if shape.use_l1:
            u[self._l1_up] = data.reference.ravel()
            l[self._l1_lo] = data.reference.ravel()
        vals = self._coo_vals
        vals[self._grad_pos] = g.ravel()
        a_data = np.empty_like(vals)
        a_data[self._pos] = vals
        return a_data, _linear_q(shape, self.lay, data)

    def solve(self, data: SubproblemData) -> SubproblemSolution:
        a_data, q = self._fill(data)
        t0 = time.perf_counter()
        if self._solver is None:
            self.A.data[:] = a_data
            self._solver = self._osqp.OSQP()
            self._solver.setup(
                self.P,
                q,
                self.A,
                self.l,
                self.u,
                verbose=False,
                eps_abs=self.tol,
                eps_rel=self.tol,
                eps_prim_inf=1e-6,
                eps_dual_inf=1e-6,
                polishing=True,
                max_iter=self.max_iter,
                warm_starting=True,
                adaptive_rho=True,
            )
        else:
            self._solver.update(q=q, l=self.l, u=self.u, Ax=a_data)
        res = self._solver.solve(raise_error=False)
        dt = time.perf_counter() - t0
        raw = res.info.status
        val = int(res.info.status_val)
        S = self._osqp.SolverStatus
        if val == S.OSQP_SOLVED:
            status = "optimal"
        elif val == S.OSQP_SOLVED_INACCURATE:
            status = "inaccurate"
        elif val in (S.OSQP_PRIMAL_INFEASIBLE, S.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            status = "infeasible"
        elif val in (S.OSQP_DUAL_INFEASIBLE, S.OSQP_DUAL_INFEASIBLE_INACCURATE):
            status = "unbounded"
        else:
            status = "failed"
        if status in ("optimal", "inaccurate"):
            x = np.asarray(res.x)
            return SubproblemSolution(
                status, raw, x[self.lay.theta], x[self.lay.slack], None, dt, res.info.iter
            )
        cert = None
        if status == "infeasible":
            cert = np.asarray(res.prim_inf_cert)
        elif status == "unbounded":
            cert = np.asarray(res.dual_inf_cert)
        return SubproblemSolution(status, raw, None, None, cert, dt, res.info.iter)


class CvxpySolver:
    """The reference: the same subproblem in CVXPY, built once with Parameters (DPP).

    With ``rebuild=True`` a new problem is built from constants on every call (the naive loop).
    """

    def __init__(
        self, shape: SubproblemShape, solver: str = "clarabel", rebuild: bool = False, tol: float = 1e-7
    ) -> None:
        import cvxpy as cp

        self._cp = cp
        self.shape = shape
        self.solver = solver.upper()
        self.rebuild = rebuild
        self.tol = tol
        self.name = f"cvxpy-{solver}" + ("-rebuild" if rebuild else "")
        self._params: dict = {}
        if not rebuild:
            self._problem, self._theta, self._slack, self._cons = self._build(None)
            if not self._problem.is_dcp(dpp=True):
                raise AssertionError("subproblem is not DPP")

    def _value(self, name: str, shape, data: Optional[dict], **kw):
        cp = self._cp
        if data is not None:
            return data[name]
        p = cp.Parameter(shape, name=name, **kw)
        self._params[name] = p
        return p

    def _build(self, values: Optional[dict]):
        cp = self._cp
        sh = self.shape
        T, n, R = sh.n_knots, sh.n_joints, sh.n_rows
        knots = np.asarray(sh.row_knots, dtype=int)
        P = lambda name, shape, **kw: self._value(name, shape, values, **kw)  # noqa: E731
        theta = cp.Variable((T, n), name="theta")
        s = cp.Variable(R, name="slack")
        cons = []
        free = T - 1 if sh.fixed_final else T
        cons += [theta[:free] >= P("lower", (free, n)), theta[:free] <= P("upper", (free, n))]
        if sh.fixed_final:
            cons.append(theta[T - 1] == P("theta_final", (n,)))
        theta_init = P("theta_init", (1, n))
        diff = theta - cp.vstack([theta_init, theta[:-1]])
        if sh.has_step_limit:
            step = P("max_step", (T, n), nonneg=True)
            cons += [diff <= step, diff >= -step]
        cons.append(s >= 0)
        cost = P("slack_weight", (R,), nonneg=True) @ s if R else cp.Constant(0.0)
        if sh.use_l1:
            e = cp.Variable((T, n), name="epigraph")
            ref = P("reference", (T, n))
            cons += [theta - ref <= e, ref - theta <= e]
            cost = cost + P("l1_weight", (), nonneg=True) * cp.sum(e)
        if sh.velocity_weight > 0:
            cost = cost + sh.velocity_weight * cp.sum_squares(diff)
        if sh.proximal_weight > 0:
            cost = cost + sh.proximal_weight * cp.sum_squares(theta - P("theta_bar", (T, n)))
        # Row r: sum_j G[r, j] theta[t_r, j] + k_r (+ |L_r theta_{t_r} - m_r|^2) <= s_r.
        if R:
            row_theta = theta[knots, :]
            lin = cp.sum(cp.multiply(P("G", (R, n)), row_theta), axis=1) + P("k", (R,))
        if sh.second_order and R:
            rep = theta[np.repeat(knots, n), :]
            Y = cp.sum(cp.multiply(P("L", (R * n, n)), rep), axis=1) - P("m", (R * n,))
            for r in range(R):
                cons.append(cp.sum_squares(Y[r * n : (r + 1) * n]) + lin[r] <= s[r])
        elif R:
            cons.append(lin <= s)
        problem = cp.Problem(cp.Minimize(cost), cons)
        return problem, theta, s, cons

    def _values(self, data: SubproblemData) -> dict:
        sh = self.shape
        T, n = sh.n_knots, sh.n_joints
        knots = np.asarray(sh.row_knots, dtype=int)
        free = T - 1 if sh.fixed_final else T
        tb = data.theta_bar[knots]
        v = {
            "lower": data.lower[:free],
            "upper": data.upper[:free],
            "theta_init": data.theta_init.reshape(1, n),
        }
        if sh.n_rows:
            v["slack_weight"] = np.broadcast_to(np.asarray(data.slack_weight, dtype=float), (sh.n_rows,))
            v["G"] = data.row_grad
            v["k"] = data.row_value - np.einsum("rj,rj->r", data.row_grad, tb)
        if sh.fixed_final:
            v["theta_final"] = data.theta_final
        if sh.proximal_weight > 0:
            v["theta_bar"] = data.theta_bar
        if sh.has_step_limit:
            v["max_step"] = np.tile(data.max_step, (T, 1))
        if sh.use_l1:
            v["l1_weight"] = float(data.l1_weight)
            v["reference"] = data.reference
        if sh.second_order and sh.n_rows:
            L = data.row_sqrt_hess
            v["L"] = L.reshape(-1, n)
            v["m"] = np.einsum("rij,rj->ri", L, tb).ravel()
        return v

    def _solver_options(self) -> dict:
        tol = self.tol
        if self.solver == "CLARABEL":
            return {"tol_gap_abs": tol, "tol_gap_rel": tol, "tol_feas": tol}
        if self.solver == "ECOS":
            return {"abstol": tol, "reltol": tol, "feastol": tol, "max_iters": 200}
        if self.solver == "SCS":
            return {"eps_abs": 1e-6, "eps_rel": 1e-6, "max_iters": 20000}
        if self.solver == "OSQP":
            return {"eps_abs": tol, "eps_rel": tol, "max_iter": 20000, "polish": True}
        return {}

    def solve(self, data: SubproblemData) -> SubproblemSolution:
        cp = self._cp
        values = self._values(data)
        t0 = time.perf_counter()
        if self.rebuild:
            problem, theta, s, cons = self._build(values)
        else:
            for name, val in values.items():
                self._params[name].value = val
            problem, theta, s, cons = self._problem, self._theta, self._slack, self._cons
        try:
            problem.solve(solver=self.solver, warm_start=True, **self._solver_options())
            raw = str(problem.status)
        except cp.error.SolverError as exc:
            raw = f"solver error: {exc}"
        dt = time.perf_counter() - t0
        status = {
            "optimal": "optimal",
            "optimal_inaccurate": "inaccurate",
            "infeasible": "infeasible",
            "infeasible_inaccurate": "infeasible",
            "unbounded": "unbounded",
            "unbounded_inaccurate": "unbounded",
        }.get(raw, "failed")
        if status in ("optimal", "inaccurate") and theta.value is not None:
            return SubproblemSolution(status, raw, np.array(theta.value), np.array(s.value), None, dt)
        cert = None
        if status == "infeasible":
            duals = [np.atleast_1d(c.dual_value).ravel() for c in cons if c.dual_value is not None]
            cert = np.concatenate(duals) if duals else None
        return SubproblemSolution(status if status != "optimal" else "failed", raw, None, None, cert, dt)


def make_solver(shape: SubproblemShape, interface: str, solver: str, tol: float = 1e-7, max_iter: int = 4000):
    """A subproblem solver for a shape: direct Clarabel or OSQP, or CVXPY (DPP or rebuilt)."""
    if interface == "direct":
        if solver == "clarabel":
            return ClarabelSolver(shape, tol=tol, max_iter=min(max_iter, 200))
        if solver == "osqp":
            # ADMM reaches 1e-7 only slowly on these LP-like subproblems; 1e-5 plus polishing suffices.
            return OsqpSolver(shape, tol=max(tol, 1e-5), max_iter=max_iter)
    elif interface in ("cvxpy", "cvxpy_rebuild"):
        return CvxpySolver(shape, solver=solver, rebuild=interface == "cvxpy_rebuild", tol=tol)
    raise ValueError(f"no solver {solver!r} through interface {interface!r}")


def problem_size(shape: SubproblemShape) -> dict:
    """Size of a subproblem as the direct Clarabel formulation poses it (the paper's counts)."""
    s = ClarabelSolver(shape)
    return {
        "variables": int(s.lay.n_var),
        "linear_inequalities": int(s.n_linear),
        "equalities": int(s.n_equalities),
        "soc_constraints": int(s.n_soc),
        "soc_dimension": 6 if shape.second_order else 0,
    }
