"""The reference: the subproblem in CVXPY, built once with Parameters (DPP) or rebuilt every call.

Serves interfaces ``"cvxpy"`` (DPP) and ``"cvxpy_rebuild"`` (a new problem from constants every
call, the naive loop), each with the solvers in ``_MODELS``. CVXPY is imported when a solver is
built, not with this module.
"""

from __future__ import annotations

import time
from functools import partial
from typing import Optional

import numpy as np

from .base import Backend, SubproblemData, SubproblemShape, SubproblemSolution

__all__ = ["CvxpySolver", "BACKENDS"]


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


def _make(shape: SubproblemShape, tol: float, max_iter: int, *, solver: str, rebuild: bool) -> CvxpySolver:
    # max_iter is not passed on: each solver's own limit is in CvxpySolver._solver_options.
    return CvxpySolver(shape, solver=solver, rebuild=rebuild, tol=tol)


# Solvers reached through CVXPY, with the models each solves (OSQP takes no cones).
_MODELS = {
    "clarabel": ("second_order", "first_order"),
    "ecos": ("second_order", "first_order"),
    "scs": ("second_order", "first_order"),
    "osqp": ("first_order",),
}

BACKENDS = tuple(
    Backend(interface, solver, models, partial(_make, solver=solver, rebuild=interface == "cvxpy_rebuild"),
            warm_started=interface == "cvxpy")
    for interface in ("cvxpy", "cvxpy_rebuild")
    for solver, models in _MODELS.items()
)
