"""Hyperparameter files in the RL Baselines3 Zoo's format: one YAML file per algorithm, keyed by env id.

The same file drives ``scripts/train.py`` and ``python -m rl_zoo3.train --conf-file``. Strings the
Zoo evaluates (``policy_kwargs``, ``replay_buffer_kwargs``, ``normalize``) are parsed here without
``eval``: only ``dict(...)`` calls of literals are accepted.

The Zoo's other features go through rl_zoo3's own parsing (`zoo_schedules`, `zoo_callbacks`,
`zoo_env_wrapper`, `zoo_policy`): ``lin_<initial value>`` schedules of ``learning_rate``, ``clip_range`` and
``clip_range_vf``; a ``callback`` (a dotted class name, a ``{name: kwargs}`` mapping, or a list
of them); an ``env_wrapper`` of one class or a list (innermost first), each with a static
``transform_observation`` (agents act on raw observations; see ``agents.artifacts``); a
``policy`` given as a dotted class name. The
Zoo's features this project's training does not have (`UNSUPPORTED`) are refused by
`check_zoo_features` with the reason.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Any

import yaml

__all__ = ["HYPERPARAMS_DIR", "Hyperparams", "load_hyperparams", "parse_zoo_value", "UNSUPPORTED", "SCHEDULE_KEYS",
           "check_zoo_features", "zoo_policy", "zoo_schedules", "zoo_callbacks", "zoo_env_wrapper"]

HYPERPARAMS_DIR = Path(__file__).with_name("hyperparams")


def _literal(node: ast.AST, field: str, text: str) -> Any:
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args:
        return {kw.arg: _literal(kw.value, field, text) for kw in node.keywords}
    if isinstance(node, ast.List):
        return [_literal(e, field, text) for e in node.elts]
    if isinstance(node, ast.Tuple):
        return tuple(_literal(e, field, text) for e in node.elts)
    if isinstance(node, ast.Dict):
        return {_literal(k, field, text): _literal(v, field, text) for k, v in zip(node.keys, node.values)}
    try:
        return ast.literal_eval(node)
    except ValueError:
        raise ValueError(f"{field}={text!r}: only dict(...) of literals is supported") from None


def parse_zoo_value(field: str, value: Any) -> Any:
    """A Zoo string such as ``"dict(net_arch=[64, 64])"`` or ``"{'norm_obs': True}"`` as a Python value;
    other values unchanged."""
    if not isinstance(value, str) or ("(" not in value and not value.strip().startswith("{")):
        return value
    try:
        tree = ast.parse(value.strip(), mode="eval")
    except SyntaxError:
        raise ValueError(f"{field}={value!r} is not a valid expression") from None
    return _literal(tree.body, field, value)


class Hyperparams(dict):
    """An algorithm's settings for one env, split into the constructor's and the run's."""

    @property
    def run(self) -> dict[str, Any]:
        """What the Zoo handles outside the algorithm's constructor."""
        keys = ("n_timesteps", "n_envs", "normalize", "env_kwargs", "env_wrapper", "noise_type", "noise_std", "callback")
        return {k: self[k] for k in keys if k in self}

    @property
    def model(self) -> dict[str, Any]:
        """Keyword arguments for the SB3 class (replay buffer class still a name)."""
        skip = set(self.run)
        return {k: v for k, v in self.items() if k not in skip}


def load_hyperparams(algo: str, env_id: str, path: str | Path | None = None) -> Hyperparams:
    """The settings for ``env_id`` in ``path`` (default ``agents/hyperparams/<algo>.yml``)."""
    path = Path(path) if path is not None else HYPERPARAMS_DIR / f"{algo}.yml"
    if not path.is_file():
        raise FileNotFoundError(f"hyperparameter file {str(path)!r} does not exist")
    try:
        table = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ValueError(f"{str(path)!r} is not valid YAML: {err}") from None
    if not isinstance(table, dict):
        raise ValueError(f"{str(path)!r} must map env ids to settings")
    key = env_id.split(":")[-1]
    if key not in table and "default" not in table:
        raise ValueError(f"{str(path)!r} has no entry for env {key!r} (has {sorted(table)})")
    entry = table.get(key, table.get("default"))
    if not isinstance(entry, dict):
        raise ValueError(f"{str(path)!r}: the entry for {key!r} must map settings to values, not {entry!r}")
    params = Hyperparams({str(k): parse_zoo_value(str(k), v) for k, v in entry.items()})
    if "n_timesteps" in params:
        try:
            params["n_timesteps"] = int(float(params["n_timesteps"]))
        except (TypeError, ValueError):
            raise ValueError(f"{str(path)!r}: n_timesteps={params['n_timesteps']!r} is not a number") from None
    return params


