"""The Nao H25 right arm's published figures: the one source of truth for the model.

Every number the URDF, the analytic kinematics, the simulation and the planner's clearance
margins use comes from this module. SI units: metres, radians, kilograms, seconds.
At the zero configuration every frame has the torso's orientation: +x forward, +y the robot's
left, +z up; at zero angles the arm points straight forward.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "JointSpec",
    "InertialSpec",
    "CapsuleSpec",
    "JOINTS",
    "WRIST_ORIGIN_M",
    "HAND_OFFSET_M",
    "INERTIALS",
    "LINK_CAPSULES",
    "TORSO_HALF_EXTENTS_M",
    "TORSO_CENTER_M",
    "TORSO_CLEARANCE_M",
    "JOINT_NAMES",
    "LOWER_RAD",
    "UPPER_RAD",
    "MAX_SPEED_RAD_S",
    "MAX_TORQUE_NM",
    "N_JOINTS",
]


@dataclass(frozen=True)
class JointSpec:
    """One revolute joint: its name, parent and child links, origin in the parent frame, axis, limits."""

    name: str
    parent: str
    child: str
    origin_m: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower_rad: float
    upper_rad: float
    max_speed_rad_s: float
    max_torque_nm: float


@dataclass(frozen=True)
class InertialSpec:
    """Mass, centre of mass (in the link's frame) and inertia (about the centre of mass) of a link."""

    link: str
    mass_kg: float
    com_m: tuple[float, float, float]
    # ixx, iyy, izz, ixy, ixz, iyz
    inertia_kg_m2: tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class CapsuleSpec:
    """A collision capsule of a link: the segment from ``start_m`` to ``end_m`` in the link's frame."""

    link: str
    start_m: tuple[float, float, float]
    end_m: tuple[float, float, float]
    radius_m: float


# The four actuated joints, in the order of q.
JOINTS: tuple[JointSpec, ...] = (
    JointSpec("RShoulderPitch", "torso", "RShoulder", (0.0, -0.098, 0.100), (0.0, 1.0, 0.0),
              -2.0857, 2.0857, 8.26797, 1.329),
    JointSpec("RShoulderRoll", "RShoulder", "RBicep", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0),
              -1.3265, 0.3142, 7.19407, 1.783),
    JointSpec("RElbowYaw", "RBicep", "RElbow", (0.105, -0.015, 0.0), (1.0, 0.0, 0.0),
              -2.0857, 2.0857, 8.26797, 1.547),
    JointSpec("RElbowRoll", "RElbow", "RForeArm", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0),
              0.0349, 1.5446, 7.19407, 1.532),
)

# RWristYaw is fixed at 0 in this model: RForeArm -> RWrist, then RWrist -> RHand (end effector).
WRIST_YAW = JointSpec("RWristYaw", "RForeArm", "RWrist", (0.05595, 0.0, 0.0), (1.0, 0.0, 0.0),
                      -1.8239, 1.8239, 24.6229, 0.4075)
WRIST_ORIGIN_M: tuple[float, float, float] = WRIST_YAW.origin_m
HAND_OFFSET_M: tuple[float, float, float] = (0.05775, 0.0, -0.01231)

INERTIALS: tuple[InertialSpec, ...] = (
    InertialSpec("torso", 1.04956, (-0.00413, 0.0, 0.04342),
                 (3.08361e-3, 2.88350e-3, 1.59240e-3, 1.43116e-5, -3.30211e-5, -2.70793e-5)),
    InertialSpec("RShoulder", 0.09304, (-0.00165, 0.02663, 0.00014),
                 (1.83025e-5, 1.39005e-5, 2.01862e-5, -2.06011e-6, 1.88776e-9, 3.66592e-7)),
    InertialSpec("RBicep", 0.15777, (0.02455, -0.00563, 0.0033),
                 (1.03401e-4, 2.70770e-4, 2.54529e-4, 5.48849e-5, -1.32643e-5, 9.16707e-6)),
    InertialSpec("RElbow", 0.06483, (-0.02744, 0.0, -0.00014),
                 (5.59588e-6, 2.66179e-5, 2.76294e-5, 4.21e-9, 2.92241e-7, -1.84e-9)),
    InertialSpec("RForeArm", 0.07761, (0.02556, -0.00281, 0.00076),
                 (2.47331e-5, 3.84719e-5, 3.59319e-5, -3.24180e-6, 9.06451e-7, -1.38804e-7)),
    InertialSpec("RWrist", 0.18533, (0.03434, 0.00088, 0.00308),
                 (6.86477e-5, 1.35756e-4, 1.33228e-4, 1.13165e-5, -2.87254e-6, 3.68003e-6)),
)

# Simple collision shapes of about the real size (the maker's meshes are not redistributable).
# Upper arm: shoulder to elbow, radius 0.03 m; forearm: elbow to wrist, radius 0.025 m;
# hand: wrist to hand point, radius 0.03 m.
LINK_CAPSULES: tuple[CapsuleSpec, ...] = (
    CapsuleSpec("RBicep", (0.0, 0.0, 0.0), JOINTS[2].origin_m, 0.03),
    CapsuleSpec("RForeArm", (0.0, 0.0, 0.0), WRIST_ORIGIN_M, 0.025),
    CapsuleSpec("RWrist", (0.0, 0.0, 0.0), HAND_OFFSET_M, 0.03),
)

# Torso collision box, 0.10 x 0.12 x 0.20 m around the torso origin: 2 cm narrower than the
# documented ~0.14 m so that the arm hanging straight down (0.098 m out from the midline, radius
# 0.03 m) keeps 8 mm of clearance, as on the real robot; and centred 1.5 cm behind the origin so
# that the paper's start configuration, whose hand is 7.4 cm in front of the origin at belly
# height, is clear of it (by 6 mm) rather than 9 mm inside it.
TORSO_CENTER_M: tuple[float, float, float] = (-0.015, 0.0, 0.0)
TORSO_HALF_EXTENTS_M: tuple[float, float, float] = (0.05, 0.06, 0.10)
# The upper arm passes 8 mm from the torso at the shoulder whatever the angles, so the torso has
# its own, smaller margin: sampled starts keep this much from it, and a collision with the torso
# is counted at min(collision margin, TORSO_CLEARANCE_M) (a larger margin would flag every state).
TORSO_CLEARANCE_M = 0.006

N_JOINTS: int = len(JOINTS)
JOINT_NAMES: tuple[str, ...] = tuple(j.name for j in JOINTS)
LOWER_RAD: np.ndarray = np.array([j.lower_rad for j in JOINTS])
UPPER_RAD: np.ndarray = np.array([j.upper_rad for j in JOINTS])
MAX_SPEED_RAD_S: np.ndarray = np.array([j.max_speed_rad_s for j in JOINTS])
MAX_TORQUE_NM: np.ndarray = np.array([j.max_torque_nm for j in JOINTS])
for _a in (LOWER_RAD, UPPER_RAD, MAX_SPEED_RAD_S, MAX_TORQUE_NM):
    _a.setflags(write=False)
