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

Observations follow the env's Dict layout (see the README). ``load_dataset`` checks the schema
(`check_dataset`): the arrays' dtypes, rows and widths (the observation's that of the recorded
env's layout), finite values, actions in [-1, 1], episodes numbered 0..E-1 back to back, and the
metadata's fields (one non-negative integer seed per episode); ``save_dataset`` writes only a
dataset that passes it.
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
from .observation import ObservationLayout
from .robot_spec import N_JOINTS

__all__ = ["SCHEMA_VERSION", "TransitionDataset", "record_episodes", "save_dataset", "load_dataset",
           "check_dataset", "concatenate_datasets", "export_minari", "import_minari", "minari_dataset_dir"]

SCHEMA_VERSION = 1
_ARRAYS = {
    "observation": np.float32, "achieved_goal": np.float32, "desired_goal": np.float32,
    "next_observation": np.float32, "next_achieved_goal": np.float32, "next_desired_goal": np.float32,
    "action": np.float32, "reward": np.float64, "terminated": np.bool_, "truncated": np.bool_,
    "episode": np.int64, "is_success": np.bool_, "collision": np.bool_, "distance_m": np.float64,
}
_OPTIONAL_ARRAYS = {"expert_action": np.float32}
# The width of each row of the two-dimensional arrays (None: the observation's, the env's layout).
_WIDTHS = {"observation": None, "next_observation": None, "achieved_goal": 3, "desired_goal": 3,
           "next_achieved_goal": 3, "next_desired_goal": 3, "action": N_JOINTS, "expert_action": N_JOINTS}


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
        state, actor_state, start, done, step = None, None, True, False, 0
        while not done:
            expert, state = policy.predict(obs, state=state, episode_start=np.array([start]), deterministic=True)
            if not np.all(np.isfinite(np.asarray(expert, dtype=np.float64))):
                raise ValueError(f"the policy's action {np.asarray(expert).tolist()} at step {step} of the episode "
                                 f"of seed {seed} contains NaN or infinity")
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
            # What the env applied: NaoReach clips actions to [-1, 1].
            rows["action"].append(np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0))
            rows["reward"].append(reward)
            rows["terminated"].append(terminated)
            rows["truncated"].append(truncated)
            rows["episode"].append(episode)
            rows["is_success"].append(info["is_success"])
            rows["collision"].append(info["collision"])
            rows["distance_m"].append(info["distance_m"])
            obs, done, step = next_obs, terminated or truncated, step + 1
    arrays = {k: np.asarray(v, dtype=keys[k]) for k, v in rows.items()}
    if not seeds:  # no rows: the two-dimensional arrays still have the env's widths
        spaces = {**{k: env.observation_space[k.removeprefix("next_")].shape for k in _WIDTHS if "action" not in k},
                  "action": env.action_space.shape, "expert_action": env.action_space.shape}
        arrays = {k: v.reshape((0, *spaces[k])) if k in _WIDTHS else v for k, v in arrays.items()}
    metadata = {"schema_version": SCHEMA_VERSION, "env_id": env_id, "env_kwargs": env_kwargs or {},
                "seeds": seeds, "policy": policy_name, "action_noise_std": float(action_noise_std)}
    if actor is not None:
        metadata["actor"] = str(getattr(actor, "name", type(actor).__name__))
    return TransitionDataset(arrays, metadata)


def save_dataset(path: Path | str, dataset: TransitionDataset) -> Path:
    """Write ``dataset`` to ``path`` (.npz, compressed) atomically; ValueError (nothing written) if it does not
    pass `check_dataset`, so that every file written loads."""
    check_dataset(dataset, f"not writing {path}")
    payload = dict(dataset.arrays, metadata=np.array(json.dumps(dataset.metadata)))

    def write(tmp: str) -> None:
        with open(tmp, "wb") as handle:
            np.savez_compressed(handle, **payload)

    return atomic_write(path, write)


def load_dataset(path: Path | str) -> TransitionDataset:
    """Read a dataset written by `save_dataset`; ValueError naming the file, and the array or field and its bad
    value, if the file does not follow the schema (`check_dataset`)."""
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
    dataset = TransitionDataset(arrays, metadata)
    check_dataset(dataset, str(path))
    return dataset


def _observation_size(metadata: dict[str, Any], where: str) -> int | None:
    """The observation width of the env the metadata records (a NaoReach env id), or None for another id."""
    env_id = metadata.get("env_id") or ""
    spec = gym.registry.get(env_id.split(":")[-1])
    if spec is None or not str(spec.entry_point).startswith("nao_reach_env"):
        return None
    n_obstacles = {**spec.kwargs, **metadata.get("env_kwargs", {})}.get("n_obstacles", 1)
    try:
        return ObservationLayout(n_obstacles).size
    except ValueError as err:
        raise ValueError(f"{where}: metadata env_kwargs={metadata.get('env_kwargs')!r}: {err}") from None


def _check_metadata(metadata: dict[str, Any], where: str) -> None:
    if not isinstance(metadata.get("env_id", ""), str):
        raise ValueError(f"{where}: metadata env_id={metadata['env_id']!r} must be a string")
    if not isinstance(metadata.get("env_kwargs", {}), dict):
        raise ValueError(f"{where}: metadata env_kwargs={metadata['env_kwargs']!r} must be a mapping")
    noise = metadata.get("action_noise_std", 0.0)
    values = noise if isinstance(noise, list) else [noise]
    if not values or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and v >= 0
                             for v in values):
        raise ValueError(f"{where}: metadata action_noise_std={noise!r} must be a non-negative number "
                         f"(or a list of them, one per merged shard)")


