"""Training SB3 agents on NaoReach: evaluation on held-apart seeds, checkpoints, resume, metadata.

``train(TrainConfig(...))`` writes, in ``config.out``:

| path | what |
|---|---|
| ``model.zip``, ``vecnormalize.pkl``, ``metadata.json`` | the final agent (see ``agents.artifacts``) |
| ``best/`` | the agent of the best periodic evaluation (success, then final distance), same files |
| ``checkpoints/`` | SB3 checkpoints every ``checkpoint_every`` steps (model, normalisation; the replay buffer of the newest only) |
| ``evaluations.json`` | every periodic evaluation: steps, wall time, success and collision rates |
| ``evaluations.npz`` | the same evaluations in SB3's ``EvalCallback`` format (``timesteps``, ``results``, ``ep_lengths``, ``successes``) |
| ``logs/`` | TensorBoard events (one run, continued by a resumed training) and ``progress.csv`` (``progress_resumed_at_<N>.csv`` after a resume) |

The periodic evaluations log SB3's ``EvalCallback`` tags (``eval/mean_reward``,
``eval/mean_ep_length``, ``eval/success_rate``) and ``eval/collision_rate`` and
``eval/final_distance_m_mean``, so the curves line up with the Zoo's in TensorBoard.
"""

from __future__ import annotations

import copy
import inspect
import json
import pickle
import platform
import subprocess
import sys
import time
import zipfile
from dataclasses import asdict, dataclass, field
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any, Callable, Iterable

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import CSVOutputFormat, Logger, TensorBoardOutputFormat
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

import nao_reach_env  # noqa: F401  (registers the envs)
from nao_reach_env.cli import progress
from nao_reach_env.dataset import TransitionDataset, load_dataset
from nao_reach_env.evaluation import run_episodes, summarise
from nao_reach_env.fileio import atomic_write, atomic_write_json
from nao_reach_env.seeds import RANGE_SIZE, TRAINING_MAX, seed_range

from .artifacts import (ALGORITHMS, METADATA_FILE, MODEL_FILE, NORMALIZE_FILE, LoadedAgent, algorithm_class,
                        checkpoint_steps_of, observation_transform)
from .bc import bc_pretrain
from .hyperparams import (HYPERPARAMS_DIR, SCHEDULE_KEYS, check_zoo_features, load_hyperparams, zoo_callbacks,
                          zoo_env_wrapper, zoo_policy, zoo_schedules)

__all__ = ["TrainConfig", "TrainConfigError", "TrainingPlan", "TrainingProgress", "train", "check_training",
           "evaluate_policy_on_seeds", "prune_replay_buffers", "write_evaluations_npz", "final_eval_seeds", "EVAL_SEED_OFFSET", "FINAL_EVAL_SEED_OFFSET"]

# Offsets in the "agent_eval" seed range: periodic evaluations, then the final one.
EVAL_SEED_OFFSET = 0
FINAL_EVAL_SEED_OFFSET = 50_000


def final_eval_seeds(episodes: int) -> list[int]:
    """The held-apart seeds of the final evaluations (training's, ``evaluate_agent.py``'s, the shipped agents')."""
    return seed_range("agent_eval", episodes, FINAL_EVAL_SEED_OFFSET)


_PACKAGES = ("numpy", "torch", "gymnasium", "stable_baselines3", "sb3_contrib", "pybullet", "naoreach")


