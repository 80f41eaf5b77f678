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


# ------------------------------------------------------------------ the schema load_dataset and merge_demos check
@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Path:
    """Two episodes of the line policy, written by the project's writer."""
    env = gym.make("NaoReachBox-v0")
    try:
        data = record_episodes(env, JointSpaceLinePolicy(), [200_900, 200_901], env_id="NaoReachBox-v0",
                               policy_name="line")
    finally:
        env.close()
    assert data.n_episodes == 2 and len(data) >= 4
    return save_dataset(tmp_path_factory.mktemp("small") / "small.npz", data)


def _altered(source: Path, out: Path, arrays=None, metadata=None) -> Path:
    """``source`` rewritten with some arrays or metadata fields changed, bypassing save_dataset's check."""
    import json

    data = load_dataset(source)
    changed = {k: v.copy() for k, v in data.arrays.items()}
    for key, change in (arrays or {}).items():
        changed[key] = change(changed[key])
    np.savez(out, **changed, metadata=np.array(json.dumps({**data.metadata, **(metadata or {})})))
    return out


def _set(row, column, value):
    def change(a):
        a[(row, column) if a.ndim == 2 else row] = value
        return a
    return change


def _last_episode_plus(k):
    def change(a):
        a[a == a.max()] += k
        return a
    return change


BAD_FILES = {
    "observation 5 wide": ({"observation": lambda a: a[:, :5].copy(), "next_observation": lambda a: a[:, :5].copy()},
                           None, ["observation has shape", ", 5)", "17"]),
    "next_observation narrower": ({"next_observation": lambda a: a[:, :11].copy()}, None,
                                  ["next_observation has shape", ", 11)"]),
    "goal 2 wide": ({"desired_goal": lambda a: a[:, :2].copy()}, None, ["desired_goal has shape", ", 2)"]),
    "layout of another env": (None, {"env_kwargs": {"n_obstacles": 2}}, ["observation has shape", "23",
                                                                         "'n_obstacles': 2"]),
    "NaN observation": ({"observation": _set(3, 0, np.nan)}, None, ["observation holds NaN", "row 3", "nan"]),
    "infinite reward": ({"reward": _set(1, None, np.inf)}, None, ["reward holds NaN or infinity", "inf"]),
    "action outside [-1, 1]": ({"action": _set(2, 1, 1.5)}, None, ["action holds values outside [-1, 1]", "1.5"]),
    "episodes from 1": ({"episode": lambda a: a + 1}, None, ["episode is 1 at row 0"]),
    "negative episode": ({"episode": lambda a: a - 1}, None, ["episode is -1 at row 0"]),
    "a gap in the episodes": ({"episode": _last_episode_plus(1)}, None, ["episode is 2 at row", "after 0"]),
    "seeds a string": (None, {"seeds": "ab"}, ["seeds='ab'"]),
    "a seed not an integer": (None, {"seeds": [200_900, "x"]}, ["seeds hold ['x']"]),
    "a negative seed": (None, {"seeds": [200_900, -1]}, ["seeds hold [-1]"]),
    "a seed short": (None, {"seeds": [200_900]}, ["seeds has 1 entries for 2 episodes"]),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_load_dataset_names_the_file_field_and_value_of_a_bad_dataset(small, tmp_path, case):
    arrays, metadata, fragments = BAD_FILES[case]
    bad = _altered(small, tmp_path / "bad.npz", arrays, metadata)
    with pytest.raises(ValueError) as err:
        load_dataset(bad)
    message = str(err.value)
    assert message.startswith(str(bad)), message
    for fragment in fragments:
        assert fragment in message, message


@pytest.mark.parametrize("case", ["seeds a string", "NaN observation", "observation 5 wide"])
def test_merge_demos_refuses_a_bad_input_and_writes_nothing(small, tmp_path, capsys, case):
    arrays, metadata, fragments = BAD_FILES[case]
    other = _altered(small, tmp_path / "other.npz", arrays, {"seeds": [300, 301], **(metadata or {})})
    out = tmp_path / "merged.npz"
    with pytest.raises(SystemExit) as exit_:
        _script("merge_demos").main(["--out", str(out), str(small), str(other), "--quiet"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"inputs={other}" in err[0] and all(f in err[0] for f in fragments), err
    assert not out.exists() and not list(tmp_path.glob(".merged.npz.*"))


class _Overshoot:
    """A policy asking for twice the speed the env allows (the env clips it)."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.array([2.0, -2.0, 0.5, 0.0], dtype=np.float32), state


def test_every_dataset_the_writer_writes_loads(tmp_path):
    env = gym.make("NaoReachBox-v0")
    try:
        empty = record_episodes(env, JointSpaceLinePolicy(), [], env_id="NaoReachBox-v0")
        over = record_episodes(env, _Overshoot(), [200_950], env_id="NaoReachBox-v0")
        labelled = record_episodes(env, _Overshoot(), [200_951], env_id="NaoReachBox-v0", action_noise_std=0.1)
    finally:
        env.close()
    back = load_dataset(save_dataset(tmp_path / "empty.npz", empty))
    assert len(back) == 0 and back.arrays["observation"].shape == (0, 17) and back.arrays["action"].shape == (0, 4)
    # The action recorded is the one the env applied, clipped to [-1, 1]; the expert's own stays the label.
    np.testing.assert_array_equal(load_dataset(save_dataset(tmp_path / "over.npz", over)).arrays["action"][0],
                                  [1.0, -1.0, 0.5, 0.0])
    loaded = load_dataset(save_dataset(tmp_path / "labelled.npz", labelled))
    assert np.abs(loaded.arrays["action"]).max() <= 1.0 and loaded.arrays["expert_action"].max() == 2.0
    # The writer refuses a dataset that would not load, and writes nothing.
    from nao_reach_env.dataset import TransitionDataset

    bad = TransitionDataset(over.arrays, {**over.metadata, "seeds": "ab"})
    with pytest.raises(ValueError, match="not writing .*bad.npz: metadata seeds='ab'"):
        save_dataset(tmp_path / "bad.npz", bad)
    assert not (tmp_path / "bad.npz").exists()


@pytest.mark.parametrize("seeds,fragment", [([350_000, 350_001], "agent_eval range [300000, 400000), e.g. [350000"),
                                            ([200_000, 300_007], "e.g. [300007]"),
                                            ([1_000_005], "comparison range [1000000, 1100000)")])
def test_demos_are_not_recorded_on_evaluation_seeds(seeds, fragment):
    spec, = resolve_policies(["line"])
    with pytest.raises(ValueError) as err:
        record_demos("NaoReachBox-v0", spec, seeds)
    assert "seeds include evaluation seeds" in str(err.value) and fragment in str(err.value), str(err.value)
