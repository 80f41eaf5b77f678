"""A trained agent on disk, and loading it back as a policy with SB3's ``predict``.

``load_agent`` takes a Zoo run directory (``agents.zoo``: the shipped agents'
``models/<algo>/NaoReachBox-v0_<n>/``, or one ``python -m rl_zoo3.train`` wrote) or a training
run of ``scripts/train.py``. A training run holds the files below; an exported agent (a Zoo run
directory) holds the same under the Zoo's names (``<env>.zip``, ``<env>/vecnormalize.pkl``,
``<env>/metadata.json`` with its ``name`` in the comparison added):

| file | what |
|---|---|
| ``model.zip`` | the SB3 model (``model.save``) |
| ``vecnormalize.pkl`` | observation-normalisation statistics, when the agent was trained with them |
| ``metadata.json`` | ``algo``, ``env_id``, ``env_kwargs``, ``env_wrapper`` (the dotted name of an observation wrapper the agent was trained behind, a list of them, or null), ``evaluation_env_kwargs`` (those of the evaluations: episodes end at a collision), ``total_timesteps``, ``wall_time_s``, ``seed``, ``command``, ``git_revision``, ``packages``, ``hyperparams``, ``final_evaluation`` (``success_rate``, ``collision_rate``, ``episodes``, ``seeds``) |
"""

from __future__ import annotations

import json
import pickle
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from nao_reach_env.fileio import atomic_write_json

__all__ = ["record_final_evaluation", "ALGORITHMS", "MODEL_FILE", "NORMALIZE_FILE", "METADATA_FILE", "LoadedAgent", "load_agent", "export_agent",
           "algorithm_class", "checkpoint_steps_of", "evaluation_env", "read_metadata", "wrapper_class",
           "wrapper_classes", "observation_transform"]

MODEL_FILE = "model.zip"
NORMALIZE_FILE = "vecnormalize.pkl"
METADATA_FILE = "metadata.json"
ALGORITHMS = ("crossq", "ppo", "sac", "td3", "tqc")


def algorithm_class(algo: str) -> type:
    """The SB3 (or sb3-contrib) class for an algorithm name of ``ALGORITHMS``; for ``crossq``,
    sb3-contrib's CrossQ with Dict observations (`agents.crossq.DictCrossQ`)."""
    name = str(algo).lower()
    if name == "crossq":
        from .crossq import DictCrossQ
        return DictCrossQ
    if name == "tqc":
        from sb3_contrib import TQC
        return TQC
    import stable_baselines3 as sb3
    classes = {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}
    if name not in classes:
        raise ValueError(f"algo={algo!r} is not one of {list(ALGORITHMS)}")
    return classes[name]


def wrapper_class(name: Any) -> type | None:
    """The observation wrapper class a dotted name (the Zoo's ``env_wrapper``) names, or None for None.

    Agents act on raw env observations, so the class must offer a static ``transform_observation``
    (as ``nao_reach_env.features.ArmFeatures`` does).
    """
    if name is None:
        return None
    if not isinstance(name, str) or "." not in name:
        raise ValueError(f"env_wrapper={name!r} must be one dotted class name such as "
                         f"'nao_reach_env.features.ArmFeatures'")
    import importlib

    module_name, _, class_name = name.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError):
        raise ValueError(f"env_wrapper={name!r}: no class {class_name!r} in module {module_name!r}") from None
    if not callable(getattr(cls, "transform_observation", None)):
        raise ValueError(f"env_wrapper={name!r} has no static transform_observation, so an agent trained behind "
                         f"it cannot act on the env's raw observations")
    return cls


def wrapper_classes(spec: Any) -> list[type]:
    """The observation wrapper classes of a Zoo ``env_wrapper`` (None, one dotted name, or a list of them, innermost
    first); each resolved by `wrapper_class`.

    The Zoo's ``{name: kwargs}`` entries are taken with empty kwargs only: agents act on raw
    observations through each class's static ``transform_observation``, which takes none.
    """
    if spec is None:
        return []
    items = spec if isinstance(spec, list) else [spec]
    classes = []
    for item in items:
        if isinstance(item, dict):
            if len(item) != 1:
                raise ValueError(f"env_wrapper={spec!r}: an entry {item!r} must name one wrapper")
            (name, kwargs), = item.items()
            if kwargs:
                raise ValueError(f"env_wrapper={spec!r}: wrapper arguments {kwargs!r} are not supported (agents act "
                                 f"on raw observations through the wrapper's static transform_observation)")
            item = name
        classes.append(wrapper_class(item))
    return classes