@dataclass
class TrainConfig:
    """Everything a training run needs; ``None`` fields come from the hyperparameter file."""

    algo: str
    out: Path
    env_id: str = "NaoReachBox-v0"
    timesteps: int | None = None
    seed: int = 0
    hyperparams_file: Path | None = None
    n_envs: int | None = None
    demos: Path | None = None
    demos_successful_only: bool = True
    bc_epochs: int = 30
    bc_learning_rate: float = 1e-3
    critic_warmup_steps: int = 2000
    # The share of each batch drawn from the demos, kept in a buffer of their own (RLPD's symmetric
    # sampling; agents/replay.py); None: the demos join the agent's transitions in one buffer.
    demo_fraction: float | None = None
    dagger_rounds: int = 0  # DAgger rounds after the cloning (agents/dagger.py), each refitting on all labels
    dagger_episodes: int = 100  # the learner's episodes per round, relabelled by the SCP expert
    dagger_workers: int = 1  # processes for those episodes
    dagger_expert: str = "scp"  # the labelling expert: a built-in policy of the comparison
    eval_every: int = 10_000
    eval_episodes: int = 50
    final_eval_episodes: int = 200
    checkpoint_every: int = 50_000
    resume: bool = False
    progress: bool = True  # progress on stderr: SB3's bar on a terminal, else a line every progress_interval_s
    progress_interval_s: float = 30.0
    torch_threads: int = 1
    command: str = field(default_factory=lambda: " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]))

    def validate(self) -> None:
        """Raise `TrainConfigError` naming the first bad field (no file is read or written)."""
        def bad(name: str, message: str) -> None:
            raise TrainConfigError(name, message)

        if self.algo not in ALGORITHMS:
            bad("algo", f"algo={self.algo!r} is not one of {list(ALGORITHMS)}")
        if not isinstance(self.env_id, str) or self.env_id.split(":")[-1] not in gym.registry:
            bad("env_id", f"env_id={self.env_id!r} is not a registered env id")
        if self.timesteps is not None and self.timesteps < 1:
            bad("timesteps", f"timesteps={self.timesteps} must be at least 1")
        n_envs = self.n_envs or 1
        if not 0 <= self.seed or self.seed + n_envs > TRAINING_MAX:
            bad("seed", f"seed={self.seed} (with {n_envs} envs seeded seed..seed+{n_envs - 1}) must be >= 0 and keep "
                        f"below {TRAINING_MAX}, apart from the evaluation seeds")
        for name in ("eval_every", "eval_episodes", "final_eval_episodes", "checkpoint_every", "torch_threads"):
            if getattr(self, name) < 1:
                bad(name, f"{name}={getattr(self, name)} must be at least 1")
        if self.n_envs is not None and self.n_envs < 1:
            bad("n_envs", f"n_envs={self.n_envs} must be at least 1")
        if self.eval_episodes > FINAL_EVAL_SEED_OFFSET:
            bad("eval_episodes", f"eval_episodes={self.eval_episodes} must be at most {FINAL_EVAL_SEED_OFFSET}")
        if self.final_eval_episodes > RANGE_SIZE - FINAL_EVAL_SEED_OFFSET:
            bad("final_eval_episodes", f"final_eval_episodes={self.final_eval_episodes} must be at most "
                                       f"{RANGE_SIZE - FINAL_EVAL_SEED_OFFSET}")
        if self.critic_warmup_steps < 0:
            bad("critic_warmup_steps", f"critic_warmup_steps={self.critic_warmup_steps} must be >= 0")
        if not self.bc_learning_rate > 0:
            bad("bc_learning_rate", f"bc_learning_rate={self.bc_learning_rate} must be > 0")
        if not (self.progress_interval_s > 0):
            bad("progress_interval_s", f"progress_interval_s={self.progress_interval_s} must be > 0")
        if self.demos is not None and self.algo != "ppo" and (self.n_envs or 1) > 1:
            bad("n_envs", f"n_envs={self.n_envs}: demonstrations go into an off-policy buffer of one env")
        if self.demos is not None and not Path(self.demos).is_file():
            bad("demos", f"demos={str(self.demos)!r} is not a file")
        if self.demos is not None and self.bc_epochs < 0:
            bad("bc_epochs", f"bc_epochs={self.bc_epochs} must be non-negative")
        if self.demo_fraction is not None:
            if not (isinstance(self.demo_fraction, (int, float)) and 0.0 < self.demo_fraction < 1.0):
                bad("demo_fraction", f"demo_fraction={self.demo_fraction!r} must lie strictly between 0 and 1")
            if self.demos is None or self.algo == "ppo":
                bad("demo_fraction", f"demo_fraction={self.demo_fraction}: needs demos and an off-policy algorithm")
        if self.dagger_rounds < 0:
            bad("dagger_rounds", f"dagger_rounds={self.dagger_rounds} must be >= 0")
        for name in ("dagger_episodes", "dagger_workers"):
            if getattr(self, name) < 1:
                bad(name, f"{name}={getattr(self, name)} must be at least 1")
        if self.dagger_rounds and (self.demos is None or self.bc_epochs < 1):
            bad("dagger_rounds", f"dagger_rounds={self.dagger_rounds} needs demos and bc_epochs >= 1: DAgger refits "
                                 f"the cloned actor")
        from nao_reach_compare.policies import BUILTIN_POLICIES

        if self.dagger_expert not in BUILTIN_POLICIES:
            bad("dagger_expert", f"dagger_expert={self.dagger_expert!r} is not one of {sorted(BUILTIN_POLICIES)}")
        if self.dagger_rounds * self.dagger_episodes > RANGE_SIZE:
            bad("dagger_rounds", f"dagger_rounds={self.dagger_rounds} x dagger_episodes={self.dagger_episodes} "
                                 f"episodes exceed the DAgger seed range of {RANGE_SIZE}")
        if self.hyperparams_file is not None and not Path(self.hyperparams_file).is_file():
            bad("hyperparams_file", f"hyperparams_file={str(self.hyperparams_file)!r} is not a file")
        out = Path(self.out)
        if out.exists() and not out.is_dir():
            bad("out", f"out={str(out)!r} exists and is not a directory")


class TrainConfigError(ValueError):
    """A bad training configuration, found before any work; ``field`` names the `TrainConfig` field."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


# ---------------------------------------------------------------------------------------- helpers
def _git_revision() -> str:
    root = Path(__file__).resolve().parent.parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                             check=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            versions[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return repr(value)


def _save_model(model: Any, path: Path) -> None:
    """``model.save`` to a temporary name beside ``path``, then rename."""
    atomic_write(path, model.save)


def _save_pickle(obj: Any, path: Path) -> None:
    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            pickle.dump(obj, f)
    atomic_write(path, write)


def _normalizer(venv: Any) -> VecNormalize | None:
    return venv if isinstance(venv, VecNormalize) else None


def _as_policy(model: Any, venv: Any, name: str, transform: Any = None) -> LoadedAgent:
    return LoadedAgent.with_normalizer(name, model, {}, _normalizer(venv), transform=transform)


def evaluate_policy_on_seeds(policy: Any, env: gym.Env, seeds: list[int],
                             progress: Callable[[list[int]], Iterable[int]] | None = None) -> dict[str, Any]:
    """Deterministic episodes, one per seed: success and collision rates and the rest of ``summarise``.

    ``progress`` wraps the seeds as they are run (``nao_reach_env.cli.progress``, for instance).
    """
    seeds = [int(s) for s in seeds]
    episodes = run_episodes(env, policy, seeds if progress is None else progress(seeds))
    summary = summarise(episodes)
    summary["mean_reward"] = float(np.mean([e.total_reward for e in episodes]))
    summary["seeds"] = [int(s) for s in seeds]
    summary["per_episode"] = [{"seed": int(e.seed), "success": bool(e.success), "collision": bool(e.collision),
                               "steps": int(e.steps), "final_distance_m": round(float(e.final_distance_m), 6),
                               "total_reward": round(float(e.total_reward), 6)}
                              for e in episodes]
    return summary


class SeededEvaluation(BaseCallback):
    """Every ``eval_every`` steps: deterministic episodes on fixed held-apart seeds; keep the best model."""

    def __init__(self, config: TrainConfig, env_kwargs: dict, history: list[dict], best_key: tuple,
                 wall_offset_s: float, write_metadata: Any, transform: Any = None) -> None:
        super().__init__()
        self.config = config
        self.transform = transform
        self.seeds = seed_range("agent_eval", config.eval_episodes, EVAL_SEED_OFFSET)
        self.eval_env = gym.make(config.env_id, **env_kwargs)
        self.history = history
        self.best_key = best_key
        self.wall_offset_s = wall_offset_s
        self.write_metadata = write_metadata
        self.t0 = time.perf_counter()
        self.last_eval = history[-1]["timesteps"] if history else 0

    def wall_time_s(self) -> float:
        """Training wall time so far, including earlier runs of a resumed training."""
        return self.wall_offset_s + time.perf_counter() - self.t0

    def _on_step(self) -> bool:
        if self.num_timesteps - self.last_eval >= self.config.eval_every:
            self.evaluate()
        return True

    def evaluate(self) -> dict:
        """Run the evaluation now and record it."""
        self.last_eval = self.num_timesteps
        policy = _as_policy(self.model, self.training_env, "eval", self.transform)
        summary = evaluate_policy_on_seeds(policy, self.eval_env, self.seeds)
        row = {"timesteps": int(self.num_timesteps), "wall_time_s": round(self.wall_time_s(), 2),
               **{k: summary[k] for k in ("episodes", "success_rate", "collision_rate",
                                           "final_distance_m_mean", "steps_mean", "mean_reward")},
               "rewards": [e["total_reward"] for e in summary["per_episode"]],
               "ep_lengths": [e["steps"] for e in summary["per_episode"]],
               "successes": [e["success"] for e in summary["per_episode"]]}
        self.history.append(row)
        # SB3's EvalCallback tags first, so that runs line up with the Zoo's.
        self.logger.record("eval/mean_reward", row["mean_reward"])
        self.logger.record("eval/mean_ep_length", row["steps_mean"])
        self.logger.record("eval/success_rate", row["success_rate"])
        for key in ("collision_rate", "final_distance_m_mean"):
            self.logger.record(f"eval/{key}", row[key])
        self.logger.dump(self.num_timesteps)
        atomic_write_json(self.config.out / "evaluations.json", self.history)
        write_evaluations_npz(self.config.out / "evaluations.npz", self.history)
        key = (row["success_rate"], -row["collision_rate"], -row["final_distance_m_mean"])
        if key > self.best_key:
            self.best_key = key
            best = self.config.out / "best"
            best.mkdir(exist_ok=True)
            _save_model(self.model, best / MODEL_FILE)
            norm = _normalizer(self.training_env)
            if norm is not None:
                _save_pickle(norm, best / NORMALIZE_FILE)
            self.write_metadata(best, self.model, self.wall_time_s(), summary)
        return row


def _say(config: TrainConfig, message: str) -> None:
    """A progress message on stderr, unless the config turns progress off."""
    if config.progress:
        print(message, file=sys.stderr, flush=True)


class TrainingProgress(BaseCallback):
    """A line on stderr every ``interval_s`` of wall time: steps done of the total, elapsed time, rate, time left."""

    def __init__(self, total_timesteps: int, interval_s: float = 30.0, stream: Any = None) -> None:
        super().__init__()
        self.total = int(total_timesteps)
        self.interval_s = float(interval_s)
        self.stream = stream

    def _on_training_start(self) -> None:
        self.t0 = self.last = time.perf_counter()
        self.start_steps = int(self.num_timesteps)

    def _on_step(self) -> bool:
        now = time.perf_counter()
        if now - self.last >= self.interval_s:
            self.last = now
            self.report(now)
        return True

    def _on_training_end(self) -> None:
        self.report(time.perf_counter())

    def report(self, now: float) -> None:
        """Print one progress line."""
        elapsed = now - self.t0
        done = int(self.num_timesteps) - self.start_steps
        rate = done / elapsed if elapsed > 0 else 0.0
        left = self.total - int(self.num_timesteps)
        eta = f", about {left / rate:.0f} s left" if rate > 0 and left > 0 else ""
        print(f"training: {int(self.num_timesteps)}/{self.total} steps ({100 * self.num_timesteps / self.total:.0f} %) "
              f"in {elapsed:.0f} s, {rate:.0f} steps/s{eta}", file=self.stream or sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------- demos
def _demo_arrays(data: TransitionDataset, successful_only: bool) -> dict[str, np.ndarray]:
    arrays = data.arrays
    keep = np.ones(len(data), dtype=bool)
    if successful_only:
        good = np.unique(arrays["episode"][arrays["is_success"]])
        keep = np.isin(arrays["episode"], good)
    if not keep.any():
        raise ValueError("the demonstrations hold no successful episode; pass demos_successful_only=False")
    return {k: v[keep] for k, v in arrays.items()}


def _add_demos_to_buffer(model: Any, demos: dict[str, np.ndarray], env: gym.Env, transform: Any = None) -> int:
    """Append demo transitions (raw observations), episode by episode, with rewards recomputed by the
    training env and observations transformed as the training env's wrapper does."""
    unwrapped = env.unwrapped
    buffer = getattr(model.replay_buffer, "demos", model.replay_buffer)  # a buffer of their own, if it has one
    n = len(demos["action"])
    for i in range(n):
        obs = {k: demos[k][i:i + 1] for k in ("observation", "achieved_goal", "desired_goal")}
        nxt = {k: demos[f"next_{k}"][i:i + 1] for k in ("observation", "achieved_goal", "desired_goal")}
        action = demos["action"][i:i + 1]
        info = {"is_success": bool(demos["is_success"][i]), "collision": bool(demos["collision"][i]),
                "distance_m": float(demos["distance_m"][i]),
                "action_cost": unwrapped.action_cost * float(action[0] @ action[0]) / action.shape[1],
                "proximity_cost": unwrapped.proximity_cost(nxt["observation"][0])}
        reward = unwrapped.compute_reward(nxt["achieved_goal"][0], nxt["desired_goal"][0], info)
        if transform is not None:
            obs, nxt = transform(obs), transform(nxt)
        terminated, truncated = bool(demos["terminated"][i]), bool(demos["truncated"][i])
        last_of_episode = i == n - 1 or demos["episode"][i + 1] != demos["episode"][i]
        done = terminated or truncated or last_of_episode
        info["TimeLimit.truncated"] = done and not terminated
        buffer.add(obs, nxt, action, np.array([reward]), np.array([done]), [info])
    return n


def _warm_up_critic(model: Any, gradient_steps: int) -> None:
    """Train the critic on the buffer while keeping the (cloned) actor as it is."""
    actor_state = copy.deepcopy(model.actor.state_dict())
    optim_state = copy.deepcopy(model.actor.optimizer.state_dict())
    ent_state = None
    if getattr(model, "log_ent_coef", None) is not None:
        ent_state = (model.log_ent_coef.detach().clone(), copy.deepcopy(model.ent_coef_optimizer.state_dict()))
    model.train(gradient_steps=gradient_steps, batch_size=model.batch_size)
    model.actor.load_state_dict(actor_state)
    model.actor.optimizer.load_state_dict(optim_state)
    if ent_state is not None:
        with th.no_grad():
            model.log_ent_coef.copy_(ent_state[0])
        model.ent_coef_optimizer.load_state_dict(ent_state[1])
    if hasattr(model, "actor_target"):
        model.actor_target.load_state_dict(actor_state)


# ---------------------------------------------------------------------------------------- training
def _latest_checkpoint(directory: Path) -> tuple[int, Path] | None:
    steps = checkpoint_steps_of(directory.parent)
    return (steps[-1], directory / f"rl_model_{steps[-1]}_steps.zip") if steps else None


def _make_venv(config: TrainConfig, n_envs: int, env_kwargs: dict, wrapper: type | None = None) -> Any:
    # Worker processes start with forkserver/spawn, so they import the env's module by name.
    env_id = config.env_id if ":" in config.env_id else f"nao_reach_env:{config.env_id}"
    subproc = config.algo == "ppo" and n_envs > 1
    return make_vec_env(env_id, n_envs=n_envs, seed=config.seed, env_kwargs=env_kwargs,
                        vec_env_cls=SubprocVecEnv if subproc else DummyVecEnv, wrapper_class=wrapper,
                        monitor_kwargs={"info_keywords": ("is_success", "collision")})


# Hyperparameters with obvious bounds: (lowest, lowest allowed, highest (allowed) or None, whole number).
_BOUNDS: dict[str, tuple[float, bool, float | None, bool]] = {
    "gamma": (0, False, 1, False), "tau": (0, False, 1, False), "gae_lambda": (0, True, 1, False),
    "learning_rate": (0, False, None, False), "batch_size": (1, True, None, True), "buffer_size": (1, True, None, True),
    "n_steps": (1, True, None, True), "n_epochs": (1, True, None, True), "learning_starts": (0, True, None, True),
}


def _check_bounded_hyperparams(params: dict[str, Any]) -> None:
    """ValueError naming the setting and its value for the first of ``params`` (`_BOUNDS`: ``gamma``, ``tau``,
    ``learning_rate`` (or its ``lin_<initial value>``), ``batch_size``, ``buffer_size``...) out of its range."""
    for name, (low, low_ok, high, whole) in _BOUNDS.items():
        if name not in params:
            continue
        value = params[name]
        number = value
        if isinstance(value, str) and name in SCHEDULE_KEYS and value.startswith("lin_"):
            try:  # a linear schedule's initial value
                number = float(value.partition("_")[2])
            except ValueError:
                number = None
        ok = isinstance(number, (int, float)) and not isinstance(number, bool) and bool(np.isfinite(number))
        ok = ok and (isinstance(number, int) or not whole)
        ok = ok and (number >= low if low_ok else number > low) and (high is None or number <= high)
        if not ok:
            rule = (f"a whole number >= {low}" if whole else f"a number > {low}" if high is None else
                    f"a number in {'[' if low_ok else '('}{low}, {high}]")
            raise ValueError(f"{name}={value!r} must be {rule}")


def _keywords(target: type) -> set[str] | None:
    """The keyword arguments ``target``'s constructor takes, following ``**kwargs`` up its bases; None: any."""
    names: set[str] = set()
    for klass in inspect.getmro(target):
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        try:
            params = inspect.signature(init).parameters.values()
        except (TypeError, ValueError):
            return None
        names |= {p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            return names - {"self"}
    return None


def _check_keywords(setting: str, value: Any, target: type, passed: set[str]) -> None:
    """ValueError naming ``setting`` unless ``value`` is a dict of arguments of ``target``'s constructor (other
    than ``passed``, which the caller gives it)."""
    if not isinstance(value, dict):
        raise ValueError(f"{setting}={value!r} must be dict(...) of {target.__name__}'s arguments")
    accepted = _keywords(target)
    if accepted is None:
        return
    unknown = sorted(str(k) for k in value if k not in accepted - passed)
    if unknown:
        raise ValueError(f"{setting}={value!r}: {unknown} are not arguments of {target.__name__} "
                         f"(it takes {sorted(accepted - passed)})")


def _check_model_keywords(algo: str, model_kwargs: dict[str, Any], normalize: Any) -> None:
    """The dict settings against the constructors they go to: ``normalize`` VecNormalize's,
    ``replay_buffer_kwargs`` the replay buffer class's, ``policy_kwargs`` the policy class's."""
    from stable_baselines3 import HerReplayBuffer
    from stable_baselines3.common.buffers import DictReplayBuffer

    if isinstance(normalize, dict):
        _check_keywords("normalize", normalize, VecNormalize, {"venv"})
    if "replay_buffer_kwargs" in model_kwargs:
        buffer = model_kwargs.get("replay_buffer_class") or DictReplayBuffer
        if isinstance(buffer, type):
            passed = {"buffer_size", "observation_space", "action_space", "device", "n_envs", "optimize_memory_usage"}
            _check_keywords("replay_buffer_kwargs", model_kwargs["replay_buffer_kwargs"], buffer,
                            passed | ({"env"} if issubclass(buffer, HerReplayBuffer) else set()))
    if "policy_kwargs" in model_kwargs:
        policy = model_kwargs.get("policy", "MultiInputPolicy")
        policy = getattr(algorithm_class(algo), "policy_aliases", {}).get(policy, policy)
        if isinstance(policy, type):
            _check_keywords("policy_kwargs", model_kwargs["policy_kwargs"], policy,
                            {"observation_space", "action_space", "lr_schedule"})


def _setting_of(error: BaseException, given: dict[str, Any]) -> str | None:
    """The dict setting of ``given`` (``policy_kwargs``, ``replay_buffer_kwargs``) whose keys the
    message of ``error``, raised by a constructor, names; None if none or more than one does."""
    text = str(error)
    named = [name for name, value in given.items() if isinstance(value, dict) and any(str(k) in text for k in value)]
    return named[0] if len(named) == 1 else None


def _build_model(cls: Any, config: TrainConfig, plan: "TrainingPlan", venv: Any) -> tuple[Any, Any]:
    """The new model (and its venv, behind VecNormalize if the file asks for it); `TrainConfigError` naming
    the hyperparameter file's setting if a constructor refuses it. No file is read or written."""
    conf = str(plan.hyperparams_file)

    def refuse(setting: str | None, value: Any, err: BaseException) -> TrainConfigError:
        named = f" {setting}={value!r}:" if setting else ""
        return TrainConfigError("hyperparams_file", f"hyperparams_file={conf!r}:{named} {cls.__name__} does not "
                                                    f"build from it: {type(err).__name__}: {err}")

    if plan.norm_kwargs is not None:
        try:
            venv = VecNormalize(venv, **plan.norm_kwargs)
        except (TypeError, ValueError, AssertionError) as err:
            raise refuse("normalize", plan.params.run.get("normalize"), err) from None
    given = copy.deepcopy({k: plan.params.get(k) for k in ("policy_kwargs", "replay_buffer_kwargs")})  # SB3 adds keys
    try:
        model = cls(env=venv, seed=config.seed, verbose=0, device="cpu", **plan.model_kwargs)
    except (TypeError, ValueError, AssertionError) as err:
        setting = _setting_of(err, given)
        raise refuse(setting, given.get(setting), err) from None
    return model, venv


@dataclass
class TrainingPlan:
    """What `check_training` read and checked (hyperparameters, demonstrations, checkpoint), for `train` to use."""

    params: Any
    total: int
    n_envs: int
    env_kwargs: dict
    env_wrapper: Any
    wrapper: type | None
    norm_kwargs: dict | None
    model_kwargs: dict
    latest: tuple[int, Path] | None
    demos: TransitionDataset | None
    callbacks: list = field(default_factory=list)  # the hyperparameter file's (rl_zoo3's get_callback_list)
    hyperparams_file: Path | None = None  # the file read, for error messages


def check_training(config: TrainConfig) -> TrainingPlan:
    """Check everything a run needs before it starts, touching no file: `TrainConfigError` naming the field.

    The config's fields, the hyperparameter file (its bounded settings such as ``gamma`` in their
    ranges, its ``normalize``, ``replay_buffer_kwargs`` and ``policy_kwargs`` arguments of the classes
    they go to), the demonstrations (readable and following the schema, of the same env, of the
    observation and action widths of the env the run trains on, not on evaluation seeds, not
    empty) and, with ``resume``, a complete checkpoint to resume from.
    """
    config.validate()
    out = Path(config.out)
    conf = Path(config.hyperparams_file) if config.hyperparams_file is not None else HYPERPARAMS_DIR / f"{config.algo}.yml"
    try:
        params = load_hyperparams(config.algo, config.env_id, conf)
    except (FileNotFoundError, ValueError) as err:
        raise TrainConfigError("hyperparams_file", f"hyperparams_file={str(conf)!r}: {err}") from None
    run, model_kwargs = params.run, params.model
    try:
        total = int(config.timesteps or run.get("n_timesteps", 100_000))
        n_envs = int(config.n_envs or run.get("n_envs", 1))
        env_kwargs = dict(run.get("env_kwargs") or {})
        env_wrapper = run.get("env_wrapper")
        check_zoo_features(params, config.algo)
        wrapper = zoo_env_wrapper(params)
        callbacks = zoo_callbacks(params)
        if total < 1 or n_envs < 1:
            raise ValueError(f"n_timesteps={total} and n_envs={n_envs} must be at least 1")
        if "noise_type" in run and run["noise_type"] != "normal":
            raise ValueError(f"noise_type={run['noise_type']!r}: only 'normal' is supported")
        if "noise_type" in run:
            float(run["noise_std"])
        probe = gym.make(config.env_id, **env_kwargs)  # the env takes the file's env_kwargs
        spaces = {**probe.observation_space.spaces, "action": probe.action_space}
        probe.close()
    except (ValueError, TypeError, KeyError) as err:
        raise TrainConfigError("hyperparams_file", f"hyperparams_file={str(conf)!r}: "
                                                   f"{type(err).__name__}: {err}") from None
    try:
        _check_bounded_hyperparams(params)
    except ValueError as err:
        raise TrainConfigError("hyperparams_file", f"hyperparams_file={str(conf)!r}: {err}") from None
    if config.seed + n_envs > TRAINING_MAX:
        raise TrainConfigError("seed", f"seed={config.seed} (with {n_envs} envs seeded seed..seed+{n_envs - 1}) "
                                       f"must keep below {TRAINING_MAX}")
    normalize = run.get("normalize", False)
    if not isinstance(normalize, (bool, dict)):
        raise TrainConfigError("hyperparams_file", f"hyperparams_file={str(conf)!r}: normalize={normalize!r} must be "
                                                   f"true, false or dict(...) of VecNormalize's arguments")
    norm_kwargs = normalize if isinstance(normalize, dict) else ({} if normalize else None)
    if norm_kwargs is not None and "gamma" in model_kwargs:
        norm_kwargs = {"gamma": model_kwargs["gamma"], **norm_kwargs}
    model_kwargs = zoo_schedules(model_kwargs)
    if "policy" in model_kwargs:
        model_kwargs["policy"] = zoo_policy(params, config.algo)  # checked above
    if config.demo_fraction is not None and model_kwargs.get("replay_buffer_class") != "HerReplayBuffer":
        raise TrainConfigError("demo_fraction", f"demo_fraction={config.demo_fraction}: the hyperparameter file "
                                                f"{str(conf)!r} must use replay_buffer_class: HerReplayBuffer")
    if model_kwargs.get("replay_buffer_class") == "HerReplayBuffer":
        # SB3's buffer, storing only the reward's info keys and sampling them without deep copies.
        from .replay import DemoMixHerReplayBuffer, RewardInfoHerReplayBuffer
        model_kwargs["replay_buffer_class"] = RewardInfoHerReplayBuffer
        if config.demo_fraction is not None:  # the demo buffer's size is set once the demos are read, below
            model_kwargs["replay_buffer_class"] = DemoMixHerReplayBuffer
    if "noise_type" in run:
        model_kwargs["action_noise"] = NormalActionNoise(np.zeros(4), float(run["noise_std"]) * np.ones(4))
    if config.demos is not None and config.algo != "ppo":
        model_kwargs["learning_starts"] = 0  # the buffer starts full of demonstrations

    latest = None
    if config.resume:
        ckpt_dir = out / "checkpoints"
        latest = _latest_checkpoint(ckpt_dir)
        if latest is None:
            raise TrainConfigError("resume", f"resume: no checkpoint in {str(ckpt_dir)!r}")
        steps, path = latest
        norm_path = ckpt_dir / f"rl_model_vecnormalize_{steps}_steps.pkl"
        buffer_path = ckpt_dir / f"rl_model_replay_buffer_{steps}_steps.pkl"
        if norm_kwargs is not None and not norm_path.is_file():
            raise TrainConfigError("resume", f"resume: checkpoint {path.name} has no {norm_path.name} "
                                             f"(incomplete checkpoint)")
        if config.algo != "ppo" and not buffer_path.is_file():
            raise TrainConfigError("resume", f"resume: checkpoint {path.name} has no {buffer_path.name} "
                                             f"(incomplete checkpoint)")
        if not zipfile.is_zipfile(path):
            raise TrainConfigError("resume", f"resume: checkpoint {str(path)!r} is not a readable model file")
        if config.demo_fraction is not None:  # the checkpoint's buffer goes on as it was made
            state = ckpt_dir / f"train_state_{steps}_steps.json"
            saved = json.loads(state.read_text()) if state.is_file() else {}
            started = (saved.get("demos") or {}).get("demo_fraction")
            if started != config.demo_fraction:
                raise TrainConfigError("demo_fraction", f"demo_fraction={config.demo_fraction}: the run resumed was "
                                                        f"started with demo_fraction={started}; give the same or none")

    demos = None
    if config.demos is not None:
        try:
            demos = load_dataset(config.demos)
        except ValueError as err:
            raise TrainConfigError("demos", f"demos={str(config.demos)!r}: {err}") from None
        recorded = demos.metadata.get("env_id")
        if recorded and recorded.split(":")[-1] != config.env_id.split(":")[-1]:
            raise TrainConfigError("demos", f"demos={str(config.demos)!r} were recorded on {recorded!r}, "
                                            f"not on env_id={config.env_id!r}")
        if not len(demos):
            raise TrainConfigError("demos", f"demos={str(config.demos)!r} holds no transition")
        # Rows of the env the run trains on (raw observations: a wrapper transforms the demos as it does the env's).
        for name, array in demos.arrays.items():
            key = name.removeprefix("next_").removeprefix("expert_")
            if key in spaces and array.shape[1:] != spaces[key].shape:
                raise TrainConfigError("demos", f"demos={str(config.demos)!r}: {name} has rows of shape "
                                                f"{array.shape[1:]}; the env the run trains on ({config.env_id} with "
                                                f"env_kwargs {env_kwargs}) has {spaces[key].shape}")
        from .demos import check_not_evaluation_seeds

        try:
            check_not_evaluation_seeds(demos.metadata["seeds"], "its metadata seeds")
        except ValueError as err:
            raise TrainConfigError("demos", f"demos={str(config.demos)!r}: {err}") from None
        try:
            kept = _demo_arrays(demos, config.demos_successful_only)
        except ValueError as err:
            raise TrainConfigError("demos", f"demos={str(config.demos)!r}: {err}") from None
        if config.demo_fraction is not None:
            if config.dagger_rounds:
                raise TrainConfigError("demo_fraction", f"demo_fraction={config.demo_fraction} with dagger_rounds="
                                                        f"{config.dagger_rounds}: DAgger's transitions have no buffer")
            model_kwargs["replay_buffer_kwargs"] = {**model_kwargs.get("replay_buffer_kwargs", {}),
                                                    "demo_fraction": float(config.demo_fraction),
                                                    "demo_buffer_size": len(kept["action"])}
    try:
        _check_model_keywords(config.algo, model_kwargs, normalize)
    except ValueError as err:
        raise TrainConfigError("hyperparams_file", f"hyperparams_file={str(conf)!r}: {err}") from None
    return TrainingPlan(params, total, n_envs, env_kwargs, env_wrapper, wrapper, norm_kwargs, model_kwargs, latest, demos,
                        callbacks, conf)


def train(config: TrainConfig) -> Path:
    """Train (or resume) the agent ``config`` describes; returns the output directory.

    Everything is checked first (`check_training`), and a new model is built from the settings
    (VecNormalize, the replay buffer, the policy): a bad config raises `TrainConfigError` before
    ``config.out`` is created or changed.
    """
    plan = check_training(config)
    out = Path(config.out)
    config.out = out
    th.set_num_threads(config.torch_threads)
    params = plan.params
    total, n_envs, env_kwargs = plan.total, plan.n_envs, plan.env_kwargs
    env_wrapper, wrapper, norm_kwargs, latest = plan.env_wrapper, plan.wrapper, plan.norm_kwargs, plan.latest
    transform = observation_transform(env_wrapper)

    cls = algorithm_class(config.algo)
    ckpt_dir = out / "checkpoints"
    state_path = out / "train_state.json"
    history: list[dict] = []
    wall_offset_s = 0.0
    demo_info: dict[str, Any] | None = None

    venv = _make_venv(config, n_envs, env_kwargs, wrapper)
    try:
        if latest is not None:
            steps, path = latest
            norm_path = ckpt_dir / f"rl_model_vecnormalize_{steps}_steps.pkl"
            buffer_path = ckpt_dir / f"rl_model_replay_buffer_{steps}_steps.pkl"
            if norm_kwargs is not None:
                venv = VecNormalize.load(str(norm_path), venv)
            model = cls.load(path, env=venv, device="cpu")
            if config.algo != "ppo":
                model.load_replay_buffer(buffer_path)
            eval_path = out / "evaluations.json"
            if eval_path.is_file():
                history = [r for r in json.loads(eval_path.read_text()) if r["timesteps"] <= steps]
            # The wall time and demo record of this checkpoint (not of a later end of training).
            for candidate in (ckpt_dir / f"train_state_{steps}_steps.json", state_path):
                saved = json.loads(candidate.read_text()) if candidate.is_file() else {}
                if saved.get("timesteps") == steps:
                    wall_offset_s = float(saved.get("wall_time_s", 0.0))
                    demo_info = saved.get("demos")
                    break
            else:
                wall_offset_s = float(history[-1]["wall_time_s"]) if history else 0.0
        else:
            model, venv = _build_model(cls, config, plan, venv)
        out.mkdir(parents=True, exist_ok=True)
        # One TensorBoard run: a resumed training writes its events beside the first ones, at
        # its continued step counts; its CSV goes to a file of its own (SB3's CSV writer truncates).
        log_dir = out / "logs"
        log_dir.mkdir(exist_ok=True)
        csv_name = "progress.csv" if latest is None else f"progress_resumed_at_{latest[0]}.csv"
        model.set_logger(Logger(str(log_dir), [CSVOutputFormat(str(log_dir / csv_name)),
                                               TensorBoardOutputFormat(str(log_dir))]))

        t_start = time.perf_counter()
        if latest is None and config.demos is not None:
            demo_info = _learn_from_demos(model, venv, config, env_kwargs, plan.demos, transform)
            _say(config, f"learned from the demonstrations in {time.perf_counter() - t_start:.0f} s")
        bc_time_s = time.perf_counter() - t_start

        # Evaluation is on the task as the comparison poses it: an episode ends at a collision,
        # even if training let episodes go on after one (terminate_on_collision: false).
        eval_kwargs = {**env_kwargs, "terminate_on_collision": True}

        def write_metadata(directory: Path, mdl: Any, wall_s: float, evaluation: dict) -> None:
            meta = {
                "algo": config.algo, "env_id": config.env_id.split(":")[-1], "env_kwargs": env_kwargs,
                "env_wrapper": env_wrapper,
                "evaluation_env_kwargs": eval_kwargs,
                "total_timesteps": int(mdl.num_timesteps), "wall_time_s": round(wall_s, 1),
                "seed": config.seed, "command": config.command, "git_revision": _git_revision(),
                "packages": _package_versions(), "hyperparams": _jsonable(dict(params)),
                "normalize": norm_kwargs is not None, "demos": demo_info,
                "final_evaluation": _jsonable(evaluation),
                "config": _jsonable({k: str(v) if isinstance(v, Path) else v for k, v in asdict(config).items()}),
            }
            atomic_write_json(directory / METADATA_FILE, meta)

        best_key = (-1.0, 0.0, 0.0)
        if history:
            best_key = max((r["success_rate"], -r["collision_rate"], -r["final_distance_m_mean"]) for r in history)
        evaluation = SeededEvaluation(config, eval_kwargs, history, best_key, wall_offset_s + bc_time_s,
                                      write_metadata, transform)
        checkpoints = _Checkpoints(config, n_envs, evaluation, demo_info)
        remaining = total - model.num_timesteps
        callbacks: list[BaseCallback] = [evaluation, checkpoints, *plan.callbacks]
        bar = config.progress and sys.stderr.isatty()
        if config.progress and not bar:
            callbacks.append(TrainingProgress(total, config.progress_interval_s))
        try:
            if remaining > 0:
                model.learn(remaining, callback=CallbackList(callbacks),
                            reset_num_timesteps=latest is None, progress_bar=bar)
        finally:
            evaluation.eval_env.close()
        wall_s = evaluation.wall_time_s()

        final_seeds = final_eval_seeds(config.final_eval_episodes)
        env = gym.make(config.env_id, **eval_kwargs)
        try:
            final = evaluate_policy_on_seeds(
                _as_policy(model, venv, "final", transform), env, final_seeds,
                progress=lambda seeds: progress(seeds, desc="final evaluation", quiet=not config.progress,
                                                interval_s=config.progress_interval_s))
        finally:
            env.close()
        _save_model(model, out / MODEL_FILE)
        if _normalizer(venv) is not None:
            _save_pickle(venv, out / NORMALIZE_FILE)  # VecNormalize pickles without its envs
        write_metadata(out, model, wall_s, final)
        atomic_write_json(state_path, {"timesteps": int(model.num_timesteps), "wall_time_s": wall_s,
                                       "demos": demo_info})
    finally:
        venv.close()
    return out


class _Checkpoints(CheckpointCallback):
    """SB3's checkpoints (model, replay buffer, normalisation) plus the run's wall time."""

    def __init__(self, config: TrainConfig, n_envs: int, evaluation: SeededEvaluation,
                 demo_info: dict | None) -> None:
        super().__init__(save_freq=max(config.checkpoint_every // n_envs, 1),
                         save_path=str(config.out / "checkpoints"), name_prefix="rl_model",
                         save_replay_buffer=True, save_vecnormalize=True)
        self.evaluation = evaluation
        self.config = config
        self.demo_info = demo_info

    def _on_step(self) -> bool:
        # SB3's files and names, each written to a temporary name and renamed, so that a run cut
        # off mid-write never leaves a truncated checkpoint for --resume to read.
        if self.n_calls % self.save_freq == 0:
            # The model last: --resume finds checkpoints by their model file.
            if self.save_replay_buffer and getattr(self.model, "replay_buffer", None) is not None:
                atomic_write(self._checkpoint_path("replay_buffer_", extension="pkl"), self.model.save_replay_buffer)
            normalizer = self.model.get_vec_normalize_env()
            if self.save_vecnormalize and normalizer is not None:
                atomic_write(self._checkpoint_path("vecnormalize_", extension="pkl"), normalizer.save)
            _save_model(self.model, Path(self._checkpoint_path(extension="zip")))
            atomic_write_json(Path(self.save_path) / f"train_state_{self.num_timesteps}_steps.json",
                              {"timesteps": int(self.num_timesteps), "wall_time_s": self.evaluation.wall_time_s(),
                               "demos": self.demo_info})
            prune_replay_buffers(Path(self.save_path), keep_steps=int(self.num_timesteps))
        return True


def prune_replay_buffers(directory: Path, keep_steps: int) -> list[Path]:
    """Delete the replay buffers of the checkpoints in ``directory`` older than ``keep_steps``; the one of
    ``keep_steps`` stays, for ``--resume``. (SB3 allocates a buffer whole: at ``buffer_size: 300000`` its
    arrays alone are 64 MB on the raw observations and 181 MB behind ``ArmFeatures``, per checkpoint.)

    Called once that checkpoint's model is written, so that a run cut off before then still has
    the previous checkpoint's buffer. Returns the deleted paths.
    """
    import re

    removed = []
    for path in directory.glob("rl_model_replay_buffer_*_steps.pkl"):
        match = re.fullmatch(r"rl_model_replay_buffer_(\d+)_steps\.pkl", path.name)
        if match and int(match.group(1)) < keep_steps:
            path.unlink()
            removed.append(path)
    return sorted(removed)


def write_evaluations_npz(path: Path, history: list[dict]) -> None:
    """The periodic evaluations in SB3's ``EvalCallback`` format (what the Zoo's plotting scripts read), atomically.

    ``timesteps`` (n,), ``results`` (n, episodes) episode returns, ``ep_lengths`` (n, episodes),
    ``successes`` (n, episodes); rows recorded before the rewards were kept are left out.
    """
    rows = [r for r in history if "rewards" in r]
    if not rows or len({len(r["rewards"]) for r in rows}) != 1:
        return

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            np.savez(f, timesteps=np.array([r["timesteps"] for r in rows], dtype=np.int64),
                     results=np.array([r["rewards"] for r in rows], dtype=np.float64),
                     ep_lengths=np.array([r["ep_lengths"] for r in rows], dtype=np.int64),
                     successes=np.array([r["successes"] for r in rows], dtype=bool))
    atomic_write(path, write)


def dagger_seeds(config: TrainConfig) -> list[list[int]]:
    """The scenario seeds of each DAgger round of ``config``: consecutive blocks of the ``dagger`` range, from an
    offset the training seed fixes (so that runs of seeds 0, 1, 2... relabel disjoint scenarios)."""
    n = config.dagger_rounds * config.dagger_episodes
    seeds = seed_range("dagger", n, (config.seed * n) % (RANGE_SIZE - n + 1))
    return [seeds[r * config.dagger_episodes:(r + 1) * config.dagger_episodes] for r in range(config.dagger_rounds)]


def _learn_from_demos(model: Any, venv: Any, config: TrainConfig, env_kwargs: dict, data: TransitionDataset,
                      transform: Any = None) -> dict[str, Any]:
    """Behaviour cloning of the actor, DAgger's rounds, then (off-policy) demos in the buffer and a critic warm-up."""
    demos = _demo_arrays(data, config.demos_successful_only)
    _say(config, f"learning from {len(demos['action'])} transitions of {len(np.unique(demos['episode']))} demo "
                 f"episodes{' (the successful ones)' if config.demos_successful_only else ''} ({config.bc_epochs} "
                 f"behaviour-cloning epochs, {config.critic_warmup_steps} critic warm-up steps)...")
    demos["action"] = demos["action"].clip(-1.0, 1.0)  # what the env applied
    # The expert's choice is the label (it differs from the action taken if that was perturbed).
    labels = demos.get("expert_action", demos["action"]).clip(-1.0, 1.0)
    obs = {k: demos[k] for k in ("observation", "achieved_goal", "desired_goal")}
    if transform is not None:
        obs = transform(obs)
    norm = _normalizer(venv)
    if norm is not None and norm.norm_obs:
        # Start the statistics from the expert's states, so the cloned actor sees what it was fitted on.
        for key in norm.obs_rms:
            norm.obs_rms[key].update(obs[key])
        obs = norm.normalize_obs(obs)
    losses = bc_pretrain(model, obs, labels, epochs=config.bc_epochs,
                         learning_rate=config.bc_learning_rate, seed=config.seed) if config.bc_epochs else []
    rollouts: list[TransitionDataset] = []
    dagger_info = None
    if config.dagger_rounds:
        from nao_reach_compare.policies import BUILTIN_POLICIES, PolicySpec

        from .dagger import dagger, learner_actor

        inputs, targets = [obs], [labels]

        def fit(round_data: TransitionDataset) -> list[float]:
            # The normalisation keeps the demos' statistics while DAgger runs, as the learner's snapshots do.
            seen = round_data.observations()
            seen = transform(seen) if transform is not None else seen
            inputs.append(norm.normalize_obs(seen) if norm is not None and norm.norm_obs else seen)
            targets.append(round_data.expert_actions().clip(-1.0, 1.0))
            return bc_pretrain(model, {k: np.concatenate([o[k] for o in inputs]) for k in inputs[0]},
                               np.concatenate(targets), epochs=config.bc_epochs,
                               learning_rate=config.bc_learning_rate, seed=config.seed + len(inputs))

        t0 = time.perf_counter()
        rollouts, rounds = dagger(fit, lambda: learner_actor(model, norm, transform),
                                  PolicySpec(config.dagger_expert, config.dagger_expert,
                                             BUILTIN_POLICIES[config.dagger_expert]), config.env_id, dagger_seeds(config),
                                  env_kwargs=env_kwargs, workers=config.dagger_workers,
                                  say=lambda message: _say(config, message))
        dagger_info = {"rounds": rounds, "episodes": sum(r["episodes"] for r in rounds),
                       "env_steps": sum(r["env_steps"] for r in rounds),
                       "wall_time_s": round(time.perf_counter() - t0, 1), "expert": config.dagger_expert}
    added = 0
    if hasattr(model, "replay_buffer"):
        env = gym.make(config.env_id, **env_kwargs)
        try:
            added = _add_demos_to_buffer(model, demos, env, transform)
            for round_data in rollouts:  # the learner's own transitions, with the actions it took
                added += _add_demos_to_buffer(model, dict(round_data.arrays), env, transform)
        finally:
            env.close()
        if config.critic_warmup_steps:
            _warm_up_critic(model, config.critic_warmup_steps)
    return {"path": str(config.demos), "transitions": int(len(demos["action"])),
            "action_noise_std": data.metadata.get("action_noise_std", 0.0),
            "episodes": int(len(np.unique(demos["episode"]))), "successful_only": config.demos_successful_only,
            "bc_epochs": config.bc_epochs, "bc_loss_first": losses[0] if losses else None,
            "bc_loss_last": losses[-1] if losses else None, "buffer_transitions": added,
            "demo_fraction": config.demo_fraction,
            "critic_warmup_steps": config.critic_warmup_steps if added else 0, "dagger": dagger_info}
