"""Recorded episodes (e.g. expert demonstrations) in a documented ``.npz`` schema.

One row per transition, episodes back to back. Arrays (N transitions, D observation size):

| key | shape | dtype | meaning |
|---|---|---|---|
| ``observation``, ``achieved_goal``, ``desired_goal`` | (N, D), (N, 3), (N, 3) | float32 | the observation the action was taken in |
| ``next_observation``, ``next_achieved_goal``, ``next_desired_goal`` | same | float32 | the observation after the step |
| ``action`` | (N, 4) | float32 | the action taken, in [-1, 1] |
| ``reward`` | (N,) | float64 | the step's reward |
| ``terminated``, ``truncated`` | (N,) | bool | Gymnasium's end flags of the step |
| ``episode`` | (N,) | int64 | episode index, 0..E-1 |
| ``is_success``, ``collision`` | (N,) | bool | the step's info flags |
| ``distance_m`` | (N,) | float64 | hand-target distance after the step |
| ``expert_action`` (optional) | (N, 4) | float32 | the expert's action, when the one taken was perturbed |
| ``metadata`` | () | str | JSON: schema version, env id and kwargs, seeds, policy, action noise |

Recording with ``action_noise_std > 0`` perturbs the action taken with seeded Gaussian noise while
``expert_action`` keeps what the expert chose (DART, Laskey et al. 2017): the expert is then seen
correcting from states a little off its own path, the states a cloned policy drifts into.
Recording with an ``actor`` lets another policy (a learner) drive the episode while the expert's
choice in each state it visits is recorded as ``expert_action`` (DAgger, Ross et al. 2011).
``action`` is always what the env applied, so the transitions stay valid for a replay buffer.

Observations follow the env's Dict layout (see the README); ``load_dataset`` checks the schema.
``export_minari`` writes a dataset as a Minari dataset (the optional ``minari`` package), and
``import_minari`` reads it back.
"""

from __future__ import annotations

import json
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

import gymnasium as gym
import numpy as np

from .fileio import atomic_write

__all__ = ["SCHEMA_VERSION", "TransitionDataset", "record_episodes", "save_dataset", "load_dataset",
           "concatenate_datasets", "export_minari", "import_minari", "minari_dataset_dir"]

SCHEMA_VERSION = 1
_ARRAYS = {
    "observation": np.float32, "achieved_goal": np.float32, "desired_goal": np.float32,
    "next_observation": np.float32, "next_achieved_goal": np.float32, "next_desired_goal": np.float32,
    "action": np.float32, "reward": np.float64, "terminated": np.bool_, "truncated": np.bool_,
    "episode": np.int64, "is_success": np.bool_, "collision": np.bool_, "distance_m": np.float64,
}
_OPTIONAL_ARRAYS = {"expert_action": np.float32}


@dataclass(frozen=True, eq=False)
class TransitionDataset:
    """Transitions of whole episodes, as arrays keyed by the schema's names, and metadata."""

    arrays: dict[str, np.ndarray]
    metadata: dict[str, Any]

    def __len__(self) -> int:
        return int(self.arrays["action"].shape[0])

    @property
    def n_episodes(self) -> int:
        """Number of episodes."""
        return int(self.arrays["episode"].max()) + 1 if len(self) else 0

    def expert_actions(self) -> np.ndarray:
        """The expert's actions: ``expert_action`` if the recorded actions were perturbed, else ``action``."""
        return self.arrays.get("expert_action", self.arrays["action"])

    def observations(self) -> dict[str, np.ndarray]:
        """The observations as the env's Dict (batched)."""
        return {k: self.arrays[k] for k in ("observation", "achieved_goal", "desired_goal")}


