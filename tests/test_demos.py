"""Demonstrations at scale: the comparison's backends give the same dataset as serial recording; Minari export."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from conftest import import_script as _script

import nao_reach_env  # noqa: F401
from agents.demos import record_demos
from nao_reach_compare.policies import resolve_policies
from nao_reach_env.dataset import (export_minari, import_minari, load_dataset, minari_dataset_dir, record_episodes,
                                   save_dataset)
from nao_reach_env.reference_policies import JointSpaceLinePolicy

ROOT = Path(__file__).resolve().parent.parent
SEEDS = list(range(200_100, 200_106))


def _same(a, b) -> None:
    assert a.metadata == b.metadata
    assert sorted(a.arrays) == sorted(b.arrays)
    for key in a.arrays:
        np.testing.assert_array_equal(a.arrays[key], b.arrays[key], err_msg=key)


@pytest.fixture(scope="module")
def serial(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("demos") / "serial.npz"
    assert _script("collect_demos").main(["--episodes", str(len(SEEDS)), "--seed-start", str(SEEDS[0]),
                                          "--policy", "line", "--action-noise", "0.1", "--out", str(out),
                                          "--quiet"]) == 0
    return out


def test_serial_recording_is_record_episodes_over_the_seeds(serial):
    env = gym.make("NaoReachBox-v0")
    try:
        direct = record_episodes(env, JointSpaceLinePolicy(control_dt_s=env.unwrapped.control_dt_s), SEEDS,
                                 env_id="NaoReachBox-v0", policy_name="line", action_noise_std=0.1)
    finally:
        env.close()
    data = load_dataset(serial)
    _same(data, direct)
    assert data.n_episodes == len(SEEDS) and "expert_action" in data.arrays


def test_the_process_pool_with_2_workers_gives_the_serial_dataset(serial, tmp_path, capsys):
    out = tmp_path / "pool.npz"
    assert _script("collect_demos").main(["--episodes", str(len(SEEDS)), "--seed-start", str(SEEDS[0]),
                                          "--policy", "line", "--action-noise", "0.1", "--workers", "2",
                                          "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert f"episodes: {len(SEEDS)}/{len(SEEDS)} done" in captured.err  # progress on stderr
    assert f"wrote {out}" in captured.out
    _same(load_dataset(out), load_dataset(serial))


def test_ray_gives_the_serial_dataset(serial):
    import ray

    spec, = resolve_policies(["line"])
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        data = record_demos("NaoReachBox-v0", spec, SEEDS, action_noise_std=0.1, workers=2, backend="ray")
    finally:
        ray.shutdown()
    _same(data, load_dataset(serial))


def test_a_shipped_agent_records_as_the_expert_on_the_pool():
    spec, = resolve_policies(["ppo_box"], ROOT / "models")
    serial = record_demos("NaoReachBox-v0", spec, SEEDS[:2])
    pooled = record_demos("NaoReachBox-v0", spec, SEEDS[:2], workers=2)
    _same(serial, pooled)
    assert serial.metadata["policy"] == "ppo_box"


def test_bad_input_is_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "x.npz"
    for argv, fragment in [(["--policy", "nope"], "--policy=nope"), (["--minari", "no-version"], "--minari="),
                           (["--minari-path", str(tmp_path)], "needs --minari"),
                           (["--ray-address", "127.0.0.1:1"], "--ray-address")]:
        with pytest.raises(SystemExit) as exit_:
            _script("collect_demos").main(["--episodes", "2", "--out", str(out), *argv])
        assert exit_.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and fragment in err[0], err
    assert not out.exists()
    with pytest.raises(ValueError, match="seeds repeat"):
        record_demos("NaoReachBox-v0", resolve_policies(["line"])[0], [1, 1])
    with pytest.raises(ValueError, match="backend="):
        record_demos("NaoReachBox-v0", resolve_policies(["line"])[0], [1], backend="threads")


def test_minari_export_round_trip(serial, tmp_path, capsys):


    data = load_dataset(serial)
    root = tmp_path / "minari"
    md = export_minari(data, "naoreach/line-box-v0", datasets_path=root, author="test")
    assert md.total_episodes == data.n_episodes and md.total_steps == len(data)
    episode = next(md.iterate_episodes())
    first = data.arrays["episode"] == 0
    np.testing.assert_array_equal(episode.observations["observation"][:-1], data.arrays["observation"][first])
    np.testing.assert_array_equal(episode.actions, data.arrays["action"][first])
    assert episode.id == 0 and len(episode.observations["desired_goal"]) == first.sum() + 1
    env = md.recover_environment()
    assert env.spec.id == "NaoReachBox-v0"
    env.close()
    _same(import_minari("naoreach/line-box-v0", datasets_path=root), data)
    with pytest.raises(ValueError, match="exists already"):
        export_minari(data, "naoreach/line-box-v0", datasets_path=root)
    with pytest.raises(ValueError, match="namespace/name-v<N>"):
        minari_dataset_dir("line-box")
    # The script's --minari writes the same dataset beside the .npz.
    out = tmp_path / "demos.npz"
    assert _script("collect_demos").main(["--episodes", "2", "--seed-start", str(SEEDS[0]), "--policy", "line",
                                          "--out", str(out), "--minari", "naoreach/line-two-v0", "--minari-path",
                                          str(root), "--quiet"]) == 0
    _same(import_minari("naoreach/line-two-v0", datasets_path=root), load_dataset(out))
    with pytest.raises(SystemExit):
        _script("collect_demos").main(["--episodes", "2", "--out", str(tmp_path / "again.npz"), "--minari",
                                       "naoreach/line-two-v0", "--minari-path", str(root)])
    assert "exists already" in capsys.readouterr().err and not (tmp_path / "again.npz").exists()


def test_saved_shards_from_the_pool_still_merge(serial, tmp_path):
    from nao_reach_env.dataset import concatenate_datasets

    data = load_dataset(serial)
    spec, = resolve_policies(["line"])
    more = record_demos("NaoReachBox-v0", spec, [200_201, 200_202], action_noise_std=0.1, workers=2)
    merged = concatenate_datasets([data, more])
    assert merged.n_episodes == data.n_episodes + 2 and merged.metadata["seeds"] == SEEDS + [200_201, 200_202]
    save_dataset(tmp_path / "merged.npz", merged)
    _same(load_dataset(tmp_path / "merged.npz"), merged)
