"""The subproblem on Clarabel directly: matrices assembled once, values updated in place.

Serves interface ``"direct"``, solver ``"clarabel"``, both models (an SOCP or a QP). Also
:func:`problem_size`, the subproblem's size as this formulation poses it (the paper's counts).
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

__all__ = ["ClarabelSolver", "problem_size", "BACKENDS"]


class ClarabelSolver:
    """The subproblem on Clarabel, matrices assembled once and updated in place.

    Second-order rows become second-order cones of dimension n + 2 (6 for the arm's 4 joints)
    ``|(2 L d, w - 1)| <= w + 1`` with ``w = s - c - g.d``, which is ``|L d|^2 <= w``.
    """

    name = "clarabel"

    def __init__(self, shape: SubproblemShape, tol: float = 1e-7, max_iter: int = 200) -> None:
        import clarabel

        self._clarabel = clarabel
        self.shape = shape
        T, n, R = shape.n_knots, shape.n_joints, shape.n_rows
        lay = self.lay = VariableLayout(shape)
        knots = np.asarray(shape.row_knots, dtype=int)
        coo = CooMatrix()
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

        # Entries that change: located by the COO entry count so far.
        theta_cols = lay.theta[knots]  # (R, n)
        if not shape.second_order:
            r = coo.block(R)
            self._lin_rows = r
            self._grad_pos = coo.n_entries() + np.arange(R * n)
            coo.add(np.repeat(r, n), theta_cols.ravel(), 0.0)
            coo.add(r, lay.slack, -1.0)
            cones.append(clarabel.NonnegativeConeT(coo.n - n_nonneg_start))
        else:
            cones.append(clarabel.NonnegativeConeT(coo.n - n_nonneg_start))
            cone = n + 2  # |(2 L d, w - 1)| <= w + 1: two rows in w and the n of L d
            self._soc_rows = np.empty((R, cone), dtype=int)
            grad_pos = np.empty((R, 2, n), dtype=int)
            fac_pos = np.empty((R, n, n), dtype=int)
            for k in range(R):
                r = coo.block(cone)
                self._soc_rows[k] = r
                for j in (0, 1):
                    grad_pos[k, j] = coo.n_entries() + np.arange(n)
                    coo.add(np.full(n, r[j]), theta_cols[k], 0.0)
                    coo.add(r[j], lay.slack[k], -1.0)
                fac_pos[k] = coo.n_entries() + np.arange(n * n).reshape(n, n)
                coo.add(np.repeat(r[2:], n), np.tile(theta_cols[k], n), 0.0)
                cones.append(clarabel.SecondOrderConeT(cone))
            self._grad_pos = grad_pos
            self._fac_pos = fac_pos
        self.A, self._pos, _ = coo.to_csc(lay.n_var)
        self._coo_vals = np.concatenate(coo.vals)
        self.b = np.zeros(coo.n)
        self.cones = cones
        self.P = objective_hessian(shape, lay.n_var)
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
        # On the QP, iterative refinement of each KKT solve costs more than it saves: off, a first
        # plan's subproblems solve in two thirds of the time, in as many interior-point iterations
        # (the loop judges every step by the true merit). The SOCP keeps it: without, its answers
        # lose about 3e-4 in accuracy (tests/test_scp_loop.py).
        self.settings.iterative_refinement_enable = bool(shape.second_order)
        self._solver = None
        self._retry_settings = None
        self.retries = 0
        self.n_soc = R if shape.second_order else 0
        self.n_linear = int(coo.n - (n if shape.fixed_final else 0) - (n + 2) * self.n_soc)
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
        return a_data, b, linear_cost(shape, lay, data)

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


def _make(shape: SubproblemShape, tol: float, max_iter: int) -> ClarabelSolver:
    return ClarabelSolver(shape, tol=tol, max_iter=min(max_iter, 200))


BACKENDS = (Backend("direct", "clarabel", ("second_order", "first_order"), _make),)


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
