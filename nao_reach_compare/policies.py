"""The comparison's policies: names -> specs -> policies built for an env.

Built-in names:

| name | policy |
|---|---|
| ``scp`` | :class:`scp_baseline.SCPPolicy` with its defaults (the project's best settings) |
| ``scp_paper`` | the SCP policy with the paper's planner settings (:func:`paper_scp_config`) |
| ``line`` | :class:`JointSpaceLinePolicy`: the straight joint-space line to the goal (theta_lin) |
| ``random`` | uniformly random actions, seeded from each episode's seed |

Every agent under ``models_dir`` is a policy: each Zoo run directory
``<models_dir>/<algo>/<env>_<n>/`` (the shipped agents' layout, ``agents.zoo``), named by its
metadata's ``name`` (``bc_sac_her_box``, ``sac_her_box``, ``ppo_box``) or else
``<algo>_<env>_<n>``, and each ``scripts/train.py`` agent directory ``<models_dir>/<name>/``
holding a ``model.zip``. A policy given as a path (it contains a ``/`` or names an existing
directory or ``.zip``) is an agent too: a Zoo run directory or a ``train.py`` run.

A policy given as ``module:attribute`` (``mypackage.policies:expert``) is any object with SB3's
``predict``: the attribute is that object, or a class or factory called with the env to make
one. It is named by the spec itself.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Optional

import gymnasium as gym
import numpy as np

__all__ = ["BUILTIN_POLICIES", "PolicySpec", "paper_scp_config", "discover_agents", "resolve_policies",
           "validate_agents", "build_policy", "load_policy_object", "EpisodeSeededRandomPolicy"]

BUILTIN_POLICIES = {
    "scp": "SCP policy, the project's best settings (SCPPolicyConfig defaults)",
    "scp_paper": "SCP policy, the paper's planner settings (T = 15 knots, second-order model, fixed "
                 "trust box 0.075 rad, 12 iterations, delta = 15 per m)",
    "line": "straight joint-space line to an IK goal, ignoring obstacles (the paper's theta_lin)",
    "random": "uniformly random actions, seeded per episode",
}


@dataclass(frozen=True)
class PolicySpec:
    """What a worker needs to build a policy: picklable, no live objects.

    kind: ``"scp"``, ``"scp_paper"``, ``"line"``, ``"random"``, ``"agent"`` or ``"object"``; path:
    the agent directory (agents), or ``module:attribute`` (objects); training_timesteps / training_wall_time_s: the agent's training cost
    from its metadata (``total_timesteps``, ``wall_time_s``), None for the others.
    """

    name: str
    kind: str
    description: str
    path: Optional[str] = None
    algo: Optional[str] = None
    training_timesteps: Optional[int] = None
    training_wall_time_s: Optional[float] = None

    def to_dict(self) -> dict[str, Any]:
        """The spec as a JSON-able dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "PolicySpec":
        """The inverse of :meth:`to_dict`."""
        return cls(**{k: data.get(k) for k in cls.__dataclass_fields__})


def paper_scp_config() -> Any:
    """The SCP policy with the paper's planner settings, as far as ``SCPPolicyConfig`` expresses them.

    From the paper (Sec. 4-5): a horizon of T = 15 knots; the second-order (convex/concave Taylor
    split) model solved as an SOCP; a fixed trust box theta_r = 0.075 rad; a fixed 12 iterations
    with no convergence test; slack weight delta = 1.5 per decimetre = 15 per metre. Every replan
    runs the same loop. The paper's 15 knots span the whole motion (about 0.13 rad per knot on its
    scenario); here a knot is one 20 ms control step, so the plan's step limit is the full speed
    limit (``planned_speed_fraction=1``, up to 0.165 rad per knot), which lets 15 knots reach
    targets up to about 2.5 rad away, as the paper's did.

    Left out, as the project's additions: the roadmap's paths, the paths grown by RRT-Connect and
    the tiers with rounded margins (the paper's box constraints), and the clearance rows over
    the steps between the knots (the paper's rows hold at the knots). Kept from the policy: the via paths, and,
    because the config has no field for them, the whole-arm clearance points
    and the capsule check before a plan is followed (the paper bounds the hand only), and the
    velocity objective (the paper's gamma ||theta - theta_lin||_1 pulls towards the straight line
    to the goal configuration, which the policy does not observe).
    """
    from scp_baseline import ObjectiveWeights, SCPPolicyConfig
    from scp_baseline.paper import DELTA_PER_M, PAPER_N_KNOTS, paper_settings

    return SCPPolicyConfig(
        n_knots=PAPER_N_KNOTS,
        first_plan_knot_steps=1,  # the paper's knots, each a control step here
        first_safe_plan=False,  # the paper's 12 iterations, not the first safe one
        planned_speed_fraction=1.0,
        settings=paper_settings(),
        replan_settings=paper_settings(),
        weights=ObjectiveWeights(l1_reference=0.0, velocity=1.0, slack_per_m=DELTA_PER_M),
        roadmap_nodes=0,  # the paper's box constraints and no sampled paths: the project's additions
        rrt_samples=0,
        rounded_tiers=False,
        clear_between_knots=False,  # the paper's rows, at the knots only
    )


