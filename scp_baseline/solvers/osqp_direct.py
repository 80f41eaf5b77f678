"""The first-order subproblem as a QP on OSQP directly: matrices assembled once, warm-started.

Serves interface ``"direct"``, solver ``"osqp"``, the first-order model only.
"""

from __future__ import annotations

import time

import numpy as np

from .base import (
    Backend,
    CooMatrix,
    SubproblemData,
    SubproblemShape,
    SubproblemSolution,
    VariableLayout,
    linear_cost,
    objective_hessian,
)

__all__ = ["OsqpSolver", "BACKENDS"]


class OsqpSolver:
    """The first-order (linearised) subproblem as a QP on OSQP, warm-started from its last solution."""

    name = "osqp"

    def __init__(self, shape: SubproblemShape, tol: float = 1e-7, max_iter: int = 4000) -> None:
        import osqp

        if shape.second_order:
            raise ValueError(
                f"shape.second_order={shape.second_order}: OsqpSolver solves the first-order model only"
            )
        self._osqp = osqp
        self.shape = shape
        T, n, R = shape.n_knots, shape.n_joints, shape.n_rows
        lay = self.lay = VariableLayout(shape)
        knots = np.asarray(shape.row_knots, dtype=int)
        coo = CooMatrix()
        self._box = r = coo.block(T * n)
        coo.add(r, lay.theta.ravel(), 1.0)
        if shape.has_step_limit:
            self._step = r = coo.block(T * n)
            coo.add(r, lay.theta.ravel(), 1.0)
            coo.add(r[n:], lay.theta[:-1].ravel(), -1.0)
        self._slack_rows = r = coo.block(R)
        coo.add(r, lay.slack, 1.0)
        self._lin_rows = r = coo.block(R)
        self._grad_pos = coo.n_entries() + np.arange(R * n)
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
        self.P = objective_hessian(shape, lay.n_var)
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
        return a_data, linear_cost(shape, self.lay, data)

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


def _make(shape: SubproblemShape, tol: float, max_iter: int) -> OsqpSolver:
    # ADMM reaches 1e-7 only slowly on these LP-like subproblems; 1e-5 plus polishing suffices.
    return OsqpSolver(shape, tol=max(tol, 1e-5), max_iter=max_iter)


BACKENDS = (Backend("direct", "osqp", ("first_order",), _make, warm_started=True),)
