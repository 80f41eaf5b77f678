"""NaoReachBox: the Nao right arm brings its hand to a target past box obstacles (Gymnasium).

Goal-conditioned observations in the convention of gymnasium-robotics and panda-gym, so SB3's
HerReplayBuffer works unchanged. See the README for the spaces, the reward and the options.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .controller import ServoLimits, shape_velocity_command
from .geometry import arm_box_clearance
from .motion import BoxMotion, box_center_at, motion_from_options, sample_motions
from .robot_spec import N_JOINTS
from .scenarios import SamplerConfig, Scenario, sample_scenario, scenario_from_options
from .simulation import ArmSimulation

__all__ = ["NaoReachEnv", "NaoReachMovingEnv"]

_OBS_ARM = 2 * N_JOINTS + 3  # q, qd, hand position
_OBS_PER_BOX = 6  # centre, half extents


class NaoReachEnv(gym.Env):
    """The Nao right arm reaching a target past axis-aligned boxes, in PyBullet.

    Args:
        render_mode: None, "rgb_array" (headless) or "human" (PyBullet GUI).
        n_obstacles: boxes per scenario (the observation has a slot for each).
        obstacle_half_extent_range_m: range of the sampled boxes' half extents.
        clearance_m: the sampled start and goal keep the whole arm this far from every box.
        control_dt_s: control period; ``substeps`` physics steps run inside it.
        speed_fraction: joints never move faster than this fraction of their speed limit.
        max_acceleration_rad_s2: largest change of the velocity command per second.
        success_threshold_m: the episode succeeds when the hand is this close to the target.
        reward_type: "dense" (minus the distance, minus costs) or "sparse" (0 at success, else -1).
        collision_penalty: subtracted from the reward at a step with a collision.
        action_cost: weight of the mean squared action in the dense reward.
        terminate_on_collision: end the episode at a collision.
        collision_margin_m: contacts closer than this count as collisions.
        proximity_penalty: reward shaping, off by default: at each step the arm's capsules come
            closer than ``proximity_distance_m`` to a box, subtract this times the fraction of
            that distance they have closed (``proximity_penalty`` when touching). It depends on
            the arm and the boxes only, not on the goal, so HER's relabelling keeps it.
        proximity_distance_m: the clearance below which the proximity penalty starts.
        success_bonus: dense reward only, off by default: added at a step that ends within
            ``success_threshold_m`` of the (desired) goal without a collision. Computed from the
            goals, so HER's relabelled goals get it too.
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
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is not one of {self.metadata['render_modes']}")
        if reward_type not in ("dense", "sparse"):
            raise ValueError(f"reward_type={reward_type!r} is not 'dense' or 'sparse'")
        for name, value in (("success_threshold_m", success_threshold_m), ("collision_margin_m", collision_margin_m),
                            ("proximity_distance_m", proximity_distance_m)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name}={value} must be positive and finite")
        for name, value in (("collision_penalty", collision_penalty), ("action_cost", action_cost),
                            ("proximity_penalty", proximity_penalty), ("success_bonus", success_bonus)):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name}={value} must be non-negative and finite")
        if int(render_width) != render_width or int(render_height) != render_height or min(render_width, render_height) < 16:
            raise ValueError(f"render_width={render_width}, render_height={render_height} must be integers >= 16")
        if not isinstance(terminate_on_collision, (bool, np.bool_)):
            raise ValueError(f"terminate_on_collision={terminate_on_collision!r} must be a bool")
        self.render_mode = render_mode
        # Frames come at the control rate.
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / control_dt_s))}
        self.sampler = SamplerConfig(n_obstacles=n_obstacles, half_extent_range_m=tuple(obstacle_half_extent_range_m),
                                     clearance_m=clearance_m)
        self.servo = ServoLimits(speed_fraction=speed_fraction, max_acceleration_rad_s2=max_acceleration_rad_s2)
        self.n_obstacles = int(n_obstacles)
        self.control_dt_s = float(control_dt_s)
        self.success_threshold_m = float(success_threshold_m)
        self.reward_type = reward_type
        self.collision_penalty = float(collision_penalty)
        self.action_cost = float(action_cost)
        self.terminate_on_collision = bool(terminate_on_collision)
        self.collision_margin_m = float(collision_margin_m)
        self.proximity_penalty = float(proximity_penalty)
        self.proximity_distance_m = float(proximity_distance_m)
        self.success_bonus = float(success_bonus)
        self.render_size = (int(render_width), int(render_height))
        self.sim = ArmSimulation(control_dt_s=control_dt_s, substeps=substeps, gui=render_mode == "human")

        n_obs = _OBS_ARM + _OBS_PER_BOX * self.n_obstacles
        self._obs_size = n_obs
        goal_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.observation_space = spaces.Dict({
            # Angles (rad), speeds (rad/s) and positions (m) all lie well inside +-20.
            "observation": spaces.Box(-20.0, 20.0, shape=(n_obs,), dtype=np.float32),
            "achieved_goal": goal_space,
            "desired_goal": goal_space,
        })
        self.action_space = spaces.Box(-1.0, 1.0, shape=(N_JOINTS,), dtype=np.float32)
        self.scenario: Scenario | None = None
        self._command = [0.0] * N_JOINTS
        self._q = [0.0] * N_JOINTS
        self._goal = np.zeros(3)
        self._goal32 = np.zeros(3, dtype=np.float32)
        self._box_block = np.zeros(_OBS_PER_BOX * self.n_obstacles)

    # ------------------------------------------------------------------ API
    @property
    def command_rad_s(self) -> tuple[float, ...]:
        """The joint velocity command the motors were last given (rad/s)."""
        return tuple(self._command)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode on a sampled scenario, or the one ``options`` describes (see README)."""
        # A rejected reset leaves everything as it was, the random stream included.
        saved_rng, saved_seed = copy.deepcopy(self._np_random), self._np_random_seed
        super().reset(seed=seed)
        try:
            scenario = self._scenario_for(options)
        except ValueError:
            self._np_random, self._np_random_seed = saved_rng, saved_seed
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
        if self.scenario is None:
            raise RuntimeError("call reset() before step()")
        a = self._check_action(action)
        self._command = shape_velocity_command(a, self._command, self._q, self.control_dt_s, self.servo)
        contacts = self.sim.step(self._command, self.collision_margin_m)
        obs = self._observation()
        collision = bool(contacts)
        info = self._info(obs, collision, contacts, self.action_cost * float(a @ a) / N_JOINTS)
        reward = self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        terminated = bool(info["is_success"] or (collision and self.terminate_on_collision))
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, False, info

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray | float:
        """Reward for (batches of) achieved and desired goals; ``info`` a dict or an array of dicts."""
        if isinstance(info, dict) and np.ndim(achieved_goal) == 1:  # one transition: plain floats
            distance = math.dist(np.asarray(achieved_goal).tolist(), np.asarray(desired_goal).tolist())
            collided = float(info.get("collision", 0.0))
            penalty = self.collision_penalty * collided + float(info.get("proximity_cost", 0.0))
            if self.reward_type == "sparse":
                return -float(distance >= self.success_threshold_m) - penalty
            bonus = self.success_bonus * float(distance < self.success_threshold_m) * (1.0 - collided)
            return -distance - float(info.get("action_cost", 0.0)) - penalty + bonus
        distance = np.linalg.norm(np.asarray(achieved_goal, dtype=np.float64)
                                  - np.asarray(desired_goal, dtype=np.float64), axis=-1)
        collision = _from_info(info, "collision", distance.shape)
        penalty = self.collision_penalty * collision + _from_info(info, "proximity_cost", distance.shape)
        if self.reward_type == "sparse":
            reward = -(distance >= self.success_threshold_m).astype(np.float64) - penalty
        else:
            bonus = self.success_bonus * (distance < self.success_threshold_m) * (1.0 - collision)
            reward = -distance - _from_info(info, "action_cost", distance.shape) - penalty + bonus
        return reward if np.ndim(reward) else float(reward)

    def render(self) -> np.ndarray | None:
        """An RGB frame in "rgb_array" mode; the GUI shows the scene in "human" mode."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' to make()")
            return None
        if self.render_mode == "rgb_array":
            return self.sim.render(*self.render_size, target_m=self._goal)
        return None

    def close(self) -> None:
        """Release the PyBullet client."""
        self.sim.close()

    # ------------------------------------------------------------------ internals
    def _check_action(self, action: Any) -> np.ndarray:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action={action!r} is not numeric; expected shape ({N_JOINTS},)") from None
        if a.shape != (N_JOINTS,):
            raise ValueError(f"action has shape {a.shape}; expected ({N_JOINTS},)")
        if not np.isfinite(a).all():
            raise ValueError(f"action={a.tolist()} contains NaN or infinity")
        return a.clip(-1.0, 1.0)

    def _scenario_for(self, options: dict[str, Any] | None) -> Scenario:
        if options:
            scenario = scenario_from_options(options, self.np_random, self.sampler, self.collision_margin_m)
        else:
            scenario = sample_scenario(self.np_random, self.sampler)
        if len(scenario.obstacles) > self.n_obstacles:
            raise ValueError(f"options['obstacles'] has {len(scenario.obstacles)} boxes; this env observes at "
                             f"most n_obstacles={self.n_obstacles}")
        return scenario

    def _apply(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self._goal = np.asarray(scenario.goal_m, dtype=np.float64)
        self._goal32 = self._goal.astype(np.float32)
        self.sim.set_obstacles(list(scenario.obstacles))
        self.sim.reset_arm(np.asarray(scenario.start_rad))
        self.sim.set_target(self._goal)
        self._command = [0.0] * N_JOINTS
        block = np.zeros((self.n_obstacles, _OBS_PER_BOX))
        for i, box in enumerate(scenario.obstacles):
            block[i, :3], block[i, 3:] = box.center_m, box.half_extents_m
        self._box_block = block.ravel()

    def _observation(self) -> dict[str, np.ndarray]:
        q, qd = self.sim.joint_state()
        hand = self.sim.hand_position()
        self._q = q
        observation = np.empty(self._obs_size, dtype=np.float32)
        observation[:_OBS_ARM] = q + qd + list(hand)
        observation[_OBS_ARM:] = self._box_block
        return {
            "observation": observation,
            "achieved_goal": np.array(hand, dtype=np.float32),
            "desired_goal": self._goal32.copy(),
        }

    def _info(self, obs: dict, collision: bool, contacts: list, action_cost: float) -> dict[str, Any]:
        distance = math.dist(obs["achieved_goal"].tolist(), obs["desired_goal"].tolist())
        return {
            "is_success": bool(distance < self.success_threshold_m and not collision),
            "collision": collision,
            "collision_pairs": sorted({f"{c.arm_link}-{c.other}" for c in contacts}) if contacts else [],
            "distance_m": distance,
            "action_cost": action_cost,
            "proximity_cost": self.proximity_cost(obs["observation"]),
        }

    def proximity_cost(self, observation: np.ndarray) -> float:
        """The proximity penalty of the arm and boxes an ``observation`` vector describes (0 when off)."""
        if self.proximity_penalty == 0.0:
            return 0.0
        obs = np.asarray(observation, dtype=np.float64)
        boxes = obs[_OBS_ARM:].reshape(-1, _OBS_PER_BOX)
        boxes = boxes[(boxes[:, 3:] > 0.0).all(axis=1)]  # unused slots are zeros
        if len(boxes) == 0:
            return 0.0
        clearance = float(arm_box_clearance(obs[:N_JOINTS], boxes[:, :3], boxes[:, 3:]).min())
        return self.proximity_penalty * min(max(1.0 - clearance / self.proximity_distance_m, 0.0), 1.0)


def _from_info(info: Any, key: str, shape: tuple) -> np.ndarray:
    """A field of an info dict, or of each dict in an array of them, as floats of ``shape``."""
    if isinstance(info, dict):
        return np.full(shape, float(info.get(key, 0.0)))
    if info is None:
        return np.zeros(shape)
    values = np.array([float(i.get(key, 0.0)) for i in np.ravel(info)], dtype=np.float64)
    return values.reshape(shape)




class NaoReachMovingEnv(NaoReachEnv):
    """NaoReachBox with boxes that move during the episode (NaoReachMovingBox-v0).

    Each box moves back and forth along a seeded segment at constant speed, or at constant
    velocity throughout; its current centre is in the observation each step (the layout is the
    static env's). The segment a box sweeps keeps ``clearance_m`` from the whole arm at the start
    and at the goal configuration. Extra args: ``obstacle_speed_range_m_s``, ``motion`` ("mixed",
    "oscillate" or "constant"), ``episode_steps`` (for the motion's extent; the time limit
    itself is the registration's: give both when changing it). ``reset(options={"motion": [{"velocity_m_s": v,
    "amplitude_m": a, "phase_m": s0}, ...]})`` fixes the motions of the scenario's boxes.
    """

    def __init__(self, *args: Any, obstacle_speed_range_m_s: tuple[float, float] = (0.02, 0.08),
                 motion: str = "mixed", episode_steps: int = 100, **kwargs: Any) -> None:
        lo, hi = obstacle_speed_range_m_s
        if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo <= hi):
            raise ValueError(f"obstacle_speed_range_m_s={obstacle_speed_range_m_s} must satisfy 0 <= low <= high")
        if motion not in ("mixed", "oscillate", "constant"):
            raise ValueError(f"motion={motion!r} is not 'mixed', 'oscillate' or 'constant'")
        super().__init__(*args, **kwargs)
        self.speed_range_m_s = (float(lo), float(hi))
        self.motion_mode = motion
        self.episode_s = episode_steps * self.control_dt_s
        self.motions: tuple[BoxMotion, ...] = ()
        self._time_s = 0.0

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
        if self.scenario is None:
            raise RuntimeError("call reset() before step()")
        self._check_action(action)  # reject bad actions before the boxes move
        self._time_s += self.control_dt_s
        self._move_boxes()
        return super().step(action)

    def _move_boxes(self) -> None:
        boxes = self.scenario.obstacles
        centers = [box_center_at(b, m, self._time_s) for b, m in zip(boxes, self.motions)]
        self.sim.move_obstacles(centers)
        block = self._box_block.reshape(self.n_obstacles, _OBS_PER_BOX).copy()
        for i, c in enumerate(centers):
            block[i, :3] = c
        self._box_block = block.ravel()