# The Zoo's features that scripts/train.py does not implement, and why.
UNSUPPORTED = {
    "frame_stack": "frame stacking (VecFrameStack) is for image observations; the env's are Dict vectors",
    "vec_env_wrapper": "VecEnv wrappers other than VecNormalize are not supported",
    "monitor_kwargs": "the Monitor records is_success and collision already; other monitor arguments are not supported",
    "eval_env_kwargs": "evaluations use the training env_kwargs with terminate_on_collision=True",
    "n_stack": "frame stacking is not supported",
}
# The keys whose value may be a schedule (as the Zoo's _preprocess_schedules reads them).
SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf")


def check_zoo_features(params: dict[str, Any], algo: str) -> None:
    """Refuse, with a ValueError naming the setting, what the Zoo reads but this project's training does not support.

    The algorithm's own keyword arguments are checked against its constructor (an unknown one is
    an error here, before any work).
    """
    import inspect

    from .artifacts import algorithm_class, observation_transform

    for key, why in UNSUPPORTED.items():
        if key in params:
            raise ValueError(f"{key}={params[key]!r} is not supported: {why}")
    for key, value in params.items():
        if isinstance(value, str) and key in SCHEDULE_KEYS:
            kind, sep, initial = value.partition("_")
            if kind != "lin" or not sep:
                raise ValueError(f"{key}={value!r}: only 'lin_<initial value>' schedules are supported")
            try:
                float(initial)
            except ValueError:
                raise ValueError(f"{key}={value!r}: the initial value {initial!r} is not a number") from None
        elif isinstance(value, str) and value.startswith("lin_"):
            raise ValueError(f"{key}={value!r}: schedules are supported for {list(SCHEDULE_KEYS)} only")
    observation_transform(params.get("env_wrapper"))  # every wrapper resolves and can act on raw observations
    zoo_policy(params, algo)
    accepted = set(inspect.signature(algorithm_class(algo).__init__).parameters) - {"self", "env"}
    unknown = sorted(k for k in Hyperparams(params).model if k not in accepted)
    if unknown:
        raise ValueError(f"{unknown}: not settings of {algo.upper()}'s constructor, nor run settings this "
                         f"project reads (n_timesteps, n_envs, normalize, env_kwargs, env_wrapper, callback, "
                         f"noise_type, noise_std)")


def zoo_policy(params: dict[str, Any], algo: str) -> Any:
    """The ``policy`` setting: one of the algorithm's policy names, or a dotted class name resolved as the Zoo does
    (``rl_zoo3.utils.get_class_by_name``); ValueError naming it otherwise."""
    from .artifacts import algorithm_class

    policy = params.get("policy", "MultiInputPolicy")
    if not isinstance(policy, str):
        raise ValueError(f"policy={policy!r} must be a policy name or a dotted class name")
    if "." not in policy:
        aliases = sorted(getattr(algorithm_class(algo), "policy_aliases", {}))
        if policy not in aliases:
            raise ValueError(f"policy={policy!r} is not one of {algo.upper()}'s policies {aliases}")
        return policy
    from rl_zoo3.utils import get_class_by_name

    try:
        return get_class_by_name(policy)
    except (ImportError, AttributeError, ValueError) as err:
        raise ValueError(f"policy={policy!r}: {type(err).__name__}: {err}") from None


def zoo_schedules(model_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The model's keyword arguments with each ``lin_<x>`` string made rl_zoo3's linear schedule (its own parsing)."""
    from rl_zoo3.exp_manager import ExperimentManager

    strings = {k: v for k, v in model_kwargs.items() if k in SCHEDULE_KEYS and isinstance(v, str)}
    return {**model_kwargs, **ExperimentManager._preprocess_schedules(dict(strings))}


def zoo_callbacks(params: dict[str, Any]) -> list[Any]:
    """The ``callback`` setting's callbacks, built by rl_zoo3 (``rl_zoo3.utils.get_callback_list``); ValueError if one
    does not resolve or is not an SB3 callback."""
    from rl_zoo3.utils import get_callback_list
    from stable_baselines3.common.callbacks import BaseCallback

    if params.get("callback") is None:
        return []
    try:
        callbacks = get_callback_list({"callback": params["callback"]})
    except (ImportError, AttributeError, ValueError, TypeError, AssertionError) as err:
        raise ValueError(f"callback={params['callback']!r}: {type(err).__name__}: {err}") from None
    for cb in callbacks:
        if not isinstance(cb, BaseCallback):
            raise ValueError(f"callback={params['callback']!r}: {type(cb).__name__} is not an SB3 BaseCallback")
    return callbacks


def zoo_env_wrapper(params: dict[str, Any]) -> Any:
    """The ``env_wrapper`` setting as rl_zoo3 builds it (``rl_zoo3.utils.get_wrapper_class``: one callable applying
    every wrapper), or None."""
    from rl_zoo3.utils import get_wrapper_class

    if params.get("env_wrapper") is None:
        return None
    return get_wrapper_class({"env_wrapper": params["env_wrapper"]})
