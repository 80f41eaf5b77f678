"""Agents: short real training runs of each algorithm, resume, behaviour cloning, the Zoo, shipped models."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from conftest import import_script as _script

import nao_reach_env  # noqa: F401
from agents.artifacts import evaluation_env, export_agent, load_agent, read_metadata
from agents.bc import bc_pretrain, deterministic_actions
from agents.hyperparams import load_hyperparams, parse_zoo_value
from agents.training import FINAL_EVAL_SEED_OFFSET, TrainConfig, dagger_seeds, evaluate_policy_on_seeds, train
from nao_reach_env.dataset import load_dataset, record_episodes, save_dataset
from nao_reach_env.features import feature_size
from nao_reach_env.reference_policies import JointSpaceLinePolicy
from nao_reach_env.robot_spec import N_JOINTS
from nao_reach_env.seeds import seed_range

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT / "models"


# Small settings of every algorithm, in the Zoo's format, so each run takes seconds.
SMALL_YAML = """
NaoReachBox-v0: &off
  policy: 'MultiInputPolicy'
  buffer_size: 2000
  batch_size: 32
  learning_starts: 100
  gamma: 0.95
  normalize: "dict(norm_obs=True, norm_reward=False)"
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=2, copy_info_dict=True)"
  policy_kwargs: "dict(net_arch=[16, 16])"
NaoReachBoxSparse-v0: *off
"""
SMALL_TD3 = SMALL_YAML.replace("  normalize:", "  noise_type: 'normal'\n  noise_std: 0.2\n  normalize:")
SMALL_PPO = """
NaoReachBox-v0:
  policy: 'MultiInputPolicy'
  n_envs: 2
  n_steps: 64
  batch_size: 32
  n_epochs: 2
  normalize: true
  policy_kwargs: "dict(net_arch=[16, 16])"
