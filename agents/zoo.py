"""The RL Baselines3 Zoo's run-directory layout: reading it, writing it, finding the agents in it.

A Zoo run directory (``python -m rl_zoo3.train -f LOGS`` writes ``LOGS/<algo>/<env>_<n>/``; the
shipped agents are ``models/<algo>/NaoReachBox-v0_<n>/``) holds:

| path | what |
|---|---|
| ``<env>.zip`` | the SB3 model |
| ``<env>/config.yml`` | the hyperparameters, as the Zoo saves them (``env_wrapper``, ``normalize``, ``replay_buffer_class``, ...) |
| ``<env>/args.yml`` | the run's arguments, ``algo``, ``env`` and ``env_kwargs`` among them |
| ``<env>/vecnormalize.pkl`` | the observation-normalisation statistics, when ``normalize`` is on |
| ``<env>/metadata.json`` | this project's record of the run (``agents.artifacts``), when the project wrote the directory |
| ``evaluations.json`` / ``evaluations.npz`` | the periodic evaluations (this project's / SB3's ``EvalCallback``'s) |
| ``rl_model_<N>_steps.zip`` (with ``rl_model_vecnormalize_<N>_steps.pkl``) | the Zoo's checkpoints |

``python -m rl_zoo3.enjoy --algo ALGO --env ENV --gym-packages nao_reach_env -f models --exp-id N``
runs such a directory; ``agents.load_agent`` loads it (with or without ``metadata.json``).
"""

from __future__ import annotations

import re
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

__all__ = ["ZooRun", "find_zoo_run", "read_zoo_yaml", "write_zoo_yaml", "zoo_metadata", "zoo_config",
           "discover_zoo_runs", "zoo_string", "zoo_args", "write_zoo_run", "check_export_dest", "CONFIG_FILE",
           "ARGS_FILE"]

CONFIG_FILE = "config.yml"
ARGS_FILE = "args.yml"
# What `write_zoo_run` puts in a directory besides ``<env>.zip`` and ``<env>/``: the evaluations, and the
# hyperparameter file the agent was trained from (any ``*.yml`` / ``*.yaml`` name).
_EXPORT_TOP_FILES = ("evaluations.json", "evaluations.npz")
_EXPORT_CONF_SUFFIXES = (".yml", ".yaml")
_EXPORT_PARAMS_FILES = (CONFIG_FILE, ARGS_FILE, "metadata.json", "vecnormalize.pkl")
_EXPORT_REQUIRED_PARAMS_FILES = (CONFIG_FILE, ARGS_FILE, "metadata.json")
# Hyperparameters the Zoo keeps as Python-expression strings (it evaluates them when it trains).
_ZOO_STRING_KEYS = ("policy_kwargs", "replay_buffer_kwargs", "normalize")


@dataclass(frozen=True)
class ZooRun:
    """Where the files of one Zoo run directory are."""

    run_dir: Path
    env_id: str

    @property
    def model_path(self) -> Path:
        """``<run>/<env>.zip``: the final model."""
        return self.run_dir / f"{self.env_id}.zip"

    @property
    def params_dir(self) -> Path:
        """``<run>/<env>/``: config.yml, args.yml, vecnormalize.pkl (and metadata.json)."""
        return self.run_dir / self.env_id

    def name(self, meta: dict[str, Any]) -> str:
        """The agent's name: its metadata's ``name``, else ``<algo>_<env>_<n>`` (the directory names)."""
        return str(meta.get("name") or f"{self.run_dir.parent.name}_{self.run_dir.name}")

    @property
    def exp_id(self) -> int | None:
        """The ``<n>`` of ``<env>_<n>`` (the Zoo's ``--exp-id``), or None for another directory name."""
        match = re.fullmatch(re.escape(self.env_id) + r"_(\d+)", self.run_dir.name)
        return int(match.group(1)) if match else None


