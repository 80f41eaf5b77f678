"""The PyBullet scene: the arm on its fixed torso, box obstacles and a target marker.

`ArmSimulation` alone owns the PyBullet client; every call passes its ``physicsClientId``.

The joints are position-controlled servos, as on the real Nao: each control period the velocity
command is integrated into a position target, which PyBullet's position motors track with the
joints' published torque limits and a speed cap (``maxVelocity``), under gravity. A zero command
therefore holds the arm where it is (a velocity motor only damps motion, so a torque-limited
joint creeps under the constraint solver's residual).

Collisions are measured with PyBullet's closest-point queries after every physics substep:
between every arm link and each box, and between each arm link and the torso, up to the caller's
margin. The boxes' and the torso's collision margins are set to zero so that these distances are
the exact capsule-box distances (`geometry.arm_box_clearance`), not those of boxes with rounded
edges. A query is skipped while a joint-space bound proves the pair still clear of the margin.
The upper arm's capsule is never more than 8 mm from the torso (at the shoulder), so the torso
is checked at min(margin, robot_spec.TORSO_CLEARANCE_M = 6 mm): a larger margin would count
every state as a torso contact.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pybullet as p

from .box import Box
from .controller import SOLVER_GUARD_BAND
from .robot_spec import (HAND_OFFSET_M, JOINTS, LINK_CAPSULES, LOWER_RAD, MAX_SPEED_RAD_S, MAX_TORQUE_NM, N_JOINTS,
                         TORSO_CLEARANCE_M, UPPER_RAD, WRIST_ORIGIN_M)
from .urdf import URDF_PATH

__all__ = ["Contact", "ArmSimulation", "CONTROL_MODES"]

CONTROL_MODES = ("position", "velocity")


@dataclass(frozen=True)
class Contact:
    """An arm link closer than the margin to another body, with the distance PyBullet measured."""

    arm_link: str
    other: str  # "torso" or "box<i>"
    distance_m: float


_OBSTACLE_RGBA = (0.85, 0.2, 0.2, 0.75)
# Box shapes created before the world is rebuilt (PyBullet keeps every shape a body used).
_MAX_SHAPES = 1000
_TARGET_RGBA = (0.1, 0.75, 0.2, 0.9)
# The position servo's target stays within this angle of the measured joint angle, so a blocked
# joint does not wind its target up and jump when it is freed. It is also kept within the joint's
# limits, so a joint an impact pushed past one is driven back inside.
_TARGET_WINDOW_RAD = 0.05
_SPEEDS = [float(v) for v in MAX_SPEED_RAD_S]
_LOWER = [float(v) for v in LOWER_RAD]
_UPPER = [float(v) for v in UPPER_RAD]
# The speed cap of a joint found past a position limit (after an impact): the largest command's.
_RECOVERY_CAPS = [SOLVER_GUARD_BAND * v for v in _SPEEDS]
# Closest-point queries look this far past the margin, so a pair found clear by more can skip
# the queries of the next substeps while the bound in `ArmSimulation._closest` allows.
_QUERY_BUFFER_M = 0.05


def _levers(link: str) -> list[float]:
    """For each joint, the farthest any point of ``link``'s capsule can be from that joint's axis (m).

    The shoulder joints' axes pass through the shoulder, the elbow joints' through the elbow; a
    point moves at most this times the joint's rotation, so its displacement over a change of
    angles dq is at most sum_j lever_j |dq_j|.
    """
    upper = float(np.linalg.norm(JOINTS[2].origin_m))
    forearm = float(np.linalg.norm(WRIST_ORIGIN_M))
    hand = float(np.linalg.norm(HAND_OFFSET_M))
    radius = {c.link: c.radius_m for c in LINK_CAPSULES}[link]
    if link == "RBicep":
        return [upper + radius, upper + radius, 0.0, 0.0]
    if link == "RForeArm":
        return [upper + forearm + radius] * 2 + [forearm + radius] * 2
    if link == "RWrist":
        return [upper + forearm + hand + radius] * 2 + [forearm + hand + radius] * 2
    raise ValueError(f"link={link!r} has no collision capsule")


# A position servo's speed cap: its command plus _CATCH_UP_RAD_S, and at least _HOLD_CAP_RAD_S
# (a lower cap lets gravity win: the servo falls behind and its target window drags along),
# never above the published limit. So a fast command (a fraction of the limit) is not overshot.
_CATCH_UP_RAD_S = 0.05
_HOLD_CAP_RAD_S = 1.0


class ArmSimulation:
    """One PyBullet world with the Nao right arm, box obstacles and a target marker.

    Args:
        control_dt_s: control period; each `step` advances the physics by this much.
        substeps: physics steps per control period.
        gui: open the PyBullet GUI instead of a headless (DIRECT) client.
        solver_iterations: PyBullet constraint-solver iterations per physics step. The servos'
            speed caps hold only as far as the projected Gauss-Seidel solver converges: with 50,
            RShoulderPitch at its cap (0.956 x its limit) reached 1.054 x its limit within a
            substep while RShoulderRoll's motor reversed (`tests/test_physics.py` replays the
            case); with 100 it reaches 0.971 x, with 200 0.957 x.
        control: "position" (servos tracking the integrated velocity command, the default) or
            "velocity" (PyBullet velocity motors, kept for comparison).
        exact_solver: use PyBullet's Dantzig LCP solver instead of projected Gauss-Seidel.
        position_gain, velocity_gain: the position servos' gains (PyBullet's ``positionGain`` and
            ``velocityGain``: the fraction of the position error, and of the speed error, the
            motor constraint removes per physics step).
    """

    def __init__(self, control_dt_s: float = 0.02, substeps: int = 2, gui: bool = False,
                 solver_iterations: int = 100, control: str = "position", exact_solver: bool = False,
                 position_gain: float = 0.3, velocity_gain: float = 1.0) -> None:
        if control_dt_s <= 0 or not np.isfinite(control_dt_s):
            raise ValueError(f"control_dt_s={control_dt_s} must be positive and finite")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps={substeps} must be a positive integer")
        if int(solver_iterations) != solver_iterations or solver_iterations < 1:
            raise ValueError(f"solver_iterations={solver_iterations} must be a positive integer")
        if control not in CONTROL_MODES:
            raise ValueError(f"control={control!r} is not one of {CONTROL_MODES}")
        self.control_dt_s = float(control_dt_s)
        self.substeps = int(substeps)
        self.physics_dt_s = self.control_dt_s / self.substeps
        self.gui = gui
        self.control = control
        for name, value in (("position_gain", position_gain), ("velocity_gain", velocity_gain)):
            if not (np.isfinite(value) and 0.0 < value <= 1.0):
                raise ValueError(f"{name}={value} must be in (0, 1]")
        self.position_gain = float(position_gain)
        self.velocity_gain = float(velocity_gain)
        self._position_gains = [self.position_gain] * N_JOINTS
        self._velocity_gains = [self.velocity_gain] * N_JOINTS
        self.exact_solver = bool(exact_solver)
        if gui and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
            raise RuntimeError("render_mode='human' opens the PyBullet GUI, which needs a display (DISPLAY is "
                               "not set); use render_mode='rgb_array' to render headless")
        self._client = p.connect(p.GUI if gui else p.DIRECT)
        if self._client < 0:
            raise RuntimeError("could not connect to PyBullet")
        self.solver_iterations = int(solver_iterations)
        self._forces = [float(f) for f in MAX_TORQUE_NM]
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
        params = {"numSolverIterations": self.solver_iterations, "deterministicOverlappingPairs": 1}
        if self.exact_solver:
            params["constraintSolverType"] = p.CONSTRAINT_SOLVER_LCP_DANTZIG
        p.setPhysicsEngineParameter(**params, physicsClientId=c)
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
        # The torso box without Bullet's rounding margin: distances to it are exact.
        p.changeDynamics(self.robot, -1, collisionMargin=0.0, physicsClientId=c)
        for i in range(len(names)):
            p.changeDynamics(self.robot, i, linearDamping=0.0, angularDamping=0.0, physicsClientId=c)
        self._obstacles: list[int] = []
        self._obstacle_half_extents: list[tuple[float, ...]] = []
        self._body_names: dict[int, str] = {self.robot: "torso"}
        visual = p.createVisualShape(p.GEOM_SPHERE, radius=0.015, rgbaColor=_TARGET_RGBA, physicsClientId=c)
        self.target_marker = p.createMultiBody(0.0, -1, visual, basePosition=[0.0, 0.0, -1.0],
                                               physicsClientId=c)
        self.obstacles: list[Box] = []
        self._shapes_created = 0
        self._target_rad = [0.0] * N_JOINTS
        # The speed caps the motors hold (PyBullet keeps a joint's maxVelocity until it is sent
        # again; setJointMotorControlArray leaves it as it is); None: not sent yet.
        self._caps_sent: list[float | None] = [None] * N_JOINTS
        # The joint angles and velocities now, when known without a read (None: read them).
        self._state_now: tuple[list[float], list[float]] | None = None
        self._torso_pairs = [(link, self.link_names[link]) for link in arm_links]
        self._levers = {link: _levers(names[link]) for link in arm_links}
        # The last measured distances of each (body, arm link) pair, with the angles they were measured at.
        self._known: dict = {}
        self._q_now: list[float] | None = None

    # ----------------------------------------------------------------- state
    @property
    def client(self) -> int:
        """The PyBullet client id (owned by this object)."""
        return self._client

    def reset_arm(self, q_rad: Sequence[float]) -> None:
        """Place the arm at ``q_rad`` at rest, its servos holding that configuration."""
        c = self._client
        q = [float(v) for v in np.asarray(q_rad, dtype=float)]
        for i, qi in zip(self.joint_indices, q):
            p.resetJointState(self.robot, i, qi, 0.0, physicsClientId=c)
        self._target_rad = list(q)
        self._q_now = list(q)  # the angles now (None: read them)
        self._state_now = (list(q), [0.0] * N_JOINTS)
        self._known.clear()
        if self.control == "velocity":
            p.setJointMotorControlArray(self.robot, self.joint_indices, p.VELOCITY_CONTROL,
                                        targetVelocities=[0.0] * N_JOINTS, forces=self._forces, physicsClientId=c)

    def joint_state(self) -> tuple[list[float], list[float]]:
        """Joint angles (rad) and velocities (rad/s)."""
        if self._state_now is not None:
            q, qd = self._state_now
            return list(q), list(qd)
        states = p.getJointStates(self.robot, self.joint_indices, physicsClientId=self._client)
        return [s[0] for s in states], [s[1] for s in states]

    def hand_position(self) -> tuple[float, float, float]:
        """The hand frame's position in the torso frame (m), as PyBullet computes it."""
        return p.getLinkState(self.robot, self.hand_link, computeForwardKinematics=1,
                              physicsClientId=self._client)[4]

    def set_obstacles(self, boxes: Sequence[Box]) -> None:
        """Replace the obstacle boxes (static bodies); reuse bodies whose size is unchanged."""
        c = self._client
        boxes = [b if isinstance(b, Box) else Box(b.center_m, b.half_extents_m) for b in boxes]
        for i, b in enumerate(boxes):
            if not b.is_finite:
                raise ValueError(f"boxes[{i}].half_extents_m={list(b.half_extents_m)} must be finite in the scene")
        sizes = [b.half_extents_m for b in boxes]
        if sizes != self._obstacle_half_extents and self._shapes_created + len(sizes) > _MAX_SHAPES:
            # PyBullet never frees a collision shape once a body used it: rebuild the world
            # before the shapes pile up (the arm's state is set again by the caller's reset).
            p.resetSimulation(physicsClientId=c)
            self._build_world()
        if sizes != self._obstacle_half_extents:
            # PyBullet keeps a removed body's shapes registered (removeCollisionShape refuses them).
            for body in self._obstacles:
                p.removeBody(body, physicsClientId=c)
            for body in self._obstacles:
                self._known.pop(body, None)
            self._obstacles = []
            self._body_names = {self.robot: "torso"}
            for i, half in enumerate(sizes):
                col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
                vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=_OBSTACLE_RGBA,
                                          physicsClientId=c)
                # A static rigid body (maximal coordinates): cheaper to create than a multibody.
                body = p.createMultiBody(0.0, col, vis, basePosition=list(boxes[i].center_m),
                                         useMaximalCoordinates=True, physicsClientId=c)
                p.changeDynamics(body, -1, collisionMargin=0.0, physicsClientId=c)
                self._obstacles.append(body)
                self._shapes_created += 1
                self._body_names[body] = f"box{i}"
            self._obstacle_half_extents = sizes
        self.move_obstacles([b.center_m for b in boxes])

    def move_obstacles(self, centers_m: Sequence[Sequence[float]]) -> None:
        """Move the obstacle boxes to new centres (same count and sizes)."""
        c = self._client
        if len(centers_m) != len(self._obstacles):
            raise ValueError(f"centers_m has {len(centers_m)} centres; the scene has {len(self._obstacles)} boxes")
        moved = []
        for body, center, half in zip(self._obstacles, centers_m, self._obstacle_half_extents):
            xyz = [float(v) for v in center]
            p.resetBasePositionAndOrientation(body, xyz, [0, 0, 0, 1], physicsClientId=c)
            self._known.pop(body, None)
            moved.append(Box(tuple(xyz), half))
        self.obstacles = moved

    def set_target(self, target_m: Sequence[float]) -> None:
        """Move the (visual-only) target marker."""
        p.resetBasePositionAndOrientation(self.target_marker, [float(v) for v in target_m], [0, 0, 0, 1],
                                          physicsClientId=self._client)

    # ----------------------------------------------------------------- dynamics
    def _drive(self, velocity_rad_s: list[float], caps_rad_s: list[float], q_rad: list[float] | None) -> None:
        """Hand the position servos the command for the next physics substep.

        Each target advances by the command over one substep (first brought within
        `_TARGET_WINDOW_RAD` of ``q_rad``, the measured angles, when given); the command is the
        target speed and ``caps_rad_s`` the speed caps.
        """
        c, robot, h = self._client, self.robot, self.physics_dt_s
        targets = self._target_rad
        if q_rad is not None:
            w = _TARGET_WINDOW_RAD
            targets = [q - w if t < q - w else (q + w if t > q + w else t) for t, q in zip(targets, q_rad)]
        targets = [t + v * h for t, v in zip(targets, velocity_rad_s)]
        targets = [low if t < low else (high if t > high else t) for t, low, high in zip(targets, _LOWER, _UPPER)]
        self._target_rad = targets
        gain, vgain, control = self.position_gain, self.velocity_gain, p.POSITION_CONTROL
        sent = self._caps_sent
        if sent == caps_rad_s:  # the caps are held: one call for the four joints
            p.setJointMotorControlArray(robot, self.joint_indices, control, targetPositions=targets,
                                        targetVelocities=velocity_rad_s, forces=self._forces,
                                        positionGains=self._position_gains, velocityGains=self._velocity_gains,
                                        physicsClientId=c)
            return
        for i, (t, v, force, cap) in enumerate(zip(targets, velocity_rad_s, self._forces, caps_rad_s)):
            p.setJointMotorControl2(robot, i, control, targetPosition=t, targetVelocity=v, force=force,
                                    maxVelocity=cap, positionGain=gain, velocityGain=vgain, physicsClientId=c)
        self._caps_sent = list(caps_rad_s)

    def step(self, velocity_rad_s: Sequence[float], margin_m: float) -> list[Contact]:
        """Drive the joints at ``velocity_rad_s`` for one control period.

        Position servos get a new target at every substep (the command integrated over it), so
        the joint moves at the commanded speed throughout the period. Returns the arm's links
        closer than ``margin_m`` to a box or the torso after any substep (the final state
        included), one entry per link and body with its least distance.
        """
        c, robot, joints = self._client, self.robot, self.joint_indices
        velocity = [float(v) for v in velocity_rad_s]
        found: dict[tuple[str, str], float] = {}
        position = self.control == "position"
        if position:
            q = self._q_now
            if q is None:
                q = [s[0] for s in p.getJointStates(robot, joints, physicsClientId=c)]
            # The speed cap must be given (without it PyBullet's position motors overshoot by a third).
            caps = [min(speed, max((v if v > 0.0 else -v) + _CATCH_UP_RAD_S, _HOLD_CAP_RAD_S))
                    for v, speed in zip(velocity, _SPEEDS)]
            # A joint an impact pushed past a limit is pulled back inside at up to its recovery cap
            # (its target is kept within the limits by `_drive`).
            caps = [cap if low <= qj <= high else max(cap, rescue)
                    for cap, qj, low, high, rescue in zip(caps, q, _LOWER, _UPPER, _RECOVERY_CAPS)]
        else:
            p.setJointMotorControlArray(robot, joints, p.VELOCITY_CONTROL, targetVelocities=velocity,
                                        forces=self._forces, physicsClientId=c)
        for k in range(self.substeps):
            if position:
                self._drive(velocity, caps, q if k == 0 else None)
            p.stepSimulation(physicsClientId=c)
            states = p.getJointStates(robot, joints, physicsClientId=c)
            q = [s[0] for s in states]
            self._closest(margin_m, found, q)
        self._q_now = q
        self._state_now = (q, [s[1] for s in states])
        return [Contact(link, other, d) for (link, other), d in found.items()]

    def contacts(self, margin_m: float) -> list[Contact]:
        """The arm's links closer than ``margin_m`` to a box or the torso in the current state."""
        found: dict[tuple[str, str], float] = {}
        self._closest(margin_m, found, None)
        return [Contact(link, other, d) for (link, other), d in found.items()]

    def _closest(self, margin_m: float, found: dict[tuple[str, str], float], q: list[float] | None) -> None:
        """Add to ``found`` each (arm link, body) pair closer than ``margin_m`` now, keeping the least distance.

        A pair is queried (PyBullet's closest points, up to ``margin_m`` plus `_QUERY_BUFFER_M`)
        unless a bound shows it is still clear: the distance last measured at angles q_ref minus
        the most any point of the link can have moved since, sum_j lever_j |q_j - q_ref_j|, is
        above the margin. With ``q`` None (angles unknown) every pair is queried.
        """
        c, robot, names = self._client, self.robot, self.link_names
        reach = margin_m + _QUERY_BUFFER_M
        known, levers = self._known, self._levers
        moved: dict = {}  # |q - q_ref| per reference, computed once per call
        q_ref = None if q is None else list(q)  # shared by the records made now
        for body in self._obstacles:
            key = body
            record = None if q is None else known.get(key)
            if record is not None and self._still_clear(record, q, margin_m, moved):
                continue
            dist = dict.fromkeys(self.arm_links, reach)
            for cp in p.getClosestPoints(robot, body, reach, physicsClientId=c):
                link, d = cp[3], cp[8]
                if link >= 0 and d < dist[link]:
                    dist[link] = d
            other = self._body_names[body]
            for link, d in dist.items():
                if d < margin_m:
                    pair = (names[link], other)
                    if d < found.get(pair, np.inf):
                        found[pair] = d
            known[key] = (q_ref, tuple((d, *levers[link]) for link, d in dist.items()))
        torso_margin = min(margin_m, TORSO_CLEARANCE_M)
        torso_reach = torso_margin + _QUERY_BUFFER_M
        for link, name in self._torso_pairs:
            key = ("torso", link)
            record = None if q is None else known.get(key)
            if record is not None and self._still_clear(record, q, torso_margin, moved):
                continue
            d = torso_reach
            for cp in p.getClosestPoints(robot, robot, torso_reach, linkIndexA=-1, linkIndexB=link,
                                         physicsClientId=c):
                d = min(d, cp[8])
            if d < torso_margin:
                pair = (name, "torso")
                if d < found.get(pair, np.inf):
                    found[pair] = d
            known[key] = (q_ref, ((d, *levers[link]),))

    def _still_clear(self, record: tuple, q: list[float], margin_m: float, moved: dict) -> bool:
        """Whether every link of a record is provably farther than ``margin_m`` at ``q``.

        A record is (q_ref, rows): the angles it was measured at and, per link, its distance and
        its four levers (`_levers`).
        """
        q_ref, rows = record
        if q_ref is None:
            return False
        key = id(q_ref)
        dq = moved.get(key)
        if dq is None:
            dq = moved[key] = (abs(q[0] - q_ref[0]), abs(q[1] - q_ref[1]), abs(q[2] - q_ref[2]), abs(q[3] - q_ref[3]))
        dq0, dq1, dq2, dq3 = dq
        for d, l0, l1, l2, l3 in rows:
            if d - (l0 * dq0 + l1 * dq1 + l2 * dq2 + l3 * dq3) <= margin_m:
                return False
        return True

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