"""


def _conf(tmp_path: Path, algo: str) -> Path:
    text = {"ppo": SMALL_PPO, "td3": SMALL_TD3}.get(algo, SMALL_YAML)
    path = tmp_path / f"{algo}.yml"
    path.write_text(text)
    return path


def _config(tmp_path: Path, algo: str, steps: int, **kw) -> TrainConfig:
    return TrainConfig(algo=algo, out=tmp_path / algo, timesteps=steps, seed=3,
                       hyperparams_file=_conf(tmp_path, algo), eval_every=kw.pop("eval_every", 100),
                       eval_episodes=2, final_eval_episodes=2, checkpoint_every=kw.pop("checkpoint_every", 10_000),
                       progress=False, command="test", **kw)


@pytest.fixture(scope="module")
def line_demos(tmp_path_factory) -> Path:
    """Eight episodes of the joint-space line policy (71 transitions: it collides early), as a demo file."""
    env = gym.make("NaoReachBox-v0")
    data = record_episodes(env, JointSpaceLinePolicy(), seed_range("demos", 8, offset=90_000),
                           env_id="NaoReachBox-v0", policy_name="line")
    path = tmp_path_factory.mktemp("demos") / "line.npz"
    save_dataset(path, data)
    env.close()
    return path


@pytest.mark.parametrize("algo,env_id", [("ppo", "NaoReachBox-v0"), ("sac", "NaoReachBox-v0"),
                                         ("td3", "NaoReachBox-v0"), ("tqc", "NaoReachBox-v0"),
                                         ("crossq", "NaoReachBox-v0"), ("sac", "NaoReachBoxSparse-v0")])
def test_short_training_saves_reloads_and_predicts(tmp_path, algo, env_id):
    config = _config(tmp_path, algo, 256 if algo == "ppo" else 200, env_id=env_id)
    out = train(config)
    meta = read_metadata(out)
    assert meta["algo"] == algo and meta["env_id"] == env_id
    assert meta["total_timesteps"] >= 200 and meta["wall_time_s"] > 0
    assert meta["final_evaluation"]["episodes"] == 2
    assert meta["final_evaluation"]["seeds"] == seed_range("agent_eval", 2, FINAL_EVAL_SEED_OFFSET)
    assert len(meta["git_revision"]) >= 7 and meta["packages"]["stable_baselines3"]
    assert meta["normalize"] is True and (out / "vecnormalize.pkl").is_file()
    if algo != "ppo":
        assert meta["hyperparams"]["replay_buffer_class"] == "HerReplayBuffer"
    evaluations = json.loads((out / "evaluations.json").read_text())
    assert [r["timesteps"] for r in evaluations] == sorted(r["timesteps"] for r in evaluations)
    assert (out / "best" / "model.zip").is_file() and (out / "logs" / "progress.csv").is_file()

    agent = load_agent(out)
    env = gym.make(env_id)
    obs, _ = env.reset(seed=5)
    action, _ = agent.predict(obs, deterministic=True)
    assert action.shape == (4,) and np.all(np.abs(action) <= 1.0)
    # The loaded agent is the trained one: it reproduces the final evaluation episode by episode.
    again = evaluate_policy_on_seeds(agent, env, meta["final_evaluation"]["seeds"])
    _same_episodes(again["per_episode"], meta["final_evaluation"]["per_episode"])
    # Batched observations (a VecEnv's) work too.
    batch = {k: np.stack([v, v]) for k, v in obs.items()}
    actions, _ = agent.predict(batch, deterministic=True)
    assert actions.shape == (2, 4)
    np.testing.assert_allclose(actions[0], action, atol=1e-6)
    env.close()


def test_resume_continues_the_step_count(tmp_path):
    config = _config(tmp_path, "sac", 200, checkpoint_every=100)
    train(config)
    first = json.loads((config.out / "evaluations.json").read_text())
    assert (config.out / "checkpoints" / "rl_model_200_steps.zip").is_file()
    assert (config.out / "checkpoints" / "rl_model_replay_buffer_200_steps.pkl").is_file()
    assert not (config.out / "checkpoints" / "rl_model_replay_buffer_100_steps.pkl").exists()  # pruned
    assert (config.out / "checkpoints" / "rl_model_100_steps.zip").is_file()
    assert (config.out / "checkpoints" / "rl_model_vecnormalize_200_steps.pkl").is_file()
    assert not list((config.out / "checkpoints").glob(".*.tmp"))  # written to temporary names, renamed
    resumed = _config(tmp_path, "sac", 400, checkpoint_every=100, resume=True)
    train(resumed)
    meta = read_metadata(config.out)
    assert meta["total_timesteps"] == 400
    assert (config.out / "checkpoints" / "rl_model_400_steps.zip").is_file()
    rows = json.loads((config.out / "evaluations.json").read_text())
    assert [r["timesteps"] for r in rows[:len(first)]] == [r["timesteps"] for r in first]
    saved = json.loads((config.out / "checkpoints" / "train_state_200_steps.json").read_text())
    assert rows[-1]["timesteps"] == 400 and rows[-1]["wall_time_s"] > saved["wall_time_s"] > 0
    # The resumed run logs to the same TensorBoard run (one directory), its CSV to a file of its own.
    assert (config.out / "logs" / "progress_resumed_at_200.csv").is_file()
    assert (config.out / "logs" / "progress.csv").is_file()
    assert len(list((config.out / "logs").glob("events.out.tfevents.*"))) == 2
    # Only the newest checkpoint keeps its replay buffer.
    assert [p.name for p in (config.out / "checkpoints").glob("rl_model_replay_buffer_*")] == [
        "rl_model_replay_buffer_400_steps.pkl"]
    # Wall time carries on from the checkpoint: every later evaluation is stamped after it.
    assert all(r["wall_time_s"] >= saved["wall_time_s"] for r in rows[len(first):])
    model = load_agent(config.out).model
    assert model.num_timesteps == 400
    # A checkpoint loads as an agent too, and the evaluation script takes it.
    early = load_agent(config.out, checkpoint_steps=200)
    assert early.model.num_timesteps == 200 and early.metadata["checkpoint_steps"] == 200
    with pytest.raises(FileNotFoundError, match=r"checkpoint_steps=150: .*checkpoints at \[100, 200, 300, 400\]"):
        load_agent(config.out, checkpoint_steps=150)
    evaluate_agent = _script("evaluate_agent")
    out_json = tmp_path / "eval.json"
    assert evaluate_agent.main([str(config.out), "--checkpoint", "200", "--episodes", "2", "--out", str(out_json)]) == 0
    report = json.loads(out_json.read_text())
    assert report["timesteps"] == 200 and report["seeds"] == seed_range("agent_eval", 2, FINAL_EVAL_SEED_OFFSET)
    with pytest.raises(SystemExit, match="2"):
        evaluate_agent.main([str(config.out), "--checkpoint", "150"])
    # A run still going has no final metadata: its checkpoints load with the best model's.
    (config.out / "metadata.json").rename(tmp_path / "final_metadata.json")
    running = load_agent(config.out, checkpoint_steps=300)
    assert running.model.num_timesteps == 300 and running.metadata["checkpoint_steps"] == 300
    assert running.metadata["env_id"] == meta["env_id"] and "final_evaluation" not in running.metadata
    with pytest.raises(FileNotFoundError, match="no metadata.json"):
        load_agent(config.out)
    diagnose_agent = _script("diagnose_agent")
    diag_json = tmp_path / "diag.json"
    assert diagnose_agent.main([str(config.out), "--checkpoint", "300", "--episodes", "3", "--out", str(diag_json)]) == 0
    diag = json.loads(diag_json.read_text())
    assert diag["episodes"] == 3 and 1 <= diag["failures"] == len(diag["per_failure"])  # 300 steps: no expert yet
    assert all(f["entropy_nats"] is not None for f in diag["per_failure"])  # SAC: the entropy is estimated
    with pytest.raises(SystemExit, match="2"):
        diagnose_agent.main([str(config.out), "--checkpoint", "150"])


def test_resume_without_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="no checkpoint"):
        train(_config(tmp_path, "sac", 200, resume=True))


@pytest.mark.parametrize("field,value,message", [("algo", "dqn", "algo='dqn'"), ("env_id", "Nope-v0", "Nope-v0"),
                                                 ("timesteps", 0, "timesteps=0"), ("seed", 300_000, "seed=300000")])
def test_bad_config_names_the_field(tmp_path, field, value, message):
    config = _config(tmp_path, "sac", 200)
    setattr(config, field, value)
    with pytest.raises(ValueError, match=message):
        train(config)
    assert not (tmp_path / "sac").exists()  # checked before the output directory is created


def test_zoo_strings_parse_without_eval():
    assert parse_zoo_value("policy_kwargs", "dict(net_arch=[64, 64], n_critics=2)") == {
        "net_arch": [64, 64], "n_critics": 2}
    # The Zoo's own files write normalize as a dict literal too.
    assert parse_zoo_value("normalize", "{'norm_obs': True, 'norm_reward': False}") == {
        "norm_obs": True, "norm_reward": False}
    with pytest.raises(ValueError, match="policy_kwargs"):
        parse_zoo_value("policy_kwargs", "dict(net_arch=__import__('os').getcwd())")
    params = load_hyperparams("sac", "NaoReachBox-v0")
    assert params.model["replay_buffer_class"] == "HerReplayBuffer"
    assert params.run["n_timesteps"] == 300_000


def test_bc_lowers_the_loss_and_matches_the_expert(tmp_path, line_demos):
    from stable_baselines3 import SAC

    data = load_dataset(line_demos)
    env = gym.make("NaoReachBox-v0")
    model = SAC("MultiInputPolicy", env, policy_kwargs={"net_arch": [64, 64]}, seed=0, device="cpu")
    obs, actions = data.observations(), data.arrays["action"]
    before = np.abs(deterministic_actions(model, obs) - actions).mean()
    losses = bc_pretrain(model, obs, actions, epochs=150, batch_size=64, learning_rate=3e-3)
    after = np.abs(deterministic_actions(model, obs) - actions).mean()
    assert losses[-1] < 0.2 * losses[0]
    assert after < 0.1 < before
    env.close()


@pytest.mark.parametrize("algo", ["sac", "crossq"])
def test_training_from_demos_fills_the_buffer(tmp_path, line_demos, algo):
    config = _config(tmp_path, algo, 150, demos=line_demos, demos_successful_only=False, bc_epochs=40,
                     critic_warmup_steps=20)
    out = train(config)
    demos = read_metadata(out)["demos"]
    n = len(load_dataset(line_demos))
    assert demos["transitions"] == n and demos["buffer_transitions"] == n
    # The recorded losses are the deterministic action's mean squared error, while BC maximises the
    # actions' likelihood: over the first few epochs the error can rise, so 40 epochs are run.
    assert demos["bc_loss_last"] < 0.95 * demos["bc_loss_first"]


def test_training_behind_the_feature_wrapper_acts_on_raw_observations(tmp_path, line_demos):
    """env_wrapper in the YAML: the model sees the arm features, the saved agent takes raw observations."""
    conf = tmp_path / "feat.yml"
    conf.write_text(SMALL_YAML.replace("  policy_kwargs:", "  env_wrapper: nao_reach_env.features.ArmFeatures\n"
                                       "  env_kwargs:\n    proximity_penalty: 0.3\n  policy_kwargs:"))
    config = TrainConfig(algo="sac", out=tmp_path / "feat", timesteps=150, seed=3, hyperparams_file=conf,
                         eval_every=100, eval_episodes=2, final_eval_episodes=2, progress=False, command="test",
                         demos=line_demos, demos_successful_only=False, bc_epochs=3, critic_warmup_steps=10)
    out = train(config)
    meta = read_metadata(out)
    assert meta["env_wrapper"] == "nao_reach_env.features.ArmFeatures"
    assert meta["env_kwargs"] == {"proximity_penalty": 0.3}
    agent = load_agent(out)
    n_raw = gym.make("NaoReachBox-v0").observation_space["observation"].shape[0]
    assert agent.model.observation_space["observation"].shape[0] == n_raw + feature_size(1)
    # The demos went into the buffer transformed.
    assert meta["demos"]["buffer_transitions"] == len(load_dataset(line_demos))
    env = gym.make("NaoReachBox-v0", **meta["evaluation_env_kwargs"])
    again = evaluate_policy_on_seeds(agent, env, meta["final_evaluation"]["seeds"])
    _same_episodes(again["per_episode"], meta["final_evaluation"]["per_episode"])
    env.close()
    conf.write_text(SMALL_YAML.replace("  policy_kwargs:", "  env_wrapper: nao_reach_env.features.Missing\n"
                                       "  policy_kwargs:"))
    with pytest.raises(ValueError, match="env_wrapper='nao_reach_env.features.Missing'"):
        train(TrainConfig(algo="sac", out=tmp_path / "bad", timesteps=10, hyperparams_file=conf, progress=False))


# One file per algorithm, the experiments' files, and each shipped agent's own.
YAMLS = sorted([*(ROOT / "agents" / "hyperparams").glob("*.yml"), *(ROOT / "experiments" / "hyperparams").glob("*.yml"),
                *MODELS.glob("*/*/*.yml")])


@pytest.mark.parametrize("path", YAMLS, ids=[str(p.relative_to(ROOT)) for p in YAMLS])
def test_every_hyperparameter_file_builds_its_env(path):
    """Each file's env_kwargs are the env's own arguments and its env_wrapper resolves."""
    from agents.artifacts import wrapper_classes

    import yaml

    algo = path.stem.split("_")[0]
    env_ids = [e for e in yaml.safe_load(path.read_text()) if e.startswith("NaoReach")]
    assert env_ids, f"{path.name} has no NaoReach entry"
    for env_id in env_ids:
        params = load_hyperparams(algo, env_id, path).run
        env = gym.make(env_id, **params.get("env_kwargs", {}))
        for wrapper in wrapper_classes(params.get("env_wrapper")):
            env = wrapper(env)
        try:
            obs, _ = env.reset(seed=1)
            assert env.observation_space.contains(obs)
            _, reward, _, _, info = env.step(np.zeros(N_JOINTS, dtype=np.float32))
            base = env.unwrapped
            if base.reward_type == "sparse":
                # -1 short of the target, less the proximity cost (no collision when standing still).
                assert reward == pytest.approx(-1.0 - info["proximity_cost"])
            else:
                assert reward == pytest.approx(-info["distance_m"] - info["proximity_cost"])
        finally:
            env.close()


@pytest.mark.parametrize("conf", ["agents/hyperparams/sac.yml", "models/sac/NaoReachBox-v0_1/sac_features.yml"])
def test_rl_zoo3_trains_from_the_shipped_hyperparameters(tmp_path, conf):
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "sac", "--env", "NaoReachBox-v0",
           "--gym-packages", "nao_reach_env", "--conf-file", str(ROOT / conf),
           "-n", "200", "-f", str(tmp_path), "--eval-freq", "-1", "--seed", "1",
           "--hyperparams", "learning_starts:100", "buffer_size:1000", "policy_kwargs:dict(net_arch=[16,16])"]
    result = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=480,
                            env={**os.environ, "MPLBACKEND": "Agg"})
    assert result.returncode == 0, result.stderr[-2000:]
    assert list(tmp_path.glob("sac/NaoReachBox-v0_*/NaoReachBox-v0.zip"))


def test_export_copies_an_agent(tmp_path):
    out = train(_config(tmp_path, "sac", 150))
    dest = export_agent(out, tmp_path / "models" / "sac" / "NaoReachBox-v0_1", name="tiny")
    # The Zoo's layout, with the project's metadata beside the Zoo's config.yml and args.yml.
    assert sorted(str(p.relative_to(dest)) for p in dest.rglob("*")) == [
        "NaoReachBox-v0", "NaoReachBox-v0.zip", "NaoReachBox-v0/args.yml", "NaoReachBox-v0/config.yml",
        "NaoReachBox-v0/metadata.json", "NaoReachBox-v0/vecnormalize.pkl", "evaluations.json", "sac.yml"]
    assert load_agent(dest).metadata == {**read_metadata(out), "name": "tiny"}
    assert load_agent(dest).name == "tiny"
    # A Zoo directory named for another env is refused before anything is written.
    with pytest.raises(ValueError, match="named for NaoReachMovingBox-v0, but the agent was trained on NaoReachBox-v0"):
        export_agent(out, tmp_path / "models" / "sac" / "NaoReachMovingBox-v0_1")
    assert not (tmp_path / "models" / "sac" / "NaoReachMovingBox-v0_1").exists()
    # The best model goes out with an evaluation on the final seeds, its selection kept beside it.
    with pytest.raises(ValueError, match="final_evaluation"):
        export_agent(out, tmp_path / "models" / "best", best=True)
    assert not (tmp_path / "models" / "best").exists()
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "export_agent.py"), str(out),
                             "--out", str(tmp_path / "models" / "best"), "--best", "--episodes", "2"],
                            cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    best = load_agent(tmp_path / "models" / "best")
    chosen = read_metadata(out / "best")
    assert best.metadata["total_timesteps"] == chosen["total_timesteps"]
    assert best.metadata["selection_evaluation"] == chosen["final_evaluation"]
    final = best.metadata["final_evaluation"]
    assert final["seeds"] == seed_range("agent_eval", 2, FINAL_EVAL_SEED_OFFSET)
    env = evaluation_env(best.metadata)
    _same_episodes(evaluate_policy_on_seeds(best, env, final["seeds"])["per_episode"], final["per_episode"])
    env.close()


def test_load_agent_rejects_missing_and_corrupt_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_agent(tmp_path / "absent")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "metadata.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_agent(broken)
    (broken / "metadata.json").write_text(json.dumps({"algo": "sac"}))
    (broken / "model.zip").write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="no 'env_id' field"):
        load_agent(broken)
    (broken / "metadata.json").write_text(json.dumps({"algo": "sac", "env_id": "NaoReachBox-v0"}))
    with pytest.raises(ValueError, match="cannot load the model"):
        load_agent(broken)


def _same_episodes(a: list[dict], b: list[dict]) -> None:
    """Outcomes equal; distances to 1e-4 m (thread counts may change float rounding)."""
    assert [(r["seed"], r["success"], r["collision"], r["steps"]) for r in a] == \
        [(r["seed"], r["success"], r["collision"], r["steps"]) for r in b]
    np.testing.assert_allclose([r["final_distance_m"] for r in a], [r["final_distance_m"] for r in b], atol=1e-4)


# The shipped agents: models/<algo>/NaoReachBox-v0_<n>/, the Zoo's layout, each with its metadata.
SHIPPED = sorted(p.parent.parent for p in MODELS.glob("*/*/NaoReachBox-v0/metadata.json"))
SHIPPED_NAMES = {"sac/NaoReachBox-v0_1": "sac_her_box", "sac/NaoReachBox-v0_2": "bc_sac_her_box",
                 "tqc/NaoReachBox-v0_1": "bc_tqc_her_box", "tqc/NaoReachBox-v0_2": "tqc_her_box",
                 "ppo/NaoReachBox-v0_1": "ppo_box"}


def test_models_are_shipped():
    found = {str(p.relative_to(MODELS)): read_metadata(p / "NaoReachBox-v0")["name"] for p in SHIPPED}
    assert found == SHIPPED_NAMES


@pytest.mark.parametrize("model_dir", SHIPPED, ids=[str(p.relative_to(MODELS)) for p in SHIPPED])
def test_shipped_model_matches_its_recorded_evaluation(model_dir):
    agent = load_agent(model_dir)
    meta = agent.metadata
    assert agent.name == SHIPPED_NAMES[str(model_dir.relative_to(MODELS))]
    assert sum(f.stat().st_size for f in model_dir.rglob("*") if f.is_file()) < 5_000_000
    env = evaluation_env(meta)
    recorded = meta["final_evaluation"]["per_episode"][:20]
    again = evaluate_policy_on_seeds(agent, env, [r["seed"] for r in recorded])["per_episode"]
    env.close()
    # On the CPU that recorded them the episodes repeat exactly (the freshly trained agents' tests
    # check that, episode by episode). Another CPU's float kernels
    # (MKL's and OpenBLAS's AVX-512 paths against AVX2) round differently, and a few closed-loop
    # episodes then part ways; most must still end as recorded, at the recorded distance.
    assert [r["seed"] for r in again] == [r["seed"] for r in recorded]
    same = sum((a["success"], a["collision"]) == (r["success"], r["collision"]) for a, r in zip(again, recorded))
    assert same >= 16, f"{same} of 20 episodes end as recorded"
    moved_m = np.abs([a["final_distance_m"] - r["final_distance_m"] for a, r in zip(again, recorded)])
    assert np.median(moved_m) < 1e-4, f"final distances moved by a median {np.median(moved_m):.6f} m"


def test_demo_shards_concatenate(tmp_path, line_demos):
    from nao_reach_env.dataset import TransitionDataset, concatenate_datasets

    data = load_dataset(line_demos)
    other = TransitionDataset(data.arrays, {**data.metadata, "seeds": [s + 10 for s in data.metadata["seeds"]]})
    both = concatenate_datasets([data, other])
    assert len(both) == 2 * len(data) and both.n_episodes == 2 * data.n_episodes
    assert both.metadata["seeds"] == data.metadata["seeds"] + other.metadata["seeds"]
    np.testing.assert_array_equal(both.arrays["episode"][len(data):], data.arrays["episode"] + data.n_episodes)
    with pytest.raises(ValueError, match="share scenario seeds"):
        concatenate_datasets([data, data])


def test_her_relabelled_rewards_keep_the_collision_penalty():
    """Relabelled goals change the distance term only: a collision stays penalised."""
    from stable_baselines3 import SAC

    params = load_hyperparams("sac", "NaoReachBox-v0")
    env = gym.make("NaoReachBox-v0")
    from stable_baselines3 import HerReplayBuffer
    model = SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                replay_buffer_kwargs=params.model["replay_buffer_kwargs"], buffer_size=500, device="cpu")
    obs, _ = env.reset(seed=7)
    penalty = env.unwrapped.collision_penalty
    for t in range(20):
        action = env.action_space.sample()
        nxt, reward, _, _, info = env.step(action)
        info = {**info, "collision": True, "TimeLimit.truncated": t == 19}
        reward = env.unwrapped.compute_reward(nxt["achieved_goal"], nxt["desired_goal"], info)
        model.replay_buffer.add({k: v[None] for k, v in obs.items()}, {k: v[None] for k, v in nxt.items()},
                                action[None], np.array([reward]), np.array([t == 19]), [info])
        obs = nxt
    sample = model.replay_buffer.sample(200)
    assert float(sample.rewards.max()) <= -penalty
    env.close()


def test_reward_info_buffer_samples_what_sb3s_buffer_samples():
    """The training's HER buffer: SB3's samples and rewards, keeping only the reward keys of each
    info, which a sample shares instead of copying."""
    import copy

    from stable_baselines3 import HerReplayBuffer
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.replay import RewardInfoHerReplayBuffer
    from nao_reach_env.env import REWARD_INFO_KEYS

    venv = DummyVecEnv([lambda: gym.make("NaoReachBox-v0", reward_type="sparse", proximity_penalty=2.0)])
    kwargs = dict(goal_selection_strategy="future", n_sampled_goal=4, copy_info_dict=True)
    ours, sb3s = (cls(300, venv.observation_space, venv.action_space, venv, **kwargs)  # 400 steps wrap it
                  for cls in (RewardInfoHerReplayBuffer, HerReplayBuffer))
    venv.seed(3)
    obs = venv.reset()
    rng = np.random.default_rng(3)
    ends = 0
    for _ in range(400):
        action = rng.uniform(-1.0, 1.0, size=(1, 4)).astype(np.float32)
        nxt, reward, done, infos = venv.step(action)
        ends += int(done[0])  # the info of an episode's end holds its terminal observation
        for buffer in (ours, sb3s):
            buffer.add(obs, nxt, action, reward, done, infos)
        obs = nxt
    assert ends >= 2 and ours.full
    stored = ours.infos[:, 0]
    assert all(set(info) <= set(REWARD_INFO_KEYS) and "proximity_cost" in info for info in stored)
    assert any(info["collision"] for info in stored) and any(info["proximity_cost"] > 0 for info in stored)
    assert copy.deepcopy(ours.infos[np.arange(5), np.zeros(5, dtype=int)])[0] is ours.infos[0, 0]
    for _ in range(3):
        np.random.seed(11)
        a = ours.sample(256)
        np.random.seed(11)
        b = sb3s.sample(256)
        for key in a.observations:
            np.testing.assert_array_equal(a.observations[key].numpy(), b.observations[key].numpy())
            np.testing.assert_array_equal(a.next_observations[key].numpy(), b.next_observations[key].numpy())
        np.testing.assert_array_equal(a.rewards.numpy(), b.rewards.numpy())
        np.testing.assert_array_equal(a.actions.numpy(), b.actions.numpy())
        np.testing.assert_array_equal(a.dones.numpy(), b.dones.numpy())
    assert len(np.unique(a.rewards.numpy())) >= 3  # success, steps short of it and penalised steps
    venv.close()


def _filled_mix_buffer(own_steps: int, demo_steps: int, demo_fraction: float = 0.5, demo_buffer_size: int = 60):
    """A DemoMixHerReplayBuffer with ``demo_steps`` demo transitions (actions +0.5) and ``own_steps``
    of the agent's (actions -0.5), in episodes of 10 steps."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.replay import DemoMixHerReplayBuffer

    venv = DummyVecEnv([lambda: gym.make("NaoReachBox-v0", reward_type="sparse")])
    buffer = DemoMixHerReplayBuffer(100, venv.observation_space, venv.action_space, venv,
                                    demo_fraction=demo_fraction, demo_buffer_size=demo_buffer_size, copy_info_dict=True,
                                    goal_selection_strategy="future", n_sampled_goal=4)
    venv.seed(5)
    obs = venv.reset()
    for target, steps, sign in ((buffer.demos, demo_steps, 1.0), (buffer, own_steps, -1.0)):
        for t in range(steps):
            action = np.full((1, 4), 0.5 * sign, dtype=np.float32)
            nxt, reward, _, infos = venv.step(action * 0.0)  # the arm holds still: no episode ends early
            target.add(obs, nxt, action, reward, np.array([t % 10 == 9]), infos)
            obs = nxt
    return buffer, venv


