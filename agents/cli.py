"""What the agent scripts share: the arguments that name an agent and its final-seed episodes, and loading it."""

from __future__ import annotations

import argparse
from typing import Any

from nao_reach_env.cli import add_out, add_quiet, check_output_path, make_parser, positive_int
from nao_reach_env.seeds import RANGE_SIZE

from .artifacts import LoadedAgent, evaluation_env, load_agent
from .training import FINAL_EVAL_SEED_OFFSET

__all__ = ["agent_parser", "check_agent_args", "load_agent_from_args", "evaluation_env_from_args", "evaluate_on_final_seeds",
           "MAX_FINAL_EPISODES"]


# The final-evaluation seeds: what is left of the "agent_eval" range after FINAL_EVAL_SEED_OFFSET.
MAX_FINAL_EPISODES = RANGE_SIZE - FINAL_EVAL_SEED_OFFSET


def agent_parser(description: str, out_help: str, prog: str | None = None) -> argparse.ArgumentParser:
    """A parser with ``agent``, ``--checkpoint``, ``--episodes`` (final-evaluation seeds), ``--out`` and ``--quiet``."""
    parser = make_parser(description, prog)
    parser.add_argument("agent", help="agent directory: a shipped agent or another Zoo run directory, or a "
                                      "scripts/train.py run")
    parser.add_argument("--checkpoint", type=positive_int, metavar="STEPS",
                        help="the run's checkpoint at this step count instead of its final agent")
    parser.add_argument("--episodes", type=positive_int, default=200,
                        help=f"episodes, on the final-evaluation seeds (at most {MAX_FINAL_EPISODES})")
    add_out(parser, None, out_help + " (JSON; nothing is written without it)")
    add_quiet(parser)
    return parser


def check_agent_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Exit with status 2 on a bad ``--episodes`` or an unwritable ``--out`` (before any work)."""
    if args.episodes > MAX_FINAL_EPISODES:
        parser.error(f"--episodes={args.episodes} must be at most {MAX_FINAL_EPISODES} (the final-evaluation seeds)")
    check_output_path(parser, args.out)


def load_agent_from_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> LoadedAgent:
    """The agent ``args`` name, after `check_agent_args`; exits with status 2 and one line if it cannot be loaded."""
    check_agent_args(parser, args)
    try:
        return load_agent(args.agent, checkpoint_steps=args.checkpoint)
    except (FileNotFoundError, ValueError) as err:
        arg = "--checkpoint" if args.checkpoint is not None and "checkpoint_steps=" in str(err) else "agent"
        value = args.checkpoint if arg == "--checkpoint" else args.agent
        parser.error(f"{arg}={value}: {err}")


def evaluation_env_from_args(parser: argparse.ArgumentParser, agent: LoadedAgent) -> Any:
    """``evaluation_env(agent.metadata)``; exits with status 2 if the metadata names no usable env."""
    try:
        return evaluation_env(agent.metadata)
    except ValueError as err:
        parser.error(f"agent={agent.path}: {err}")



def evaluate_on_final_seeds(parser: argparse.ArgumentParser, agent: LoadedAgent, episodes: int,
                            quiet: bool = False) -> dict[str, Any]:
    """The agent's evaluation on the first ``episodes`` final seeds, with progress on stderr."""
    from nao_reach_env.cli import progress

    from .training import evaluate_policy_on_seeds, final_eval_seeds

    env = evaluation_env_from_args(parser, agent)
    try:
        return evaluate_policy_on_seeds(agent, env, final_eval_seeds(episodes),
                                        progress=lambda s: progress(s, desc="episodes", quiet=quiet))
    finally:
        env.close()
