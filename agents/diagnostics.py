"""Why an agent's episodes fail: each failure classified, with the policy's entropy where it stopped.

``diagnose(agent, env, seeds)`` runs the deterministic policy on each seed and, for every episode
that did not succeed, records how it ended (``classify_failure``):

- ``collision``: the arm touched a box or the torso;
- ``near_miss``: time ran out with the hand within ``near_m`` of the target;
- ``joint_limit``: time ran out farther away, with the policy's last action pushing a joint that
  stands at its limit further into it (the controller stops joints ``limit_margin_rad`` inside);
- ``far``: any other time-out.

For SAC-style actors (``actor.action_log_prob``) it also estimates the policy's entropy at the
last state, ``H = -E[log pi(a|s)]`` by sampling, and ``ent_coef * H``. SAC's soft target for a
step is ``r + gamma * (Q(s', a') - ent_coef * log pi(a'|s'))``, so at a state whose entropy is
positive the target pays ``gamma * ent_coef * H`` for every further step in the episode; where
``H`` is negative (the tuned target entropy is -4 for four joints) the term is a cost instead.
A near miss whose bonus is as large as the dense reward's per-step cost there (the distance in
metres) is an agent paid to stay in the episode rather than end it.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass
from typing import Any, Iterable, Literal

import gymnasium as gym
import numpy as np

from nao_reach_env.controller import ServoLimits
from nao_reach_env.robot_spec import JOINT_NAMES, LOWER_RAD, N_JOINTS, UPPER_RAD

__all__ = ["Failure", "FailureKind", "classify_failure", "diagnose", "policy_entropy", "summarise_failures"]

FailureKind = Literal["collision", "near_miss", "joint_limit", "far"]
FAILURE_KINDS: tuple[str, ...] = ("collision", "near_miss", "joint_limit", "far")
# A joint counts as at its limit within the controller's stopping margin and 2 cm-worth more.
_LIMIT_TOLERANCE_RAD = ServoLimits().limit_margin_rad + 0.02


@dataclass(frozen=True)
class Failure:
    """One failed episode: how it ended and where."""

    seed: int
    kind: FailureKind
    steps: int
    final_distance_m: float
    min_distance_m: float
    joints_pushed_at_limit: tuple[str, ...]
    joint_speed_max_rad_s: float
    entropy_nats: float | None  # the policy's entropy at the last state (SAC-style actors)
    entropy_term: float | None  # ent_coef * entropy_nats, in reward units per step

    def as_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return asdict(self)


def classify_failure(collided: bool, final_distance_m: float, pushed_at_limit: Iterable[str],
                     near_m: float = 0.06) -> FailureKind:
    """The kind of a failed episode (see the module docstring); collision first, then near miss."""
    if collided:
        return "collision"
    if final_distance_m < near_m:
        return "near_miss"
    if tuple(pushed_at_limit):
        return "joint_limit"
    return "far"


def joints_pushed_at_limit(q_rad: np.ndarray, action: np.ndarray,
                           tolerance_rad: float = _LIMIT_TOLERANCE_RAD) -> tuple[str, ...]:
    """Names of the joints within ``tolerance_rad`` of a limit that ``action`` drives further into it."""
    q = np.asarray(q_rad, dtype=float).reshape(N_JOINTS)
    a = np.asarray(action, dtype=float).reshape(N_JOINTS)
    pushing = ((q - LOWER_RAD < tolerance_rad) & (a < 0.0)) | ((UPPER_RAD - q < tolerance_rad) & (a > 0.0))
    return tuple(name for name, p in zip(JOINT_NAMES, pushing) if p)


def policy_entropy(model: Any, obs: dict[str, np.ndarray], samples: int = 200) -> tuple[float, float] | None:
    """(entropy in nats, ent_coef * entropy) of an SB3 actor at one model-side observation, or None.

    Only for actors with ``action_log_prob`` (SAC, TQC); the entropy is a Monte Carlo estimate
    from ``samples`` actions. ``obs`` is a single (unbatched) observation of the model's space.
    """
    import torch

    if int(samples) != samples or samples < 1:
        raise ValueError(f"samples={samples} must be a positive integer")
    actor = getattr(getattr(model, "policy", None), "actor", None)
    if actor is None or not hasattr(actor, "action_log_prob"):
        return None
    for key, space in model.observation_space.spaces.items():
        if np.shape(obs[key]) != space.shape:
            raise ValueError(f"obs[{key!r}] has shape {np.shape(obs[key])}; expected one observation, {space.shape}")
    model.policy.set_training_mode(False)  # as the agent acts (CrossQ's Batch Renorm by its running statistics)
    obs_t, _ = model.policy.obs_to_tensor({k: np.repeat(np.asarray(v)[None], samples, axis=0) for k, v in obs.items()})
    with torch.no_grad():
        _, log_prob = actor.action_log_prob(obs_t)
        if getattr(model, "log_ent_coef", None) is not None:
            coef = float(torch.exp(model.log_ent_coef.detach()).item())
        else:
            coef = float(model.ent_coef_tensor.item())
    entropy = float(-log_prob.mean().item())
    return entropy, coef * entropy


def diagnose(agent: Any, env: gym.Env, seeds: Iterable[int], near_m: float = 0.06,
             entropy_samples: int = 200) -> tuple[int, list[Failure]]:
    """(episodes run, the failed ones classified) for an agent on ``env``, one episode per seed.

    ``agent`` needs ``predict`` on raw observations; a ``LoadedAgent`` (with ``normalize`` and
    ``model``) also gets the entropy estimate.
    """
    if not (np.isfinite(near_m) and near_m > 0):
        raise ValueError(f"near_m={near_m} must be positive and finite")
    failures, n = [], 0
    for seed in seeds:
        n += 1
        obs, info = env.reset(seed=int(seed))
        done, steps, collided = False, 0, False
        min_d, action = float(info["distance_m"]), np.zeros(N_JOINTS)
        while not done:
            action, _ = agent.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            steps += 1
            min_d = min(min_d, float(info["distance_m"]))
            collided |= bool(info["collision"])
            done = terminated or truncated
        if info["is_success"]:
            continue
        q = np.asarray(obs["observation"][:N_JOINTS], dtype=float)
        qd = np.asarray(obs["observation"][N_JOINTS:2 * N_JOINTS], dtype=float)
        pushed = joints_pushed_at_limit(q, action)
        distance = float(info["distance_m"])
        ent = None
        if hasattr(agent, "model") and hasattr(agent, "normalize"):
            ent = policy_entropy(agent.model, agent.normalize(obs), entropy_samples)
        failures.append(Failure(int(seed), classify_failure(collided, distance, pushed, near_m), steps, distance,
                                min_d, pushed, float(np.abs(qd).max()),
                                None if ent is None else ent[0], None if ent is None else ent[1]))
    return n, failures


def summarise_failures(episodes: int, failures: list[Failure]) -> dict[str, Any]:
    """Counts per kind, and the medians of the near misses' distance, entropy and entropy term."""
    kinds = Counter(f.kind for f in failures)
    out: dict[str, Any] = {"episodes": episodes, "failures": len(failures),
                           **{k: kinds.get(k, 0) for k in FAILURE_KINDS}}
    near = [f for f in failures if f.kind == "near_miss"]
    if near:
        out["near_miss_distance_m_median"] = float(np.median([f.final_distance_m for f in near]))
        out["near_miss_min_distance_m_median"] = float(np.median([f.min_distance_m for f in near]))
        if all(f.entropy_nats is not None for f in near):
            out["near_miss_entropy_nats_median"] = float(np.median([f.entropy_nats for f in near]))
            out["near_miss_entropy_term_median"] = float(np.median([f.entropy_term for f in near]))
    return out
