#!/usr/bin/env python
"""Record SCP-policy episodes as expert demonstrations (the .npz schema of nao_reach_env.dataset).

    python scripts/collect_demos.py --episodes N --out PATH.npz [--env ID] [--seed-start S] [--action-noise STD]
                                    [--quiet]

Shards recorded in parallel on disjoint seeds are joined by scripts/merge_demos.py.
"""

from __future__ import annotations

import sys
from pathlib import Path

from nao_reach_env.cli import (add_out, add_quiet, check_output_path, echo, env_id, make_parser, non_negative_float,
                               non_negative_int, positive_int, progress)  # first: PyBullet's banner off stdout

import gymnasium as gym  # noqa: E402

from nao_reach_env.dataset import record_episodes, save_dataset  # noqa: E402
from nao_reach_env.seeds import SEED_STARTS  # noqa: E402
from scp_baseline import SCPPolicy  # noqa: E402

# Demonstration seeds, apart from every evaluation suite (nao_reach_env.seeds).
DEFAULT_SEED_START = SEED_STARTS["demos"]


def main(argv: list[str] | None = None) -> int:
    """Record the demonstrations; exit status 2 and one line on bad input."""
    parser = make_parser(__doc__.splitlines()[0], Path(__file__).name)
    parser.add_argument("--episodes", type=positive_int, required=True, help="number of episodes")
    add_out(parser, None, "output .npz file", required=True)
    parser.add_argument("--env", type=env_id, default="NaoReachBox-v0", help="env id")
    parser.add_argument("--seed-start", type=non_negative_int, default=DEFAULT_SEED_START, help="first scenario seed")
    parser.add_argument("--action-noise", type=non_negative_float, default=0.0,
                        help="standard deviation of Gaussian noise added to the actions taken (the expert's "
                             "own actions are recorded as expert_action)")
    add_quiet(parser)
    args = parser.parse_args(argv)
    check_output_path(parser, args.out)
    env = gym.make(args.env)
    try:
        policy = SCPPolicy(env)
        data = record_episodes(env, policy, range(args.seed_start, args.seed_start + args.episodes),
                               env_id=args.env, policy_name="scp_baseline.SCPPolicy (default config)",
                               action_noise_std=args.action_noise,
                               progress=lambda s: progress(s, desc="episodes", quiet=args.quiet))
    finally:
        env.close()
    save_dataset(args.out, data)
    successes = int(data.arrays["is_success"].sum())
    echo(args.quiet)(f"wrote {args.out}: {len(data)} transitions, {data.n_episodes} episodes, {successes} successful")
    return 0


if __name__ == "__main__":
    sys.exit(main())
