"""Running the comparison's episodes: tasks (policy, seed) -> per-episode records.

Each episode depends only on its policy and seed: the env is reset with ``seed``, the policy is
told ``episode_start=True`` on the first step (stateful policies start afresh), and the random
policy restarts its stream from the seed. So the records are identical, episode by episode,
whatever the backend (serial, a pool of local processes, a Ray cluster) and worker count; only
the decision-time fields (:data:`TIMING_FIELDS`) differ between runs. Each worker builds its env
and policies once and reuses them across its episodes.
"""

from __future__ import annotations

import math
import os
import platform
import socket
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any, Callable, Iterable, Iterator, Optional, Sequence

import gymnasium as gym
import numpy as np

from nao_reach_env.observation import ObservationLayout

from .policies import PolicySpec, build_policy

__all__ = ["EpisodeTask", "EpisodeWorker", "JointRecorder", "TIMING_FIELDS", "make_tasks", "run_tasks",
           "without_timing", "check_ray_address", "connect_ray", "RayUnavailableError", "machine_info"]

TIMING_FIELDS = ("decision_ms", "decision_ms_median", "decision_ms_p95", "decision_ms_max")
RAY_CONNECT_TIMEOUT_S = 5.0
RAY_PROBE_TIMEOUT_S = 30.0

Progress = Optional[Callable[[dict], None]]


class RayUnavailableError(RuntimeError):
    """Ray is not installed, or the given cluster address does not answer."""


@dataclass(frozen=True)
class EpisodeTask:
    """One episode of the suite: a policy by name, a scenario seed, and whether to keep its path.

    With ``record_path`` the record also holds, per step, the hand position (``hand_positions_m``),
    the boxes (``boxes_m``) and the joint angles (``joint_rad``, reset included: steps + 1 rows).
    """

    policy: str
    seed: int
    record_path: bool = False


def make_tasks(specs: Sequence[PolicySpec], seeds: Sequence[int],
               showcase_seed: Optional[int]) -> list[EpisodeTask]:
    """Every (policy, seed) pair, seed-major so that expensive policies spread over the workers."""
    return [EpisodeTask(s.name, int(seed), int(seed) == showcase_seed) for seed in seeds for s in specs]


MACHINE_PACKAGES = ("numpy", "pybullet", "gymnasium", "torch", "stable-baselines3", "cvxpy", "clarabel",
                    "ray")


def _cpu_model() -> Optional[str]:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def machine_info(ray_cluster: bool = False) -> dict[str, Any]:
    """Where the episodes ran: platform, CPU model, CPU count, Python and the main packages' versions.

    With ``ray_cluster`` (a connected Ray instance), also the cluster's CPU count (``cluster_cpus``).
    """
    from importlib.metadata import PackageNotFoundError, version

    packages = {}
    for name in MACHINE_PACKAGES:
        try:
            packages[name] = version(name)
        except PackageNotFoundError:
            packages[name] = None
    info: dict[str, Any] = {"platform": platform.platform(), "cpu_model": _cpu_model(),
                            "cpus": os.cpu_count(), "python": platform.python_version(), "packages": packages}
    if ray_cluster:
        import ray

        info["cluster_cpus"] = int(ray.cluster_resources().get("CPU", 0))
    return info


def _finite(x: float) -> Optional[float]:
    return None if x is None or not math.isfinite(x) else float(x)


class JointRecorder(gym.Wrapper):
    """A pass-through wrapper that keeps the joint angles of every observation in ``joint_rad``
    (the reset's, then one per step); the episode is the same as on the wrapped env."""

    def reset(self, **kwargs: Any) -> tuple[Any, dict]:
        """Reset the env; ``joint_rad`` restarts with the first angles."""
        obs, info = self.env.reset(**kwargs)
        self.joint_rad = [_joints(obs)]
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        """Step the env and keep the angles after the step."""
        out = self.env.step(action)
        self.joint_rad.append(_joints(out[0]))
        return out


def _joints(obs: dict[str, np.ndarray]) -> list[float]:
    return [float(v) for v in obs["observation"][ObservationLayout.q]]


def _record(task: EpisodeTask, metrics: Any, joint_rad: Optional[list[list[float]]] = None) -> dict[str, Any]:
    decisions = np.asarray(metrics.decision_ms, dtype=float)
    rec: dict[str, Any] = {
        "policy": task.policy,
        "seed": task.seed,
        "success": bool(metrics.success),
        "collision": bool(metrics.collision),
        "collision_pairs": list(metrics.collision_pairs),
        "steps": int(metrics.steps),
        "steps_to_success": metrics.steps_to_success,
        "final_distance_m": float(metrics.final_distance_m),
        "total_reward": float(metrics.total_reward),
        "hand_path_m": float(metrics.hand_path_m),
        "joint_path_rad": float(metrics.joint_path_rad),
        "jerk_rms_rad_s3": _finite(metrics.jerk_rms_rad_s3),
        "obstacle_half_extent_m": _finite(metrics.obstacle_half_extent_m),
        "start_rad": [float(v) for v in metrics.start_rad],
        "goal_m": [float(v) for v in metrics.goal_m],
        "decision_ms": [float(v) for v in decisions],
        "decision_ms_median": float(np.median(decisions)),
        "decision_ms_p95": float(np.percentile(decisions, 95)),
        "decision_ms_max": float(decisions.max()),
    }
    if task.record_path:
        rec["hand_positions_m"] = [list(p) for p in metrics.hand_positions_m]
        rec["boxes_m"] = [list(b) for b in metrics.boxes_m]
        rec["joint_rad"] = joint_rad
    return rec