def test_demo_mix_buffer_draws_its_share_of_each_batch_from_the_demos():
    import pickle

    buffer, venv = _filled_mix_buffer(own_steps=40, demo_steps=30)
    batch = buffer.sample(64)
    signs = np.sign(batch.actions.numpy()[:, 0])
    assert (signs[:32] == 1).all() and (signs[32:] == -1).all()
    assert batch.observations["desired_goal"].shape == (64, 3) and batch.rewards.shape == (64, 1)
    quarter = _filled_mix_buffer(own_steps=40, demo_steps=30, demo_fraction=0.25)[0].sample(64)
    assert (np.sign(quarter.actions.numpy()[:, 0]) == 1).sum() == 16
    # Before the agent has a whole episode every transition is a demo; with no demos, none is.
    early, _ = _filled_mix_buffer(own_steps=5, demo_steps=30)
    assert (early.sample(32).actions.numpy() > 0).all()
    alone, _ = _filled_mix_buffer(own_steps=40, demo_steps=0)
    assert (alone.sample(32).actions.numpy() < 0).all()
    # Saved and loaded as a checkpoint's buffer is: both parts, the env set again on both.
    loaded = pickle.loads(pickle.dumps(buffer))
    loaded.set_env(venv)
    assert loaded.demos.env is venv and loaded.demos.pos == 30 and loaded.pos == 40
    assert (np.sign(loaded.sample(8).actions.numpy()[:, 0]) == [1] * 4 + [-1] * 4).all()
    with pytest.raises(ValueError, match="demo_fraction=1.0"):
        type(buffer)(10, venv.observation_space, venv.action_space, venv, demo_fraction=1.0)
    venv.close()
    # Sized to one episode exactly, the demo buffer still samples it.
    one, venv = _filled_mix_buffer(own_steps=0, demo_steps=10, demo_buffer_size=10)
    assert (one.sample(16).actions.numpy() > 0).all()
    venv.close()