class EpisodeSeededRandomPolicy:
    """Uniform random actions whose stream restarts from the episode's seed (``seed_episode``)."""

    def __init__(self, action_space: gym.spaces.Box) -> None:
        from nao_reach_env.reference_policies import RandomPolicy

        self._policy = RandomPolicy(action_space, seed=0)

    def seed_episode(self, seed: int) -> None:
        """Restart the random stream for the episode of scenario seed ``seed``."""
        self._policy.rng = np.random.default_rng(seed)

    def predict(self, observation: dict[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Random actions (SB3's convention)."""
        return self._policy.predict(observation, state, episode_start, deterministic)


def _is_path(name: str) -> bool:
    return "/" in name or name.endswith(".zip") or Path(name).is_dir()


def _is_object_spec(name: str) -> bool:
    module, sep, attribute = name.partition(":")
    return bool(sep) and all(part.isidentifier() for part in module.split(".") + attribute.split("."))


def load_policy_object(spec: str) -> Any:
    """The attribute ``module:attribute`` names (dotted attributes allowed); ValueError naming the spec if it is
    missing or neither has ``predict`` nor is callable."""
    import importlib

    module_name, _, attribute = spec.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as err:
        raise ValueError(f"policy {spec!r}: cannot import module {module_name!r}: {err}") from None
    for part in attribute.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"policy {spec!r}: {module_name!r} has no attribute {attribute!r}")
        obj = getattr(obj, part)
    if not (callable(getattr(obj, "predict", None)) or callable(obj)):
        raise ValueError(f"policy {spec!r} has no predict method and is not a class or factory to call with the env")
    return obj


def _object_spec(name: str) -> PolicySpec:
    obj = load_policy_object(name)
    what = "object" if not isinstance(obj, type) and callable(getattr(obj, "predict", None)) else "factory"
    return PolicySpec(name=name, kind="object", description=f"policy {what} {name}", path=name)


def _agent_spec(path: Path, name: str | None = None) -> PolicySpec:
    from agents.zoo import find_zoo_run, zoo_metadata

    zoo = find_zoo_run(path)
    if zoo is not None and name is None:
        try:
            meta = zoo_metadata(zoo)
        except (OSError, ValueError):
            meta = {}
        name = zoo.name(meta)
    directory = path.parent if path.suffix == ".zip" else path
    return PolicySpec(name=name or directory.name, kind="agent", description=f"trained agent {directory}",
                      path=str(path))


def discover_agents(models_dir: str | Path) -> list[PolicySpec]:
    """An agent spec for every Zoo run ``<models_dir>/<algo>/<env>_<n>/`` and every ``<models_dir>/<name>/`` with a
    ``model.zip``, sorted by name."""
    from agents.zoo import discover_zoo_runs

    root = Path(models_dir)
    if not root.is_dir():
        return []
    specs = [_agent_spec(run.run_dir) for run in discover_zoo_runs(root)]
    specs += [_agent_spec(d) for d in sorted(root.iterdir()) if d.is_dir() and (d / "model.zip").is_file()]
    return sorted(specs, key=lambda s: s.name)


def resolve_policies(names: Optional[list[str]], models_dir: str | Path = "models") -> list[PolicySpec]:
    """Specs for ``names`` (built-in names, agent names under ``models_dir`` or agent paths).

    ``None`` (or an empty list) means every built-in policy and every agent under ``models_dir``.
    Raises ValueError for an unknown name or two policies of the same name.
    """
    agents = {s.name: s for s in discover_agents(models_dir)}
    if not names:
        specs = [PolicySpec(n, n, d) for n, d in BUILTIN_POLICIES.items()] + list(agents.values())
    else:
        specs = []
        for name in names:
            if name in BUILTIN_POLICIES:
                specs.append(PolicySpec(name, name, BUILTIN_POLICIES[name]))
            elif name in agents:
                specs.append(agents[name])
            elif _is_object_spec(name) and not Path(name).exists():
                specs.append(_object_spec(name))
            elif _is_path(name):
                specs.append(_agent_spec(Path(name)))
            else:
                known = list(BUILTIN_POLICIES) + sorted(agents)
                raise ValueError(f"unknown policy {name!r}: choose from {known}, give an agent directory path "
                                 f"(agents are looked for in {str(models_dir)!r}) or a module:attribute")
    seen: dict[str, PolicySpec] = {}
    for spec in specs:
        if spec.name in seen:
            first = seen[spec.name].path or seen[spec.name].kind
            raise ValueError(f"two policies are named {spec.name!r} ({first} and {spec.path or spec.kind}); "
                             "rename one agent directory")
        seen[spec.name] = spec
    return specs


def _space_shapes(space: gym.spaces.Space) -> dict[str, tuple[int, ...]]:
    if isinstance(space, gym.spaces.Dict):
        return {k: tuple(s.shape) for k, s in space.spaces.items()}
    return {"": tuple(space.shape)}


def validate_agents(specs: list[PolicySpec], env: gym.Env) -> list[PolicySpec]:
    """Load every agent once (a missing or corrupt file raises ValueError naming it), check that its
    observation and action spaces fit ``env``, and fill in its algorithm and training cost."""
    from agents.artifacts import load_agent

    out = []
    for spec in specs:
        if spec.kind != "agent":
            out.append(spec)
            continue
        try:
            agent = load_agent(spec.path)
        except (FileNotFoundError, ValueError) as err:
            raise ValueError(f"policy {spec.name!r}: {err}") from None
        model_obs = _space_shapes(agent.model.observation_space)
        env_obs = _space_shapes(env.observation_space)
        if agent.transform is not None:  # the agent's observation wrapper, applied at predict
            sample = agent.transform(env.observation_space.sample())
            env_obs = {k: tuple(np.shape(v)) for k, v in sample.items()}
        if model_obs != env_obs:
            raise ValueError(f"policy {spec.name!r} ({spec.path}) expects observations {model_obs}; "
                             f"the env gives {env_obs}"
                             + (" after the agent's observation wrapper" if agent.transform is not None else ""))
        if tuple(agent.model.action_space.shape) != tuple(env.action_space.shape):
            raise ValueError(f"policy {spec.name!r} ({spec.path}) acts in shape "
                             f"{agent.model.action_space.shape}; the env takes {env.action_space.shape}")
        meta = agent.metadata
        steps = meta.get("total_timesteps")
        wall = meta.get("wall_time_s")
        out.append(PolicySpec(spec.name, "agent", f"{meta.get('algo', '?')} agent {spec.path}", spec.path,
                              algo=str(meta.get("algo")),
                              training_timesteps=int(steps) if steps is not None else None,
                              training_wall_time_s=float(wall) if wall is not None else None))
    return out


def build_policy(spec: PolicySpec, env: gym.Env) -> Any:
    """The policy of ``spec`` for ``env`` (an object with SB3's ``predict``)."""
    if spec.kind == "scp":
        from scp_baseline import SCPPolicy

        return SCPPolicy(env)
    if spec.kind == "scp_paper":
        from scp_baseline import SCPPolicy

        return SCPPolicy(env, paper_scp_config())
    if spec.kind == "line":
        from nao_reach_env.reference_policies import JointSpaceLinePolicy

        return JointSpaceLinePolicy(control_dt_s=env.unwrapped.control_dt_s)
    if spec.kind == "random":
        return EpisodeSeededRandomPolicy(env.action_space)
    if spec.kind == "agent":
        from agents.artifacts import load_agent

        return load_agent(spec.path)
    if spec.kind == "object":
        obj = load_policy_object(str(spec.path))
        if isinstance(obj, type) or not callable(getattr(obj, "predict", None)):
            obj = obj(env)
        if not callable(getattr(obj, "predict", None)):
            raise ValueError(f"policy {spec.path!r}: called with the env, it gave {type(obj).__name__!r}, "
                             f"which has no predict method")
        return obj
    raise ValueError(f"policy kind={spec.kind!r} is not one of {list(BUILTIN_POLICIES) + ['agent', 'object']}")