def record_episodes(env: gym.Env, policy: Any, seeds: Iterable[int], env_id: str = "",
                    env_kwargs: dict | None = None, policy_name: str = "",
                    action_noise_std: float = 0.0,
                    progress: Callable[[list[int]], Iterable[int]] | None = None,
                    actor: Any = None) -> TransitionDataset:
    """Run ``policy`` (SB3's ``predict``) for one episode per seed and record every transition.

    With ``action_noise_std`` > 0 the action taken is the policy's plus Gaussian noise of that
    standard deviation (clipped to [-1, 1], seeded by the episode's seed) and the policy's own
    action is recorded as ``expert_action``. With an ``actor`` (SB3's ``predict`` too) the action
    taken is the actor's (plus the noise, if any) and ``policy`` is only asked for its choice, which
    is recorded as ``expert_action``. ``progress`` wraps the list of seeds as they are run (for
    instance ``lambda s: nao_reach_env.cli.progress(s, desc="episodes")``).
    """
    if not (np.isfinite(action_noise_std) and action_noise_std >= 0):
        raise ValueError(f"action_noise_std={action_noise_std} must be a non-negative number")
    if actor is not None and not callable(getattr(actor, "predict", None)):
        raise ValueError(f"actor={actor!r} has no predict method")
    relabelled = action_noise_std > 0 or actor is not None
    keys = dict(_ARRAYS, **(_OPTIONAL_ARRAYS if relabelled else {}))
    rows: dict[str, list] = {k: [] for k in keys}
    seeds = [int(s) for s in seeds]
    for episode, seed in enumerate(seeds if progress is None else progress(seeds)):
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        state, actor_state, start, done = None, None, True, False
        while not done:
            expert, state = policy.predict(obs, state=state, episode_start=np.array([start]), deterministic=True)
            action = expert
            if actor is not None:
                action, actor_state = actor.predict(obs, state=actor_state, episode_start=np.array([start]),
                                                    deterministic=True)
            start = False
            if action_noise_std > 0:
                noise = rng.normal(0.0, action_noise_std, np.shape(action))
                action = np.clip(np.asarray(action, dtype=np.float64) + noise, -1.0, 1.0).astype(np.float32)
            if relabelled:
                rows["expert_action"].append(np.asarray(expert, dtype=np.float32))
            next_obs, reward, terminated, truncated, info = env.step(action)
            for key in ("observation", "achieved_goal", "desired_goal"):
                rows[key].append(obs[key])
                rows[f"next_{key}"].append(next_obs[key])
            rows["action"].append(np.asarray(action, dtype=np.float32))
            rows["reward"].append(reward)
            rows["terminated"].append(terminated)
            rows["truncated"].append(truncated)
            rows["episode"].append(episode)
            rows["is_success"].append(info["is_success"])
            rows["collision"].append(info["collision"])
            rows["distance_m"].append(info["distance_m"])
            obs, done = next_obs, terminated or truncated
    arrays = {k: np.asarray(v, dtype=keys[k]) for k, v in rows.items()}
    metadata = {"schema_version": SCHEMA_VERSION, "env_id": env_id, "env_kwargs": env_kwargs or {},
                "seeds": seeds, "policy": policy_name, "action_noise_std": float(action_noise_std)}
    if actor is not None:
        metadata["actor"] = str(getattr(actor, "name", type(actor).__name__))
    return TransitionDataset(arrays, metadata)


def save_dataset(path: Path | str, dataset: TransitionDataset) -> Path:
    """Write ``dataset`` to ``path`` (.npz, compressed) atomically."""
    payload = dict(dataset.arrays, metadata=np.array(json.dumps(dataset.metadata)))

    def write(tmp: str) -> None:
        with open(tmp, "wb") as handle:
            np.savez_compressed(handle, **payload)

    return atomic_write(path, write)