def without_timing(record: dict[str, Any]) -> dict[str, Any]:
    """The record without its decision-time fields (what is identical across runs)."""
    return {k: v for k, v in record.items() if k not in TIMING_FIELDS}


class EpisodeWorker:
    """Runs episodes of one env id for a fixed set of policies, built once and reused.

    With an agent among the policies torch is limited to one thread, so that its arithmetic (and
    so every action) is the same in every process.
    """

    def __init__(self, env_id: str, specs: Sequence[PolicySpec]) -> None:
        import gymnasium as gym

        import nao_reach_env  # noqa: F401  (registers the envs)

        if any(s.kind == "agent" for s in specs):
            import torch

            torch.set_num_threads(1)
        self.env = gym.make(env_id)
        self.specs = {s.name: s for s in specs}
        self._policies: dict[str, Any] = {}

    def policy(self, name: str) -> Any:
        """The policy ``name``, built on first use."""
        if name not in self._policies:
            self._policies[name] = build_policy(self.specs[name], self.env)
        return self._policies[name]

    def run(self, task: EpisodeTask) -> dict[str, Any]:
        """Run one episode and return its record."""
        from nao_reach_env.evaluation import run_episode

        policy = self.policy(task.policy)
        if hasattr(policy, "seed_episode"):
            policy.seed_episode(task.seed)
        if not task.record_path:
            metrics, _ = run_episode(self.env, policy, seed=task.seed)
            return _record(task, metrics)
        recorder = JointRecorder(self.env)
        metrics, _ = run_episode(recorder, policy, seed=task.seed, record_path=True)
        return _record(task, metrics, recorder.joint_rad)

    def close(self) -> None:
        """Close the env."""
        self.env.close()


# The pool's per-process worker, set by the pool initializer in each worker process.
_PROCESS_WORKER: Any = None


def _init_process(worker_cls: type, worker_args: tuple) -> None:
    global _PROCESS_WORKER
    _PROCESS_WORKER = worker_cls(*worker_args)


def _run_in_process(method: str, task: Any) -> Any:
    assert _PROCESS_WORKER is not None, "the worker process was not initialised"
    return getattr(_PROCESS_WORKER, method)(task)


def _sorted(records: Iterable[dict], specs: Sequence[PolicySpec]) -> list[dict]:
    order = {s.name: i for i, s in enumerate(specs)}
    return sorted(records, key=lambda r: (order[r["policy"]], r["seed"]))


def _run_serial(worker_cls: type, worker_args: tuple, tasks: Sequence[Any], method: str) -> Iterator[Any]:
    worker = worker_cls(*worker_args)
    try:
        for task in tasks:
            yield getattr(worker, method)(task)
    finally:
        worker.close()


def _run_pool(worker_cls: type, worker_args: tuple, tasks: Sequence[Any], workers: int,
              method: str) -> Iterator[Any]:
    context = get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_process,
                             initargs=(worker_cls, worker_args)) as pool:
        futures = [pool.submit(_run_in_process, method, t) for t in tasks]
        try:
            for future in as_completed(futures):
                yield future.result()
        finally:
            for f in futures:
                f.cancel()


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise RayUnavailableError("--ray-address needs Ray: pip install -e '.[ray]' "
                                  "(or pip install 'ray>=2.9')") from None
    return ray


def _check_endpoint(address: str, timeout_s: float) -> None:
    """The address is well formed and, unless ``auto``, its host accepts a TCP connection."""
    if address == "auto":
        return
    hostport = address.split("://", 1)[1] if "://" in address else address
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise RayUnavailableError(f"--ray-address={address!r} is not 'auto', 'local', host:port or "
                                  "ray://host:port")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            pass
    except OSError as err:
        raise RayUnavailableError(f"--ray-address={address!r} does not answer within {timeout_s:g} s: "
                                  f"{err}") from None


