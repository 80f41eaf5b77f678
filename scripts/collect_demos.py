#!/usr/bin/env python
"""Record a policy's episodes (the SCP policy by default) as expert demonstrations (nao_reach_env.dataset's .npz).

    python scripts/collect_demos.py --episodes N --out PATH.npz [--policy scp] [--env ID] [--seed-start S]
                                    [--action-noise STD] [--workers W | --ray-address ADDR]
                                    [--minari DATASET_ID [--minari-path DIR]] [--quiet]

Episodes run on the comparison's backends (``agents.demos``): serial, ``--workers W`` spawned
processes, or Ray actors with ``--ray-address``; the dataset is the same, array for array, on
each. Progress goes to stderr. ``--minari`` also writes the demonstrations as a Minari dataset
(``pip install 'minari[hdf5]>=0.5,<0.6'``). Shards recorded apart on disjoint seeds are joined
by scripts/merge_demos.py.
"""

from __future__ import annotations

import sys
from pathlib import Path

from nao_reach_env.cli import (add_out, add_quiet, check_output_path, echo, env_id, make_parser, non_negative_float,
                               non_negative_int, positive_int, progress)  # first: PyBullet's banner off stdout

from nao_reach_env.seeds import SEED_STARTS  # noqa: E402

# Demonstration seeds, apart from every evaluation suite (nao_reach_env.seeds).
DEFAULT_SEED_START = SEED_STARTS["demos"]
# The shipped agents, by name, as in the comparison.
MODELS_DIR = Path(__file__).resolve().parents[1] / "models"


def main(argv: list[str] | None = None) -> int:
    """Record the demonstrations; exit status 2 and one line on bad input."""
    parser = make_parser(__doc__.splitlines()[0], Path(__file__).name)
    parser.add_argument("--episodes", type=positive_int, required=True, help="number of episodes")
    add_out(parser, None, "output .npz file", required=True)
    parser.add_argument("--policy", default="scp",
                        help="the expert: a comparison policy (scp, scp_paper, line, an agent directory or "
                             "module:attribute)")
    parser.add_argument("--env", type=env_id, default="NaoReachBox-v0", help="env id")
    parser.add_argument("--seed-start", type=non_negative_int, default=DEFAULT_SEED_START, help="first scenario seed")
    parser.add_argument("--action-noise", type=non_negative_float, default=0.0,
                        help="standard deviation of Gaussian noise added to the actions taken (the expert's "
                             "own actions are recorded as expert_action)")
    parser.add_argument("--workers", type=positive_int, default=1,
                        help="worker processes (or Ray actors with --ray-address); 1: this process")
    parser.add_argument("--ray-address", help="run on Ray: 'auto', host:port, ray://host:port, or 'local' to start one")
    parser.add_argument("--minari", metavar="DATASET_ID", help="also write a Minari dataset of this id "
                                                               "(namespace/name-v<N>)")
    parser.add_argument("--minari-path", type=Path, metavar="DIR",
                        help="Minari's datasets folder (default: MINARI_DATASETS_PATH or ~/.minari/datasets)")
    add_quiet(parser)
    args = parser.parse_args(argv)
    check_output_path(parser, args.out)
    if args.minari_path is not None and args.minari is None:
        parser.error(f"--minari-path={args.minari_path} needs --minari")
    if args.minari is not None:
        from nao_reach_env.dataset import minari_dataset_dir

        try:
            import minari  # noqa: F401
        except ImportError:
            parser.error(f"--minari={args.minari} needs minari: pip install 'minari[hdf5]>=0.5,<0.6'")
        try:
            target = minari_dataset_dir(args.minari, args.minari_path)
        except ValueError as err:
            parser.error(f"--minari={args.minari}: {err}")
        if target.exists():
            parser.error(f"--minari={args.minari}: {target} exists already")
        check_output_path(parser, target, "--minari-path", directory=True)
    from nao_reach_compare.policies import resolve_policies, validate_agents

    try:
        spec, = resolve_policies([args.policy], MODELS_DIR)
        if spec.kind == "agent":
            import gymnasium as gym

            env = gym.make(args.env)
            try:
                spec, = validate_agents([spec], env)
            finally:
                env.close()
    except ValueError as err:
        parser.error(f"--policy={args.policy}: {err}")
    from agents.demos import check_not_evaluation_seeds

    try:
        check_not_evaluation_seeds(range(args.seed_start, args.seed_start + args.episodes), "the episodes' seeds")
    except ValueError as err:
        parser.error(f"--seed-start={args.seed_start}: {err}")
    backend, started_ray = "auto", False
    if args.ray_address is not None:
        from nao_reach_compare.runner import RayUnavailableError, connect_ray

        try:
            started_ray = connect_ray(args.ray_address, num_cpus=args.workers if args.ray_address == "local" else None)
        except RayUnavailableError as err:
            parser.error(str(err))
        backend = "ray"
    from agents.demos import record_demos
    from nao_reach_env.dataset import export_minari, save_dataset

    seeds = range(args.seed_start, args.seed_start + args.episodes)
    try:
        data = record_demos(args.env, spec, seeds, action_noise_std=args.action_noise, workers=args.workers,
                            backend=backend,
                            progress=lambda it: progress(it, total=args.episodes, desc="episodes", quiet=args.quiet))
    finally:
        if started_ray:
            import ray

            ray.shutdown()
    save_dataset(args.out, data)
    say = echo(args.quiet)
    successes = int(data.arrays["is_success"].sum())
    say(f"wrote {args.out}: {len(data)} transitions, {data.n_episodes} episodes, {successes} successful")
    if args.minari is not None:
        export_minari(data, args.minari, datasets_path=args.minari_path)
        say(f"wrote the Minari dataset {args.minari} in {minari_dataset_dir(args.minari, args.minari_path)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