def observation_transform(spec: Any) -> Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]] | None:
    """The composed ``transform_observation`` of an ``env_wrapper`` spec (`wrapper_classes`), or None without one."""
    classes = wrapper_classes(spec)
    if not classes:
        return None
    if len(classes) == 1:
        return classes[0].transform_observation

    def transform(observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        for cls in classes:
            observation = cls.transform_observation(observation)
        return observation
    return transform


def checkpoint_directory(run_dir: str | Path) -> Path:
    """Where a run keeps its SB3 checkpoints: ``checkpoints/`` (``scripts/train.py``) or the run itself (the Zoo)."""
    run_dir = Path(run_dir)
    return run_dir / "checkpoints" if (run_dir / "checkpoints").is_dir() else run_dir


def checkpoint_steps_of(run_dir: str | Path) -> list[int]:
    """Step counts of the SB3 checkpoints (``rl_model_<N>_steps.zip``, see `checkpoint_directory`) of a run, sorted."""
    found = (re.fullmatch(r"rl_model_(\d+)_steps\.zip", p.name) for p in checkpoint_directory(run_dir).glob("*.zip"))
    return sorted(int(m.group(1)) for m in found if m)


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The metadata of an agent directory; a clear error when it is missing or not valid JSON."""
    meta_path = Path(path) / METADATA_FILE
    if not meta_path.is_file():
        raise FileNotFoundError(f"agent directory {str(path)!r} has no {METADATA_FILE}")
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{str(meta_path)!r} is not valid JSON: {err}") from None
    if not isinstance(meta, dict) or "algo" not in meta:
        raise ValueError(f"{str(meta_path)!r} has no 'algo' field")
    return meta


@dataclass
class LoadedAgent:
    """A trained SB3 agent as a policy: ``predict`` takes raw env observations (single or batched).

    ``transform`` is the observation wrapper's transformation (``env_wrapper``), applied before
    the normalisation.
    """

    name: str
    model: Any
    metadata: dict[str, Any]
    obs_rms: Any = None  # RunningMeanStd per observation key, or None
    clip_obs: float = 10.0
    epsilon: float = 1e-8
    path: Path | None = field(default=None)
    transform: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]] | None = None

    @classmethod
    def with_normalizer(cls, name: str, model: Any, metadata: dict[str, Any], vecnorm: Any,
                        path: Path | None = None, transform: Callable | None = None) -> "LoadedAgent":
        """An agent that normalises observations as ``vecnorm`` (a VecNormalize, or None) does."""
        if vecnorm is None or not getattr(vecnorm, "norm_obs", False):
            return cls(name=name, model=model, metadata=metadata, path=path, transform=transform)
        rms = vecnorm.obs_rms
        keys = getattr(vecnorm, "norm_obs_keys", None) or list(rms)
        obs_rms = {k: rms[k] for k in keys} if isinstance(rms, dict) else {"observation": rms}
        return cls(name=name, model=model, metadata=metadata, obs_rms=obs_rms, clip_obs=float(vecnorm.clip_obs),
                   epsilon=float(vecnorm.epsilon), path=path, transform=transform)

    def normalize(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The raw observation as the model saw it in training (the wrapper's, then VecNormalize's)."""
        if self.transform is not None:
            observation = self.transform(observation)
        if self.obs_rms is None:
            return observation
        out = dict(observation)
        for key, rms in self.obs_rms.items():
            x = np.asarray(observation[key], dtype=np.float64)
            out[key] = np.clip((x - rms.mean) / np.sqrt(rms.var + self.epsilon),
                               -self.clip_obs, self.clip_obs).astype(np.float32)
        return out

    def predict(self, observation: dict[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3's ``predict`` on the normalised observation."""
        return self.model.predict(self.normalize(observation), state=state, episode_start=episode_start,
                                  deterministic=deterministic)


def evaluation_env(metadata: dict[str, Any]) -> Any:
    """A fresh env as the agent's evaluations used it (``env_id`` with ``evaluation_env_kwargs``)."""
    import gymnasium as gym

    import nao_reach_env  # noqa: F401  (registers the envs)

    env_id = metadata.get("env_id")
    if not isinstance(env_id, str) or env_id.split(":")[-1] not in gym.registry:
        raise ValueError(f"metadata env_id={env_id!r} is not a registered env id")
    kwargs = metadata.get("evaluation_env_kwargs", metadata.get("env_kwargs")) or {}
    if not isinstance(kwargs, dict):
        raise ValueError(f"metadata evaluation_env_kwargs={kwargs!r} must be a mapping")
    try:
        return gym.make(env_id, **kwargs)
    except TypeError as err:  # an env keyword the env does not take
        raise ValueError(f"metadata evaluation_env_kwargs={kwargs!r} do not suit {env_id!r}: {err}") from None


def _locate_project_run(path: Path, checkpoint_steps: int | None) -> tuple[str, Path, Path, dict[str, Any]]:
    """Name, model path, normalisation path and metadata of a ``scripts/train.py`` run or exported agent."""
    directory = path.parent if path.suffix == ".zip" else path
    model_path = path if path.suffix == ".zip" else directory / MODEL_FILE
    norm_path = directory / NORMALIZE_FILE
    if (directory / METADATA_FILE).is_file():
        meta = read_metadata(directory)
    elif checkpoint_steps is not None and (directory / "best" / METADATA_FILE).is_file():
        # A run still going (or stopped early) has no final metadata yet; its best model's
        # describes the same run (algorithm, env, wrapper, normalisation), less what is final.
        meta = {k: v for k, v in read_metadata(directory / "best").items()
                if k not in ("final_evaluation", "total_timesteps", "wall_time_s")}
    elif checkpoint_steps_of(directory):
        raise FileNotFoundError(f"agent directory {str(directory)!r} has no {METADATA_FILE} (a run still going, or "
                                f"stopped?): its checkpoints at {checkpoint_steps_of(directory)} load with "
                                f"checkpoint_steps once best/{METADATA_FILE} exists (after the first evaluation)")
    else:
        raise FileNotFoundError(f"agent directory {str(path)!r} has neither {METADATA_FILE} nor the Zoo's "
                                f"<env>.zip with <env>/config.yml or <env>/args.yml")
    return directory.name, model_path, norm_path, meta


def load_agent(path: str | Path, device: str = "cpu", checkpoint_steps: int | None = None) -> LoadedAgent:
    """Load an agent: a Zoo run directory (``agents.zoo``; also its ``<env>.zip``), or a ``scripts/train.py`` run
    or exported agent (see the module docstring; also its ``model.zip``).

    ``checkpoint_steps``: the run's checkpoint at that step count instead (its model and
    normalisation from ``checkpoints/``, or from the Zoo run directory itself; the run's metadata
    for the rest, or, while a ``train.py`` run has none yet, that of its ``best/`` model without
    the final figures).
    """
    from .zoo import find_zoo_run, zoo_metadata

    path = Path(path)
    directory = path.parent if path.suffix == ".zip" else path
    if not directory.is_dir():
        raise FileNotFoundError(f"agent path {str(path)!r} does not exist")
    zoo = find_zoo_run(path)
    if zoo is not None:
        meta = zoo_metadata(zoo)
        name, model_path, norm_path = zoo.name(meta), zoo.model_path, zoo.params_dir / NORMALIZE_FILE
        directory = zoo.run_dir
    else:
        name, model_path, norm_path, meta = _locate_project_run(path, checkpoint_steps)
    meta_file = zoo.params_dir / METADATA_FILE if zoo is not None else directory / METADATA_FILE
    if checkpoint_steps is not None:
        ckpt = checkpoint_directory(directory)
        model_path = ckpt / f"rl_model_{checkpoint_steps}_steps.zip"
        norm_path = ckpt / f"rl_model_vecnormalize_{checkpoint_steps}_steps.pkl"
        if not model_path.is_file():
            raise FileNotFoundError(f"checkpoint_steps={checkpoint_steps}: {str(ckpt)!r} has no "
                                    f"{model_path.name} (checkpoints at {checkpoint_steps_of(directory)})")
        meta = {**meta, "checkpoint_steps": int(checkpoint_steps)}
        if zoo is not None and not norm_path.is_file():
            # The Zoo's checkpoints hold no normalisation; rl_zoo3.enjoy --load-checkpoint uses the run's.
            norm_path = zoo.params_dir / NORMALIZE_FILE
    if not model_path.is_file():
        raise FileNotFoundError(f"agent directory {str(directory)!r} has no {model_path.name}")
    if not isinstance(meta.get("env_id"), str) or not meta["env_id"]:
        raise ValueError(f"{str(meta_file)!r} has no 'env_id' field (the env the agent was trained on)")
    cls = algorithm_class(meta["algo"])
    try:
        # For acting, an off-policy model needs no replay buffer (HER's would also need the env).
        custom = {} if meta["algo"] == "ppo" else {"replay_buffer_class": None, "replay_buffer_kwargs": {},
                                                   "buffer_size": 1}
        # The Zoo's own loading replaces the schedules too (a lin_ schedule pickles as the Zoo's class).
        custom.update({"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0})
        model = cls.load(model_path, device=device, custom_objects=custom)
    except Exception as err:  # SB3 raises zipfile, pickle or torch errors on a damaged file
        raise ValueError(f"cannot load the model {str(model_path)!r}: {type(err).__name__}: {err}") from None
    if meta.get("zoo_run"):
        meta = {**meta, "total_timesteps": int(model.num_timesteps)}
    vecnorm = None
    if meta.get("normalize") and not norm_path.is_file():
        raise FileNotFoundError(f"agent directory {str(directory)!r} was trained with normalised observations "
                                f"but has no {norm_path.name}")
    if norm_path.is_file():
        try:
            with norm_path.open("rb") as f:
                vecnorm = pickle.load(f)
        except Exception as err:
            raise ValueError(f"cannot load {str(norm_path)!r}: {type(err).__name__}: {err}") from None
    transform = observation_transform(meta.get("env_wrapper"))
    return LoadedAgent.with_normalizer(name, model, meta, vecnorm, path=directory, transform=transform)


def export_agent(run_dir: str | Path, dest: str | Path, *, best: bool = False,
                 final_evaluation: dict | None = None, name: str | None = None) -> Path:
    """Write a training run's agent to ``dest`` as a Zoo run directory (``agents.zoo``: for instance
    ``models/sac/NaoReachBox-v0_3``), which ``rl_zoo3.enjoy``, plain SB3 and `load_agent` all load.

    ``run_dir`` may be a Zoo run directory too (``python -m rl_zoo3.train``'s, or an exported
    agent): its final model, with ``final_evaluation`` (its evaluation on the final seeds), which
    is required when it has no ``metadata.json`` of this project's. ``dest`` gets ``<env>.zip``, ``<env>/config.yml``, ``<env>/args.yml``, ``<env>/vecnormalize.pkl``,
    ``<env>/metadata.json``, the run's ``evaluations.json`` and a copy of the hyperparameter file
    it was trained from. ``name`` (default: ``dest``'s directory name) is the agent's name in the
    comparison (metadata ``name``). ``best=True`` exports the run's best model (``best/``, chosen
    by the periodic evaluations on their own seeds) instead of its last one. Its metadata then
    keeps that periodic evaluation as ``selection_evaluation`` and takes ``final_evaluation`` (an
    evaluation of it on the final seeds), which is required there. The source agent is loaded
    first (a damaged model or normalisation file is a ``ValueError`` and nothing is written); the
    export is written to a temporary directory beside ``dest`` and renamed into place, replacing
    an earlier ``dest``.
    """
    from .zoo import find_zoo_run

    run_dir, dest = Path(run_dir), Path(dest)
    zoo = find_zoo_run(run_dir)
    if zoo is not None:
        return _export_zoo_run(zoo, dest, best=best, final_evaluation=final_evaluation, name=name)
    source = run_dir / "best" if best else run_dir
    meta = read_metadata(source)
    if not (source / MODEL_FILE).is_file():
        raise FileNotFoundError(f"directory {str(source)!r} has no {MODEL_FILE}")
    if best:
        if not final_evaluation or "per_episode" not in final_evaluation:
            raise ValueError(f"final_evaluation={final_evaluation!r}: exporting the best model needs its "
                             "evaluation on the final seeds, episode by episode")
        meta = {**meta, "selected": f"best periodic evaluation, at {meta['total_timesteps']} steps",
                "selection_evaluation": meta["final_evaluation"], "final_evaluation": final_evaluation}
    elif final_evaluation is not None:
        raise ValueError("final_evaluation is only taken with best=True; the last model has its own")
    if dest.exists() and not dest.is_dir():
        raise ValueError(f"dest={str(dest)!r} exists and is not a directory")
    if name is not None and (not isinstance(name, str) or not name or "/" in name):
        raise ValueError(f"name={name!r} must be a non-empty name without '/'")
    load_agent(source)  # the model (and normalisation) open and load: raises before anything is written
    conf = (meta.get("config") or {}).get("hyperparams_file")
    if conf is None:
        from .hyperparams import HYPERPARAMS_DIR
        conf = HYPERPARAMS_DIR / f"{meta['algo']}.yml"
    extra = {Path(conf).name: Path(conf)} if Path(conf).is_file() else {}
    if (run_dir / "evaluations.json").is_file():
        extra["evaluations.json"] = run_dir / "evaluations.json"
    from .zoo import write_zoo_run

    return write_zoo_run(dest, {**meta, "name": name or dest.name}, source / MODEL_FILE,
                         source / NORMALIZE_FILE if (source / NORMALIZE_FILE).is_file() else None, extra)


def _export_zoo_run(zoo: Any, dest: Path, *, best: bool, final_evaluation: dict | None, name: str | None) -> Path:
    """`export_agent` of a Zoo run directory: its final model, the metadata built from its files."""
    from .zoo import write_zoo_run

    if best:
        raise ValueError(f"best=True: {str(zoo.run_dir)!r} is a Zoo run; its best_model.zip has no normalisation "
                         f"of its own, so only its final model is exported")
    if dest.exists() and not dest.is_dir():
        raise ValueError(f"dest={str(dest)!r} exists and is not a directory")
    if dest.resolve() == zoo.run_dir.resolve():
        raise ValueError(f"dest={str(dest)!r} is the run's own directory")
    if name is not None and (not isinstance(name, str) or not name or "/" in name):
        raise ValueError(f"name={name!r} must be a non-empty name without '/'")
    agent = load_agent(zoo.run_dir)  # raises before anything is written
    meta = dict(agent.metadata)
    if final_evaluation is not None:
        if not isinstance(final_evaluation, dict) or "per_episode" not in final_evaluation:
            raise ValueError(f"final_evaluation={final_evaluation!r} must hold the episodes (per_episode)")
        meta["final_evaluation"] = final_evaluation
    elif "final_evaluation" not in meta:
        raise ValueError(f"final_evaluation=None: {str(zoo.run_dir)!r} is a Zoo run without this project's "
                         f"metadata, so its evaluation on the final seeds must be given")
    if meta.pop("zoo_run", False):
        meta["exported_from"] = str(zoo.run_dir)
    extra = {f: zoo.run_dir / f for f in ("evaluations.json", "evaluations.npz") if (zoo.run_dir / f).is_file()}
    norm = zoo.params_dir / NORMALIZE_FILE
    return write_zoo_run(dest, {**meta, "name": name or meta.get("name") or dest.name}, zoo.model_path,
                         norm if norm.is_file() else None, extra)


def record_final_evaluation(path: str | Path, summary: dict[str, Any], reason: str) -> Path:
    """Make ``summary`` (an evaluation on the final seeds) the agent's ``final_evaluation``.

    The evaluation it replaces moves, without its episodes, to ``earlier_final_evaluations`` with
    ``reason`` (why the agent was evaluated again, e.g. a change of the env's physics). The
    metadata file is rewritten atomically; returns its path.
    """
    from .zoo import find_zoo_run

    if "per_episode" not in summary or "success_rate" not in summary:
        raise ValueError("summary must be an evaluation on the final seeds, with per_episode and success_rate")
    if not isinstance(reason, str) or not reason.strip():
        raise ValueError(f"reason={reason!r} must say why the agent was evaluated again")
    path = Path(path)
    zoo = find_zoo_run(path)
    meta_file = zoo.params_dir / METADATA_FILE if zoo is not None else (
        path.parent if path.suffix == ".zip" else path) / METADATA_FILE
    meta = read_metadata(meta_file.parent)
    earlier = [{k: v for k, v in meta.get("final_evaluation", {}).items() if k != "per_episode"}]
    meta["earlier_final_evaluations"] = meta.get("earlier_final_evaluations", []) + (earlier if earlier[0] else [])
    meta["final_evaluation"] = {**summary, "reason": reason}
    atomic_write_json(meta_file, meta)
    return meta_file