def test_training_with_a_demo_fraction_keeps_the_demos_apart(tmp_path, line_demos, capsys):
    import pickle

    config = _config(tmp_path, "sac", 200, demos=line_demos, demos_successful_only=False, bc_epochs=2,
                     critic_warmup_steps=10, demo_fraction=0.5, checkpoint_every=200)
    out = train(config)
    n = len(load_dataset(line_demos))
    assert read_metadata(out)["demos"]["demo_fraction"] == 0.5
    with open(out / "checkpoints" / "rl_model_replay_buffer_200_steps.pkl", "rb") as f:
        buffer = pickle.load(f)
    assert buffer.demos.pos == n and not buffer.demos.full  # the demos, all of them
    assert buffer.pos == 199  # the agent's own steps only (SB3 checkpoints before storing the 200th)
    # A resumed run keeps its buffer: another fraction is refused.
    resumed = replace(config, timesteps=300, resume=True, demo_fraction=0.25)
    with pytest.raises(ValueError, match="started with demo_fraction=0.5"):
        train(resumed)
    train(replace(resumed, demo_fraction=0.5))
    assert read_metadata(out)["total_timesteps"] == 300
    for field, value, message in (("demo_fraction", 1.5, "demo_fraction=1.5"), ("demos", None, "needs demos")):
        bad = replace(config, out=tmp_path / "bad", **{field: value})
        with pytest.raises(ValueError, match=message):
            train(bad)
        assert not bad.out.exists()
    with pytest.raises(SystemExit, match="2"):
        _script("train").main(["--algo", "sac", "--out", str(tmp_path / "cli"), "--demo-fraction", "0.5"])
    assert "--demo-fraction=0.5: needs demos and an off-policy algorithm" in capsys.readouterr().err


