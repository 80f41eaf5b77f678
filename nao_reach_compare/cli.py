"""The command line of the comparison (``scripts/compare.py``).

Every input is checked before the first episode runs (the output directory, policy names, agent
files, the env id, the episode count, the worker count, the Ray address); a bad one ends the run
with exit status 2 and one line naming the argument and its value. The output files are written
only when every episode is done (:func:`.report.write_report`): ``results.json`` first, then the
rest built in a temporary directory inside DIR and renamed into place, so that a bad input or a
failed run leaves DIR as it was, and a report that fails once the episodes are done leaves only
``results.json``, from which ``--report-only`` builds it again.
``--report-only SRC`` rebuilds the report from ``SRC/results.json`` into ``--out`` (default SRC)
the same way, after checking the results whole (:func:`.report.validate_results`: every field the
report reads, its type, shape and range); bad results end with exit status 2 and one line naming
the episode or policy, the field and its value, and leave SRC and ``--out`` as they were.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

from nao_reach_env.cli import add_out, add_quiet, check_output_path, make_parser, positive_int, progress

from .policies import BUILTIN_POLICIES, PolicySpec, resolve_policies, validate_agents
from .report import load_results, render_terminal_table, write_report
from .runner import RayUnavailableError, connect_ray, machine_info, make_tasks, run_tasks

__all__ = ["build_parser", "main", "run_comparison", "SEED_RANGE", "PROGRESS_INTERVAL_S"]

PROG = "compare.py"
SEED_RANGE = "comparison"
DEFAULT_MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
PROGRESS_INTERVAL_S = 30.0
AUTO = "auto"


def _workers(text: str) -> int | str:
    """An argparse type: ``auto`` or a positive integer."""
    if text == AUTO:
        return AUTO
    try:
        return positive_int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is neither 'auto' nor a positive integer") from None


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows every default, except a None default (whose meaning the help text gives)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.default is None:
            return action.help or ""
        return super()._get_help_string(action)


def _one_line_errors(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Make ``parser.error`` print one line (no usage block) and exit with status 2."""
    def error(message: str) -> None:
        print(f"{PROG}: error: {message}", file=sys.stderr)
        sys.exit(2)

    parser.error = error  # type: ignore[method-assign]
    return parser


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``scripts/compare.py`` (defaults shown in ``--help``)."""
    p = make_parser("Run the SCP planner, the trained agents and the reference policies on one seeded "
                    "scenario suite and report where each wins: comparison.md, comparison.json, "
                    "episodes.csv, results.json, plots and report.html in --out.")
    p.prog = PROG
    p.formatter_class = _HelpFormatter
    p.add_argument("--episodes", type=positive_int,
                   help="scenarios in the suite (seeds of the 'comparison' range); required unless "
                        "--report-only")
    add_out(p, None, "output directory (required; with --report-only, default the SRC directory)")
    p.add_argument("--env", default="NaoReachBox-v0", help="env id (or NaoReachMovingBox-v0)")
    p.add_argument("--policies", nargs="+", metavar="POLICY",
                   help=f"policies: {', '.join(BUILTIN_POLICIES)}, agent names under --models-dir, agent "
                        "or RL Zoo run directories, or module:attribute naming an object with SB3's predict "
                        "(default: every built-in policy and every agent)")
    p.add_argument("--models-dir", type=Path, default=DEFAULT_MODELS_DIR, help="where agents are looked for")
    p.add_argument("--workers", type=_workers, default=AUTO,
                   help="worker processes, or Ray actors with --ray-address; 'auto': 1 (serial) locally, "
                        "every CPU of the cluster on Ray")
    p.add_argument("--ray-address",
                   help="run on Ray: 'auto', host:port, ray://host:port, or 'local' to start one")
    p.add_argument("--showcase-seed", type=int,
                   help="the scenario recorded for every policy and animated in report.html "
                        "(default: the first seed of the suite)")
    p.add_argument("--report-only", type=Path, metavar="SRC",
                   help="no episodes: rebuild the report from SRC/results.json into --out (default SRC)")
    add_quiet(p)
    return _one_line_errors(p)


def _check_env(env_id: str) -> None:
    import nao_reach_env  # noqa: F401  (registers the envs)
    from nao_reach_env.cli import project_env_ids

    known = project_env_ids()
    if env_id.removeprefix("nao_reach_env:") not in known:
        raise ValueError(f"--env={env_id!r} is not one of this project's env ids ({', '.join(known)})")


def _validated_specs(env_id: str, names: Optional[list[str]], models_dir: Path) -> list[PolicySpec]:
    import gymnasium as gym

    try:
        specs = resolve_policies(names, models_dir)
    except ValueError as err:
        raise ValueError(f"--policies: {err}") from None
    if not specs:
        raise ValueError(f"--policies: no policies to compare (none given and no agents in "
                         f"{str(models_dir)!r})")
    if any(s.kind == "agent" for s in specs):
        env = gym.make(env_id)
        try:
            specs = validate_agents(specs, env)
        except ValueError as err:
            raise ValueError(f"--policies: {err}") from None
        finally:
            env.close()
    return specs


def _control_dt_s(env_id: str) -> float:
    import gymnasium as gym

    import nao_reach_env  # noqa: F401  (registers the envs)

    env = gym.make(env_id)
    try:
        return float(env.unwrapped.control_dt_s)
    finally:
        env.close()


def run_comparison(env_id: str, specs: Sequence[PolicySpec], seeds: Sequence[int], workers: int = 1,
                   backend: str = "auto", showcase_seed: Optional[int] = None,
                   progress: Optional[Callable[[dict], None]] = None, command: Optional[str] = None) -> dict:
    """Run every policy on every seed and return the results (what ``results.json`` holds).

    The showcase scenario (default the first seed) is recorded step by step for every policy.
    ``run`` records the backend, the worker count, the episodes' wall time, the machine
    (:func:`.runner.machine_info`) and ``command`` if given.
    """
    if backend == "auto":
        backend = "serial" if workers <= 1 else "process"
    showcase = seeds[0] if showcase_seed is None else showcase_seed
    tasks = make_tasks(specs, seeds, showcase)
    t0 = time.perf_counter()
    records = run_tasks(env_id, specs, tasks, workers=workers, backend=backend, progress=progress)
    run: dict[str, Any] = {"backend": backend, "workers": workers, "wall_time_s": time.perf_counter() - t0,
                           "machine": machine_info(ray_cluster=backend == "ray")}
    if command is not None:
        run["command"] = command
    return {
        "env_id": env_id,
        "seed_range": SEED_RANGE,
        "seeds": [int(s) for s in seeds],
        "showcase_seed": int(showcase),
        "control_dt_s": _control_dt_s(env_id),
        "policies": [s.to_dict() for s in specs],
        "episodes": records,
        "run": run,
    }


class _EpisodeProgress:
    """Progress of the episodes through :func:`nao_reach_env.cli.progress`: a bar on a terminal,
    else a line every ``interval_s`` seconds and one at the end; call the object per finished episode."""

    def __init__(self, total: int, quiet: bool, interval_s: float = PROGRESS_INTERVAL_S) -> None:
        # progress() counts an item when the next one is asked for: one item more than the episodes,
        # the first asked for now, so that the k-th call reports k episodes done.
        self._ticks = progress(range(total + 1), total=total, desc="episodes", quiet=quiet,
                               interval_s=interval_s)
        next(self._ticks)

    def __call__(self, record: dict) -> None:
        next(self._ticks, None)

    def close(self) -> None:
        """End the bar."""
        self._ticks.close()


def _error(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return 2


def _command(argv: Sequence[str]) -> str:
    return "python scripts/compare.py " + shlex.join(argv)


def _report_only(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    src: Path = args.report_only
    given = [f"--{k.replace('_', '-')}" for k in ("episodes", "policies", "ray_address", "showcase_seed")
             if getattr(args, k) is not None]
    if given:
        return _error(f"--report-only={str(src)!r} rebuilds a report from results.json; {', '.join(given)} "
                      "cannot be given with it")
    out: Path = args.out if args.out is not None else src
    check_output_path(parser, out, "--out", directory=True)
    try:
        results = load_results(src)
    except ValueError as err:
        return _error(f"--report-only={str(src)!r}: {err}")
    comparison, paths = write_report(out, results, with_results=out.resolve() != src.resolve())
    _finish(comparison, paths, args.quiet)
    return 0


def main(argv: Optional[list[str]] = None) -> int:
    """Run the comparison (or rebuild its report); 0 on success, 2 on a bad input, with one line."""
    try:
        return _main(list(sys.argv[1:] if argv is None else argv))
    except SystemExit as stop:  # the parser's exits: --help, or a bad argument (status 2)
        return stop.code if isinstance(stop.code, int) else 2


def _main(argv: list[str]) -> int:
    from nao_reach_env.seeds import seed_range

    parser = build_parser()
    args = parser.parse_args(argv)
    if args.report_only is not None:
        return _report_only(parser, args)
    if args.out is None:
        return _error("--out DIR is required (or --report-only SRC)")
    check_output_path(parser, args.out, "--out", directory=True)
    if args.episodes is None:
        return _error("--episodes N is required (or --report-only SRC)")
    started_ray = False
    try:
        try:
            seeds = seed_range(SEED_RANGE, args.episodes)
        except ValueError as err:
            raise ValueError(f"--episodes={args.episodes}: {err}") from None
        if args.showcase_seed is not None and args.showcase_seed not in seeds:
            raise ValueError(f"--showcase-seed={args.showcase_seed} is not in the suite "
                             f"{seeds[0]}..{seeds[-1]}")
        _check_env(args.env)
        specs = _validated_specs(args.env, args.policies, args.models_dir)
        if args.ray_address is None:
            backend, workers = "auto", 1 if args.workers == AUTO else args.workers
        else:
            num_cpus = None if args.workers == AUTO else args.workers
            started_ray = connect_ray(args.ray_address, num_cpus=num_cpus)
            backend = "ray"
            workers = _cluster_cpus() if args.workers == AUTO else args.workers
    except (ValueError, RayUnavailableError) as err:
        if started_ray:
            _shutdown_ray()
        return _error(str(err))
    try:
        ticker = _EpisodeProgress(len(specs) * len(seeds), args.quiet)
        try:
            results = run_comparison(args.env, specs, seeds, workers=workers, backend=backend,
                                     showcase_seed=args.showcase_seed, progress=ticker,
                                     command=_command(argv))
        finally:
            ticker.close()
    finally:
        if started_ray:
            _shutdown_ray()
    comparison, paths = write_report(args.out, results, with_results=True)
    _finish(comparison, paths, args.quiet)
    return 0


def _cluster_cpus() -> int:
    import ray

    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def _shutdown_ray() -> None:
    import ray

    ray.shutdown()


def _finish(comparison: dict, written: list[Path], quiet: bool) -> None:
    """The table, the files written, and the page's path on the last line."""
    if quiet:
        return
    sys.stdout.write(render_terminal_table(comparison))
    for path in written[:-1]:
        print(f"wrote {path}")
    print(f"report: {written[-1]}")

