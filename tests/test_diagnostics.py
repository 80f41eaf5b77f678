"""The failure diagnosis of agents: classification, joints at their limits, SAC's entropy term."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import nao_reach_env  # noqa: F401
from agents.diagnostics import (classify_failure, diagnose, joints_pushed_at_limit, policy_entropy,
                                summarise_failures)
from nao_reach_env.robot_spec import JOINT_NAMES, LOWER_RAD, N_JOINTS, UPPER_RAD


class _Constant:
    def __init__(self, action):
        self.action = np.asarray(action, dtype=np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.action, state


def test_classification_puts_collisions_first_then_near_misses():
    assert classify_failure(True, 0.01, ["RElbowRoll"]) == "collision"
    assert classify_failure(False, 0.05, ["RElbowRoll"]) == "near_miss"
    assert classify_failure(False, 0.07, ["RElbowRoll"]) == "joint_limit"
    assert classify_failure(False, 0.07, []) == "far"
    assert classify_failure(False, 0.07, [], near_m=0.1) == "near_miss"


def test_a_joint_counts_at_its_limit_only_when_pushed_into_it():
    q = (LOWER_RAD + UPPER_RAD) / 2
    q[0], q[3] = LOWER_RAD[0] + 0.01, UPPER_RAD[3] - 0.01
    assert joints_pushed_at_limit(q, [-0.5, 1.0, 1.0, 0.5]) == (JOINT_NAMES[0], JOINT_NAMES[3])
    assert joints_pushed_at_limit(q, [0.5, 1.0, 1.0, -0.5]) == ()  # moving away from both
    q[0] = LOWER_RAD[0] + 0.2
    assert joints_pushed_at_limit(q, [-1.0, 0.0, 0.0, 0.0]) == ()  # pushing, but not at the limit


def test_diagnose_sorts_real_episodes():
    env = gym.make("NaoReachBox-v0")
    try:
        # Every joint driven to its lower limit: on these seeds the arm ends there, clear of the box
        # and far from the target, after the whole episode.
        n, failures = diagnose(_Constant([-1.0] * N_JOINTS), env, range(10))
        assert n == 10 and len(failures) == 10
        for f in failures:
            assert f.kind == "joint_limit" and f.joints_pushed_at_limit == JOINT_NAMES, f
            assert f.steps == 100 and f.final_distance_m >= 0.06 and f.joint_speed_max_rad_s < 1e-3
            assert f.entropy_nats is None and f.entropy_term is None  # not an SB3 agent
        summary = summarise_failures(n, failures)
        assert summary["failures"] == 10 and summary["joint_limit"] == 10 and summary["near_miss"] == 0
        # Driven to the upper limits instead, the arm hits the box or the torso on these seeds.
        _, crashes = diagnose(_Constant([1.0] * N_JOINTS), env, range(10))
        assert [f.kind for f in crashes] == ["collision"] * 10 and all(f.steps < 100 for f in crashes)
        # A policy that never pushes is never held at a limit.
        _, still = diagnose(_Constant([0.0] * N_JOINTS), env, range(5))
        assert len(still) == 5 and {f.kind for f in still} <= {"near_miss", "far"}
        assert all(not f.joints_pushed_at_limit for f in still)
    finally:
        env.close()
    with pytest.raises(ValueError, match="near_m=0"):
        diagnose(_Constant([0.0] * N_JOINTS), env, [], near_m=0)


def _independent_entropy(model, obs, n: int = 200_000) -> float:
    """-E[log pi] from the actor's Gaussian parameters, sampled and squashed here."""
    obs_t, _ = model.policy.obs_to_tensor(obs)
    with torch.no_grad():
        mean, log_std, _ = model.actor.get_action_dist_params(obs_t)
    mean, std = mean.numpy()[0].astype(np.float64), np.exp(log_std.numpy()[0].astype(np.float64))
    u = mean + std * np.random.default_rng(0).standard_normal((n, len(mean)))
    log_gauss = -0.5 * ((u - mean) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi)
    log_prob = log_gauss.sum(axis=1) - np.log(1.0 - np.tanh(u) ** 2 + 1e-6).sum(axis=1)
    return float(-log_prob.mean())


@pytest.mark.parametrize("ent_coef,coef", [(0.1, 0.1), ("auto_0.05", 0.05)])
def test_policy_entropy_matches_an_independent_estimate(ent_coef, coef):
    from stable_baselines3 import SAC

    env = gym.make("NaoReachBox-v0")
    model = SAC("MultiInputPolicy", env, ent_coef=ent_coef, device="cpu", seed=0)
    obs, _ = env.reset(seed=3)
    entropy, term = policy_entropy(model, obs, samples=20_000)
    assert entropy == pytest.approx(_independent_entropy(model, obs), abs=0.05)
    assert term == pytest.approx(coef * entropy, rel=1e-5)
    with pytest.raises(ValueError, match="samples=0"):
        policy_entropy(model, obs, samples=0)
    with pytest.raises(ValueError, match=r"has shape \(2, \d+\); expected one observation"):
        policy_entropy(model, {k: np.stack([v, v]) for k, v in obs.items()})
    env.close()


def test_policy_entropy_is_none_without_a_squashed_actor():
    from stable_baselines3 import PPO

    env = gym.make("NaoReachBox-v0")
    model = PPO("MultiInputPolicy", env, device="cpu", n_steps=64, batch_size=64)
    obs, _ = env.reset(seed=3)
    assert policy_entropy(model, obs) is None
    env.close()