def _check_seeds(metadata: dict[str, Any], n_episodes: int, where: str) -> None:
    if "seeds" not in metadata:
        raise ValueError(f"{where}: metadata has no seeds (one scenario seed per episode)")
    seeds = metadata["seeds"]
    if not isinstance(seeds, list):
        raise ValueError(f"{where}: metadata seeds={seeds!r} must be a list of integers, one per episode")
    bad = [s for s in seeds if isinstance(s, bool) or not isinstance(s, int) or s < 0]
    if bad:
        raise ValueError(f"{where}: metadata seeds hold {bad[:5]!r}; expected non-negative integers, "
                         f"one per episode")
    if len(seeds) != n_episodes:
        raise ValueError(f"{where}: metadata seeds has {len(seeds)} entries for {n_episodes} episodes; "
                         f"expected one seed per episode")


def check_dataset(dataset: TransitionDataset, where: str = "dataset") -> None:
    """ValueError, starting with ``where`` (e.g. the file) and naming the array or metadata field and the bad
    value, unless ``dataset`` follows the schema.

    The schema's arrays with their dtypes, one row per transition, each two-dimensional array of
    its width (the goals 3, the actions 4, both observations one width, that of the recorded
    env's layout for a NaoReach env id, else one the layout has), no NaN or infinity, ``action``
    in [-1, 1], ``episode`` numbering the episodes 0..E-1 back to back (0 first, then each row's
    the previous one's or one more), and the metadata: ``env_id`` a string, ``env_kwargs`` a
    mapping, ``action_noise_std`` non-negative, ``seeds`` a list of E non-negative integers.
    """
    arrays, metadata = dataset.arrays, dataset.metadata
    if not isinstance(metadata, dict) or metadata.get("schema_version") != SCHEMA_VERSION:
        raise ValueError(f"{where}: metadata missing or schema_version is not {SCHEMA_VERSION}")
    _check_metadata(metadata, where)
    missing = set(_ARRAYS) - set(arrays)
    if missing:
        raise ValueError(f"{where} lacks the arrays {sorted(missing)}")
    present = {**_ARRAYS, **{k: v for k, v in _OPTIONAL_ARRAYS.items() if k in arrays}}
    scalars = sorted(k for k in present if np.ndim(arrays[k]) == 0)
    if scalars:
        raise ValueError(f"{where}: {scalars} hold a single value; expected one row per transition")
    n = arrays["action"].shape[0]
    size = _observation_size(metadata, where)
    for key, dtype in present.items():
        array = arrays[key]
        if array.shape[0] != n or array.dtype != dtype:
            raise ValueError(f"{where}: {key} has shape {array.shape} and dtype {array.dtype}; "
                             f"expected {n} rows of {np.dtype(dtype)}")
        if key not in _WIDTHS:
            if array.ndim != 1:
                raise ValueError(f"{where}: {key} has shape {array.shape}; expected ({n},), one value per row")
            continue
        width = _WIDTHS[key] if _WIDTHS[key] is not None else size
        if array.ndim != 2 or (width is not None and array.shape[1] != width):
            expected = f"({n}, {width if width is not None else 'D'})"
            if _WIDTHS[key] is None and width is not None:
                expected += (f", the observation of the recorded env {metadata.get('env_id')!r} with env_kwargs "
                             f"{metadata.get('env_kwargs', {})!r}")
            raise ValueError(f"{where}: {key} has shape {array.shape}; expected {expected}")
    if arrays["next_observation"].shape[1] != arrays["observation"].shape[1]:
        raise ValueError(f"{where}: next_observation has {arrays['next_observation'].shape[1]} columns and "
                         f"observation {arrays['observation'].shape[1]}; expected the same width")
    if size is None:
        try:
            ObservationLayout.for_size(arrays["observation"].shape[1])
        except ValueError as err:
            raise ValueError(f"{where}: {err}") from None
    for key in present:
        array = arrays[key]
        if array.dtype.kind == "f" and not np.isfinite(array).all():
            row = int(np.flatnonzero(~np.isfinite(array).reshape(n, -1).all(axis=1))[0])
            raise ValueError(f"{where}: {key} holds NaN or infinity (row {row}: {array[row].tolist()})")
    outside = np.abs(arrays["action"]) > 1.0
    if outside.any():
        row = int(np.flatnonzero(outside.reshape(n, -1).any(axis=1))[0])
        raise ValueError(f"{where}: action holds values outside [-1, 1] (row {row}: {arrays['action'][row].tolist()})")
    episode = arrays["episode"]
    if n:
        step = np.diff(episode)
        if episode[0] != 0 or not np.isin(step, (0, 1)).all():
            row = 0 if episode[0] != 0 else int(np.flatnonzero(~np.isin(step, (0, 1)))[0]) + 1
            after = "" if row == 0 else f" after {int(episode[row - 1])}"
            raise ValueError(f"{where}: episode is {int(episode[row])} at row {row}{after}; expected the episodes "
                             f"numbered 0..E-1 back to back (0 first, then each row's the previous one's or one more)")
    _check_seeds(metadata, int(episode[-1]) + 1 if n else 0, where)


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
    for key in ("observation", "action"):
        widths = sorted({data.arrays[key].shape[1:] for data in datasets})
        if len(widths) > 1:
            raise ValueError(f"datasets differ in the shape of a row of {key}: {widths}")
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
