"""The constants of the paper's experiment, defined once (SI units).

*Motion Trajectory Generation for Robotic Manipulators via Sequential Convex Optimization*: the
Nao right arm moves from ``PAPER_THETA_INIT_RAD`` to ``PAPER_THETA_FINAL_RAD`` round a sphere
treated in the y-z plane only. The prototype measured lengths in decimetres, so its slack weight
delta = 1.5 per decimetre is 15 per metre here; gamma = 1.1 per radian is unchanged.
The env's paper scenario (`nao_reach_env.scenarios.paper_scenario`) and the planner's paper
problem (`scp_baseline.paper`) both read these.
"""

from __future__ import annotations

__all__ = [
    "PAPER_THETA_INIT_RAD", "PAPER_THETA_FINAL_RAD", "PAPER_SPHERE_CENTER_M", "PAPER_SPHERE_RADIUS_M",
    "PAPER_SPHERE_SAFETY", "DECIMETRES_PER_METRE", "DELTA_PER_M", "GAMMA_PER_RAD", "PAPER_N_KNOTS",
    "PAPER_ITERATIONS", "PAPER_TRUST_RADIUS_RAD",
]

PAPER_THETA_INIT_RAD = (1.0, 0.1, -0.4, 0.6)
PAPER_THETA_FINAL_RAD = (-1.0, 0.3, -0.5, 0.7)
PAPER_SPHERE_CENTER_M = (0.11, -0.06, 0.10)
PAPER_SPHERE_RADIUS_M = 0.08
PAPER_SPHERE_SAFETY = 1.2  # the sphere is inflated by this factor
DECIMETRES_PER_METRE = 10.0
DELTA_PER_M = 1.5 * DECIMETRES_PER_METRE  # the paper's delta = 1.5 per decimetre
GAMMA_PER_RAD = 1.1
PAPER_N_KNOTS = 15
PAPER_ITERATIONS = 12
PAPER_TRUST_RADIUS_RAD = 0.075
