"""The subproblem on Clarabel directly: matrices assembled once, values updated in place.

Serves interface ``"direct"``, solver ``"clarabel"``, both models (an SOCP or a QP). Also
:func:`problem_size`, the subproblem's size as this formulation poses it (the paper's counts).

The rows that cannot bind in a subproblem (:func:`~.base.inactive_rows`) are left out of the solve:
their slack is zero at the optimum, so the optimum is the same. Their cones are what an
interior-point iteration pays for: in the paper policy's replans, about two thirds of the arm's
second-order rows (the points far from every box) are such rows. A solver is kept for the last set
of kept rows and updated in place while that set stays the same.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from .base import (
    Backend,
    CooMatrix,
    SubproblemData,
    SubproblemShape,
    SubproblemSolution,
    VariableLayout,
    inactive_rows,
    linear_cost,
    objective_hessian,
)

__all__ = ["ClarabelSolver", "problem_size", "BACKENDS"]


# Factor rows with a smaller squared norm (an eigenvalue below 2e-18) are left out of the cones:
# they change the model by less than 1e-18 times |d|^2.
_FACTOR_ROW_TOL = 1e-18


class ClarabelSolver:
    """The subproblem on Clarabel, matrices assembled once and updated in place.

    Second-order rows become second-order cones ``|(2 L d, w - 1)| <= w + 1`` with
    ``w = s - c - g.d``, which is ``|L d|^2 <= w``: of dimension n + 2 (6 for the arm's 4 joints)
    as posed, and of 2 + the Hessian's number of positive eigenvalues as solved.
    """

    name = "clarabel"

    def __init__(self, shape: SubproblemShape, tol: float = 1e-7, max_iter: int = 200,
                 screen: bool = True) -> None:
        """``screen``: leave out the rows that cannot bind and the cones' zero factor rows;
        False: solve the whole subproblem as posed (the reference the screened solve is tested
        against)."""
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
        # The nonconvex rows' own constraint rows come last, after every other row.
        row_rows = self._soc_rows if shape.second_order else self._lin_rows[:, None]
        self._n_fixed_rows = int(row_rows.min()) if R else coo.n
        assert not R or row_rows.max() == coo.n - 1 and row_rows.size == coo.n - self._n_fixed_rows
        self._n_fixed_nonneg = self._n_fixed_rows - (n if shape.fixed_final else 0)
        # The CSR order of A's entries, to take a subset of its rows without scipy's indexing.
        order = sp.csc_matrix((np.arange(self.A.nnz, dtype=float), self.A.indices, self.A.indptr),
                              shape=self.A.shape).tocsr()
        self._csr_order = order.data.astype(np.int64)
        self._csr_indices = order.indices
        self._csr_indptr = order.indptr
        self.screen = bool(screen)
        self._kept_key: bytes | None = None
        self.last_rows_kept = R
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

    def _pose_rows(self, keep: np.ndarray, factor_rows: np.ndarray | None) -> None:
        """Set up the matrices' structure, the rows, columns and cones of a solve with the kept
        rows' constraints and slacks only, and of the second-order rows' factors only the rows
        ``factor_rows`` (R, n) marks."""
        shape, clarabel, lay = self.shape, self._clarabel, self.lay
        fixed = np.ones(self._n_fixed_rows, dtype=bool)
        fixed[self._slack_rows[~keep]] = False  # the sign rows of the slacks left out
        if shape.second_order:
            in_cone = np.concatenate([np.ones((keep.size, 2), dtype=bool), factor_rows], axis=1)[keep]
            row_rows = self._soc_rows[keep][in_cone]
            cone_dims = in_cone.sum(axis=1)
        else:
            row_rows = self._lin_rows[keep]
        rows = np.concatenate([np.flatnonzero(fixed), row_rows])
        cols = np.concatenate([lay.theta.ravel(), lay.slack[keep]] + ([lay.epi.ravel()] if shape.use_l1 else []))
        new_col = np.full(lay.n_var, -1, dtype=np.int64)
        new_col[cols] = np.arange(cols.size)
        start = self._csr_indptr[rows]
        length = self._csr_indptr[rows + 1] - start
        indptr = np.concatenate([[0], np.cumsum(length)])
        take = np.repeat(start - indptr[:-1], length) + np.arange(indptr[-1])
        # The kept rows touch only kept columns. The sub-matrix's entries carry their index into
        # A's data through the CSR-to-CSC sort.
        sub = sp.csr_matrix((self._csr_order[take].astype(float), new_col[self._csr_indices[take]], indptr),
                            shape=(rows.size, cols.size)).tocsc()
        self._sub_map = sub.data.astype(np.int64)
        self._sub_A = sub
        # P acts on theta alone, the first columns, which are all kept.
        P = self.P
        p_ptr = np.concatenate([P.indptr[: lay.N + 1], np.full(cols.size - lay.N, P.indptr[lay.N])])
        self._sub_P = sp.csc_matrix((P.data, P.indices, p_ptr), shape=(cols.size, cols.size))
        self._sub_rows, self._sub_cols = rows, cols
        K = int(keep.sum())
        cones = [clarabel.ZeroConeT(shape.n_joints)] if shape.fixed_final else []
        n_nonneg = self._n_fixed_nonneg - int((~keep).sum())
        if shape.second_order:
            cones.append(clarabel.NonnegativeConeT(n_nonneg))
            cones += [clarabel.SecondOrderConeT(int(d)) for d in cone_dims]
        else:
            cones.append(clarabel.NonnegativeConeT(n_nonneg + K))
        self._sub_cones = cones
        self.last_rows_kept = K

    def solve(self, data: SubproblemData) -> SubproblemSolution:
        a_data, b, q = self._fill(data)
        t0 = time.perf_counter()
        keep = ~inactive_rows(self.shape, data) if self.screen else np.ones(self.shape.n_rows, dtype=bool)
        factor_rows = None
        if self.shape.second_order and not self.screen:
            factor_rows = np.ones((self.shape.n_rows, self.shape.n_joints), dtype=bool)  # the whole cones
        elif self.shape.second_order:
            # A factor's row is sqrt(lambda / 2) times an eigenvector: the rows of the Hessian's
            # non-positive eigenvalues are zero, and add nothing to the cone but its size.
            factor_rows = np.einsum("rij,rij->ri", data.row_sqrt_hess, data.row_sqrt_hess) > _FACTOR_ROW_TOL
        key = keep.tobytes() + (b"" if factor_rows is None else factor_rows[keep].tobytes())
        if self._solver is None or key != self._kept_key:
            self._solver = self._kept_key = None
            self._pose_rows(keep, factor_rows)
            self._sub_A.data[:] = a_data[self._sub_map]
            self._solver = self._clarabel.DefaultSolver(
                self._sub_P, q[self._sub_cols], self._sub_A, b[self._sub_rows], self._sub_cones, self.settings)
            self._kept_key = key
        else:
            self._solver.update(q=q[self._sub_cols], A=a_data[self._sub_map], b=b[self._sub_rows])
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
            A = self._sub_A.copy()
            A.data[:] = a_data[self._sub_map]
            sol = self._clarabel.DefaultSolver(
                self._sub_P, q[self._sub_cols], A, b[self._sub_rows], self._sub_cones, self._retry_settings).solve()
            raw = f"{sol.status} (after {raw}, retried with equilibration)"
            self.retries += 1
        dt = time.perf_counter() - t0
        x = np.zeros(self.lay.n_var)
        x[self._sub_cols] = sol.x  # a slack left out is zero: its row holds at every feasible theta
        status = {
            "Solved": "optimal",
            "AlmostSolved": "inaccurate",
            "PrimalInfeasible": "infeasible",
            "AlmostPrimalInfeasible": "infeasible",
            "DualInfeasible": "unbounded",
            "AlmostDualInfeasible": "unbounded",
        }.get(str(sol.status), "failed")
        if status in ("optimal", "inaccurate"):
            return SubproblemSolution(status, raw, x[self.lay.theta], x[self.lay.slack], None, dt,
                                      sol.iterations)
        cert = None
        if status == "infeasible":
            # The multipliers of the rows left out are zero: a certificate of the rows solved is
            # one of all of them.
            cert = np.zeros(self.b.size)
            cert[self._sub_rows] = np.asarray(sol.z)
        elif status == "unbounded":
            cert = x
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
