#!/usr/bin/env python
"""Train an SB3 agent on NaoReach, with periodic evaluation on held-apart seeds and checkpoints.

    python scripts/train.py --algo sac --timesteps N --seed S --out DIR [--env ID] [--demos PATH]
                            [--bc-epochs E] [--demo-fraction F] [--dagger-rounds R --dagger-episodes N] [--resume]
                            [--conf-file FILE] [--quiet]

Every argument is checked (the hyperparameter file read, with the Zoo's features it supports and
a clear error for the others, its bounded settings such as gamma in range, the model built from
it; the demonstrations loaded and checked against the env the run trains on, and refused if
recorded on evaluation seeds; the checkpoint to resume from found) before DIR is created or changed. The run logs SB3's EvalCallback tags to TensorBoard, and a
resumed run continues the same TensorBoard run (see agents.training). Progress goes to stderr: a bar on a
terminal, else a line every --progress-interval seconds (steps done, elapsed time, rate).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from nao_reach_env.cli import (add_out, add_quiet, check_output_path, echo, env_id, existing_file, make_parser,
                               non_negative_int, positive_float, positive_int)

from agents.artifacts import ALGORITHMS  # noqa: E402  (after nao_reach_env: PyBullet's banner off stdout)
from agents.training import TrainConfig, TrainConfigError, train  # noqa: E402
from nao_reach_compare.policies import BUILTIN_POLICIES  # noqa: E402

# The command-line flag of each TrainConfig field, for error messages.
_FLAGS = {"algo": "--algo", "out": "--out", "env_id": "--env", "timesteps": "--timesteps", "seed": "--seed",
          "hyperparams_file": "--conf-file", "n_envs": "--n-envs", "demos": "--demos", "bc_epochs": "--bc-epochs",
          "critic_warmup_steps": "--critic-warmup", "demo_fraction": "--demo-fraction",
          "dagger_rounds": "--dagger-rounds", "dagger_episodes": "--dagger-episodes", "dagger_workers": "--dagger-workers",
          "dagger_expert": "--dagger-expert",
          "eval_every": "--eval-every", "eval_episodes": "--eval-episodes",
          "final_eval_episodes": "--final-eval-episodes", "checkpoint_every": "--checkpoint-every",
          "resume": "--resume", "progress_interval_s": "--progress-interval"}


def main(argv: list[str] | None = None) -> int:
    """Train one agent from the command line; exit status 2 and one line on bad input."""
    parser = make_parser(__doc__.splitlines()[0], Path(__file__).name)
    parser.add_argument("--algo", required=True, choices=ALGORITHMS, help="algorithm")
    add_out(parser, None, "output directory (created after every argument is checked)", required=True)
    parser.add_argument("--env", type=env_id, default="NaoReachBox-v0", help="env id")
    parser.add_argument("--timesteps", type=positive_int, help="environment steps (default: the hyperparameter file's)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="training seed, below 100,000")
    parser.add_argument("--conf-file", type=existing_file,
                        help="hyperparameters in the Zoo's YAML format, lin_ schedules, callbacks and wrapper lists "
                             "included; a setting it does not support is refused (default: "
                             "agents/hyperparams/<algo>.yml)")
    parser.add_argument("--n-envs", type=positive_int, help="parallel envs (default: the hyperparameter file's)")
    parser.add_argument("--demos", type=existing_file, help="expert demonstrations (.npz) for behaviour cloning")
    parser.add_argument("--all-demos", action="store_true", help="clone unsuccessful demo episodes too (with --demos)")
    parser.add_argument("--bc-epochs", type=non_negative_int, default=30, help="behaviour-cloning epochs")
    parser.add_argument("--critic-warmup", type=non_negative_int, default=2000,
                        help="critic gradient steps on the demos before RL (off-policy)")
    parser.add_argument("--demo-fraction", type=positive_float,
                        help="keep the demos in a buffer of their own and draw this share of every batch from it "
                             "(RLPD's 0.5; off-policy, with --demos; default: one buffer for all)")
    parser.add_argument("--dagger-rounds", type=non_negative_int, default=0,
                        help="DAgger rounds after the cloning (with --demos): the learner drives, the SCP policy "
                             "labels its states, the actor is fitted again on all labels")
    parser.add_argument("--dagger-episodes", type=positive_int, default=100, help="the learner's episodes per DAgger round")
    parser.add_argument("--dagger-workers", type=positive_int, default=1, help="processes for the DAgger episodes")
    parser.add_argument("--dagger-expert", default="scp", choices=sorted(BUILTIN_POLICIES),
                        help="the built-in policy that labels the DAgger states")
    parser.add_argument("--eval-every", type=positive_int, default=10_000, help="environment steps between evaluations")
    parser.add_argument("--eval-episodes", type=positive_int, default=50, help="episodes per periodic evaluation")
    parser.add_argument("--final-eval-episodes", type=positive_int, default=200,
                        help="episodes of the final evaluation")
    parser.add_argument("--checkpoint-every", type=positive_int, default=50_000,
                        help="environment steps between checkpoints")
    parser.add_argument("--resume", action="store_true", help="continue from the latest checkpoint in --out")
    parser.add_argument("--progress-interval", type=positive_float, default=30.0,
                        help="seconds between progress lines when stderr is not a terminal")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bar or lines (the result is still printed; --quiet silences both)")
    add_quiet(parser)
    args = parser.parse_args(argv)
    if args.all_demos and args.demos is None:
        parser.error("--all-demos=True needs --demos")
    check_output_path(parser, args.out, directory=True)
    say = echo(args.quiet)
    config = TrainConfig(
        algo=args.algo, out=args.out, env_id=args.env, timesteps=args.timesteps, seed=args.seed,
        hyperparams_file=args.conf_file, n_envs=args.n_envs, demos=args.demos,
        demos_successful_only=not args.all_demos, bc_epochs=args.bc_epochs,
        critic_warmup_steps=args.critic_warmup, demo_fraction=args.demo_fraction, dagger_rounds=args.dagger_rounds,
        dagger_episodes=args.dagger_episodes, dagger_workers=args.dagger_workers,
        dagger_expert=args.dagger_expert, eval_every=args.eval_every, eval_episodes=args.eval_episodes,
        final_eval_episodes=args.final_eval_episodes, checkpoint_every=args.checkpoint_every,
        resume=args.resume, progress=not (args.quiet or args.no_progress), progress_interval_s=args.progress_interval)
    try:
        out = train(config)
    except TrainConfigError as err:
        message = str(err)
        if message.startswith(f"{err.field}=") or message.startswith(f"{err.field}:"):
            message = _FLAGS.get(err.field, "--" + err.field.replace("_", "-")) + message[len(err.field):]
        parser.error(message)
    meta = json.loads((Path(out) / "metadata.json").read_text())
    final = meta["final_evaluation"]
    say(f"saved {out / 'model.zip'}: {meta['total_timesteps']} steps in {meta['wall_time_s']:.0f} s; "
        f"final evaluation on {final['episodes']} episodes: success {final['success_rate']:.1%}, "
        f"collisions {final['collision_rate']:.1%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