def test_training_samples_from_the_reward_info_buffer(tmp_path):
    from agents.replay import RewardInfoHerReplayBuffer

    from stable_baselines3.common.save_util import load_from_zip_file

    out = train(_config(tmp_path, "sac", 120))
    data, _, _ = load_from_zip_file(out / "model.zip")
    assert data["replay_buffer_class"] is RewardInfoHerReplayBuffer


def test_noisy_demos_record_the_expert_action_and_train_on_it(tmp_path, line_demos, monkeypatch):
    """DART-style recording: the action taken is perturbed, the expert's is kept as the label;
    shards with and without noise concatenate; training from them clones the expert's labels."""
    from nao_reach_env.dataset import concatenate_datasets

    env = gym.make("NaoReachBox-v0")
    seeds = seed_range("demos", 2, offset=91_000)
    noisy = record_episodes(env, JointSpaceLinePolicy(), seeds, env_id="NaoReachBox-v0", policy_name="line",
                            action_noise_std=0.3)
    with pytest.raises(ValueError, match="action_noise_std=-0.1"):
        record_episodes(env, JointSpaceLinePolicy(), seeds, action_noise_std=-0.1)
    env.close()
    taken, expert = noisy.arrays["action"], noisy.arrays["expert_action"]
    assert noisy.metadata["action_noise_std"] == 0.3
    assert np.abs(taken - expert).mean() > 0.1  # perturbed
    assert np.all(np.abs(taken) <= 1.0)
    # The labels are the expert's own choices in the states visited: the line policy's actions.
    again, _ = JointSpaceLinePolicy().predict(noisy.observations())
    np.testing.assert_allclose(expert, again, atol=1e-6)
    path = save_dataset(tmp_path / "noisy.npz", noisy)
    loaded = load_dataset(path)
    np.testing.assert_array_equal(loaded.expert_actions(), expert)
    both = concatenate_datasets([load_dataset(line_demos), loaded])
    clean_n = len(load_dataset(line_demos))
    np.testing.assert_array_equal(both.expert_actions()[:clean_n], both.arrays["action"][:clean_n])
    np.testing.assert_array_equal(both.expert_actions()[clean_n:], expert)
    assert both.metadata["action_noise_std"] == [0.0, 0.3]
    from nao_reach_env.dataset import TransitionDataset

    shifted = TransitionDataset(loaded.arrays, {**loaded.metadata, "seeds": [s + 500 for s in loaded.metadata["seeds"]]})
    again = concatenate_datasets([both, shifted])  # a merged file merges again: one entry per shard
    assert again.metadata["action_noise_std"] == [0.0, 0.3, 0.3]
    # The pipeline clones the expert's labels, not the perturbed actions (a spy on the real BC).
    import agents.training as training

    seen = {}

    def spy(model, observations, actions, **kw):
        seen["labels"] = np.array(actions)
        return bc_pretrain(model, observations, actions, **kw)

    monkeypatch.setattr(training, "bc_pretrain", spy)
    out = train(_config(tmp_path, "sac", 150, demos=path, demos_successful_only=False, bc_epochs=5,
                        critic_warmup_steps=0))
    np.testing.assert_allclose(seen["labels"], expert.clip(-1, 1))
    assert read_metadata(out)["demos"]["action_noise_std"] == 0.3


def test_evaluation_ends_episodes_at_a_collision_even_if_training_does_not(tmp_path, monkeypatch):
    made = []
    real_make = gym.make

    def spy(*args, **kwargs):
        made.append(kwargs.get("terminate_on_collision"))
        return real_make(*args, **kwargs)

    monkeypatch.setattr(gym, "make", spy)
    config = _config(tmp_path, "sac", 150)
    config.hyperparams_file.write_text(SMALL_YAML.replace(
        "  policy_kwargs:", "  env_kwargs:\n    collision_penalty: 5.0\n    terminate_on_collision: false\n  policy_kwargs:"))
    meta = read_metadata(train(config))
    assert meta["env_kwargs"] == {"collision_penalty": 5.0, "terminate_on_collision": False}
    assert meta["evaluation_env_kwargs"] == {"collision_penalty": 5.0, "terminate_on_collision": True}
    # The training env goes on after collisions; the periodic and the final evaluation envs do not.
    assert made.count(False) >= 1 and made.count(True) >= 2, made


