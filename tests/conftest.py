"""What the test files share: the repository's ``scripts/`` imported as modules."""

from __future__ import annotations

import sys
from pathlib import Path
from types import ModuleType

SCRIPTS_DIR = Path(__file__).resolve().parent.parent / "scripts"


def import_script(name: str) -> ModuleType:
    """Import one of ``scripts/`` (e.g. ``"train"``) as a module, to call its ``main(argv)``."""
    sys.path.insert(0, str(SCRIPTS_DIR))
    try:
        return __import__(name)
    finally:
        sys.path.pop(0)


def subproblem_at(problem, model: str, radius_rad: float, proximal_weight: float, rng):
    """The shape, data and terms of one planner subproblem round the problem's initial guess
    perturbed by up to 0.05 rad (``rng``), as the solver tests pose it."""
    import numpy as np

    from nao_reach_env.robot_spec import LOWER_RAD, UPPER_RAD
    from scp_baseline.fastkin import split_hessian
    from scp_baseline.arm import subproblem_shape
    from scp_baseline.problem import PlannerSettings
    from scp_baseline.solvers import SubproblemData
    from scp_baseline.terms import build_terms

    terms = build_terms(problem)
    shape = subproblem_shape(problem, PlannerSettings(model=model, proximal_weight=proximal_weight), terms)
    theta = np.clip(problem.initial_guess() + rng.uniform(-0.05, 0.05, (problem.n_knots, 4)), LOWER_RAD, UPPER_RAD)
    if problem.fixed_final:
        theta[-1] = problem.theta_final_rad
    m = terms.model(theta)
    w = problem.weights
    data = SubproblemData(
        theta, np.maximum(theta - radius_rad, LOWER_RAD), np.minimum(theta + radius_rad, UPPER_RAD),
        problem.theta_init_rad, problem.theta_final_rad, problem.max_step_rad, problem.reference_rad,
        w.l1_reference, w.slack_per_m, m.value, m.grad,
        split_hessian(m.hess)[0] if model == "second_order" else None,
    )
    return shape, data, terms
