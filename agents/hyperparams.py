"""Hyperparameter files in the RL Baselines3 Zoo's format: one YAML file per algorithm, keyed by env id.

The same file drives ``scripts/train.py`` and ``python -m rl_zoo3.train --conf-file``. Strings the
Zoo evaluates (``policy_kwargs``, ``replay_buffer_kwargs``, ``normalize``) are parsed here without
``eval``: only ``dict(...)`` calls of literals are accepted.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Any

import yaml

__all__ = ["HYPERPARAMS_DIR", "Hyperparams", "load_hyperparams", "parse_zoo_value"]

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
    """A Zoo string such as ``"dict(net_arch=[64, 64])"`` as a Python value; other values unchanged."""
    if not isinstance(value, str) or "(" not in value:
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
        keys = ("n_timesteps", "n_envs", "normalize", "env_kwargs", "env_wrapper", "noise_type", "noise_std")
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
