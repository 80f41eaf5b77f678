"""The first-order subproblem as a QP on PIQP directly, posed afresh each solve with only the rows
that can be active.

Serves interface ``"direct"``, solver ``"piqp"``, the first-order model only.

Two things make it cheaper than the same QP on Clarabel:
- The joint limits, the trust box and the slacks' signs are variable bounds, which PIQP keeps
  apart from its constraint rows, and the step limits are two-sided rows (one row a bound pair).
- A row whose linear model stays negative over the whole box of the subproblem
  (:func:`~.base.inactive_rows`) cannot bind: its slack is zero at the optimum, so the row and its
  slack are left out. The optimum is the same. In the SCP policy's first plans most rows are
  such rows (a median of three quarters on one-box scenarios): the arm's points far from every box.

The row set changes between solves, so the solver is set up each time (no warm start; PIQP, an
interior-point method, would gain little from one). PIQP's duality-gap tolerances stay at its
defaults; ``tol`` sets its primal and dual residual tolerances. An infeasible subproblem comes
without a certificate: PIQP's multipliers are of the rows of that one solve.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from .base import (
    Backend,
    SubproblemData,
    SubproblemShape,
    SubproblemSolution,
    VariableLayout,
    inactive_rows,
    linear_cost,
    objective_hessian,
)

__all__ = ["PiqpSolver", "BACKENDS"]


class PiqpSolver:
    """The first-order (linearised) subproblem as a QP on PIQP, with the rows that cannot bind
    left out."""

    name = "piqp"

    def __init__(self, shape: SubproblemShape, tol: float = 1e-7, max_iter: int = 200) -> None:
        import piqp

        if shape.second_order:
            raise ValueError(
                f"shape.second_order={shape.second_order}: PiqpSolver solves the first-order model only"
            )
        self._piqp = piqp
        self.shape = shape
        self.tol = tol
        self.max_iter = max_iter
        T, n = shape.n_knots, shape.n_joints
        self.lay = VariableLayout(shape)
        self._knots = np.asarray(shape.row_knots, dtype=int)
        P = objective_hessian(shape, self.lay.n_var).tocsc()[: self.lay.N, : self.lay.N]
        self._P_theta = (P.data, P.indices, P.indptr)
        self._fixed = {}  # n_var -> (P, A): the matrices that do not change with the values
        # Step rows theta_t - theta_{t-1} (theta_{-1} = theta_init) as COO triplets on theta.
        N = T * n
        if shape.has_step_limit:
            rows = np.concatenate([np.arange(N), np.arange(n, N)])
            cols = np.concatenate([np.arange(N), np.arange(N - n)])
            vals = np.concatenate([np.ones(N), -np.ones(N - n)])
            self._step_coo = (rows, cols, vals)
        if shape.use_l1:
            # The epigraph rows theta_i - e_i and theta_i + e_i, two entries each: their row offsets,
            # their columns (theta_i, then e_i less the epigraph's first column, which moves with
            # the rows kept) and values, the same every solve.
            self._epi_rows = np.repeat(np.arange(N), 2)
            self._epi_cols = np.stack([np.arange(N), np.arange(N)], axis=1).ravel()
            self._epi_moves = np.tile([0, 1], N)
            self._epi_vals = {sign: np.tile([1.0, sign], N) for sign in (-1.0, 1.0)}
        self.last_rows_kept = shape.n_rows

    def _fixed_matrices(self, n_var: int):
        """P (the velocity cost on theta, nothing on the rest) and A (the final knot pinned), for
        ``n_var`` variables."""
        if n_var not in self._fixed:
            N, n = self.lay.N, self.shape.n_joints
            p_data, p_ind, p_ptr = self._P_theta
            P = sp.csc_matrix((p_data, p_ind, np.concatenate([p_ptr, np.full(n_var - N, p_ptr[-1])])),
                              shape=(n_var, n_var))
            A = None
            if self.shape.fixed_final:
                # One entry in each of the final knot's columns N - n .. N - 1, in CSC directly
                # (what scipy's conversion from triplets gives, at a fraction of its cost).
                indptr = np.concatenate([np.zeros(N - n + 1), np.arange(1, n + 1), np.full(n_var - N, n)])
                A = sp.csc_matrix((np.ones(n), np.arange(n, dtype=np.int32), indptr.astype(np.int32)),
                                  shape=(n, n_var))
            self._fixed[n_var] = (P, A)
        return self._fixed[n_var]

    def _pose(self, data: SubproblemData):
        """P, c, A, b, G, h_l, h_u, x_l, x_u and the kept rows, for this solve."""
        shape, lay = self.shape, self.lay
        T, n, N = shape.n_knots, shape.n_joints, lay.N
        keep = np.flatnonzero(~inactive_rows(shape, data))
        K = keep.size
        n_epi = N if shape.use_l1 else 0
        n_var = N + K + n_epi
        full_q = linear_cost(shape, lay, data)
        c = np.concatenate([full_q[:N], full_q[lay.slack[keep]], full_q[lay.epi.ravel()] if n_epi else []])
        P, A = self._fixed_matrices(n_var)
        x_l = np.concatenate([data.lower.ravel(), np.zeros(K), np.full(n_epi, -np.inf)])
        x_u = np.concatenate([data.upper.ravel(), np.full(K + n_epi, np.inf)])
        b = None
        if shape.fixed_final:
            # The final knot is pinned by equalities; its bounds are left open, as Clarabel's are.
            x_l[N - n:N] = -np.inf
            x_u[N - n:N] = np.inf
            b = np.asarray(data.theta_final, dtype=float)
        # G as COO triplets, sorted once into CSC: scipy's block helpers cost more than the solve
        # on problems this size.
        rows, cols, vals, lo, hi = [], [], [], [], []
        m = 0  # rows of G so far
        if shape.has_step_limit:
            r, k, v = self._step_coo
            rows.append(r)
            cols.append(k)
            vals.append(v)
            step = np.tile(data.max_step, T)
            offset = np.zeros(N)
            offset[:n] = data.theta_init
            lo.append(offset - step)
            hi.append(offset + step)
            m += N
        if K:
            g = data.row_grad[keep]
            knots = self._knots[keep]
            rows.append(m + np.repeat(np.arange(K), n + 1))
            cols.append(np.concatenate([lay.theta[knots], (N + np.arange(K))[:, None]], axis=1).ravel())
            vals.append(np.concatenate([g, -np.ones((K, 1))], axis=1).ravel())
            lo.append(np.full(K, -np.inf))
            hi.append(np.einsum("rj,rj->r", g, data.theta_bar[knots]) - data.row_value[keep])
            m += K
        if n_epi:
            ref = data.reference.ravel()
            epi_cols = self._epi_cols + (N + K) * self._epi_moves  # theta_i, then e_i = column N + K + i
            for sign in (-1.0, 1.0):  # theta - e <= ref <= theta + e
                rows.append(m + self._epi_rows)
                cols.append(epi_cols)
                vals.append(self._epi_vals[sign])
                m += N
            lo += [np.full(N, -np.inf), ref]
            hi += [ref, np.full(N, np.inf)]
        G = h_l = h_u = None
        if m:
            rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
            order = np.lexsort((rows, cols))
            indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=n_var))])
            # 32-bit indices, as scipy would make them (it checks and casts 64-bit ones, at a cost).
            G = sp.csc_matrix((vals[order], rows[order].astype(np.int32), indptr.astype(np.int32)),
                              shape=(m, n_var))
            h_l, h_u = np.concatenate(lo), np.concatenate(hi)
        return P, c, A, b, G, h_l, h_u, x_l, x_u, keep

    def solve(self, data: SubproblemData) -> SubproblemSolution:
        P, c, A, b, G, h_l, h_u, x_l, x_u, keep = self._pose(data)
        self.last_rows_kept = keep.size
        t0 = time.perf_counter()
        solver = self._piqp.SparseSolver()
        st = solver.settings
        st.verbose = False
        st.eps_abs = self.tol
        st.eps_rel = self.tol
        st.max_iter = self.max_iter
        solver.setup(P, c, A=A, b=b, G=G, h_l=h_l, h_u=h_u, x_l=x_l, x_u=x_u)
        code = solver.solve()
        dt = time.perf_counter() - t0
        piqp = self._piqp
        status = {
            piqp.PIQP_SOLVED: "optimal",
            piqp.PIQP_PRIMAL_INFEASIBLE: "infeasible",
            piqp.PIQP_DUAL_INFEASIBLE: "unbounded",
        }.get(code, "failed")
        res = solver.result
        iterations = int(res.info.iter)
        if status == "optimal":
            x = np.asarray(res.x)
            N = self.lay.N
            slack = np.zeros(self.shape.n_rows)
            slack[keep] = x[N:N + keep.size]
            theta = x[:N].reshape(self.shape.n_knots, self.shape.n_joints)
            return SubproblemSolution(status, str(code), theta, slack, None, dt, iterations)
        # PIQP's multipliers are of this solve's rows only (the kept ones vary), so no certificate.
        return SubproblemSolution(status, str(code), None, None, None, dt, iterations)


def _make(shape: SubproblemShape, tol: float, max_iter: int) -> PiqpSolver:
    return PiqpSolver(shape, tol=tol, max_iter=min(max_iter, 200))


BACKENDS = (Backend("direct", "piqp", ("first_order",), _make),)
