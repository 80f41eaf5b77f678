#!/usr/bin/env python
"""Run the SCP policy on seeded scenarios and print a table of its results.

    python scripts/run_scp.py [--episodes N] [--env NaoReachMovingBox-v0] [--n-obstacles K] [--seed-start S]
                              [--planning-deadline SECONDS] [--out FILE.json] [--render]
                              [--video PATH.gif] [--quiet]

Besides the table, it prints (median, 95th percentile and largest) the first plans (each
episode's first decision), the slowest decision of each episode (the first plan's, or with
--planning-deadline the longest step) and the replans (decisions of stage ``replan``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from nao_reach_env.cli import (add_out, add_quiet, check_output_path, echo, env_id, make_parser, non_negative_int,
                               positive_float, positive_int, progress)  # first: registers the envs, PyBullet's banner off stdout

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from nao_reach_env.evaluation import run_episode, summarise  # noqa: E402
from nao_reach_env.fileio import atomic_write, atomic_write_json  # noqa: E402
from nao_reach_env.seeds import SEED_STARTS  # noqa: E402
from scp_baseline import SCPPolicy, SCPPolicyConfig  # noqa: E402
from scp_baseline.policy import override_config  # noqa: E402
from scp_baseline.benchmark import DecisionLog  # noqa: E402

# Scenario seeds of this script's default suite (apart from the seeds training uses).
DEFAULT_SEED_START = SEED_STARTS["scp_runs"]


def main(argv: list[str] | None = None) -> int:
    """Run the policy; exit status 2 and one line on bad input."""
    parser = make_parser(__doc__.splitlines()[0], Path(__file__).name)
    parser.add_argument("--episodes", type=positive_int, default=10, help="number of seeded episodes")
    parser.add_argument("--env", type=env_id, default="NaoReachBox-v0",
                        help="env id (NaoReachBox-v0 or NaoReachMovingBox-v0)")
    parser.add_argument("--n-obstacles", type=positive_int, default=None, metavar="K",
                        help="boxes per sampled scenario (NaoReachBox-v0's n_obstacles; default: the env's)")
    parser.add_argument("--seed-start", type=non_negative_int, default=DEFAULT_SEED_START, help="first scenario seed")
    parser.add_argument("--planning-deadline", type=positive_float, default=None, metavar="SECONDS",
                        help="SCPPolicyConfig.planning_deadline_s: bound each decision's first-plan search "
                             "and resume it at the next steps (default: none, untimed)")
    parser.add_argument("--planning-budget", type=positive_int, default=None, metavar="SOLVES",
                        help="SCPPolicyConfig.planning_budget_solves: the same bound in subproblem solves "
                             "(default: none)")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="an SCPPolicyConfig field, or one of its settings' (settings.trust_radius_rad=0.15, "
                             "replan_settings.solver=clarabel), for this run; repeatable")
    add_out(parser, None, "write the summary and every episode to this JSON file")
    parser.add_argument("--render", action="store_true", help="show the PyBullet GUI (needs a display)")
    parser.add_argument("--video", type=Path, help="save the first episode as an animated GIF")
    add_quiet(parser)
    args = parser.parse_args(argv)
    if args.render and args.video is not None:
        parser.error(f"--video={args.video} cannot be recorded with --render (the GUI renders no frames)")
    if args.render and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        parser.error("--render=True needs a display (DISPLAY is not set)")
    try:
        config = override_config(SCPPolicyConfig(planning_deadline_s=args.planning_deadline,
                                                 planning_budget_solves=args.planning_budget), args.set)
    except ValueError as err:
        parser.error(f"--set {err}")
    check_output_path(parser, args.out)
    check_output_path(parser, args.video, arg="--video")
    say = echo(args.quiet)

    render_mode = "human" if args.render else ("rgb_array" if args.video else None)
    kwargs = {} if args.n_obstacles is None else {"n_obstacles": args.n_obstacles}
    try:
        env = gym.make(args.env, render_mode=render_mode, **kwargs)
    except (TypeError, ValueError) as err:
        parser.error(f"--n-obstacles={args.n_obstacles} does not suit --env={args.env}: {err}")
    policy = DecisionLog(SCPPolicy(env, config))
    episodes = []
    seeds = range(args.seed_start, args.seed_start + args.episodes)
    try:
        for i, seed in enumerate(progress(seeds, desc="episodes", quiet=args.quiet)):
            metrics, frames = run_episode(env, policy, seed=seed,
                                          frame_every=1 if (args.video and i == 0) else 0)
            episodes.append(metrics)
            outcome = "success" if metrics.success else ("collision" if metrics.collision else "no success")
            say(f"seed {seed}: {outcome} in {metrics.steps} steps, final distance {metrics.final_distance_m:.3f} m")
            if frames:
                _write_gif(args.video, frames, fps=int(round(1.0 / env.unwrapped.control_dt_s)))
                say(f"wrote {args.video}")
    finally:
        env.close()
    summary = summarise(episodes)
    slowest = np.array([max(e.decision_ms) for e in episodes])
    summary["slowest_decision_ms"] = {"median": float(np.median(slowest)), "p95": float(np.percentile(slowest, 95)),
                                      "max": float(slowest.max())}
    summary.update(policy.timing())
    summary["first_plan_attempts"] = policy.attempt_table()
    summary["first_plan_between_knots"] = policy.between_knots(policy.policy.planner.settings.feasibility_tol_m)
    if not args.quiet:
        _print_table(args.env, summary)
        for key, what in (("first_plan_ms", "first plans"), ("slowest_decision_ms", "slowest decision of each episode"),
                          ("replan_ms", "replans")):
            s = summary[key]
            if s.get("count", 1):
                say(f"{what}: {s['median']:.1f} ms median, {s['p95']:.1f} ms p95, {s['max']:.0f} ms at most")
        _print_attempts(summary["first_plan_attempts"])
        cut = summary["first_plan_between_knots"]
        say(f"successful first-plan planner calls: {cut['successful_calls']}, {cut['cut_between_knots']} "
            f"of them into a box between knots (at most {cut['max_between_knots_m'] * 1e3:.2f} mm)")
    if args.out is not None:
        atomic_write_json(args.out, {"env": args.env, "n_obstacles": env.unwrapped.n_obstacles,
                                     "planning_deadline_s": args.planning_deadline,
                                     "planning_budget_solves": args.planning_budget, "config_overrides": args.set,
                                     "seeds": [e.seed for e in episodes], "summary": summary,
                                     "episodes": [e.__dict__ for e in episodes],
                                     "first_plan_attempts": [[r._asdict() for r in a] for a in policy.attempts]})
        say(f"wrote {args.out}")
    return 0


def _print_attempts(table: dict[str, dict]) -> None:
    """Where the first plans' time went: planner calls by tier and source of the guess."""
    if not table:
        return
    print(f"{'first-plan planner calls':28s} {'calls':>6s} {'taken':>6s} {'ms in all':>10s}")
    for key, row in sorted(table.items(), key=lambda kv: -kv[1]["ms"]):
        print(f"{key:28s} {row['calls']:6d} {row['taken']:6d} {row['ms']:10.0f}")


def _write_gif(path: Path, frames: list[np.ndarray], fps: int) -> None:
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    atomic_write(path, lambda tmp: images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                                                  duration=int(1000 / fps), loop=0))


def _print_table(env_id: str, s: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"SCP policy on {env_id}, {s['episodes']} episodes")
    for column in ("success", "collisions", "final distance", "hand path", "joint path", "decision ms (median / p95)"):
        table.add_column(column, justify="right")
    table.add_row(f"{s['success_rate']:.1%}", f"{s['collision_rate']:.1%}", f"{s['final_distance_m_mean']:.3f} m",
                  f"{s['hand_path_m_mean']:.3f} m", f"{s['joint_path_rad_mean']:.2f} rad",
                  f"{s['decision_ms_median']:.2f} / {s['decision_ms_p95']:.1f}")
    Console().print(table)


if __name__ == "__main__":
    sys.exit(main())