def find_zoo_run(path: str | Path) -> ZooRun | None:
    """The Zoo run ``path`` names (the run directory, its ``<env>.zip`` or its ``<env>/``), or None if it is not one."""
    path = Path(path)
    if path.suffix == ".zip":
        candidates = [(path.parent, path.stem)]
    elif path.is_dir() and (path / CONFIG_FILE).is_file() and (path.parent / f"{path.name}.zip").is_file():
        candidates = [(path.parent, path.name)]
    elif path.is_dir():
        candidates = [(path, d.name) for d in sorted(path.iterdir())
                      if d.is_dir() and ((d / CONFIG_FILE).is_file() or (d / ARGS_FILE).is_file())]
    else:
        return None
    for run_dir, env_id in candidates:
        if (run_dir / env_id / CONFIG_FILE).is_file() or (run_dir / env_id / ARGS_FILE).is_file():
            return ZooRun(run_dir, env_id)
    return None


class _ZooLoader(yaml.SafeLoader):
    """YAML's safe loader, plus the ``OrderedDict`` the Zoo writes its config.yml and args.yml as."""


def _ordered_dict(loader: yaml.SafeLoader, node: yaml.Node) -> dict:
    pairs = loader.construct_sequence(node.value[0], deep=True) if isinstance(node, yaml.SequenceNode) else []
    return {str(k): v for k, v in pairs}


_ZooLoader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", _ordered_dict)


def read_zoo_yaml(path: str | Path) -> dict[str, Any]:
    """A Zoo ``config.yml`` or ``args.yml`` as a dict (no arbitrary Python objects are built)."""
    path = Path(path)
    try:
        data = yaml.load(path.read_text(), Loader=_ZooLoader)
    except yaml.YAMLError as err:
        raise ValueError(f"{str(path)!r} is not a Zoo YAML file: {err}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{str(path)!r} does not map names to values")
    return data


def write_zoo_yaml(path: str | Path, data: dict[str, Any]) -> None:
    """Write ``data`` as the Zoo does (an ``OrderedDict`` sorted by key), atomically."""
    from nao_reach_env.fileio import atomic_write

    ordered = OrderedDict((k, data[k]) for k in sorted(data))
    text = yaml.dump(ordered)

    def write(tmp: str) -> None:
        Path(tmp).write_text(text)

    atomic_write(Path(path), write)


