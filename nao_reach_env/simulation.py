"""The PyBullet scene: the arm on its fixed torso, box obstacles and a target marker.

`ArmSimulation` alone owns the PyBullet client; every call passes its ``physicsClientId``.
The arm is driven by PyBullet's velocity motors with the joints' published torque limits, under
gravity. Contacts are read after every physics substep: between any arm link and a box, and
between the arm and the torso (self-collision restricted to those pairs).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import numpy as np
import pybullet as p

from .robot_spec import HAND_OFFSET_M, JOINTS, MAX_TORQUE_NM, N_JOINTS, WRIST_ORIGIN_M
from .urdf import URDF_PATH

__all__ = ["Contact", "ArmSimulation", "BoxSpec"]


@dataclass(frozen=True)
class BoxSpec:
    """An axis-aligned box in the torso frame."""

    center_m: tuple[float, float, float]
    half_extents_m: tuple[float, float, float]


@dataclass(frozen=True)
class Contact:
    """A contact (or near contact) between an arm link and another body, from PyBullet."""

    arm_link: str
    other: str  # "torso" or "box<i>"
    distance_m: float


_OBSTACLE_RGBA = (0.85, 0.2, 0.2, 0.75)
# Box shapes created before the world is rebuilt (PyBullet keeps every shape a body used).
_MAX_SHAPES = 1000
_TARGET_RGBA = (0.1, 0.75, 0.2, 0.9)


class ArmSimulation:
    """One PyBullet world with the Nao right arm, box obstacles and a target marker.

    Args:
        control_dt_s: control period; each `step` advances the physics by this much.
        substeps: physics steps per control period.
        gui: open the PyBullet GUI instead of a headless (DIRECT) client.
        solver_iterations: PyBullet constraint-solver iterations per physics step.
    """

    def __init__(self, control_dt_s: float = 0.02, substeps: int = 4, gui: bool = False,
                 solver_iterations: int = 50) -> None:
        if control_dt_s <= 0 or not np.isfinite(control_dt_s):
            raise ValueError(f"control_dt_s={control_dt_s} must be positive and finite")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps={substeps} must be a positive integer")
        self.control_dt_s = float(control_dt_s)
        self.substeps = int(substeps)
        self.physics_dt_s = self.control_dt_s / self.substeps
        self.gui = gui
        if gui and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
            raise RuntimeError("render_mode='human' opens the PyBullet GUI, which needs a display (DISPLAY is "
                               "not set); use render_mode='rgb_array' to render headless")
        self._client = p.connect(p.GUI if gui else p.DIRECT)
        if self._client < 0:
            raise RuntimeError("could not connect to PyBullet")
        self.solver_iterations = int(solver_iterations)
        self._forces = list(MAX_TORQUE_NM)
        try:
            self._build_world()
        except Exception:
            p.disconnect(physicsClientId=self._client)
            raise

    def _build_world(self) -> None:
        """Load the arm and the target marker into an empty world (at start and after a rebuild)."""
        c = self._client
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        p.setTimeStep(self.physics_dt_s, physicsClientId=c)
        p.setPhysicsEngineParameter(numSolverIterations=self.solver_iterations, deterministicOverlappingPairs=1,
                                    physicsClientId=c)
        flags = p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_SELF_COLLISION
        self.robot = p.loadURDF(str(URDF_PATH), [0.0, 0.0, 0.0], useFixedBase=True, flags=flags,
                                physicsClientId=c)
        names = [p.getJointInfo(self.robot, i, physicsClientId=c)[12].decode()
                 for i in range(p.getNumJoints(self.robot, physicsClientId=c))]
        self.link_names: dict[int, str] = {-1: "torso", **dict(enumerate(names))}
        self.joint_indices = list(range(N_JOINTS))
        self.hand_link = names.index("RHand")
        # Self-collision only between the torso and the arm's links with collision shapes.
        arm_links = [i for i in range(len(names))
                     if p.getCollisionShapeData(self.robot, i, physicsClientId=c)]
        self.arm_links = arm_links
        for a in range(-1, len(names)):
            for b in range(a + 1, len(names)):
                keep = a == -1 and b in arm_links
                if not keep:
                    p.setCollisionFilterPair(self.robot, self.robot, a, b, 0, physicsClientId=c)
        # Motors: velocity control with the published torque limits; disable default damping.
        for i in range(len(names)):
            p.changeDynamics(self.robot, i, linearDamping=0.0, angularDamping=0.0, physicsClientId=c)
        self._obstacles: list[int] = []
        self._obstacle_shapes: list[tuple[int, int]] = []
        self._obstacle_half_extents: list[tuple[float, ...]] = []
        self._body_names: dict[int, str] = {self.robot: "torso"}
        visual = p.createVisualShape(p.GEOM_SPHERE, radius=0.015, rgbaColor=_TARGET_RGBA, physicsClientId=c)
        self.target_marker = p.createMultiBody(0.0, -1, visual, basePosition=[0.0, 0.0, -1.0],
                                               physicsClientId=c)
        self.obstacles: list[BoxSpec] = []
        self._shapes_created = 0


    # ----------------------------------------------------------------- state
    @property
    def client(self) -> int:
        """The PyBullet client id (owned by this object)."""
        return self._client

    def reset_arm(self, q_rad: np.ndarray) -> None:
        """Place the arm at ``q_rad`` at rest."""
        c = self._client
        for i, qi in zip(self.joint_indices, np.asarray(q_rad, dtype=float)):
            p.resetJointState(self.robot, i, float(qi), 0.0, physicsClientId=c)
        p.setJointMotorControlArray(self.robot, self.joint_indices, p.VELOCITY_CONTROL,
                                    targetVelocities=[0.0] * N_JOINTS, forces=self._forces,
                                    physicsClientId=c)

    def joint_state(self) -> tuple[list[float], list[float]]:
        """Joint angles (rad) and velocities (rad/s)."""
        states = p.getJointStates(self.robot, self.joint_indices, physicsClientId=self._client)
        return [s[0] for s in states], [s[1] for s in states]

    def hand_position(self) -> tuple[float, float, float]:
        """The hand frame's position in the torso frame (m), as PyBullet computes it."""
        return p.getLinkState(self.robot, self.hand_link, computeForwardKinematics=1,
                              physicsClientId=self._client)[4]

    def set_obstacles(self, boxes: list[BoxSpec]) -> None:
        """Replace the obstacle boxes (static bodies); reuse bodies whose size is unchanged."""
        c = self._client
        sizes = [tuple(float(v) for v in b.half_extents_m) for b in boxes]
        if sizes != self._obstacle_half_extents and self._shapes_created + len(sizes) > _MAX_SHAPES:
            # PyBullet never frees a collision shape once a body used it: rebuild the world
            # before the shapes pile up (the arm's state is set again by the caller's reset).
            p.resetSimulation(physicsClientId=c)
            self._build_world()
        if sizes != self._obstacle_half_extents:
            # PyBullet keeps a removed body's shapes registered (removeCollisionShape refuses them).
            for body in self._obstacles:
                p.removeBody(body, physicsClientId=c)
            self._obstacles, self._obstacle_shapes = [], []
            self._body_names = {self.robot: "torso"}
            for i, half in enumerate(sizes):
                col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
                vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=_OBSTACLE_RGBA,
                                          physicsClientId=c)
                body = p.createMultiBody(0.0, col, vis, basePosition=list(boxes[i].center_m), physicsClientId=c)
                self._obstacles.append(body)
                self._shapes_created += 1
                self._obstacle_shapes.append((col, vis))
                self._body_names[body] = f"box{i}"
            self._obstacle_half_extents = sizes
        self.move_obstacles([b.center_m for b in boxes])
        self.obstacles = list(boxes)

    def move_obstacles(self, centers_m: list) -> None:
        """Move the obstacle boxes to new centres (same count and sizes)."""
        c = self._client
        for body, center in zip(self._obstacles, centers_m):
            p.resetBasePositionAndOrientation(body, [float(v) for v in center], [0, 0, 0, 1], physicsClientId=c)
        self.obstacles = [BoxSpec(tuple(float(v) for v in center), half)
                          for center, half in zip(centers_m, self._obstacle_half_extents)]

    def set_target(self, target_m: np.ndarray) -> None:
        """Move the (visual-only) target marker."""
        p.resetBasePositionAndOrientation(self.target_marker, [float(v) for v in target_m], [0, 0, 0, 1],
                                          physicsClientId=self._client)

    # ----------------------------------------------------------------- dynamics
    def step(self, velocity_rad_s: list[float], margin_m: float) -> list[Contact]:
        """Drive the joints' velocity motors at ``velocity_rad_s`` for one control period.

        Returns the contacts closer than ``margin_m`` at any substep's state, the final one included.
        """
        c = self._client
        p.setJointMotorControlArray(self.robot, self.joint_indices, p.VELOCITY_CONTROL,
                                    targetVelocities=velocity_rad_s, forces=self._forces, physicsClientId=c)
        contacts: list[Contact] = []
        for _ in range(self.substeps):
            p.stepSimulation(physicsClientId=c)
            # The manifolds hold the contacts of this substep's start state.
            contacts += self._read_contacts(margin_m)
        contacts += self.contacts(margin_m)  # the final state
        return contacts

    def contacts(self, margin_m: float) -> list[Contact]:
        """Run collision detection on the current state and return contacts closer than ``margin_m``."""
        p.performCollisionDetection(physicsClientId=self._client)
        return self._read_contacts(margin_m)

    def _read_contacts(self, margin_m: float) -> list[Contact]:
        found = []
        for cp in p.getContactPoints(bodyA=self.robot, physicsClientId=self._client):
            if cp[8] > margin_m:
                continue
            body_b, link_a, link_b = cp[2], cp[3], cp[4]
            if body_b == self.robot:  # self-collision: one side is the torso (base, -1)
                arm = link_b if link_a == -1 else link_a
                found.append(Contact(self.link_names[arm], "torso", float(cp[8])))
            elif body_b in self._body_names:
                found.append(Contact(self.link_names[link_a], self._body_names[body_b], float(cp[8])))
        return found

    # ----------------------------------------------------------------- rendering
    def render(self, width: int = 480, height: int = 360, target_m: np.ndarray | None = None) -> np.ndarray:
        """An RGB image (height, width, 3) uint8 framing the arm, the target and the boxes (headless).

        The camera looks from the robot's front right, slightly above, and frames the arm's reach
        (so it stays still during an episode), the target and the boxes.
        """
        c = self._client
        shoulder = np.asarray(JOINTS[0].origin_m)
        reach = float(np.linalg.norm(JOINTS[2].origin_m) + np.linalg.norm(np.add(WRIST_ORIGIN_M, HAND_OFFSET_M)))
        points = [shoulder + reach * d for d in np.vstack([np.eye(3), -np.eye(3)])]
        if target_m is not None:
            points.append(np.asarray(target_m))
        for box in self.obstacles:
            corners = np.array(np.meshgrid(*[(-1.0, 1.0)] * 3)).reshape(3, -1).T
            points += list(np.asarray(box.center_m) + corners * np.asarray(box.half_extents_m))
        pts = np.array(points)
        center = (pts.min(axis=0) + pts.max(axis=0)) / 2.0
        radius = float(np.linalg.norm(pts - center, axis=1).max())
        fov_deg = 40.0
        distance = 1.0 * radius / np.sin(np.radians(fov_deg / 2.0))
        direction = np.array([1.0, -0.9, 0.55])
        eye = center + distance * direction / np.linalg.norm(direction)
        view = p.computeViewMatrix(eye.tolist(), center.tolist(), [0.0, 0.0, 1.0], physicsClientId=c)
        proj = p.computeProjectionMatrixFOV(fov_deg, width / height, 0.01, 10.0, physicsClientId=c)
        renderer = p.ER_BULLET_HARDWARE_OPENGL if self.gui else p.ER_TINY_RENDERER
        _, _, rgba, _, _ = p.getCameraImage(width, height, view, proj, renderer=renderer, shadow=0,
                                            lightDirection=[1.0, -0.5, 2.0], physicsClientId=c)
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        if self._client is not None and self._client >= 0:
            if p.isConnected(physicsClientId=self._client):
                p.disconnect(physicsClientId=self._client)
            self._client = -1

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