def test_a_new_evaluation_is_recorded_beside_the_earlier_one(tmp_path):
    import shutil

    from agents.artifacts import record_final_evaluation

    run = tmp_path / "ppo" / "NaoReachBox-v0_1"
    shutil.copytree(MODELS / "ppo" / "NaoReachBox-v0_1", run)
    before = read_metadata(run / "NaoReachBox-v0")["final_evaluation"]
    agent = load_agent(run)
    env = evaluation_env(agent.metadata)
    summary = evaluate_policy_on_seeds(agent, env, [350_000, 350_001])
    env.close()
    with pytest.raises(ValueError, match="reason"):
        record_final_evaluation(run, summary, " ")
    path = record_final_evaluation(run, summary, "the env's servos changed")
    meta = read_metadata(path.parent)
    assert meta["final_evaluation"]["per_episode"] == summary["per_episode"]
    assert meta["final_evaluation"]["reason"] == "the env's servos changed"
    earlier = meta["earlier_final_evaluations"][-1]
    assert earlier["success_rate"] == before["success_rate"] and "per_episode" not in earlier
    assert load_agent(run).metadata["final_evaluation"]["episodes"] == 2


def test_seed_summary_is_the_mean_of_the_runs_last_models(tmp_path):
    """Two real tiny runs of one setting: the summary's mean is that of their final evaluations,
    its t interval holds the mean, the script prints it, and a best checkpoint is refused."""
    from agents.seeds import seed_summary

    runs = []
    for seed in (3, 4):
        (tmp_path / f"s{seed}").mkdir()
        cfg = replace(_config(tmp_path / f"s{seed}", "sac", 150), seed=seed)
        runs.append(train(cfg))
    finals = [read_metadata(r)["final_evaluation"] for r in runs]
    s = seed_summary(runs)
    assert s["n_runs"] == 2 and [r["seed"] for r in s["runs"]] == [3, 4]
    assert s["success_rate"]["mean"] == pytest.approx(np.mean([f["success_rate"] for f in finals]))
    assert s["collision_rate"]["mean"] == pytest.approx(np.mean([f["collision_rate"] for f in finals]))
    lo, hi = s["collision_rate"]["t_interval_95"]
    assert lo <= s["collision_rate"]["mean"] <= hi or (np.isnan(lo) and np.isnan(hi))
    with pytest.raises(ValueError, match="selected checkpoint"):
        seed_summary([export_agent(runs[0], tmp_path / "best", best=True, final_evaluation=finals[0])])
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "summarise_seeds.py"), *map(str, runs),
                             "--out", str(tmp_path / "summary.json")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "success_rate: mean" in result.stdout and (tmp_path / "summary.json").is_file()
    bad = subprocess.run([sys.executable, str(ROOT / "scripts" / "summarise_seeds.py"), str(tmp_path / "nothing")],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "metadata.json" in bad.stderr and not bad.stdout


class _Still:
    """An actor that never moves the arm."""

    name = "still"

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(4, dtype=np.float32), state


def test_an_actor_drives_the_episode_and_the_expert_labels_its_states():
    """DAgger's recording: the actions taken are the actor's; the labels are the expert's choices in those states."""
    env = gym.make("NaoReachBox-v0")
    seeds = seed_range("dagger", 2, offset=99_000)
    try:
        data = record_episodes(env, JointSpaceLinePolicy(), seeds, env_id="NaoReachBox-v0", policy_name="line",
                               actor=_Still())
        with pytest.raises(ValueError, match="has no predict"):
            record_episodes(env, JointSpaceLinePolicy(), seeds, actor=object())
    finally:
        env.close()
    assert data.metadata["actor"] == "still"
    np.testing.assert_array_equal(data.arrays["action"], 0.0)
    # The arm held still, so every state of an episode has the start's joint angles.
    q = data.arrays["observation"][:, :4]
    first = q[np.searchsorted(data.arrays["episode"], data.arrays["episode"])]
    np.testing.assert_allclose(q, first, atol=2e-3)
    again, _ = JointSpaceLinePolicy().predict(data.observations())
    np.testing.assert_allclose(data.arrays["expert_action"], again, atol=1e-6)
    assert np.abs(data.arrays["expert_action"]).max() > 0.5  # the expert would have moved


def test_dagger_seeds_are_disjoint_between_rounds_and_training_seeds(tmp_path):
    configs = [replace(_config(tmp_path, "sac", 100, dagger_rounds=3, dagger_episodes=40), seed=s) for s in (0, 1, 2)]
    runs = [dagger_seeds(config) for config in configs]
    flat = [seed for rounds in runs for seeds in rounds for seed in seeds]
    assert all(len(rounds) == 3 and all(len(seeds) == 40 for seeds in rounds) for rounds in runs)
    assert len(set(flat)) == len(flat) == 360
    assert set(flat) <= set(seed_range("dagger", 100_000))


@pytest.mark.parametrize("changes,message", [
    ({"dagger_rounds": -1, "demos": None}, "dagger_rounds=-1"),
    ({"dagger_rounds": 2, "demos": None}, "dagger_rounds=2 needs demos"),
    ({"dagger_rounds": 2, "bc_epochs": 0}, "dagger_rounds=2 needs demos and bc_epochs"),
    ({"dagger_rounds": 2, "dagger_episodes": 0}, "dagger_episodes=0"),
    ({"dagger_rounds": 2, "dagger_workers": 0}, "dagger_workers=0"),
    ({"dagger_rounds": 2, "dagger_expert": "oracle"}, "dagger_expert='oracle'"),
    ({"dagger_rounds": 1000, "dagger_episodes": 200}, "exceed the DAgger seed range"),
])
def test_bad_dagger_settings_name_the_field(tmp_path, line_demos, changes, message):
    config = _config(tmp_path, "sac", 100, demos=line_demos, demos_successful_only=False, bc_epochs=2)
    for key, value in changes.items():
        setattr(config, key, value)
    with pytest.raises(ValueError, match=message):
        train(config)
    assert not (tmp_path / "sac").exists()


def test_dagger_relabels_the_learners_states_and_refits_on_all_labels(tmp_path, line_demos, monkeypatch):
    """Two rounds with the line policy as expert: each round's episodes are the learner's (its snapshot acts as
    the model does), labelled by the expert; the actor is fitted on demos plus labels; the buffer gets them all."""
    import agents.training as training
    from agents import dagger as dagger_module

    fits, snapshots = [], []
    real_fit, real_actor = training.bc_pretrain, dagger_module.learner_actor

    def spy_fit(model, observations, actions, **kw):
        fits.append(len(actions))
        return real_fit(model, observations, actions, **kw)

    def spy_actor(model, normalizer=None, transform=None):
        agent = real_actor(model, normalizer, transform)
        snapshots.append(agent)
        return agent

    monkeypatch.setattr(training, "bc_pretrain", spy_fit)
    monkeypatch.setattr(dagger_module, "learner_actor", spy_actor)
    config = _config(tmp_path, "sac", 100, demos=line_demos, demos_successful_only=False, bc_epochs=3,
                     critic_warmup_steps=0, dagger_rounds=2, dagger_episodes=3, dagger_expert="line")
    out = train(config)
    info = read_metadata(out)["demos"]
    rounds = info["dagger"]["rounds"]
    n_demos = len(load_dataset(line_demos))
    assert [r["episodes"] for r in rounds] == [3, 3] and info["dagger"]["expert"] == "line"
    steps = [r["env_steps"] for r in rounds]
    assert fits == [n_demos, n_demos + steps[0], n_demos + steps[0] + steps[1]]
    assert info["dagger"]["env_steps"] == sum(steps) and info["buffer_transitions"] == n_demos + sum(steps)
    # Each round's snapshot is frozen: the first acts as the once-cloned actor, not as the final one.
    env = gym.make("NaoReachBox-v0")
    try:
        first = record_episodes(env, JointSpaceLinePolicy(), dagger_seeds(config)[0], actor=snapshots[0])
        final = load_agent(out)
        obs = first.observations()
        assert np.abs(snapshots[0].predict(obs)[0] - final.predict(obs)[0]).max() > 1e-4
    finally:
        env.close()
    assert len(first) == steps[0]  # the round's episodes, replayed from the snapshot


class _Push:
    """An actor that drives the shoulder at full speed, off any plan."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32), state


def test_the_fresh_plan_expert_plans_from_scratch_when_the_scp_policy_loses_its_plan():
    from agents.dagger import FreshPlanExpert
    from scp_baseline import SCPPolicy

    env = gym.make("NaoReachBox-v0")
    seed = seed_range("dagger", 1, offset=99_500)[0]
    try:
        plain = SCPPolicy(env)
        lost_steps = []

        class _Spy:
            def predict(self, observation, state=None, episode_start=None, deterministic=True):
                action, state = plain.predict(observation, state=state, episode_start=episode_start)
                lost_steps.append(FreshPlanExpert.lost(state))
                return action, state

        record_episodes(env, _Spy(), [seed], actor=_Push())
        expert = FreshPlanExpert(SCPPolicy(env), min_steps=3)
        data = record_episodes(env, expert, [seed], actor=_Push())
        with pytest.raises(ValueError, match="min_steps=0"):
            FreshPlanExpert(plain, min_steps=0)
    finally:
        env.close()
    assert any(lost_steps)  # pushed off its plan, the plain policy's replans fail
    steps = expert.fresh_plan_steps
    assert steps and np.all(np.diff(steps) >= 3)
    # The same states as the plain run (the actor drives), with other labels where it planned afresh.
    assert len(data) == len(lost_steps)


def test_training_benchmark_times_both_buffers_and_a_gradient_step():
    from agents.benchmark import training_suite

    result = training_suite(quick=True)
    assert set(result["her_sample_ms"]) == {"sb3", "reward_info"}
    assert all(0 < v < 1e4 for v in result["her_sample_ms"].values()) and 0 < result["sac_gradient_step_ms"] < 1e4
    assert result["buffer_transitions"] == 600 and result["batch_size"] == 256


def test_layer_norm_critics_train_and_reload(tmp_path):
    """``agents.policies.LayerNormCriticPolicy``: each critic (and its target) normalises every
    hidden layer; the critic's optimiser holds those parameters, a gradient step moves them, and
    a saved model loads with them."""
    import torch
    from stable_baselines3 import SAC

    from agents.policies import LayerNormCriticPolicy

    env = gym.make("NaoReachBox-v0")
    model = SAC(LayerNormCriticPolicy, env, learning_starts=0, batch_size=8, buffer_size=200, seed=0,
                policy_kwargs=dict(net_arch=[16, 16]), device="cpu")
    for critic in (model.critic, model.critic_target):
        assert len(critic.q_networks) == 2
        for q_net in critic.q_networks:
            assert [type(m) for m in q_net] == [torch.nn.Linear, torch.nn.LayerNorm, torch.nn.ReLU] * 2 + [torch.nn.Linear]
    held = {id(p) for group in model.critic.optimizer.param_groups for p in group["params"]}
    assert all(id(p) in held for n, p in model.critic.named_parameters() if "features_extractor" not in n)
    norm = model.critic.qf0[1].weight.detach().clone()
    model.learn(40)
    assert not torch.equal(norm, model.critic.qf0[1].weight)
    model.save(tmp_path / "ln.zip")
    loaded = SAC.load(tmp_path / "ln.zip", env=env, device="cpu")
    env.close()
    assert isinstance(loaded.policy, LayerNormCriticPolicy)
    torch.testing.assert_close(loaded.critic.qf0[1].weight, model.critic.qf0[1].weight)


def test_joinable_observations_concatenate_key_by_key():
    """CrossQ's one pass over a batch's states and next states: ``th.cat`` of two dicts."""
    import torch

    from agents.crossq import JoinableObs

    a = JoinableObs(x=torch.zeros(2, 3), y=torch.ones(2, 1))
    b = JoinableObs(x=torch.ones(4, 3), y=torch.zeros(4, 1))
    joined = torch.cat([a, b], dim=0)
    assert isinstance(joined, JoinableObs) and list(joined) == ["x", "y"]
    torch.testing.assert_close(joined["x"], torch.cat([a["x"], b["x"]]))
    assert torch.cat(tensors=[a, a], dim=1)["x"].shape == (2, 6)
    with pytest.raises(TypeError, match=r"the keys \['x', 'y'\]"):
        torch.cat([a, JoinableObs(x=torch.zeros(1, 3))])
    with pytest.raises(TypeError):
        torch.stack([a, a])


def test_crossq_learns_from_her_dicts_and_loads_with_sb3_contrib(tmp_path):
    """`agents.crossq.DictCrossQ` updates its critics from HER's dict samples, leaves the buffer as
    it found it (so buffer and model pickle as SB3's), its saved model loads as sb3-contrib's
    CrossQ (as the RL Zoo's ``--algo crossq`` loads it; the policy class is ``agents.crossq``'s)
    with the same actions, and it goes on learning from its saved buffer."""
    import torch
    from sb3_contrib import CrossQ

    from agents.crossq import DictCrossQ, MultiInputPolicy
    from agents.replay import RewardInfoHerReplayBuffer

    env = gym.make("NaoReachBox-v0")
    model = DictCrossQ("MultiInputPolicy", env, learning_starts=50, batch_size=16, buffer_size=500, seed=0,
                       replay_buffer_class=RewardInfoHerReplayBuffer,
                       replay_buffer_kwargs=dict(n_sampled_goal=2, copy_info_dict=True),
                       policy_kwargs=dict(net_arch=[16, 16]), device="cpu")
    assert isinstance(model.policy, MultiInputPolicy)
    before = [p.detach().clone() for p in model.critic.parameters()]
    model.learn(120)
    assert model._n_updates == 70
    assert any(not torch.equal(b, p) for b, p in zip(before, model.critic.parameters()))
    assert "sample" not in vars(model.replay_buffer)
    model.save(tmp_path / "crossq.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    loaded = CrossQ.load(tmp_path / "crossq.zip", env=env, device="cpu")
    assert isinstance(loaded.policy, MultiInputPolicy)
    obs, _ = env.reset(seed=4)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    again = DictCrossQ.load(tmp_path / "crossq.zip", env=env, device="cpu")
    again.load_replay_buffer(tmp_path / "buffer.pkl")
    assert again.replay_buffer.size() == model.replay_buffer.size()
    again.learn(20, reset_num_timesteps=False)
    assert again._n_updates == 90
    env.close()


def test_bc_of_a_batch_renorm_actor_records_the_loss_of_the_actor_that_acts(line_demos):
    """CrossQ's actor normalises each batch by its own statistics while it is fitted: the recorded
    loss is the eval-mode actor's, a last batch of one row is not fitted alone (its variance is NaN),
    and reading the actor's actions leaves its running statistics alone."""
    import torch

    from agents.crossq import DictCrossQ

    data = load_dataset(line_demos)
    env = gym.make("NaoReachBox-v0")
    model = DictCrossQ("MultiInputPolicy", env, policy_kwargs=dict(net_arch=[16, 16]), seed=0, device="cpu")
    obs, actions = data.observations(), data.arrays["action"]
    n = 65
    obs, actions = {k: v[:n] for k, v in obs.items()}, actions[:n]
    losses = bc_pretrain(model, obs, actions, epochs=5, batch_size=64)
    assert np.all(np.isfinite(losses))
    buffers = [b.clone() for b in model.actor.buffers()]
    after = deterministic_actions(model, obs)
    assert losses[-1] == pytest.approx(float(np.mean((after - actions.clip(-1, 1)) ** 2)), rel=1e-5)
    np.testing.assert_array_equal(deterministic_actions(model, obs), after)
    assert all(torch.equal(a, b) for a, b in zip(buffers, model.actor.buffers()))
    with pytest.raises(ValueError, match="at least 2 transitions, got 1"):
        bc_pretrain(model, {k: v[:1] for k, v in obs.items()}, actions[:1], epochs=1)
    env.close()


# ------------------------------------------------------------------ input checked before --out is created
def _rewritten(source: Path, out: Path, arrays=None, metadata=None) -> Path:
    """``source`` with some arrays or metadata fields changed, written bypassing save_dataset's check."""
    data = load_dataset(source)
    changed = {**data.arrays, **{k: change(data.arrays[k]) for k, change in (arrays or {}).items()}}
    np.savez(out, **changed, metadata=np.array(json.dumps({**data.metadata, **(metadata or {})})))
    return out


def _train_cli(tmp_path: Path, *extra: str) -> list[str]:
    return ["--algo", "sac", "--out", str(tmp_path / "run"), "--timesteps", "100", "--conf-file",
            str(_conf(tmp_path, "sac")), "--eval-episodes", "2", "--final-eval-episodes", "2", "--quiet", *extra]


def test_demos_that_do_not_fit_the_env_are_refused_before_out_is_created(tmp_path, line_demos, capsys):
    """Demos of a two-box env (a valid file, 23 observation values) for a one-box run (17), all-NaN demos and
    5-wide ones: scripts/train.py exits 2 naming --demos, and creates no --out."""
    from agents.training import TrainConfigError, check_training

    data = load_dataset(line_demos)
    pad = lambda a: np.concatenate([a, np.zeros((len(a), 6), np.float32)], axis=1)  # noqa: E731  (an empty box slot)
    two_boxes = save_dataset(tmp_path / "two_boxes.npz", type(data)(
        {**data.arrays, "observation": pad(data.arrays["observation"]), "next_observation":
         pad(data.arrays["next_observation"])}, {**data.metadata, "env_kwargs": {"n_obstacles": 2}}))
    config = _config(tmp_path, "sac", 100, demos=two_boxes, demos_successful_only=False)
    with pytest.raises(TrainConfigError) as err:
        check_training(config)
    assert err.value.field == "demos" and "observation has rows of shape (23,)" in str(err.value)
    assert "(17,)" in str(err.value)
    nan = _rewritten(line_demos, tmp_path / "nan.npz", {"observation": lambda a: np.full_like(a, np.nan)})
    narrow = _rewritten(line_demos, tmp_path / "narrow.npz", {"observation": lambda a: a[:, :5].copy(),
                                                              "next_observation": lambda a: a[:, :5].copy()})
    for demos, fragment in ((two_boxes, "(23,)"), (nan, "observation holds NaN"), (narrow, ", 5)")):
        with pytest.raises(SystemExit) as exit_:
            _script("train").main(_train_cli(tmp_path, "--demos", str(demos), "--all-demos"))
        assert exit_.value.code == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert f"--demos={str(demos)!r}" in lines[-1] and fragment in lines[-1], lines
        assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("line,value,message", [
    ("normalize", '"dict(foo=1)"', r"normalize=\{'foo': 1\}: \['foo'\] are not arguments of VecNormalize"),
    ("replay_buffer_kwargs", '"dict(bogus=1)"', r"replay_buffer_kwargs=\{'bogus': 1\}: \['bogus'\] are not arguments"),
    ("policy_kwargs", '"dict(bogus=[16])"', r"policy_kwargs=\{'bogus': \[16\]\}: \['bogus'\] are not arguments"),
    ("policy_kwargs", "\"dict(net_arch='x')\"", r"policy_kwargs=\{'net_arch': 'x'\}: SAC does not build from it: "
                                                r"AssertionError"),
    ("gamma", "5", r"gamma=5 must be a number in \(0, 1\]"),
    ("gamma", "0", r"gamma=0 must be a number in \(0, 1\]"),
    ("learning_rate", "-0.001", r"learning_rate=-0.001 must be a number > 0"),
    ("learning_rate", "lin_0", r"learning_rate='lin_0' must be a number > 0"),
    ("batch_size", "0", r"batch_size=0 must be a whole number >= 1"),
    ("buffer_size", "0.5", r"buffer_size=0.5 must be a whole number >= 1"),
    ("tau", "1.5", r"tau=1.5 must be a number in \(0, 1\]"),
    ("tau", "5e-3", r"tau='5e-3' must be a number in \(0, 1\]"),  # YAML reads it as a string
    ("gamma", "'0.9'", r"gamma='0.9' must be a number in \(0, 1\]"),
])
def test_bad_hyperparameters_are_refused_before_out_is_created(tmp_path, line, value, message):
    config = _config(tmp_path, "sac", 100)
    text = config.hyperparams_file.read_text()
    lines = [f"  {line}: {value}" if row.startswith(f"  {line}:") else row for row in text.splitlines()]
    if not any(row.startswith(f"  {line}:") for row in text.splitlines()):
        lines.insert(2, f"  {line}: {value}")
    config.hyperparams_file.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=f"hyperparams_file='{config.hyperparams_file}': {message}"):
        train(config)
    assert not config.out.exists()


def test_a_bad_hyperparameter_exits_2_naming_the_conf_file(tmp_path, capsys):
    argv = _train_cli(tmp_path)
    conf = Path(argv[argv.index("--conf-file") + 1])
    conf.write_text(conf.read_text().replace("net_arch=[16, 16]", "net_arch='x'"))
    with pytest.raises(SystemExit) as exit_:
        _script("train").main(argv)
    assert exit_.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"--conf-file={str(conf)!r}: policy_kwargs={{'net_arch': 'x'}}" in last, last
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("seeds", [seed_range("agent_eval", 8, FINAL_EVAL_SEED_OFFSET), seed_range("agent_eval", 8)],
                         ids=["final", "periodic"])
def test_demos_recorded_on_evaluation_seeds_are_refused(tmp_path, line_demos, seeds):
    data = load_dataset(line_demos)
    leaked = save_dataset(tmp_path / "leaked.npz", type(data)(data.arrays, {**data.metadata, "seeds": seeds}))
    config = _config(tmp_path, "sac", 100, demos=leaked, demos_successful_only=False)
    with pytest.raises(ValueError, match=rf"demos='{leaked}': its metadata seeds include evaluation seeds "
                                         rf"\(8 in the agent_eval range \[300000, 400000\), e.g. \[{seeds[0]}, "):
        train(config)
    assert not config.out.exists()