def load_dataset(path: Path | str) -> TransitionDataset:
    """Read a dataset written by `save_dataset`; ValueError if the file does not follow the schema."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path} is not an existing file")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{path} is not an .npz archive (not a zip file: truncated, or another format)")
    try:
        with np.load(path, allow_pickle=False) as data:  # a zip file: numpy's NpzFile
            arrays = {k: data[k] for k in data.files if k != "metadata"}
            metadata = json.loads(str(data["metadata"])) if "metadata" in data.files else None
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error, UnicodeDecodeError) as exc:
        # A truncated or damaged archive raises any of these, from numpy, zipfile or zlib.
        raise ValueError(f"{path} is not a readable dataset file: {type(exc).__name__}: {exc}") from None
    if not isinstance(metadata, dict) or metadata.get("schema_version") != SCHEMA_VERSION:
        raise ValueError(f"{path}: metadata missing or schema_version is not {SCHEMA_VERSION}")
    missing = set(_ARRAYS) - set(arrays)
    if missing:
        raise ValueError(f"{path} lacks the arrays {sorted(missing)}")
    scalars = sorted(k for k in arrays if arrays[k].ndim == 0)
    if scalars:
        raise ValueError(f"{path}: {scalars} hold a single value; expected one row per transition")
    n = arrays["action"].shape[0]
    for key, dtype in {**_ARRAYS, **{k: v for k, v in _OPTIONAL_ARRAYS.items() if k in arrays}}.items():
        if arrays[key].shape[0] != n or arrays[key].dtype != dtype:
            raise ValueError(f"{path}: {key} has shape {arrays[key].shape} and dtype {arrays[key].dtype}; "
                             f"expected {n} rows of {np.dtype(dtype)}")
    return TransitionDataset(arrays, metadata)


def concatenate_datasets(datasets: list[TransitionDataset]) -> TransitionDataset:
    """Datasets of the same env and policy back to back (e.g. shards recorded in parallel), episodes renumbered.

    If any shard was recorded with action noise, every shard's ``expert_action`` is kept (its
    ``action`` where it had none); the metadata's ``action_noise_std`` becomes a list per shard.
    """
    if not datasets:
        raise ValueError("concatenate_datasets needs at least one dataset")
    first = datasets[0].metadata
    for data in datasets[1:]:
        for key in ("env_id", "env_kwargs", "policy"):
            if data.metadata.get(key) != first.get(key):
                raise ValueError(f"datasets differ in {key}: {first.get(key)!r} and {data.metadata.get(key)!r}")
    noisy = any("expert_action" in data.arrays for data in datasets)
    keys = list(_ARRAYS) + (["expert_action"] if noisy else [])
    arrays: dict[str, list] = {k: [] for k in keys}
    offset = 0
    for data in datasets:
        for key in _ARRAYS:
            arrays[key].append(data.arrays[key] + offset if key == "episode" else data.arrays[key])
        if noisy:
            arrays["expert_action"].append(data.expert_actions())
        offset += data.n_episodes
    seeds = [s for data in datasets for s in data.metadata.get("seeds", [])]
    if len(set(seeds)) != len(seeds):
        raise ValueError("the datasets share scenario seeds; record shards on disjoint seeds")
    metadata = {**first, "seeds": seeds}
    noise: list[float] = []  # one entry per shard (a merged shard brings its own list)
    for data in datasets:
        value = data.metadata.get("action_noise_std", 0.0)
        noise += [float(v) for v in value] if isinstance(value, list) else [float(value)]
    metadata["action_noise_std"] = noise[0] if len(set(noise)) == 1 else noise
    return TransitionDataset({k: np.concatenate(v) for k, v in arrays.items()}, metadata)


# ---------------------------------------------------------------------------------------- Minari
_OBS_KEYS = ("observation", "achieved_goal", "desired_goal")
_INFO_KEYS = ("is_success", "collision", "distance_m")
# A Minari dataset's description starts so, followed by the recorded metadata as JSON (`import_minari` reads it).
_DESCRIPTION_PREFIX = "NaoReach demonstrations: "


def _episode_slices(dataset: TransitionDataset) -> list[slice]:
    episode = dataset.arrays["episode"]
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    ends = np.r_[starts[1:], len(episode)]
    return [slice(int(a), int(b)) for a, b in zip(starts, ends)]


def export_minari(dataset: TransitionDataset, dataset_id: str, *, datasets_path: Path | str | None = None,
                  author: str | None = None, author_email: str | None = None, code_permalink: str | None = None) -> Any:
    """Write ``dataset`` as the Minari dataset ``dataset_id`` (``namespace/name-v<N>``); returns the MinariDataset.

    Needs ``minari>=0.5,<0.6`` with a storage backend (``pip install 'minari[hdf5]>=0.5,<0.6'``).
    Each episode keeps its seed, the env's Dict observations (T+1 of them: the reset's, then one
    per step), the actions, rewards and end flags, and as ``infos`` the steps' ``is_success``,
    ``collision``, ``distance_m`` (and ``expert_action`` when recorded): T entries, one per step
    (the reset's info is not recorded). The recorded metadata (policy, action noise, env kwargs)
    goes into the dataset's description, as JSON after ``"NaoReach demonstrations: "``. ``datasets_path``: Minari's root folder (default:
    ``MINARI_DATASETS_PATH`` or ``~/.minari/datasets``). `import_minari` reads it back.
    """
    import os

    try:
        import minari
        from minari.data_collector import EpisodeBuffer
    except ImportError:
        raise ImportError("the Minari export needs minari: pip install 'minari[hdf5]>=0.5,<0.6'") from None
    target = minari_dataset_dir(dataset_id, datasets_path)
    if target.exists():
        raise ValueError(f"dataset_id={dataset_id!r}: {target} exists already (Minari datasets are not overwritten)")
    env_id = dataset.metadata.get("env_id") or ""
    if env_id.split(":")[-1] not in gym.registry:
        raise ValueError(f"dataset env_id={env_id!r} is not a registered env id: Minari records the env")
    if not len(dataset):
        raise ValueError("the dataset holds no transition")
    env = gym.make(env_id, **(dataset.metadata.get("env_kwargs") or {}))
    seeds = list(dataset.metadata.get("seeds") or [])
    a = dataset.arrays
    buffers = []
    for i, sl in enumerate(_episode_slices(dataset)):
        obs = {k: np.concatenate([a[k][sl], a[f"next_{k}"][sl][-1:]]) for k in _OBS_KEYS}
        infos = {k: a[k][sl] for k in _INFO_KEYS}
        if "expert_action" in a:
            infos["expert_action"] = a["expert_action"][sl]
        buffers.append(EpisodeBuffer(id=i, seed=int(seeds[i]) if i < len(seeds) else None, observations=obs,
                                     actions=a["action"][sl], rewards=list(a["reward"][sl]),
                                     terminations=list(a["terminated"][sl]), truncations=list(a["truncated"][sl]),
                                     infos=infos))
    text = f"{_DESCRIPTION_PREFIX}{json.dumps(dataset.metadata)}"
    previous = os.environ.get("MINARI_DATASETS_PATH")
    if datasets_path is not None:
        os.environ["MINARI_DATASETS_PATH"] = str(datasets_path)
    try:
        return minari.create_dataset_from_buffers(
            dataset_id, buffers, env=env, eval_env=env, algorithm_name=str(dataset.metadata.get("policy") or "unknown"),
            author=author, author_email=author_email, code_permalink=code_permalink, description=text,
            data_format="hdf5")
    finally:
        env.close()
        if datasets_path is not None:
            if previous is None:
                os.environ.pop("MINARI_DATASETS_PATH", None)
            else:
                os.environ["MINARI_DATASETS_PATH"] = previous


def minari_dataset_dir(dataset_id: str, datasets_path: Path | str | None = None) -> Path:
    """Where Minari keeps ``dataset_id`` (``namespace/name-v<N>``) under ``datasets_path`` (default: Minari's own,
    ``MINARI_DATASETS_PATH`` or ``~/.minari/datasets``); ValueError for an id of another form."""
    import os
    import re

    if not isinstance(dataset_id, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+/[A-Za-z0-9_.-]+-v\d+", dataset_id):
        raise ValueError(f"dataset_id={dataset_id!r} must be namespace/name-v<N>, for instance 'naoreach/scp-box-v0'")
    root = datasets_path or os.environ.get("MINARI_DATASETS_PATH") or Path.home() / ".minari" / "datasets"
    return Path(root) / dataset_id


def import_minari(dataset_id: str, *, datasets_path: Path | str | None = None) -> TransitionDataset:
    """The Minari dataset ``dataset_id`` written by `export_minari`, back in this module's schema."""
    import os

    import minari

    previous = os.environ.get("MINARI_DATASETS_PATH")
    if datasets_path is not None:
        os.environ["MINARI_DATASETS_PATH"] = str(datasets_path)
    try:
        md = minari.load_dataset(dataset_id)
        episodes = list(md.iterate_episodes())
        description = str(md.storage.metadata.get("description") or "")
    finally:
        if datasets_path is not None:
            if previous is None:
                os.environ.pop("MINARI_DATASETS_PATH", None)
            else:
                os.environ["MINARI_DATASETS_PATH"] = previous
    prefix = _DESCRIPTION_PREFIX
    if not description.startswith(prefix):
        raise ValueError(f"Minari dataset {dataset_id!r} was not written by export_minari (no recorded metadata)")
    metadata = json.loads(description[len(prefix):])
    rows: dict[str, list] = {k: [] for k in _ARRAYS}
    noisy = bool(episodes) and "expert_action" in episodes[0].infos
    if noisy:
        rows["expert_action"] = []
    for index, ep in enumerate(episodes):
        for k in _OBS_KEYS:
            rows[k].append(ep.observations[k][:-1])
            rows[f"next_{k}"].append(ep.observations[k][1:])
        rows["action"].append(ep.actions)
        rows["reward"].append(ep.rewards)
        rows["terminated"].append(ep.terminations)
        rows["truncated"].append(ep.truncations)
        rows["episode"].append(np.full(len(ep.actions), index))
        for k in _INFO_KEYS + (("expert_action",) if noisy else ()):
            rows[k].append(ep.infos[k])
    dtypes = {**_ARRAYS, **_OPTIONAL_ARRAYS}
    arrays = {k: np.concatenate(v).astype(dtypes[k]) for k, v in rows.items()}
    return TransitionDataset(arrays, metadata)
