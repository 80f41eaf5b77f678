"""Recording demonstrations at scale: episodes of a comparison policy on a process pool or a Ray cluster.

``record_demos`` runs one episode per seed with a policy of the comparison (``scp`` by default;
any name ``nao_reach_compare.policies.resolve_policies`` takes: ``line``, an agent directory, a
``module:attribute``), each recorded by ``nao_reach_env.dataset.record_episodes``, and joins the
episodes in seed order. Each episode depends only on its seed (the env is reset with it, the
policy is told ``episode_start``, action noise is seeded by it), so the dataset is the same,
array for array, whatever the backend and the worker count.

Backends: ``serial`` (this process), ``process`` (spawned processes of a ProcessPoolExecutor)
and ``ray`` (actors on the Ray instance ``nao_reach_compare.runner.connect_ray`` connected to),
as the comparison's. Each worker builds its env and policy once.

Demonstrations are never recorded on evaluation seeds (`EVALUATION_RANGES` of
``nao_reach_env.seeds``): an agent cloned from them would be evaluated on the scenarios it was shown.
"""

from __future__ import annotations

from typing import Any, Callable, Iterable, Iterator, Optional

from nao_reach_compare.runner import run_worker_tasks
from nao_reach_env.dataset import TransitionDataset, concatenate_datasets, record_episodes
from nao_reach_env.seeds import EVALUATION_RANGES, SEED_STARTS, range_span

__all__ = ["DemoWorker", "record_demos", "policy_name", "BACKENDS", "EVALUATION_RANGES", "check_not_evaluation_seeds"]

BACKENDS = ("auto", "serial", "process", "ray")


def check_not_evaluation_seeds(seeds: Iterable[int], name: str = "seeds") -> None:
    """ValueError naming ``name`` and a few of the seeds if any of ``seeds`` lies in an evaluation range
    (`EVALUATION_RANGES`)."""
    seeds = [int(s) for s in seeds]
    spans = {use: range_span(use) for use in EVALUATION_RANGES}
    found = {use: [s for s in seeds if lo <= s < hi] for use, (lo, hi) in spans.items()}
    found = {use: hits for use, hits in found.items() if hits}
    if found:
        parts = "; ".join(f"{len(hits)} in the {use} range [{spans[use][0]}, {spans[use][1]}), e.g. {hits[:3]}"
                          for use, hits in found.items())
        raise ValueError(f"{name} include evaluation seeds ({parts}); demonstrations must come from other seeds, "
                         f"such as the demos range from {SEED_STARTS['demos']}")
# The policy string the recorded metadata has always carried for the default SCP policy.
_POLICY_NAMES = {"scp": "scp_baseline.SCPPolicy (default config)"}


def policy_name(spec: Any) -> str:
    """The ``policy`` recorded in a dataset's metadata for a comparison policy spec."""
    return _POLICY_NAMES.get(spec.name, spec.name)


class DemoWorker:
    """Records episodes of one policy on one env, built once and reused."""

    def __init__(self, env_id: str, spec: Any, action_noise_std: float = 0.0,
                 env_kwargs: Optional[dict] = None, actor: Any = None, expert_wrapper: Any = None) -> None:
        import gymnasium as gym

        import nao_reach_env  # noqa: F401  (registers the envs)
        from nao_reach_compare.policies import build_policy

        if spec.kind == "agent" or actor is not None:
            import torch

            torch.set_num_threads(1)  # the same arithmetic, so the same actions, in every process
        self.env_id, self.spec, self.action_noise_std = env_id, spec, float(action_noise_std)
        self.env_kwargs = dict(env_kwargs or {})
        self.actor = actor
        self.env = gym.make(env_id, **self.env_kwargs)
        self.policy = build_policy(spec, self.env)
        if expert_wrapper is not None:
            self.policy = expert_wrapper(self.policy)

    def run(self, seed: int) -> TransitionDataset:
        """The episode of scenario ``seed``, recorded."""
        if hasattr(self.policy, "seed_episode"):
            self.policy.seed_episode(int(seed))
        return record_episodes(self.env, self.policy, [int(seed)], env_id=self.env_id, env_kwargs=self.env_kwargs,
                               policy_name=policy_name(self.spec), action_noise_std=self.action_noise_std,
                               actor=self.actor)

    def run_with_seed(self, seed: int) -> tuple[int, TransitionDataset]:
        """``(seed, run(seed))``: a Ray actor's result carries its seed, as results arrive out of order."""
        return int(seed), self.run(seed)

    def close(self) -> None:
        """Close the env."""
        self.env.close()


def record_demos(env_id: str, spec: Any, seeds: Iterable[int], *, action_noise_std: float = 0.0,
                 env_kwargs: Optional[dict] = None, workers: int = 1, backend: str = "auto",
                 progress: Optional[Callable[[Iterator], Iterable]] = None, actor: Any = None,
                 expert_wrapper: Any = None) -> TransitionDataset:
    """One recorded episode per seed of the policy ``spec`` (a ``nao_reach_compare.policies.PolicySpec``), joined
    in the order of ``seeds`` (``concatenate_datasets``).

    backend: ``serial``, ``process`` (``workers`` spawned processes), ``ray`` (``workers`` actors, or
    one per cluster CPU for 0, on the connected Ray instance) or ``auto`` (serial for one worker,
    else processes). ``progress`` wraps the stream of finished episodes (for instance
    ``lambda it: nao_reach_env.cli.progress(it, total=n, desc="episodes")``). With an ``actor`` (a
    picklable object with SB3's ``predict``, such as a learner's ``LoadedAgent``) the actor drives
    each episode and ``spec``'s choices are recorded as ``expert_action`` (DAgger's relabelling);
    ``expert_wrapper`` (a picklable callable, such as `agents.dagger.FreshPlanExpert`) wraps each
    worker's policy. Seeds in an evaluation range (`EVALUATION_RANGES`) are refused, before any episode.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds is empty: record at least one episode")
    if len(set(seeds)) != len(seeds):
        raise ValueError("seeds repeat: record each scenario once")
    check_not_evaluation_seeds(seeds)
    if backend not in BACKENDS:
        raise ValueError(f"backend={backend!r} is not one of {list(BACKENDS)}")
    if backend == "auto":
        backend = "serial" if workers <= 1 else "process"
    if backend == "process" and workers < 1:
        raise ValueError(f"workers={workers} must be at least 1")
    args = (env_id, spec, float(action_noise_std), dict(env_kwargs or {}), actor, expert_wrapper)
    stream = run_worker_tasks(DemoWorker, args, seeds, workers, backend, method="run_with_seed")
    episodes = dict(stream if progress is None else progress(stream))
    return concatenate_datasets([episodes[s] for s in seeds])
