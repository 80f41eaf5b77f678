"""The command line of the comparison (``scripts/compare.py``).

Every input is checked before the first episode runs (policy names, agent files, the env id,
the episode count, the Ray address), and the output files are written only when every episode
is done, each under a temporary name then renamed: a bad input or a failed run leaves DIR as it
was.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Optional, Sequence

from .policies import BUILTIN_POLICIES, PolicySpec, resolve_policies, validate_agents
from .report import load_results, rich_table, write_report, write_results
from .runner import RayUnavailableError, connect_ray, make_tasks, run_tasks

__all__ = ["build_parser", "main", "run_comparison", "SEED_RANGE"]

SEED_RANGE = "comparison"
DEFAULT_MODELS_DIR = Path(__file__).resolve().parents[1] / "models"


class InputError(ValueError):
    """A bad command-line input."""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``scripts/compare.py``."""
    p = argparse.ArgumentParser(
        prog="compare.py",
        description="Run the SCP planner, the trained agents and the reference policies on one seeded "
                    "scenario suite and report where each wins.")
    p.add_argument("--episodes", type=int, help="scenarios in the suite (seeds of the 'comparison' range)")
    p.add_argument("--out", type=Path, help="output directory")
    p.add_argument("--env", default="NaoReachBox-v0",
                   help="env id (default NaoReachBox-v0; or NaoReachMovingBox-v0)")
    p.add_argument("--policies", nargs="+", metavar="POLICY",
                   help=f"policies: {', '.join(BUILTIN_POLICIES)}, agent names under --models-dir, or agent "
                        "directory paths (default: every built-in policy and every agent)")
    p.add_argument("--models-dir", type=Path, default=DEFAULT_MODELS_DIR,
                   help=f"where agents are looked for (default {DEFAULT_MODELS_DIR})")
    p.add_argument("--workers", type=int, default=1,
                   help="local worker processes (default 1); with --ray-address, Ray actors (0: one per CPU)")
    p.add_argument("--ray-address",
                   help="run on Ray: 'auto', host:port, ray://host:port, or 'local' to start one")
    p.add_argument("--showcase-seed", type=int,
                   help="the scenario drawn for every policy (default: the first seed)")
    p.add_argument("--report-only", type=Path, metavar="DIR", help="rebuild the report from DIR/results.json")
    p.add_argument("--quiet", action="store_true", help="no progress bar or table")
    return p


def _check_env(env_id: str) -> None:
    import gymnasium as gym

    import nao_reach_env  # noqa: F401  (registers the envs)

    if env_id not in gym.registry:
        known = sorted(k for k in gym.registry if k.startswith("NaoReach"))
        raise InputError(f"--env={env_id!r} is not a registered env id; NaoReach ids: {known}")


def _validated_specs(env_id: str, names: Optional[list[str]], models_dir: Path) -> list[PolicySpec]:
    import gymnasium as gym

    specs = resolve_policies(names, models_dir)
    if not specs:
        raise InputError("no policies to compare")
    if any(s.kind == "agent" for s in specs):
        env = gym.make(env_id)
        try:
            specs = validate_agents(specs, env)
        finally:
            env.close()
    return specs


def run_comparison(env_id: str, specs: Sequence[PolicySpec], seeds: Sequence[int], workers: int = 1,
                   backend: str = "auto", showcase_seed: Optional[int] = None, progress: Any = None) -> dict:
    """Run every policy on every seed and return the results (what ``results.json`` holds)."""
    if backend == "auto":
        backend = "serial" if workers <= 1 else "process"
    showcase = seeds[0] if showcase_seed is None else showcase_seed
    tasks = make_tasks(specs, seeds, showcase)
    t0 = time.perf_counter()
    records = run_tasks(env_id, specs, tasks, workers=workers, backend=backend, progress=progress)
    return {
        "env_id": env_id,
        "seed_range": SEED_RANGE,
        "seeds": [int(s) for s in seeds],
        "showcase_seed": int(showcase),
        "policies": [s.to_dict() for s in specs],
        "episodes": records,
        "run": {"backend": backend, "workers": workers, "wall_time_s": time.perf_counter() - t0},
    }


def _progress_bar(total: int, quiet: bool) -> tuple[Any, Any]:
    if quiet:
        return None, None
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
        TimeRemainingColumn

    bar = Progress(TextColumn("episodes"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                   TimeRemainingColumn(), TextColumn("{task.description}"))
    task = bar.add_task("", total=total)
    successes: dict[str, int] = {}

    def advance(record: dict) -> None:
        successes[record["policy"]] = successes.get(record["policy"], 0) + int(record["success"])
        bar.update(task, advance=1, description=" ".join(f"{k}:{v}" for k, v in successes.items()))

    return bar, advance


def _error(message: str) -> int:
    print(f"compare.py: error: {message}", file=sys.stderr)
    return 2


def main(argv: Optional[list[str]] = None) -> int:
    """Run the comparison (or rebuild its report); 0 on success, 2 on a bad input, with a message."""
    from nao_reach_env.seeds import seed_range

    args = build_parser().parse_args(argv)
    if args.report_only is not None:
        try:
            results = load_results(args.report_only)
            comparison, written = write_report(args.report_only, results)
        except (ValueError, KeyError, TypeError) as err:
            return _error(f"--report-only={str(args.report_only)!r}: {err}")
        _finish(comparison, written, args.quiet)
        return 0
    started_ray = False
    try:
        if args.out is None:
            raise InputError("--out DIR is required (or --report-only DIR)")
        if args.episodes is None or args.episodes < 1:
            raise InputError(f"--episodes={args.episodes} must be at least 1")
        if args.workers < 0 or (args.workers == 0 and args.ray_address is None):
            raise InputError(f"--workers={args.workers} must be at least 1 (0 only with --ray-address)")
        if args.out.exists() and not args.out.is_dir():
            raise InputError(f"--out={str(args.out)!r} exists and is not a directory")
        try:
            seeds = seed_range(SEED_RANGE, args.episodes)
        except ValueError as err:
            raise InputError(f"--episodes={args.episodes}: {err}") from None
        if args.showcase_seed is not None and args.showcase_seed not in seeds:
            raise InputError(f"--showcase-seed={args.showcase_seed} is not in the suite "
                             f"{seeds[0]}..{seeds[-1]}")
        _check_env(args.env)
        specs = _validated_specs(args.env, args.policies, args.models_dir)
        backend = "auto"
        if args.ray_address is not None:
            started_ray = connect_ray(args.ray_address, num_cpus=args.workers or None)
            backend = "ray"
    except (InputError, ValueError, RayUnavailableError) as err:
        return _error(str(err))
    try:
        bar, advance = _progress_bar(len(specs) * len(seeds), args.quiet)
        if bar is not None:
            bar.start()
        try:
            results = run_comparison(args.env, specs, seeds, workers=args.workers, backend=backend,
                                     showcase_seed=args.showcase_seed, progress=advance)
        finally:
            if bar is not None:
                bar.stop()
    finally:
        if started_ray:
            import ray

            ray.shutdown()
    args.out.mkdir(parents=True, exist_ok=True)
    written = [write_results(args.out, results)]
    comparison, paths = write_report(args.out, results)
    _finish(comparison, written + paths, args.quiet)
    return 0


def _finish(comparison: dict, written: list[Path], quiet: bool) -> None:
    if quiet:
        return
    from rich.console import Console

    console = Console()
    console.width = max(console.width, 150)
    console.print(rich_table(comparison))
    for path in written:
        console.print(f"wrote {path}")
