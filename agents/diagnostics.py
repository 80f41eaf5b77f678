"""Why an agent's episodes fail: each failure classified, with the policy's entropy where it stopped.

``diagnose(agent, env, seeds)`` runs the deterministic policy on each seed and, for every episode
that did not succeed, records how it ended:

- ``collision``: the arm touched a box or the torso;
- ``near_miss``: time ran out with the hand within ``near_m`` of the target;
- ``joint_limit``: time ran out farther away, with a joint at its limit and the policy still
  pushing it there;
- ``short``: any other time-out.

For SAC-style actors (``actor.action_log_prob``) it also estimates the policy's entropy at the
last state, ``-E[log pi(a|s)]`` by sampling, and SAC's entropy bonus per step there,
``ent_coef * entropy``. A near miss whose bonus is about the dense reward's per-step cost (the
distance in metres) is an agent paid to stay in the episode rather than finish it.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass
from typing import Any, Iterable

import gymnasium as gym
import numpy as np

from nao_reach_env.robot_spec import JOINTS, N_JOINTS

__all__ = ["Failure", "diagnose", "summarise_failures", "entropy_bonus"]

_LOWER = np.array([j.lower_rad for j in JOINTS])
_UPPER = np.array([j.upper_rad for j in JOINTS])


@dataclass(frozen=True)
class Failure:
    """One failed episode: how it ended and where."""

    seed: int
    kind: str  # "collision", "joint_limit", "near_miss" or "short"
    steps: int
    final_distance_m: float
    min_distance_m: float
    joints_at_limit: tuple[str, ...]
    joint_speed_max_rad_s: float
    entropy_nats: float | None  # the policy's entropy at the last state (SAC-style actors)
    entropy_bonus: float | None  # ent_coef * entropy_nats: SAC's bonus per step for going on

    def as_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return asdict(self)


def entropy_bonus(model: Any, obs: dict[str, np.ndarray], samples: int = 200) -> tuple[float, float] | None:
    """(entropy in nats, ent_coef * entropy) of an SB3 actor at one (model-side) observation, or None.

    Only for actors with ``action_log_prob`` (SAC, TQC); the entropy is a Monte Carlo estimate.
    """
    import torch

    actor = getattr(getattr(model, "policy", None), "actor", None)
    if actor is None or not hasattr(actor, "action_log_prob"):
        return None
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
             limit_tolerance_rad: float = 0.05, entropy_samples: int = 200) -> tuple[int, list[Failure]]:
    """(episodes run, the failed ones classified) for a loaded agent on ``env``, one episode per seed.

    ``agent`` is a ``LoadedAgent`` (``predict`` on raw observations, ``normalize`` to the model's).
    """
    if not (np.isfinite(near_m) and near_m > 0):
        raise ValueError(f"near_m={near_m} must be positive and finite")
    names = [j.name for j in JOINTS]
    failures, n = [], 0
    for seed in seeds:
        n += 1
        obs, info = env.reset(seed=int(seed))
        done, steps, min_d, collided, action = False, 0, float(info["distance_m"]), False, np.zeros(N_JOINTS)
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
        a = np.asarray(action, dtype=float).ravel()
        pushing = ((q - _LOWER < limit_tolerance_rad) & (a < 0)) | ((_UPPER - q < limit_tolerance_rad) & (a > 0))
        at_limit = tuple(name for name, p in zip(names, pushing) if p)
        distance = float(info["distance_m"])
        if collided:
            kind = "collision"
        elif distance < near_m:
            kind = "near_miss"
        elif at_limit:
            kind = "joint_limit"
        else:
            kind = "short"
        model_obs = agent.normalize(obs) if hasattr(agent, "normalize") else obs
        ent = entropy_bonus(agent.model, model_obs, entropy_samples) if hasattr(agent, "model") else None
        failures.append(Failure(int(seed), kind, steps, distance, min_d, at_limit, float(np.abs(qd).max()),
                                None if ent is None else ent[0], None if ent is None else ent[1]))
    return n, failures


def summarise_failures(episodes: int, failures: list[Failure]) -> dict[str, Any]:
    """Counts per kind, and the medians of the near misses' distance and entropy bonus."""
    kinds = Counter(f.kind for f in failures)
    near = [f for f in failures if f.kind == "near_miss"]
    out: dict[str, Any] = {"episodes": episodes, "failures": len(failures),
                           **{k: kinds.get(k, 0) for k in ("collision", "joint_limit", "near_miss", "short")}}
    if near:
        out["near_miss_distance_m_median"] = float(np.median([f.final_distance_m for f in near]))
        bonuses = [f.entropy_bonus for f in near if f.entropy_bonus is not None]
        if bonuses:
            out["near_miss_entropy_bonus_median"] = float(np.median(bonuses))
    return out
