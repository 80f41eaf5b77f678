#!/usr/bin/env python
"""Export a training run's agent, its last model or its best one, as a Zoo run directory.

    python scripts/export_agent.py RUN_DIR --out models/ALGO/NaoReachBox-v0_N [--name NAME] [--best]
                                   [--episodes 200] [--quiet]

DEST gets the RL Zoo's layout (``agents.zoo``): ``rl_zoo3.enjoy --exp-id N``, plain SB3 and
``agents.load_agent`` load it, and the comparison finds it under ``models/`` by NAME. The agent is
loaded first (a damaged model or normalisation file stops the export with nothing written), then
copied to a temporary directory beside DEST and renamed into place. An existing DEST must be an
earlier export (``<env>.zip``, ``<env>/`` and the files the exporter puts beside them) or empty,
and is then replaced; any other existing directory, and a DEST inside RUN_DIR or holding it, is
refused before any work. With ``--best`` the run's best model (chosen by the periodic evaluations,
on their own seeds) is evaluated on the final seeds first, and that evaluation becomes its
``final_evaluation``. RUN_DIR may also be a Zoo run directory (``python -m rl_zoo3.train``'s): its
final model, evaluated on the final seeds first when it has no final evaluation of this project's.
"""

from __future__ import annotations

import sys
from pathlib import Path

from nao_reach_env.cli import (Parser, add_out, add_quiet, check_output_path, echo, existing_dir, make_parser,
                               positive_int)  # first: registers the envs, PyBullet's banner off stdout

from agents.artifacts import export_agent, load_agent  # noqa: E402
from agents.cli import MAX_FINAL_EPISODES, evaluate_on_final_seeds  # noqa: E402


def _check_out(parser: Parser, out: Path, runs: list[Path]) -> None:
    """Exit with status 2 unless writing ``out`` loses nothing: it is neither inside a run of ``runs`` nor
    holds one, and, if it exists, it is an earlier export (``agents.zoo.check_export_dest``)."""
    from agents.zoo import check_export_dest

    target = out.resolve()
    sources = [(run, run.resolve()) for run in runs]
    for run, source in sources:
        if target == source:
            parser.error(f"--out={out} is the run's own directory (run={run})")
    for run, source in sources:
        if source in target.parents:
            parser.error(f"--out={out} is inside the run (run={run})")
        if target in source.parents:
            parser.error(f"--out={out} holds the run (run={run}); it would be replaced")
    try:
        check_export_dest(out, "--out")
    except ValueError as err:
        parser.error(str(err))


def main(argv: list[str] | None = None) -> int:
    """Export one agent; exit status 2 and one line on bad input."""
    parser = make_parser(__doc__.splitlines()[0], Path(__file__).name)
    parser.add_argument("run", type=existing_dir, help="a scripts/train.py run, or a Zoo run directory")
    add_out(parser, None, "Zoo run directory to write (for instance models/sac/NaoReachBox-v0_3); replaced if "
                          "it is an earlier export (any other existing directory is refused)", required=True)
    parser.add_argument("--name", help="the agent's name in the comparison (default: the --out directory's name)")
    parser.add_argument("--best", action="store_true", help="export the best periodic evaluation's model")
    parser.add_argument("--episodes", type=positive_int, default=200,
                        help=f"final-seed episodes to evaluate it on (--best, or a Zoo run; at most "
                             f"{MAX_FINAL_EPISODES})")
    add_quiet(parser)
    args = parser.parse_args(argv)
    if args.name is not None and (not args.name or "/" in args.name):
        parser.error(f"--name={args.name!r} must be a non-empty name without '/'")
    if args.episodes > MAX_FINAL_EPISODES:
        parser.error(f"--episodes={args.episodes} must be at most {MAX_FINAL_EPISODES}")
    check_output_path(parser, args.out, directory=True)
    from agents.zoo import find_zoo_run

    zoo = find_zoo_run(args.run)
    _check_out(parser, args.out, [args.run] + ([zoo.run_dir] if zoo is not None else []))
    if zoo is not None and args.best:
        parser.error(f"--best: run={args.run} is a Zoo run; only its final model is exported")
    source = args.run / "best" if args.best else args.run
    try:
        agent = load_agent(source)  # checks that the model (and normalisation) open and load
    except (FileNotFoundError, ValueError) as err:
        parser.error(f"run={args.run}: {err}")
    # A Zoo run without this project's metadata has no final evaluation yet: it gets one, as --best does.
    evaluate = args.best or (zoo is not None and "final_evaluation" not in agent.metadata)
    missing = [k for k in ("total_timesteps", "final_evaluation") if k not in agent.metadata]
    if missing and not evaluate:
        parser.error(f"run={args.run}: {source / 'metadata.json'} has no {', '.join(missing)} (a run still going?)")
    final = None
    if evaluate:
        final = evaluate_on_final_seeds(parser, agent, args.episodes, args.quiet)
    try:
        dest = export_agent(args.run, args.out, best=args.best, final_evaluation=final, name=args.name)
    except (FileNotFoundError, ValueError) as err:
        parser.error(f"run={args.run}: {err}")
    meta = load_agent(dest).metadata
    ev = meta["final_evaluation"]
    echo(args.quiet)(f"wrote {dest}: {meta['total_timesteps']} steps, success {ev['success_rate']:.1%}, "
                     f"collisions {ev['collision_rate']:.1%} on {ev['episodes']} final seeds")
    return 0


if __name__ == "__main__":
    sys.exit(main())
