"""What the agent scripts share: the arguments that name an agent and its final-seed episodes, and loading it."""

from __future__ import annotations

import argparse
import sys

from .artifacts import LoadedAgent, load_agent

__all__ = ["agent_parser", "load_agent_from_args"]


def agent_parser(description: str, json_help: str) -> argparse.ArgumentParser:
    """A parser with ``agent``, ``--checkpoint``, ``--episodes`` (final-evaluation seeds) and ``--json``."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("agent", help="agent or training-run directory")
    parser.add_argument("--checkpoint", type=int, help="the run's checkpoint at this step count instead")
    parser.add_argument("--episodes", type=int, default=200, help="episodes (final-evaluation seeds)")
    parser.add_argument("--json", help=json_help)
    return parser


def load_agent_from_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> LoadedAgent | None:
    """The agent ``args`` name; ``None`` after printing why it cannot be loaded (``--episodes`` below 1 exits)."""
    if args.episodes < 1:
        parser.error(f"--episodes={args.episodes} must be at least 1")
    try:
        return load_agent(args.agent, checkpoint_steps=args.checkpoint)
    except (FileNotFoundError, ValueError) as err:
        print(f"{parser.prog}: error: {err}", file=sys.stderr)
        return None
