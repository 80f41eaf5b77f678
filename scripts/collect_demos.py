#!/usr/bin/env python
"""Record SCP-policy episodes as expert demonstrations (the .npz schema of nao_reach_env.dataset).

    python scripts/collect_demos.py --episodes N --out PATH.npz [--env ID] [--seed-start S] [--action-noise STD]

Shards recorded in parallel on disjoint seeds are joined by scripts/merge_demos.py.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import gymnasium as gym

import nao_reach_env  # noqa: F401
from nao_reach_env.dataset import record_episodes, save_dataset
from nao_reach_env.seeds import SEED_STARTS
from scp_baseline import SCPPolicy

# Demonstration seeds, apart from every evaluation suite (nao_reach_env.seeds).
DEFAULT_SEED_START = SEED_STARTS["demos"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, required=True, help="number of episodes")
    parser.add_argument("--out", type=Path, required=True, help="output .npz file")
    parser.add_argument("--env", default="NaoReachBox-v0", help="env id")
    parser.add_argument("--seed-start", type=int, default=DEFAULT_SEED_START, help="first scenario seed")
    parser.add_argument("--action-noise", type=float, default=0.0,
                        help="standard deviation of Gaussian noise added to the actions taken (the expert's "
                             "own actions are recorded as expert_action)")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes={args.episodes} must be at least 1")
    if not (args.action_noise >= 0 and args.action_noise < float("inf")):
        parser.error(f"--action-noise={args.action_noise} must be a non-negative number")
    if args.env not in gym.registry:
        parser.error(f"--env={args.env!r} is not a registered env id")
    env = gym.make(args.env)
    policy = SCPPolicy(env)
    data = record_episodes(env, policy, range(args.seed_start, args.seed_start + args.episodes),
                           env_id=args.env, policy_name="scp_baseline.SCPPolicy (default config)",
                           action_noise_std=args.action_noise)
    env.close()
    save_dataset(args.out, data)
    successes = int(data.arrays["is_success"].sum())
    print(f"wrote {args.out}: {len(data)} transitions, {data.n_episodes} episodes, {successes} successful")
    return 0


if __name__ == "__main__":
    sys.exit(main())
