"""Sequential convex programming (SCP) trajectory planner for the Nao right arm.

    from scp_baseline import PlanningProblem, PlannerSettings, Planner
    result = Planner(PlannerSettings()).plan(problem)

See :mod:`scp_baseline.problem` for the problem and settings, :mod:`scp_baseline.scp` for the
loop (robot-free), :mod:`scp_baseline.arm` for the arm's problem in it, :mod:`scp_baseline.optimizer`
for the planner and its result, :mod:`scp_baseline.solvers` for the subproblem solvers,
:mod:`scp_baseline.paper` for the paper's experiment.
"""

from .optimizer import IterationRecord, Planner, PlanResult, PlanStatus, plan
from .policy import PolicyState, SCPPolicy, SCPPolicyConfig, Stage
from .problem import (
    Clearance,
    KnotBoxes,
    ObjectiveWeights,
    ObstacleBox,
    PlannerSettings,
    PlanningProblem,
    straight_line,
)

__all__ = [
    "Clearance",
    "IterationRecord",
    "KnotBoxes",
    "ObjectiveWeights",
    "ObstacleBox",
    "Planner",
    "PlanResult",
    "PlanStatus",
    "PlannerSettings",
    "PlanningProblem",
    "PolicyState",
    "SCPPolicy",
    "SCPPolicyConfig",
    "Stage",
    "plan",
    "straight_line",
]