def check_ray_address(address: str, timeout_s: float = RAY_CONNECT_TIMEOUT_S,
                      probe_timeout_s: float = RAY_PROBE_TIMEOUT_S) -> None:
    """Fail fast unless Ray can connect to ``address`` (``auto``, ``host:port`` or ``ray://host:port``).

    A host and port must accept a TCP connection within ``timeout_s``; then a child process tries
    ``ray.init(address)`` and must succeed within ``probe_timeout_s`` (``ray.init`` waits for
    minutes on a port that answers but is not a Ray cluster, so it is bounded there, where it can
    be killed). ``local`` (start a local instance) needs no check. Raises RayUnavailableError
    naming the address.
    """
    _import_ray()
    if address == "local":
        return
    _check_endpoint(address, timeout_s)
    probe = ("import sys, ray\n"
             "try:\n    ray.init(address=sys.argv[1], log_to_driver=False)\n"
             "except Exception as err:\n"
             "    print(f'{type(err).__name__}: {err}', file=sys.stderr)\n    sys.exit(1)\n"
             "ray.shutdown()\n")
    try:
        done = subprocess.run([sys.executable, "-c", probe, address], capture_output=True, text=True,
                              timeout=probe_timeout_s)
    except subprocess.TimeoutExpired:
        raise RayUnavailableError(f"--ray-address={address!r}: no Ray cluster answered within "
                                  f"{probe_timeout_s:g} s") from None
    if done.returncode != 0:
        lines = [ln for ln in done.stderr.strip().splitlines() if ln.strip()]
        reason = lines[-1] if lines else f"exit status {done.returncode}"
        raise RayUnavailableError(f"--ray-address={address!r}: cannot connect: {reason}")


def connect_ray(address: str, num_cpus: Optional[int] = None) -> bool:
    """Connect to (or, for ``local``, start) a Ray instance; True when this call initialised Ray.

    A Ray instance already initialised in this process is used as it is.
    """
    ray = _import_ray()
    if ray.is_initialized():
        if address != "local":
            _check_endpoint(address, RAY_CONNECT_TIMEOUT_S)
        return False
    check_ray_address(address)
    try:
        if address == "local":
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    except Exception as err:  # Ray raises ConnectionError, RuntimeError or its own errors
        raise RayUnavailableError(f"--ray-address={address!r}: cannot connect: "
                                  f"{type(err).__name__}: {err}") from None
    return True


def _run_ray(worker_cls: type, worker_args: tuple, tasks: Sequence[Any], workers: Optional[int],
             method: str) -> Iterator[Any]:
    ray = _import_ray()
    from ray.util import ActorPool

    if not ray.is_initialized():
        raise RayUnavailableError("Ray is not initialised: call connect_ray first")
    n = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    actor_cls = ray.remote(num_cpus=1)(worker_cls)
    actors = [actor_cls.remote(*worker_args) for _ in range(min(n, len(tasks)))]
    try:
        pool = ActorPool(actors)
        yield from pool.map_unordered(lambda actor, task: getattr(actor, method).remote(task), list(tasks))
    finally:
        for actor in actors:
            ray.kill(actor)


def run_worker_tasks(worker_cls: type, worker_args: tuple, tasks: Sequence[Any], workers: int = 1,
                     backend: str = "auto", method: str = "run") -> Iterator[Any]:
    """Yield ``worker.<method>(task)`` for each of ``tasks``, in the order the results arrive.

    Each worker is built as ``worker_cls(*worker_args)`` once per process or actor and offers
    ``<method>(task)`` and ``close()``. backend: ``"serial"`` (this process), ``"process"``
    (``workers`` spawned processes), ``"ray"`` (actors on the Ray instance this process is
    connected to: see :func:`connect_ray`; ``workers`` actors, or one per CPU of the cluster when
    0) or ``"auto"`` (serial for one worker, else processes). The comparison's episodes and the
    demonstrations both run on these backends.
    """
    if backend == "auto":
        backend = "serial" if workers <= 1 else "process"
    if backend == "serial":
        return _run_serial(worker_cls, worker_args, tasks, method)
    if backend == "process":
        if workers < 1:
            raise ValueError(f"workers={workers} must be at least 1")
        return _run_pool(worker_cls, worker_args, tasks, workers, method)
    if backend == "ray":
        return _run_ray(worker_cls, worker_args, tasks, workers, method)
    raise ValueError(f"backend={backend!r} is not 'auto', 'serial', 'process' or 'ray'")


def run_tasks(env_id: str, specs: Sequence[PolicySpec], tasks: Sequence[EpisodeTask], workers: int = 1,
              backend: str = "auto", progress: Progress = None) -> list[dict]:
    """Run ``tasks`` and return their records sorted by (policy, in the order of ``specs``, seed).

    The backends are :func:`run_worker_tasks`'s, with an `EpisodeWorker` per process or actor.
    ``progress`` is called with each record as it arrives.
    """
    records = []
    for record in run_worker_tasks(EpisodeWorker, (env_id, tuple(specs)), tasks, workers, backend):
        records.append(record)
        if progress:
            progress(record)
    return _sorted(records, specs)