def zoo_string(value: Any) -> str:
    """A Python value as the Zoo's expression string: ``{'net_arch': [64]}`` -> ``"dict(net_arch=[64])"``."""
    if isinstance(value, dict):
        if all(isinstance(k, str) and k.isidentifier() for k in value):
            return "dict(" + ", ".join(f"{k}={zoo_string(v)}" for k, v in value.items()) + ")"
        return "{" + ", ".join(f"{zoo_string(k)}: {zoo_string(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        inner = ", ".join(zoo_string(v) for v in value)
        return f"[{inner}]" if isinstance(value, list) else f"({inner}{',' if len(value) == 1 else ''})"
    return repr(value)


def zoo_config(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """The hyperparameters as the Zoo's config.yml holds them (its expression strings where it keeps strings)."""
    out = {}
    for key, value in hyperparams.items():
        out[key] = zoo_string(value) if key in _ZOO_STRING_KEYS and isinstance(value, dict) else value
    return out


def zoo_metadata(run: ZooRun) -> dict[str, Any]:
    """The run's metadata (``agents.artifacts``' fields): its ``metadata.json`` if it has one, else built from
    config.yml and args.yml.

    Built, it has ``algo`` and ``env_id`` (args.yml, else the directory names), ``env_kwargs``
    (config.yml's, replaced by args.yml's when given, as ``rl_zoo3.enjoy`` does), ``env_wrapper``,
    ``normalize``, ``hyperparams`` and ``evaluation_env_kwargs``: the env_kwargs with
    ``terminate_on_collision=True``, the task as this project evaluates it.
    """
    import json

    meta_path = run.params_dir / "metadata.json"
    if meta_path.is_file():
        from .artifacts import read_metadata

        return read_metadata(run.params_dir)
    config = read_zoo_yaml(run.params_dir / CONFIG_FILE) if (run.params_dir / CONFIG_FILE).is_file() else {}
    args = read_zoo_yaml(run.params_dir / ARGS_FILE) if (run.params_dir / ARGS_FILE).is_file() else {}
    from .hyperparams import parse_zoo_value

    hyperparams = {k: parse_zoo_value(k, v) for k, v in config.items()}
    env_kwargs = dict(hyperparams.get("env_kwargs") or {})
    if args.get("env_kwargs") is not None:
        env_kwargs = dict(args["env_kwargs"])
    algo = str(args.get("algo") or run.run_dir.parent.name).lower()
    normalize = hyperparams.get("normalize", False)
    return {
        "algo": algo, "env_id": str(args.get("env") or run.env_id), "env_kwargs": env_kwargs,
        "env_wrapper": hyperparams.get("env_wrapper"),
        "evaluation_env_kwargs": {**env_kwargs, "terminate_on_collision": True},
        "normalize": bool(normalize) and not (isinstance(normalize, dict) and not normalize.get("norm_obs", True)),
        "hyperparams": json.loads(json.dumps(hyperparams, default=repr)),
        "seed": args.get("seed"), "total_timesteps": hyperparams.get("n_timesteps", args.get("n_timesteps")),
        "zoo_run": True,
    }


def discover_zoo_runs(models_dir: str | Path) -> list[ZooRun]:
    """Every Zoo run ``<models_dir>/<algo>/<env>_<n>/`` with its model, sorted by algorithm, env and number."""
    root = Path(models_dir)
    runs = []
    if not root.is_dir():
        return runs
    for algo_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        for run_dir in sorted(p for p in algo_dir.iterdir() if p.is_dir()):
            run = find_zoo_run(run_dir)
            if run is not None and run.model_path.is_file():
                runs.append(run)
    return sorted(runs, key=lambda r: (r.run_dir.parent.name, r.env_id, r.exp_id or 0, r.run_dir.name))


def zoo_args(meta: dict[str, Any]) -> dict[str, Any]:
    """An args.yml for an agent of this project's metadata: what ``rl_zoo3.enjoy`` and the Zoo's tools read."""
    config = meta.get("config") or {}
    return {"algo": meta["algo"], "env": meta["env_id"], "env_kwargs": dict(meta.get("env_kwargs") or {}),
            "eval_env_kwargs": dict(meta.get("evaluation_env_kwargs") or {}), "gym_packages": ["nao_reach_env"],
            "seed": meta.get("seed"), "n_timesteps": meta.get("total_timesteps"),
            "conf_file": config.get("hyperparams_file"), "trained_agent": "", "vec_env": "dummy",
            "command": meta.get("command")}


def check_export_dest(dest: str | Path, arg: str = "dest") -> None:
    """Raise ValueError (naming ``arg`` and ``dest``) unless `write_zoo_run` can write ``dest`` without losing anything.

    ``dest`` may be absent, an empty directory, or a directory `write_zoo_run` wrote (an earlier
    export, which is replaced): ``<env>.zip``, ``<env>/`` holding config.yml, args.yml, metadata.json
    (and vecnormalize.pkl), and at most evaluations.json, evaluations.npz and ``*.yml`` hyperparameter
    files beside them. Anything else (another file or directory, a training run, a folder of agents)
    is refused, so that nothing but an earlier export is ever replaced.
    """
    dest = Path(dest)
    if not dest.exists() and not dest.is_symlink():
        return
    if not dest.is_dir():
        raise ValueError(f"{arg}={str(dest)!r} exists and is not a directory")
    entries = sorted(dest.iterdir())
    if not entries:
        return
    run = find_zoo_run(dest)
    if run is None or run.run_dir.resolve() != dest.resolve():
        raise ValueError(f"{arg}={str(dest)!r} exists and is not an exported agent directory (no <env>/config.yml "
                         f"or <env>/args.yml); refusing to replace it")
    problems = []
    if not run.model_path.is_file():
        problems.append(f"no {run.model_path.name}")
    problems += [f"no {run.env_id}/{name}" for name in _EXPORT_REQUIRED_PARAMS_FILES
                 if not (run.params_dir / name).is_file()]
    for entry in entries:
        if entry.name == run.env_id and entry.is_dir() and not entry.is_symlink():
            continue
        is_file = entry.is_file() and not entry.is_symlink()
        if is_file and (entry.name in (*_EXPORT_TOP_FILES, run.model_path.name)
                        or entry.suffix in _EXPORT_CONF_SUFFIXES):
            continue
        problems.append(f"holds {entry.name!r}")
    if run.params_dir.is_dir():
        problems += [f"holds {run.env_id}/{entry.name}" for entry in sorted(run.params_dir.iterdir())
                     if entry.name not in _EXPORT_PARAMS_FILES or not entry.is_file() or entry.is_symlink()]
    if problems:
        raise ValueError(f"{arg}={str(dest)!r} exists and is not an exported agent directory ({'; '.join(problems)}); "
                         f"refusing to replace it")


def write_zoo_run(dest: str | Path, meta: dict[str, Any], model_src: Path, vecnormalize_src: Path | None,
                  extra_files: dict[str, Path] | None = None) -> Path:
    """Write an agent as the Zoo run directory ``dest`` (see the module docstring), atomically.

    ``meta``: its metadata (``agents.artifacts``; ``algo``, ``env_id``, ``hyperparams``, ...);
    ``extra_files``: more files to copy to ``dest``, by name. The directory is built beside
    ``dest`` under a temporary name and renamed into place, replacing an earlier ``dest``, which
    must be an earlier export (`check_export_dest`; ValueError, and nothing written, otherwise).
    """
    import os
    import shutil
    import tempfile

    from nao_reach_env.fileio import atomic_write_json

    dest = Path(dest)
    check_export_dest(dest)
    env_id = str(meta["env_id"]).split(":")[-1]
    named = re.fullmatch(r"(.+-v\d+)_(\d+)", dest.name)  # the Zoo's <env>_<exp id>
    if named and named.group(1) != env_id:
        raise ValueError(f"dest={str(dest)!r} is named for {named.group(1)}, but the agent was trained on {env_id}: "
                         f"the Zoo looks for it in {str(dest.parent / f'{env_id}_{named.group(2)}')!r}")
    config = zoo_config(dict(meta.get("hyperparams") or {}))
    for key in ("env_wrapper", "env_kwargs"):
        if meta.get(key) is not None:
            config[key] = meta[key]
    if meta.get("normalize") and not config.get("normalize"):
        config["normalize"] = True
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=".tmp"))
    try:
        params = tmp / env_id
        params.mkdir()
        shutil.copyfile(model_src, tmp / f"{env_id}.zip")
        if vecnormalize_src is not None:
            shutil.copyfile(vecnormalize_src, params / "vecnormalize.pkl")
        write_zoo_yaml(params / CONFIG_FILE, config)
        write_zoo_yaml(params / ARGS_FILE, zoo_args(meta))
        atomic_write_json(params / "metadata.json", meta)
        for name, src in (extra_files or {}).items():
            shutil.copyfile(src, tmp / name)
        for d in (tmp, params):
            os.chmod(d, 0o755)
        if dest.exists():
            old = Path(tempfile.mkdtemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=".old"))
            os.replace(dest, old / dest.name)
            os.replace(tmp, dest)
            shutil.rmtree(old)
        else:
            os.replace(tmp, dest)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return dest
