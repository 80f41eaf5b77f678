"""The failure diagnosis of agents: classification and SAC's entropy bonus."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import nao_reach_env  # noqa: F401
from agents.diagnostics import diagnose, entropy_bonus, summarise_failures
from nao_reach_env.robot_spec import JOINTS


class _Constant:
    def __init__(self, action):
        self.action = np.asarray(action, dtype=np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.action, state


def test_an_arm_driven_to_its_limits_is_a_joint_limit_failure():
    env = gym.make("NaoReachBox-v0")
    try:
        # Every joint pushed to its lower limit: on these seeds the arm ends there, clear of the box
        # and far from the target, after the whole episode.
        n, failures = diagnose(_Constant([-1.0, -1.0, -1.0, -1.0]), env, range(10))
        assert n == 10 and len(failures) == 10
        names = tuple(j.name for j in JOINTS)
        for f in failures:
            assert f.kind == "joint_limit" and f.joints_at_limit == names, f
            assert f.steps == 100 and f.final_distance_m >= 0.06 and f.joint_speed_max_rad_s < 1e-3
            assert f.entropy_nats is None and f.entropy_bonus is None
        summary = summarise_failures(n, failures)
        assert summary["failures"] == 10 and summary["joint_limit"] == 10 and summary["near_miss"] == 0
        # A policy that never pushes is never held at a limit.
        _, still = diagnose(_Constant([0.0, 0.0, 0.0, 0.0]), env, range(5))
        assert len(still) == 5 and {f.kind for f in still} <= {"near_miss", "short"}
        assert all(not f.joints_at_limit for f in still)
    finally:
        env.close()
    with pytest.raises(ValueError, match="near_m=0"):
        diagnose(_Constant([0.0] * 4), env, [], near_m=0)


def test_entropy_bonus_is_the_coefficient_times_the_sampled_entropy():
    from stable_baselines3 import SAC

    env = gym.make("NaoReachBox-v0")
    model = SAC("MultiInputPolicy", env, ent_coef=0.1, device="cpu", seed=0)
    obs, _ = env.reset(seed=3)
    entropy, bonus = entropy_bonus(model, obs, samples=4000)
    assert bonus == pytest.approx(0.1 * entropy)
    # An untrained actor: log std 0, mean near 0, so the squashed entropy is that of a unit Gaussian
    # (1.419 nats per joint) less E[log(1 - tanh(u)^2)] (about 0.87 per joint): about 2.2 for four.
    assert 1.5 < entropy < 3.0
    env.close()
