"""NaoReachBox-v0 and NaoReachMovingBox-v0: the Nao right arm brings its hand to a target past boxes.

Goal-conditioned observations in the convention of gymnasium-robotics and panda-gym, so SB3's
HerReplayBuffer works unchanged. `NaoReachEnv`'s docstring is the environment's specification.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .checks import integer as _integer
from .checks import real_array
from .checks import real_number as _real
from .controller import ServoLimits, shape_velocity_command
from .geometry import arm_box_clearance
from .motion import BoxMotion, box_center_at, motion_from_options, sample_motions
from .observation import MAX_BOX_HALF_EXTENT_M, WORKSPACE_HIGH_M, WORKSPACE_LOW_M, ObservationLayout
from .robot_spec import LOWER_RAD, N_JOINTS, UPPER_RAD
from .scenarios import SamplerConfig, Scenario, check_sampler, sample_scenarios, scenario_from_options
from .simulation import ArmSimulation

__all__ = ["NaoReachEnv", "NaoReachMovingEnv", "JOINT_LIMIT_EXCURSION_RAD", "JOINT_SPEED_BOUND_RAD_S",
           "DEFAULT_EPISODE_STEPS", "REWARD_INFO_KEYS"]

# How far past a position limit the observation space lets a joint angle go. PyBullet's joint
# limits are stiff constraints, not rigid ones. Measured on 20,000-60,000 steps of bang-bang
# actions per case (the deepest excursion past any limit): the torque-limited motors alone, 0.004 rad;
# episodes ended at the first contact (the default), 0.023 rad; with terminate_on_collision=False,
# the arm pressed against a static box or the torso, 0.16 rad, and pushed by a moving box, 0.40
# rad. The space allows 0.75 rad.
JOINT_LIMIT_EXCURSION_RAD = 0.75
# PyBullet clamps every joint speed of a multibody at its maxJointVelocity, 100 rad/s by default
# (the simulation keeps the default): a hard bound. The speeds measured are far inside it: the
# motors keep within 1.02 x the speed limits (8.4 rad/s at most), impacts reached 1.8 x (15 rad/s).
JOINT_SPEED_BOUND_RAD_S = 100.0
# The time limit of the registered envs, and of a moving env made without gym.make.
DEFAULT_EPISODE_STEPS = 100
# The keys of a step's info that `NaoReachEnv.compute_reward` reads (missing: 0).
REWARD_INFO_KEYS = ("collision", "action_cost", "proximity_cost")

_RENDER_SIZE_RANGE = (16, 4096)
_CONTROL_DT_RANGE_S = (1e-3, 0.1)
_MAX_SUBSTEPS = 50
_MAX_OBSTACLES = 8
_MAX_COLLISION_MARGIN_M = 0.05
# Start/goal pairs per batch of the scenario sampler: the first after a new generator, and the most.
_FIRST_BATCH, _MAX_BATCH = 16, 128


# ---------------------------------------------------------------------- argument checks
def _real_pair(name: str, value: Any, low: float, high: float, *, low_open: bool = False) -> tuple[float, float]:
    """A (low, high) pair of real numbers within [low, high] (``low_open``: (low, high]), ordered."""
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__") or len(value) != 2:
        raise ValueError(f"{name}={value!r} must be a pair (low, high) of numbers")
    lo = _real(f"{name}[0]", value[0], low, high, low_open=low_open)
    hi = _real(f"{name}[1]", value[1], low, high, low_open=low_open)
    if lo > hi:
        raise ValueError(f"{name}={value!r} must have low <= high")
    return lo, hi


def _choice(name: str, value: Any, allowed: tuple) -> Any:
    if not (value is None and None in allowed) and not (isinstance(value, str) and value in allowed):
        raise ValueError(f"{name}={value!r} is not one of {list(allowed)}")
    return value


# ---------------------------------------------------------------------- the reward
def _goal_distance(achieved: Any, desired: Any) -> Any:
    """Euclidean distance of goal triples: Python floats (x, y, z) or float64 arrays of shape (..., 3).

    Written with one sequence of IEEE operations (differences, squares, two sums, a correctly
    rounded square root, which IEEE 754 requires of both math.sqrt and numpy's) that numpy and
    Python carry out alike, so one transition and a batch give bit-identical distances.
    """
    dx = achieved[0] - desired[0]
    dy = achieved[1] - desired[1]
    dz = achieved[2] - desired[2]
    squared = dx * dx + dy * dy + dz * dz
    return math.sqrt(squared) if type(squared) is float else np.sqrt(squared)


class NaoReachEnv(gym.Env):
    r"""The Nao humanoid's right arm reaching a target past axis-aligned boxes, in PyBullet.

    ## Description
    The right arm of the Nao H25 (four revolute joints: RShoulderPitch, RShoulderRoll,
    RElbowYaw, RElbowRoll; the wrist fixed) is mounted on a fixed torso under gravity. Each
    episode places the arm at rest at a start configuration and a target point (the green
    marker) in the torso frame, with box obstacles; the hand must reach the target without
    touching a box or the torso. A sampled scenario needs avoidance: a box lies across the
    straight joint-space path from the start to a configuration that reaches the target.
    Goal-conditioned, in the gymnasium-robotics convention, so SB3's `HerReplayBuffer` works.
    Frame: +x forward, +y the robot's left, +z up, origin at the torso; SI units throughout.

    ## Action Space
    `Box(-1, 1, (4,), float32)`: joint velocities as fractions of each joint's speed limit.

    | Num | Action                        | Min | Max | Joint          | Unit                          |
    |-----|-------------------------------|-----|-----|----------------|-------------------------------|
    | 0   | shoulder pitch velocity       | -1  | 1   | RShoulderPitch | fraction of 8.26797 rad/s     |
    | 1   | shoulder roll velocity        | -1  | 1   | RShoulderRoll  | fraction of 7.19407 rad/s     |
    | 2   | elbow yaw velocity            | -1  | 1   | RElbowYaw      | fraction of 8.26797 rad/s     |
    | 3   | elbow roll velocity           | -1  | 1   | RElbowRoll     | fraction of 7.19407 rad/s     |

    Each step the action is scaled by ``speed_fraction`` and a 0.97 guard band, its change is
    bounded by ``max_acceleration_rad_s2``, and near a position limit it is bounded so the joint
    can brake 0.03 rad inside the limit (`nao_reach_env.controller`); the result drives
    PyBullet's velocity motors, torque-limited at the published figures, for ``control_dt_s``.
    Values outside [-1, 1] are clipped. An action that is not 4 finite real numbers (a wrong
    shape, NaN, infinity, or a complex, bool, object or string array) raises `ValueError`.

    ## Observation Space
    `Dict` with three float32 entries. ``observation``, of length 11 + 6 ``n_obstacles``
    (`nao_reach_env.observation.ObservationLayout` packs and unpacks it):

    | Num        | Observation                      | Min                      | Max                      | Unit  |
    |------------|----------------------------------|--------------------------|--------------------------|-------|
    | 0-3        | joint angles q (joint order)     | lower limit - 0.75       | upper limit + 0.75       | rad   |
    | 4-7        | joint speeds q-dot               | -100                     | 100                      | rad/s |
    | 8-10       | hand position (x, y, z)          | WORKSPACE_LOW_M          | WORKSPACE_HIGH_M         | m     |
    | 11+6i..+2  | box i centre (x, y, z)           | WORKSPACE_LOW_M          | WORKSPACE_HIGH_M         | m     |
    | 14+6i..+2  | box i half extents (x, y, z)     | 0                        | MAX_BOX_HALF_EXTENT_M    | m     |

    ``achieved_goal`` is the hand position and ``desired_goal`` the target, each `Box` of shape
    (3,) within [WORKSPACE_LOW_M, WORKSPACE_HIGH_M] = [(-0.5, -0.6, -0.4), (0.5, 0.4, 0.6)] m
    (a cube of +-0.5 m about the shoulder; MAX_BOX_HALF_EXTENT_M = 0.25 m). The joint limits
    (rad) are RShoulderPitch [-2.0857, 2.0857], RShoulderRoll [-1.3265, 0.3142], RElbowYaw
    [-2.0857, 2.0857], RElbowRoll [0.0349, 1.5446]; PyBullet's limits are stiff, not rigid: the
    motors alone keep within 0.004 rad of them, an arm pressed against a box or pushed by a
    moving box (``terminate_on_collision=False``) was measured up to 0.40 rad past one
    (`JOINT_LIMIT_EXCURSION_RAD`). The speed bound is PyBullet's joint speed clamp
    (`JOINT_SPEED_BOUND_RAD_S`); measured speeds stay within 1.02 x the limits, 1.8 x at an
    impact. Slots beyond the scenario's boxes are zeros. Nothing privileged is observed (no goal
    configuration). Every bound but the angles' is a hard one
    (the speed clamp, the arm's reach, the checked scenario); the angles' is measured, with a
    margin of almost twice the deepest excursion seen.

    ## Rewards
    With d the distance between ``achieved_goal`` and ``desired_goal`` (m), c = 1 at a step
    with a collision (else 0), a the clipped action:

    - dense (default): ``-d - action_cost * mean(a^2) - collision_penalty * c - p + b``;
    - sparse (``reward_type="sparse"``): ``-1 * (d >= success_threshold_m) - collision_penalty * c - p``;
    - p, the proximity penalty (off by default): ``proximity_penalty * min(max(1 - clearance /
      proximity_distance_m, 0), 1)``, the clearance being the exact distance between the arm's
      collision capsules and the nearest box; it depends on the arm and the boxes, not the goal;
    - b, the success bonus (dense only, off by default): ``success_bonus`` at a step with
      d < ``success_threshold_m`` and no collision.

    ``compute_reward(achieved_goal, desired_goal, info)`` computes exactly the reward ``step``
    returns (bit for bit) for one transition or a batch (goals of shape (..., 3), ``info`` a
    dict or an array of dicts of the batch's shape; it reads ``collision``, ``action_cost`` and
    ``proximity_cost`` from the info ``step`` returns, a missing key counting as 0), so relabelled
    goals keep the penalties when the infos are kept (SB3's ``HerReplayBuffer`` with
    ``copy_info_dict=True``; by default it passes empty dicts).

    ## Info
    ``is_success`` (bool), ``collision`` (bool), ``collision_pairs`` (e.g. ``["RWrist-box0"]``),
    ``distance_m``, ``action_cost`` (the action term), ``proximity_cost`` (p).

    ## Starting State
    Without options, a scenario drawn from the env's seeded generator: start and goal
    configurations uniform within the joint limits, the arm clear of the torso at both and along
    the straight joint-space line between them, the hands at least 8 cm apart; ``n_obstacles``
    boxes with half extents uniform in ``obstacle_half_extent_range_m``, centred near the hand or
    wrist 30-70 % along that line, at least one across it, the whole arm ``clearance_m`` clear of
    every box at both ends. The target is the goal configuration's hand position. Scenarios are
    drawn ahead in vectorised batches (`scenarios.sample_scenarios`, 16 start/goal pairs growing
    to 128), so ``reset(seed=s)`` fixes the sequence of the following episodes exactly. The arm
    starts at rest. ``reset(options=...)``: ``{"scenario": "paper"}`` (the paper's case),
    ``{"scenario": "random"}`` (as no options), or any of ``{"start": q (rad), "goal": xyz (m),
    "obstacles": [{"center": xyz, "half_extents": xyz}, ...]}`` (missing parts are sampled). Bad
    options (or a ``seed`` that is not a non-negative int) raise `ValueError` naming the field and
    the value, and change nothing: the running episode goes on and the random stream is as it was
    (but Gymnasium's ``TimeLimit``, which ``gym.make`` wraps the env in, restarts its step count
    before it calls ``reset``, so a rejected reset gives the running episode a full time limit again).

    ## Episode End
    ### Termination
    When the hand is within ``success_threshold_m`` of the target without a collision
    (``info["is_success"]``), or at a collision (an arm link closer than ``collision_margin_m`` to a
    box, or than min(``collision_margin_m``, 6 mm) to the torso, at any physics substep: the upper
    arm passes 8 mm from the torso at the shoulder whatever the angles) unless
    ``terminate_on_collision=False``.
    ### Truncation
    After 100 steps (2 s) in the registered envs (Gymnasium's `TimeLimit`).

    ## Arguments
    ``gym.make("NaoReachBox-v0", **kwargs)``; each is checked before any PyBullet client is
    created, and a bad value raises `ValueError` naming it (bools are not numbers, strings are not
    numbers, and integers must be ints).

    | Parameter                      | Type           | Default        | Description                                                     |
    |--------------------------------|----------------|----------------|-----------------------------------------------------------------|
    | `render_mode`                  | str or None    | `None`         | `"rgb_array"` (headless frames) or `"human"` (the PyBullet GUI)  |
    | `n_obstacles`                  | int in [1, 8]  | `1`            | boxes per sampled scenario; box slots in the observation         |
    | `obstacle_half_extent_range_m` | (float, float) | `(0.02, 0.04)` | range of sampled half extents, within (0, 0.25] m               |
    | `clearance_m`                  | float in [0, 0.1] | `0.02`      | sampled start and goal keep the whole arm this far from boxes    |
    | `control_dt_s`                 | float in [0.001, 0.1] | `0.02`  | control period (s); ``render_fps`` is its inverse               |
    | `substeps`                     | int in [1, 50] | `2`            | physics steps per control period                                |
    | `speed_fraction`               | float in (0, 1] | `1.0`         | joints never commanded faster than this fraction of the limit   |
    | `max_acceleration_rad_s2`      | float > 0      | `50.0`         | largest change of the velocity command per second               |
    | `success_threshold_m`          | float > 0      | `0.02`         | success distance                                                |
    | `reward_type`                  | str            | `"dense"`      | `"dense"` or `"sparse"`                                          |
    | `collision_penalty`            | float >= 0     | `20.0`         | subtracted at a step with a collision                           |
    | `action_cost`                  | float >= 0     | `0.01`         | weight of mean(a^2) in the dense reward                          |
    | `terminate_on_collision`       | bool           | `True`         | end the episode at a collision                                  |
    | `collision_margin_m`           | float in (0, 0.05] | `0.005`    | contacts closer than this are collisions                        |
    | `proximity_penalty`            | float >= 0     | `0.0`          | weight of the proximity penalty p (0: off)                      |
    | `proximity_distance_m`         | float > 0      | `0.02`         | clearance below which p starts                                  |
    | `success_bonus`                | float >= 0     | `0.0`          | the dense reward's success bonus b (0: off)                      |
    | `render_width`, `render_height`| int in [16, 4096] | `480`, `360` | ``rgb_array`` frame size                                       |

    Sampler options that leave no room for a scenario (too many or too large boxes for the
    clearance) are refused at construction (`scenarios.check_sampler`, a probe from its own
    generator). ``NaoReachBoxSparse-v0`` is ``reward_type="sparse"``. ``render_mode="human"`` needs a display
    (`RuntimeError` otherwise). After `close` (idempotent), ``reset``, ``step`` and ``render``
    raise `RuntimeError`.

    ## Version History
    * v0: initial release.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}

    def __init__(
        self,
        render_mode: str | None = None,
        n_obstacles: int = 1,
        obstacle_half_extent_range_m: tuple[float, float] = (0.02, 0.04),
        clearance_m: float = 0.02,
        control_dt_s: float = 0.02,
        substeps: int = 2,
        speed_fraction: float = 1.0,
        max_acceleration_rad_s2: float = 50.0,
        success_threshold_m: float = 0.02,
        reward_type: str = "dense",
        collision_penalty: float = 20.0,
        action_cost: float = 0.01,
        terminate_on_collision: bool = True,
        collision_margin_m: float = 0.005,
        proximity_penalty: float = 0.0,
        proximity_distance_m: float = 0.02,
        success_bonus: float = 0.0,
        render_width: int = 480,
        render_height: int = 360,
    ) -> None:
        # Every argument is checked before anything is built.
        self.render_mode = _choice("render_mode", render_mode, (None, *self.metadata["render_modes"]))
        self.n_obstacles = _integer("n_obstacles", n_obstacles, 1, _MAX_OBSTACLES)
        half_range = _real_pair("obstacle_half_extent_range_m", obstacle_half_extent_range_m, 0.0,
                                MAX_BOX_HALF_EXTENT_M, low_open=True)
        clearance = _real("clearance_m", clearance_m, 0.0, 0.1)
        self.control_dt_s = _real("control_dt_s", control_dt_s, *_CONTROL_DT_RANGE_S)
        self.substeps = _integer("substeps", substeps, 1, _MAX_SUBSTEPS)
        speed = _real("speed_fraction", speed_fraction, 0.0, 1.0, low_open=True)
        acceleration = _real("max_acceleration_rad_s2", max_acceleration_rad_s2, 0.0, low_open=True)
        self.success_threshold_m = _real("success_threshold_m", success_threshold_m, 0.0, low_open=True)
        self.reward_type = _choice("reward_type", reward_type, ("dense", "sparse"))
        self.collision_penalty = _real("collision_penalty", collision_penalty, 0.0)
        self.action_cost = _real("action_cost", action_cost, 0.0)
        if not isinstance(terminate_on_collision, (bool, np.bool_)):
            raise ValueError(f"terminate_on_collision={terminate_on_collision!r} must be a bool")
        self.terminate_on_collision = bool(terminate_on_collision)
        self.collision_margin_m = _real("collision_margin_m", collision_margin_m, 0.0, _MAX_COLLISION_MARGIN_M,
                                        low_open=True)
        self.proximity_penalty = _real("proximity_penalty", proximity_penalty, 0.0)
        self.proximity_distance_m = _real("proximity_distance_m", proximity_distance_m, 0.0, low_open=True)
        self.success_bonus = _real("success_bonus", success_bonus, 0.0)
        self.render_size = (_integer("render_width", render_width, *_RENDER_SIZE_RANGE),
                            _integer("render_height", render_height, *_RENDER_SIZE_RANGE))

        # Frames come at the control rate.
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.control_dt_s))}
        self.sampler = SamplerConfig(n_obstacles=self.n_obstacles, half_extent_range_m=half_range,
                                     clearance_m=clearance)
        if self.sampler != SamplerConfig():  # the default options are known to sample
            check_sampler(self.sampler)
        self.servo = ServoLimits(speed_fraction=speed, max_acceleration_rad_s2=acceleration)
        self.layout = ObservationLayout(self.n_obstacles)
        self.observation_space = _observation_space(self.layout)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(N_JOINTS,), dtype=np.float32)
        self.scenario: Scenario | None = None
        # Sampled scenarios drawn ahead from np_random, in batches (popped from the end), and the
        # generator they came from: a new generator (reset(seed=...)) discards them.
        self._ready: list[Scenario] = []
        self._ready_source: np.random.Generator | None = None
        self._ready_batch = _FIRST_BATCH
        self._closed = False
        self._command = [0.0] * N_JOINTS
        self._q = [0.0] * N_JOINTS
        self._goal = np.zeros(3)
        self._goal32 = np.zeros(3, dtype=np.float32)
        self._goal_list = [0.0, 0.0, 0.0]
        self._box_block = np.zeros((self.n_obstacles, 6))
        self.sim = ArmSimulation(control_dt_s=self.control_dt_s, substeps=self.substeps,
                                 gui=self.render_mode == "human")

    # ------------------------------------------------------------------ API
    @property
    def command_rad_s(self) -> tuple[float, ...]:
        """The joint velocity command the motors were last given (rad/s)."""
        return tuple(self._command)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode on a sampled scenario, or the one ``options`` describes (see the class docstring)."""
        self._check_open("reset")
        if seed is not None:
            if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed={seed!r} must be None or a non-negative int")
            seed = int(seed)
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options={options!r} must be None or a dict, not {type(options).__name__}")
        if options and not all(isinstance(key, str) for key in options):
            raise ValueError(f"options has keys {list(options)}; keys are strings")
        # A rejected reset leaves everything as it was, the random stream included.
        generator, generator_seed = self._np_random, self._np_random_seed
        state = None if generator is None else generator.bit_generator.state
        ready = (list(self._ready), self._ready_source, self._ready_batch)
        super().reset(seed=seed)
        try:
            scenario = self._scenario_for(options)
        except BaseException:
            self._np_random, self._np_random_seed = generator, generator_seed
            self._ready, self._ready_source, self._ready_batch = ready
            if generator is not None:
                generator.bit_generator.state = state
            raise
        self._apply(scenario)
        obs = self._observation()
        contacts = self.sim.contacts(self.collision_margin_m)
        info = self._info(obs, bool(contacts), contacts, 0.0)
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action: np.ndarray):
        """Apply a normalised joint-velocity action for one control period."""
        self._check_open("step")
        if self.scenario is None:
            raise RuntimeError("call reset() before step()")
        a = self._check_action(action)
        return self._step(a)

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray | float:
        """The reward ``step`` gives, for one transition (a float) or a batch (an array).

        ``achieved_goal`` and ``desired_goal``: real arrays of the same shape (..., 3); ``info``: a
        dict (shared by the whole batch) or an array of dicts of shape (...), whose collision,
        action_cost and proximity_cost (missing: 0) are real numbers or bools. ``ValueError`` on
        anything else.
        """
        achieved = real_array("achieved_goal", achieved_goal, last_dim=3)
        desired = real_array("desired_goal", desired_goal, last_dim=3)
        if achieved.shape != desired.shape:
            raise ValueError(f"achieved_goal has shape {achieved.shape} and desired_goal {desired.shape}; "
                             "expected the same shape (..., 3)")
        batch = achieved.shape[:-1]
        if not batch:  # one transition: Python floats through the same formula
            if not isinstance(info, dict):
                raise ValueError(f"info={info!r} must be a dict for one transition")
            distance = _goal_distance(achieved.tolist(), desired.tolist())
            collision, action_cost, proximity = _info_numbers(info, "info")
            reward = float(self._reward(distance, collision, action_cost, proximity))
            if not math.isfinite(reward):
                raise ValueError(f"the reward is {reward} for achieved_goal={achieved.tolist()}, "
                                 f"desired_goal={desired.tolist()}, info={info!r}: NaN or infinity in the input")
            return reward
        distance = _goal_distance(np.moveaxis(achieved, -1, 0), np.moveaxis(desired, -1, 0))
        collision, action_cost, proximity = _info_arrays(info, batch)
        reward = self._reward(distance, collision, action_cost, proximity)
        if not np.isfinite(reward).all():
            raise ValueError("the reward has NaN or infinity: the goals or the info values are not all finite")
        return reward

    def render(self) -> np.ndarray | None:
        """An RGB frame in "rgb_array" mode; the GUI shows the scene in "human" mode."""
        self._check_open("render")
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' to make()")
            return None
        if self.render_mode == "rgb_array":
            return self.sim.render(*self.render_size, target_m=self._goal)
        return None

    def close(self) -> None:
        """Release the PyBullet client (idempotent)."""
        self._closed = True
        sim = getattr(self, "sim", None)
        if sim is not None:
            sim.close()

    def proximity_cost(self, observation: Any) -> float:
        """The proximity penalty of the arm and boxes an ``observation`` vector describes (0 when off)."""
        obs = np.asarray(observation) if not isinstance(observation, (str, bytes)) else np.asarray(None)
        if obs.dtype.kind not in "fiu":
            raise ValueError(f"observation={observation!r} must be real numbers, not dtype {obs.dtype}")
        if obs.shape != (self.layout.size,):
            raise ValueError(f"observation has shape {obs.shape}; expected ({self.layout.size},)")
        if not np.isfinite(obs).all():
            raise ValueError("observation contains NaN or infinity")
        return self._proximity_cost(obs)

    # ------------------------------------------------------------------ internals
    def _check_open(self, what: str) -> None:
        if self._closed:
            raise RuntimeError(f"{what}() on a closed {type(self).__name__}: it was closed; make a new env")

    def _reward(self, distance: Any, collision: Any, action_cost: Any, proximity: Any) -> Any:
        """The reward formula: floats for one transition, arrays for a batch, the same operations."""
        penalty = self.collision_penalty * collision + proximity
        if self.reward_type == "sparse":
            return (distance >= self.success_threshold_m) * -1.0 - penalty
        bonus = self.success_bonus * (distance < self.success_threshold_m) * (1.0 - collision)
        return -distance - action_cost - penalty + bonus

    def _step(self, a: np.ndarray):
        self._command = shape_velocity_command(a, self._command, self._q, self.control_dt_s, self.servo)
        contacts = self.sim.step(self._command, self.collision_margin_m)
        obs = self._observation()
        collision = bool(contacts)
        info = self._info(obs, collision, contacts, self.action_cost * float(a @ a) / N_JOINTS)
        reward = float(self._reward(info["distance_m"], float(collision), info["action_cost"],
                                    info["proximity_cost"]))
        terminated = bool(info["is_success"] or (collision and self.terminate_on_collision))
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, False, info

    def _check_action(self, action: Any) -> np.ndarray:
        if isinstance(action, np.ma.MaskedArray):
            raise ValueError(f"action={action!r} is a masked array; expected a plain array of shape ({N_JOINTS},)")
        try:
            a = action if isinstance(action, np.ndarray) else np.asarray(action)
        except (TypeError, ValueError):
            raise ValueError(f"action={action!r} is not numeric; expected shape ({N_JOINTS},)") from None
        if a.dtype.kind not in "fiu":
            raise ValueError(f"action={action!r} is not numeric: dtype {a.dtype} (real numbers only, "
                             f"not complex, bool, object or strings); expected shape ({N_JOINTS},)")
        if a.shape != (N_JOINTS,):
            raise ValueError(f"action has shape {a.shape}; expected ({N_JOINTS},)")
        a = a.astype(np.float64)
        if not np.isfinite(a).all():
            raise ValueError(f"action={a.tolist()} contains NaN or infinity")
        return a.clip(-1.0, 1.0)

    def _scenario_for(self, options: dict[str, Any] | None) -> Scenario:
        if options:  # {"scenario": "random"} draws the next of the stream a reset without options draws
            scenario = scenario_from_options(options, self.np_random, self.sampler, self.collision_margin_m,
                                             sample=self._next_sampled)
        else:
            scenario = self._next_sampled()
        if len(scenario.obstacles) > self.n_obstacles:
            raise ValueError(f"options['obstacles'] has {len(scenario.obstacles)} boxes; this env observes at "
                             f"most n_obstacles={self.n_obstacles}")
        return scenario

    def _next_sampled(self) -> Scenario:
        """The next sampled scenario of np_random's stream, drawn in vectorised batches.

        Batches grow from `_FIRST_BATCH` to `_MAX_BATCH` start/goal pairs after each new
        generator, so a reset(seed=...) per episode stays cheap; a seed fixes the stream.
        """
        rng = self.np_random
        if self._ready_source is not rng:
            self._ready, self._ready_source, self._ready_batch = [], rng, _FIRST_BATCH
        if not self._ready:
            ready = sample_scenarios(rng, self.sampler, batch=self._ready_batch)
            self._ready = ready[::-1]  # popped from the end
            self._ready_batch = min(2 * self._ready_batch, _MAX_BATCH)
        return self._ready.pop()

    def _apply(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self._goal = np.asarray(scenario.goal_m, dtype=np.float64)
        self._goal32 = self._goal.astype(np.float32)
        self._goal_list = self._goal32.tolist()
        self.sim.set_obstacles(list(scenario.obstacles))
        self.sim.reset_arm(np.asarray(scenario.start_rad))
        self.sim.set_target(self._goal)
        self._command = [0.0] * N_JOINTS
        block = np.zeros((self.n_obstacles, 6))
        for i, box in enumerate(scenario.obstacles):
            block[i, :3], block[i, 3:] = box.center_m, box.half_extents_m
        self._box_block = block

    def _observation(self) -> dict[str, np.ndarray]:
        q, qd = self.sim.joint_state()
        hand = self.sim.hand_position()
        self._q = q
        return {
            "observation": self.layout.pack(q, qd, hand, self._box_block),
            "achieved_goal": np.array(hand, dtype=np.float32),
            "desired_goal": self._goal32.copy(),
        }

    def _info(self, obs: dict, collision: bool, contacts: list, action_cost: float) -> dict[str, Any]:
        distance = _goal_distance(obs["achieved_goal"].tolist(), self._goal_list)
        return {
            "is_success": bool(distance < self.success_threshold_m and not collision),
            "collision": collision,
            "collision_pairs": sorted({f"{c.arm_link}-{c.other}" for c in contacts}) if contacts else [],
            "distance_m": distance,
            "action_cost": action_cost,
            "proximity_cost": self._proximity_cost(obs["observation"]),
        }

    def _proximity_cost(self, observation: np.ndarray) -> float:
        if self.proximity_penalty == 0.0:
            return 0.0
        parts = self.layout.unpack(observation)
        boxes = parts.box_block[(parts.box_block[:, 3:] > 0.0).all(axis=1)]  # unused slots are zeros
        if len(boxes) == 0:
            return 0.0
        clearance = float(arm_box_clearance(parts.q_rad, boxes[:, :3], boxes[:, 3:]).min())
        return self.proximity_penalty * min(max(1.0 - clearance / self.proximity_distance_m, 0.0), 1.0)


def _observation_space(layout: ObservationLayout) -> spaces.Dict:
    """The real bounds of every observed number (see the class docstring's table)."""
    n = layout.n_boxes
    low_boxes = np.tile(np.concatenate([WORKSPACE_LOW_M, np.zeros(3)]), n)
    high_boxes = np.tile(np.concatenate([WORKSPACE_HIGH_M, np.full(3, MAX_BOX_HALF_EXTENT_M)]), n)
    speed = np.full(N_JOINTS, JOINT_SPEED_BOUND_RAD_S)
    low = layout.pack(LOWER_RAD - JOINT_LIMIT_EXCURSION_RAD, -speed, WORKSPACE_LOW_M, low_boxes)
    high = layout.pack(UPPER_RAD + JOINT_LIMIT_EXCURSION_RAD, speed, WORKSPACE_HIGH_M, high_boxes)
    goal_space = spaces.Box(np.array(WORKSPACE_LOW_M, dtype=np.float32),
                            np.array(WORKSPACE_HIGH_M, dtype=np.float32), dtype=np.float32)
    return spaces.Dict({
        "observation": spaces.Box(low, high, dtype=np.float32),
        "achieved_goal": goal_space,
        "desired_goal": goal_space,
    })


# The types of an info's numbers taken as they are (anything else is checked first).
_PLAIN_NUMBER_TYPES = frozenset((float, bool, int))


def _info_number(info: dict, key: str, where: str) -> float:
    value = info.get(key, 0.0)  # missing: 0 (SB3's HerReplayBuffer passes {} unless copy_info_dict=True)
    if type(value) in _PLAIN_NUMBER_TYPES:
        return float(value)
    if isinstance(value, (str, bytes)) or not isinstance(value, (bool, int, float, np.bool_, np.integer,
                                                                  np.floating)):
        raise ValueError(f"{where}[{key!r}]={value!r} must be a real number or a bool")
    return float(value)


def _info_numbers(info: dict, where: str) -> tuple[float, float, float]:
    """collision, action_cost and proximity_cost of one info dict, as floats."""
    return tuple(_info_number(info, key, where) for key in REWARD_INFO_KEYS)


def _info_arrays(info: Any, shape: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """collision, action_cost and proximity_cost of a dict (broadcast) or an array of dicts of ``shape``."""
    if isinstance(info, dict):
        return tuple(np.full(shape, v) for v in _info_numbers(info, "info"))
    if not isinstance(info, (np.ndarray, list, tuple)):
        raise ValueError(f"info={info!r} must be a dict or an array of dicts of shape {shape}")
    infos = info if isinstance(info, np.ndarray) else np.array(info, dtype=object)
    if infos.shape != shape:
        raise ValueError(f"info has shape {infos.shape}; expected a dict or an array of dicts of shape {shape}")
    flat = infos.ravel()
    if all(isinstance(entry, dict) for entry in flat):
        columns = [[entry.get(key, 0.0) for entry in flat] for key in REWARD_INFO_KEYS]
        if set().union(*(map(type, column) for column in columns)) <= _PLAIN_NUMBER_TYPES:  # the usual case, at once
            return tuple(np.array(column, dtype=float).reshape(shape) for column in columns)
    values = np.empty((3, infos.size))
    for k, entry in enumerate(flat):
        if not isinstance(entry, dict):
            raise ValueError(f"info[{k}]={entry!r} is not a dict")
        values[:, k] = _info_numbers(entry, f"info[{k}]")
    return tuple(v.reshape(shape) for v in values)


class NaoReachMovingEnv(NaoReachEnv):
    """NaoReachBox with boxes that move during the episode (NaoReachMovingBox-v0).

    The static env's spaces, reward, episode end and arguments (see `NaoReachEnv`), with the
    boxes moving. Each box moves at constant speed along a seeded direction, either back and
    forth over 2-6 cm either side of its sampled centre, or at constant velocity over the whole
    episode; its current centre is in the observation each step (no velocities). The region a box
    sweeps keeps ``clearance_m`` from the whole arm at the start and at the goal configuration,
    and from the torso (speed and extent are halved until it does; a box that cannot move clear
    stays still). A motion whose region leaves the workspace is refused (`ValueError` at reset).

    Extra arguments:

    | Parameter                  | Type             | Default        | Description                                     |
    |----------------------------|------------------|----------------|-------------------------------------------------|
    | `obstacle_speed_range_m_s` | (float, float)   | `(0.02, 0.08)` | range of box speeds, within [0, 1] m/s          |
    | `motion`                   | str              | `"mixed"`      | `"oscillate"`, `"constant"` or `"mixed"`         |
    | `episode_steps`            | int >= 1 or None | `None`         | steps before a constant-velocity box turns back |

    ``episode_steps=None`` (the default) takes the time limit Gymnasium registered for the env's id (the env
    reads its ``spec`` at reset), or 100 for an env constructed directly. Gymnasium keeps a
    ``gym.make(..., max_episode_steps=N)`` override in its `TimeLimit` wrapper, out of the env's
    sight: past the registered limit a constant-velocity box turns back along the segment it
    swept (its region stays cleared), unless ``episode_steps=N`` is given too.

    ``reset(options={..., "motion": [{"velocity_m_s": v, "amplitude_m": a, "phase_m": s0}, ...]})``
    fixes the motions of the scenario's boxes (one dict per box).

    Version history: v0, initial release.
    """

    def __init__(self, *args: Any, obstacle_speed_range_m_s: tuple[float, float] = (0.02, 0.08),
                 motion: str = "mixed", episode_steps: int | None = None, **kwargs: Any) -> None:
        self.speed_range_m_s = _real_pair("obstacle_speed_range_m_s", obstacle_speed_range_m_s, 0.0, 1.0)
        self.motion_mode = _choice("motion", motion, ("mixed", "oscillate", "constant"))
        self.episode_steps = None if episode_steps is None else _integer("episode_steps", episode_steps, 1, 10**6)
        super().__init__(*args, **kwargs)
        self.motions: tuple[BoxMotion, ...] = ()
        self._time_s = 0.0

    @property
    def episode_s(self) -> float:
        """The horizon of the boxes' motion (s): ``episode_steps`` control periods, or the time limit's."""
        steps = self.episode_steps
        if steps is None:
            steps = DEFAULT_EPISODE_STEPS
            spec = self.spec
            if spec is not None:
                registered = spec.max_episode_steps
                if registered is None and spec.id in gym.registry:
                    registered = gym.registry[spec.id].max_episode_steps
                if registered is not None and registered > 0:
                    steps = registered
        return steps * self.control_dt_s

    def _scenario_for(self, options: dict[str, Any] | None) -> Scenario:
        options = dict(options or {})
        given = options.pop("motion", None)
        scenario = super()._scenario_for(options or None)
        if given is not None:
            motions = motion_from_options(given, scenario.obstacles, np.asarray(scenario.start_rad))
        else:
            goal_rad = scenario.goal_rad if scenario.goal_rad is not None else scenario.start_rad
            ends = np.array([scenario.start_rad, goal_rad])
            motions = sample_motions(self.np_random, scenario.obstacles, ends, self.speed_range_m_s,
                                     self.episode_s, self.sampler.clearance_m, self.motion_mode)
        self._pending_motions = motions
        return scenario

    def _apply(self, scenario: Scenario) -> None:
        super()._apply(scenario)
        self.motions = self._pending_motions
        self._time_s = 0.0
        self._move_boxes()

    def step(self, action: np.ndarray):
        """Move the boxes to where they are at the end of this control period, then step the arm."""
        self._check_open("step")
        if self.scenario is None:
            raise RuntimeError("call reset() before step()")
        a = self._check_action(action)  # reject bad actions before the boxes move
        self._time_s += self.control_dt_s
        self._move_boxes()
        return self._step(a)

    def _move_boxes(self) -> None:
        boxes = self.scenario.obstacles
        centers = [box_center_at(b, m, self._time_s) for b, m in zip(boxes, self.motions)]
        self.sim.move_obstacles(centers)
        block = self._box_block.copy()
        for i, c in enumerate(centers):
            block[i, :3] = c
        self._box_block = block
