"""DAgger (Ross et al. 2011): the learner drives, the SCP expert labels the states it visits.

Behaviour cloning fits the actor to the expert's own states; the cloned actor then drifts into
states the expert never showed it, and its errors compound. Each DAgger round runs the current
actor for one episode per seed, asks the expert (any comparison policy, ``scp`` by default)
what it would do in every state the actor visited (``nao_reach_env.dataset.record_episodes``
with an ``actor``), adds those labels to the training set, and fits the actor again on all of
them. The episodes run on the comparison's backends (`agents.demos.record_demos`), so a round's
dataset depends only on its seeds and the actor.

The SCP policy follows a plan and replans from it, warm-started; in a learner's states, far off
any plan of its own, those replans fail more often than not, and it then steers back to its last
plan: a label for getting back to an old path, not for reaching the target from here.
`FreshPlanExpert` gives it a plan from scratch from the learner's state whenever it has lost
its plan (a replan failed, or it holds still or retreats), at most every ``min_steps`` steps.

The expert's planning in the learner's states is real work, and the learner's episodes are
real environment steps: `dagger` reports both per round.
"""

from __future__ import annotations

import copy
import time
from typing import Any, Callable, Optional

import numpy as np

from nao_reach_env.dataset import TransitionDataset

from .artifacts import LoadedAgent
from .demos import record_demos

__all__ = ["FreshPlanExpert", "learner_actor", "episode_outcomes", "dagger"]


class FreshPlanExpert:
    """A stateful expert (SB3's ``predict``, one env) that plans afresh from where the arm is when it loses its plan.

    After each decision of ``policy``, if its state says a replan failed or it holds still or
    retreats (the SCP policy's ``PolicyState``: ``reason``, ``holding``, ``retreating``), the
    decision is made again as at an episode's start, from the current observation: a plan from
    scratch. At most one such plan every ``min_steps`` steps. Other policies pass through.
    """

    def __init__(self, policy: Any, min_steps: int = 5) -> None:
        if not (isinstance(min_steps, int) and min_steps >= 1):
            raise ValueError(f"min_steps={min_steps!r} must be a positive integer")
        self.policy, self.min_steps = policy, min_steps
        self.fresh_plan_steps: list[int] = []  # the current episode's steps that planned afresh
        self._step = 0

    @staticmethod
    def lost(state: Any) -> bool:
        """Whether the policy's state says it has lost its plan."""
        st = state[0] if isinstance(state, tuple) and state else state
        return ("replan failed" in str(getattr(st, "reason", "")) or bool(getattr(st, "holding", False))
                or bool(getattr(st, "retreating", False)))

    def predict(self, observation: dict[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """The policy's action, from a fresh plan if it had lost its own."""
        if episode_start is not None and bool(np.atleast_1d(episode_start)[0]):
            self._step, self.fresh_plan_steps = 0, []
        action, state = self.policy.predict(observation, state=state, episode_start=episode_start,
                                            deterministic=deterministic)
        last = self.fresh_plan_steps[-1] if self.fresh_plan_steps else -self.min_steps
        if self.lost(state) and self._step - last >= self.min_steps:
            action, state = self.policy.predict(observation, state=None, episode_start=np.array([True]),
                                                deterministic=deterministic)
            self.fresh_plan_steps.append(self._step)
        self._step += 1
        return action, state


def learner_actor(model: Any, normalizer: Any = None, transform: Optional[Callable] = None) -> LoadedAgent:
    """A picklable snapshot of ``model``'s policy acting on raw observations, for episodes in other processes.

    ``normalizer`` is the training's VecNormalize (or None) and ``transform`` the observation
    wrapper's ``transform_observation``; the snapshot keeps its own copy of both.
    """
    source = model.policy
    policy = type(source)(**source._get_constructor_parameters())  # as SB3's own save and load rebuild it
    policy.load_state_dict(source.state_dict())
    policy.set_training_mode(False)
    agent = LoadedAgent.with_normalizer("learner", policy, {}, normalizer, transform=transform)
    agent.obs_rms = copy.deepcopy(agent.obs_rms)
    return agent


def episode_outcomes(data: TransitionDataset) -> tuple[np.ndarray, np.ndarray]:
    """Per episode of ``data``: (succeeded at its last step, collided at any step)."""
    episode = data.arrays["episode"]
    last = np.flatnonzero(np.r_[episode[1:] != episode[:-1], True])
    collided = np.zeros(data.n_episodes, dtype=bool)
    np.logical_or.at(collided, episode, data.arrays["collision"])
    return data.arrays["is_success"][last], collided


def dagger(fit: Callable[[TransitionDataset], list[float]], actor: Callable[[], Any], expert: Any, env_id: str,
           seeds_by_round: list[list[int]], *, env_kwargs: Optional[dict] = None, workers: int = 1,
           say: Callable[[str], None] = lambda message: None) -> tuple[list[TransitionDataset], list[dict]]:
    """Run DAgger's rounds; returns each round's dataset and figures.

    Round ``r`` runs ``actor()`` (a fresh snapshot of the learner) on ``seeds_by_round[r]`` with
    ``expert`` (a ``nao_reach_compare.policies.PolicySpec``) labelling every state, then calls
    ``fit(dataset)``, which adds the labels to the training set and fits the actor again (its
    per-epoch losses are recorded).
    """
    if not seeds_by_round or any(not seeds for seeds in seeds_by_round):
        raise ValueError("seeds_by_round must hold at least one round, each with at least one seed")
    datasets, rounds = [], []
    for r, seeds in enumerate(seeds_by_round):
        t0 = time.perf_counter()
        data = record_demos(env_id, expert, seeds, env_kwargs=env_kwargs, workers=workers, actor=actor(),
                            expert_wrapper=FreshPlanExpert)
        rollout_s = time.perf_counter() - t0
        success, collided = episode_outcomes(data)
        losses = fit(data)
        rounds.append({"round": r, "episodes": len(seeds), "env_steps": len(data),
                       "learner_success_rate": float(success.mean()), "learner_collision_rate": float(collided.mean()),
                       "rollout_wall_time_s": round(rollout_s, 1),
                       "fit_wall_time_s": round(time.perf_counter() - t0 - rollout_s, 1),
                       "bc_loss_last": losses[-1] if losses else None})
        datasets.append(data)
        say(f"DAgger round {r + 1}/{len(seeds_by_round)}: the learner succeeded in {success.mean():.1%} of "
            f"{len(seeds)} episodes ({collided.mean():.1%} collisions, {len(data)} steps, {rollout_s:.0f} s)")
    return datasets, rounds
