"""The RL Zoo's ecosystem: the shipped agents in its layout, its runs in the project's scripts, its hyperparameters."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from conftest import import_script as _script

import nao_reach_env  # noqa: F401
from agents.artifacts import evaluation_env, load_agent
from agents.hyperparams import check_zoo_features
from agents.training import TrainConfig, TrainConfigError, evaluate_policy_on_seeds, prune_replay_buffers, train
from agents.zoo import discover_zoo_runs, find_zoo_run, read_zoo_yaml, zoo_string

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT / "models"
SHIPPED = {"sac_her_box": ("sac", 1), "bc_sac_her_box": ("sac", 2), "bc_tqc_her_box": ("tqc", 1),
           "tqc_her_box": ("tqc", 2), "ppo_box": ("ppo", 1)}
ENV = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def test_the_shipped_agents_are_zoo_runs_with_their_names():
    runs = discover_zoo_runs(MODELS)
    found = {json.loads((r.params_dir / "metadata.json").read_text())["name"]: (r.run_dir.parent.name, r.exp_id)
             for r in runs}
    assert found == SHIPPED
    for run in runs:
        config = read_zoo_yaml(run.params_dir / "config.yml")
        args = read_zoo_yaml(run.params_dir / "args.yml")
        meta = json.loads((run.params_dir / "metadata.json").read_text())
        assert args["algo"] == meta["algo"] and args["env"] == "NaoReachBox-v0"
        assert args["env_kwargs"] == meta["env_kwargs"] == config.get("env_kwargs", {})
        assert config.get("env_wrapper") == meta.get("env_wrapper")
        assert (run.params_dir / "vecnormalize.pkl").is_file() and run.model_path.is_file()
        assert (run.run_dir / "evaluations.json").is_file()
        # The file the agent was trained from is beside it.
        conf = Path((meta["config"] or {}).get("hyperparams_file") or f"{meta['algo']}.yml").name
        assert (run.run_dir / conf).is_file()


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_rl_zoo3_enjoy_runs_each_shipped_agent(name):
    algo, exp_id = SHIPPED[name]
    cmd = [sys.executable, "-m", "rl_zoo3.enjoy", "--algo", algo, "--env", "NaoReachBox-v0", "--gym-packages",
           "nao_reach_env", "-f", "models", "--exp-id", str(exp_id), "--no-render", "-n", "120"]
    result = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, env=ENV)
    assert result.returncode == 0, result.stderr[-2000:]
    assert f"Loading models/{algo}/NaoReachBox-v0_{exp_id}/NaoReachBox-v0.zip" in result.stdout
    assert "Loading running average" in result.stdout  # the normalisation was applied
    lengths = [int(m) for m in re.findall(r"Episode Length (\d+)", result.stdout)]
    assert lengths and all(1 <= n <= 100 for n in lengths)


def test_rl_zoo3_enjoy_runs_a_crossq_her_agent_the_project_trained(tmp_path):
    """CrossQ on HER's dicts (``agents.crossq``): a short run, exported in the Zoo's layout, runs
    under ``rl_zoo3.enjoy --algo crossq`` (sb3-contrib's own class) from outside the repository."""
    conf = tmp_path / "crossq.yml"
    conf.write_text("NaoReachBox-v0:\n  policy: 'MultiInputPolicy'\n  buffer_size: 2000\n  batch_size: 32\n"
                    "  learning_starts: 100\n  normalize: \"dict(norm_obs=True, norm_reward=False)\"\n"
                    "  replay_buffer_class: HerReplayBuffer\n"
                    "  replay_buffer_kwargs: \"dict(n_sampled_goal=2, copy_info_dict=True)\"\n"
                    "  policy_kwargs: \"dict(net_arch=[16, 16])\"\n")
    run = train(TrainConfig(algo="crossq", out=tmp_path / "run", timesteps=200, seed=2, hyperparams_file=conf,
                            eval_every=10_000, final_eval_episodes=2, progress=False, command="test"))
    dest = tmp_path / "models" / "crossq" / "NaoReachBox-v0_1"
    assert _script("export_agent").main([str(run), "--out", str(dest), "--name", "cq", "--quiet"]) == 0
    cmd = [sys.executable, "-m", "rl_zoo3.enjoy", "--algo", "crossq", "--env", "NaoReachBox-v0", "--gym-packages",
           "nao_reach_env", "-f", str(tmp_path / "models"), "--exp-id", "1", "--no-render", "-n", "120"]
    result = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300, env=ENV)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "Loading running average" in result.stdout
    lengths = [int(m) for m in re.findall(r"Episode Length (\d+)", result.stdout)]
    assert lengths and all(1 <= n <= 100 for n in lengths)


def _docs_block(marker: str, page: str = "docs/agents.md") -> str:
    text = (ROOT / page).read_text()
    after = text[text.index(marker):]
    return re.search(r"```python\n(.*?)```", after, re.S).group(1)


@pytest.mark.parametrize("page", ["docs/agents.md", "README.md"])
def test_the_plain_sb3_code_in_the_docs_runs_and_acts_as_the_project_loader(page):
    code = _docs_block("<!-- plain-sb3", page)
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300,
                            env=ENV)
    assert result.returncode == 0, result.stderr[-2000:]
    printed = result.stdout.strip().splitlines()[-1]
    agent = load_agent(MODELS / "sac" / "NaoReachBox-v0_2")
    env = evaluation_env(agent.metadata)
    episode = evaluate_policy_on_seeds(agent, env, [350_000])["per_episode"][0]
    env.close()
    assert printed == f"success {episode['success']}, collision {episode['collision']}, {episode['steps']} steps"


# A Zoo run: a few hundred steps of rl_zoo3.train itself, with a schedule and a wrapper list.
ZOO_PPO = """
NaoReachBox-v0:
  n_timesteps: 256
  policy: MultiInputPolicy
  n_envs: 1
  n_steps: 64
  batch_size: 32
  n_epochs: 1
  normalize: "dict(norm_obs=True, norm_reward=False)"
  learning_rate: lin_3e-4
  env_wrapper:
    - nao_reach_env.features.ArmFeatures
  policy_kwargs: "dict(net_arch=[16])"
"""


@pytest.fixture(scope="module")
def zoo_run(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("zoo")
    (root / "ppo.yml").write_text(ZOO_PPO)
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "NaoReachBox-v0", "--gym-packages",
           "nao_reach_env", "--conf-file", str(root / "ppo.yml"), "-f", str(root / "logs"), "--eval-freq", "128",
           "--eval-episodes", "2", "--save-freq", "128", "--seed", "4"]
    result = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=480, env=ENV)
    assert result.returncode == 0, result.stderr[-2000:]
    run = root / "logs" / "ppo" / "NaoReachBox-v0_1"
    assert not (run / "NaoReachBox-v0" / "metadata.json").exists()  # the Zoo's files only
    return run


def test_a_zoo_run_loads_without_metadata(zoo_run):
    assert find_zoo_run(zoo_run) == find_zoo_run(zoo_run / "NaoReachBox-v0.zip") == find_zoo_run(
        zoo_run / "NaoReachBox-v0")
    agent = load_agent(zoo_run)
    meta = agent.metadata
    assert meta["algo"] == "ppo" and meta["env_id"] == "NaoReachBox-v0" and meta["total_timesteps"] == 256
    assert agent.name == "ppo_NaoReachBox-v0_1"  # <algo>_<env>_<n>, as in the comparison
    assert meta["env_wrapper"] == ["nao_reach_env.features.ArmFeatures"] and agent.transform is not None
    assert meta["evaluation_env_kwargs"] == {"terminate_on_collision": True} and agent.obs_rms is not None
    env = gym.make("NaoReachBox-v0")
    obs, _ = env.reset(seed=2)
    action, _ = agent.predict(obs)
    # The same action as the Zoo's own stack: the wrapper, then VecNormalize, then the model.
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from nao_reach_env.features import ArmFeatures

    venv = VecNormalize.load(str(zoo_run / "NaoReachBox-v0" / "vecnormalize.pkl"),
                             DummyVecEnv([lambda: ArmFeatures(gym.make("NaoReachBox-v0"))]))
    venv.training = False
    venv.seed(2)
    expected, _ = agent.model.predict(venv.reset(), deterministic=True)
    np.testing.assert_allclose(action, expected[0], atol=1e-6)
    venv.close()
    env.close()
    early = load_agent(zoo_run, checkpoint_steps=128)
    assert early.model.num_timesteps == 128 and early.metadata["checkpoint_steps"] == 128


def test_evaluate_agent_and_plot_curves_take_a_zoo_run(zoo_run, tmp_path):
    out = tmp_path / "eval.json"
    assert _script("evaluate_agent").main([str(zoo_run), "--episodes", "2", "--out", str(out), "--quiet"]) == 0
    report = json.loads(out.read_text())
    assert report["episodes"] == 2 and report["timesteps"] == 256
    assert _script("evaluate_agent").main([str(zoo_run), "--checkpoint", "128", "--episodes", "1", "--quiet"]) == 0
    png = tmp_path / "curves.png"
    plot = _script("plot_curves")
    assert plot.main(["--run", f"zoo={zoo_run}", "--run", f"shipped={MODELS / 'sac' / 'NaoReachBox-v0_2'}",
                      "--out", str(png), "--quiet"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from agents.curves import read_curve

    steps, success, collision = read_curve(zoo_run)
    assert list(steps) == [128, 256] and np.all((0 <= success) & (success <= 1)) and np.all(np.isnan(collision))


def test_export_agent_takes_a_zoo_run_and_evaluates_it_on_the_final_seeds(zoo_run, tmp_path, capsys):
    from agents.training import final_eval_seeds
    from nao_reach_compare.policies import discover_agents

    dest = tmp_path / "models" / "ppo" / "NaoReachBox-v0_7"
    export = _script("export_agent")
    assert export.main([str(zoo_run), "--out", str(dest), "--name", "zoo_ppo", "--episodes", "2", "--quiet"]) == 0
    agent = load_agent(dest)
    final = agent.metadata["final_evaluation"]
    assert agent.name == "zoo_ppo" and final["seeds"] == final_eval_seeds(2)
    assert agent.metadata["exported_from"] == str(zoo_run) and (dest / "evaluations.npz").is_file()
    env = evaluation_env(agent.metadata)
    again = evaluate_policy_on_seeds(agent, env, final["seeds"])["per_episode"]
    env.close()
    assert [(e["success"], e["steps"]) for e in again] == [(e["success"], e["steps"]) for e in final["per_episode"]]
    assert [s.name for s in discover_agents(tmp_path / "models")] == ["zoo_ppo"]
    with pytest.raises(SystemExit):
        export.main([str(zoo_run), "--out", str(tmp_path / "best"), "--best"])
    assert "is a Zoo run" in capsys.readouterr().err and not (tmp_path / "best").exists()


POLICY_MODULE = '''
import numpy as np

class Still:
    """Stands still."""
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(4, dtype=np.float32), state

STILL = Still()

def make(env):
    return Still()
'''


def test_compare_takes_a_zoo_run_and_module_attribute_policies(zoo_run, tmp_path):
    from nao_reach_compare.policies import build_policy, resolve_policies

    (tmp_path / "my_policies.py").write_text(POLICY_MODULE)
    sys.path.insert(0, str(tmp_path))
    try:
        specs = resolve_policies(["my_policies:STILL", "my_policies:make", str(zoo_run)])
        assert [s.kind for s in specs] == ["object", "object", "agent"]
        assert specs[2].name == "ppo_NaoReachBox-v0_1"
        env = gym.make("NaoReachBox-v0")
        obs, _ = env.reset(seed=1)
        for spec in specs[:2]:
            action, _ = build_policy(spec, env).predict(obs)
            assert np.array_equal(action, np.zeros(4))
        env.close()
        for bad, message in [("my_policies:nothing", "has no attribute"), ("no_such_module:x", "cannot import"),
                             ("my_policies:np", "no predict method")]:
            with pytest.raises(ValueError, match=message):
                resolve_policies([bad])
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("my_policies", None)
    out = tmp_path / "cmp"
    result = subprocess.run([sys.executable, "scripts/compare.py", "--episodes", "1", "--policies", "line",
                             "my_policies:STILL", str(zoo_run), "--out", str(out), "--quiet"], cwd=ROOT,
                            capture_output=True, text=True, timeout=480,
                            env={**ENV, "PYTHONPATH": os.pathsep.join([str(tmp_path), ENV["PYTHONPATH"]])})
    assert result.returncode == 0, result.stderr[-2000:]
    results = json.loads((out / "results.json").read_text())
    assert [p["name"] for p in results["policies"]] == ["line", "my_policies:STILL", "ppo_NaoReachBox-v0_1"]
    assert sorted(e["policy"] for e in results["episodes"]) == ["line", "my_policies:STILL", "ppo_NaoReachBox-v0_1"]
    still = next(e for e in results["episodes"] if e["policy"] == "my_policies:STILL")
    assert still["joint_path_rad"] < 0.01 and not still["success"]  # it stood still (the arm settles a little)


# ------------------------------------------------------------------ the Zoo's hyperparameter features
CALLBACK_MODULE = '''
import json
from stable_baselines3.common.callbacks import BaseCallback

class CountSteps(BaseCallback):
    def __init__(self, path, verbose=0):
        super().__init__(verbose)
        self.path = path
        self.steps = 0
    def _on_step(self):
        self.steps += 1
        return True
    def _on_training_end(self):
        with open(self.path, "w") as f:
            json.dump({"steps": self.steps, "lr": self.model.lr_schedule(0.5)}, f)
'''

ZOO_SAC = """
NaoReachBox-v0:
  policy: 'MultiInputPolicy'
  buffer_size: 2000
  batch_size: 32
  learning_starts: 100
  learning_rate: lin_1e-3
  normalize: "dict(norm_obs=True, norm_reward=False)"
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=2, copy_info_dict=True)"
  policy_kwargs: "dict(net_arch=[16, 16])"
  env_wrapper:
    - nao_reach_env.features.ArmFeatures
  callback:
    - my_callbacks.CountSteps:
        path: {count}
"""


def _sac_config(tmp_path: Path, text: str, steps: int = 150, **kw) -> TrainConfig:
    conf = tmp_path / "sac.yml"
    conf.write_text(text)
    return TrainConfig(algo="sac", out=tmp_path / "run", timesteps=steps, seed=2, hyperparams_file=conf,
                       eval_every=kw.pop("eval_every", 100), eval_episodes=2, final_eval_episodes=2,
                       checkpoint_every=kw.pop("checkpoint_every", 10_000), progress=False, command="test", **kw)


@pytest.fixture
def callbacks_module(tmp_path):
    (tmp_path / "my_callbacks.py").write_text(CALLBACK_MODULE)
    sys.path.insert(0, str(tmp_path))
    yield
    sys.path.remove(str(tmp_path))
    sys.modules.pop("my_callbacks", None)


def test_a_lin_schedule_a_callback_and_a_wrapper_list_train(tmp_path, callbacks_module):
    count = tmp_path / "count.json"
    # The policy as a dotted class name too, which the Zoo resolves by name.
    text = ZOO_SAC.format(count=count).replace("'MultiInputPolicy'", "stable_baselines3.sac.policies.MultiInputPolicy")
    out = train(_sac_config(tmp_path, text, steps=150))
    counted = json.loads(count.read_text())
    assert counted["steps"] == 150  # the callback ran on every step
    assert counted["lr"] == pytest.approx(0.5e-3)  # lin_1e-3 at half of the progress
    agent = load_agent(out)
    from stable_baselines3 import SAC

    saved = SAC.load(out / "model.zip", custom_objects={"replay_buffer_class": None, "replay_buffer_kwargs": {},
                                                         "buffer_size": 1})
    assert type(saved.learning_rate).__name__ == "SimpleLinearSchedule"  # rl_zoo3's own schedule class
    assert saved.lr_schedule(1.0) == pytest.approx(1e-3) and saved.lr_schedule(0.0) == 0.0
    assert agent.metadata["env_wrapper"] == ["nao_reach_env.features.ArmFeatures"]
    env = evaluation_env(agent.metadata)
    again = evaluate_policy_on_seeds(agent, env, agent.metadata["final_evaluation"]["seeds"])["per_episode"]
    env.close()
    assert [(e["success"], e["steps"]) for e in again] == [
        (e["success"], e["steps"]) for e in agent.metadata["final_evaluation"]["per_episode"]]


@pytest.mark.parametrize("change,message", [
    (("  learning_rate: lin_1e-3", "  learning_rate: exp_1e-3"), "only 'lin_<initial value>' schedules"),
    (("  learning_rate: lin_1e-3", "  learning_rate: lin_fast"), "is not a number"),
    (("  learning_rate: lin_1e-3", "  learning_rate: 0.001\n  tau: lin_0.05"), "schedules are supported for"),
    (("  buffer_size: 2000", "  buffer_size: 2000\n  frame_stack: 4"), "frame_stack=4 is not supported"),
    (("  buffer_size: 2000", "  buffer_size: 2000\n  vec_env_wrapper: stable_baselines3.common.vec_env.VecMonitor"),
     "vec_env_wrapper"),
    (("  buffer_size: 2000", "  buffer_size: 2000\n  n_quantiles: 25"), r"\['n_quantiles'\]: not settings of SAC"),
    (("  policy: 'MultiInputPolicy'", "  policy: 'MlpPolicyy'"), "is not one of SAC's policies"),
    (("  policy: 'MultiInputPolicy'", "  policy: 'my_callbacks.NoPolicy'"), "policy='my_callbacks.NoPolicy'"),
    (("    - nao_reach_env.features.ArmFeatures", "    - nao_reach_env.features.ArmFeatures:\n        scale: 2"),
     "wrapper arguments"),
    (("    - my_callbacks.CountSteps:", "    - my_callbacks.Missing:"), "callback="),
])
def test_unsupported_zoo_features_are_refused_before_any_work(tmp_path, callbacks_module, change, message):
    text = ZOO_SAC.format(count=tmp_path / "count.json").replace(*change)
    assert text != ZOO_SAC
    with pytest.raises(TrainConfigError, match=message) as err:
        train(_sac_config(tmp_path, text))
    assert err.value.field == "hyperparams_file"
    assert not (tmp_path / "run").exists() and not (tmp_path / "count.json").exists()


def test_train_script_refuses_an_unsupported_feature_in_one_line(tmp_path, capsys):
    conf = tmp_path / "sac.yml"
    conf.write_text(ZOO_SAC.format(count=tmp_path / "c.json").replace("  buffer_size: 2000",
                                                                     "  buffer_size: 2000\n  frame_stack: 4"))
    with pytest.raises(SystemExit) as exit_:
        _script("train").main(["--algo", "sac", "--out", str(tmp_path / "run"), "--conf-file", str(conf)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--conf-file" in err[0] and "frame_stack=4 is not supported" in err[0]
    assert not (tmp_path / "run").exists()


def test_check_zoo_features_accepts_every_shipped_file():
    from agents.hyperparams import load_hyperparams

    for path in [*(ROOT / "agents" / "hyperparams").glob("*.yml"), *MODELS.glob("*/*/*.yml")]:
        algo = path.stem.split("_")[0]
        check_zoo_features(load_hyperparams(algo, "NaoReachBox-v0", path), algo)


# ------------------------------------------------------------------ TensorBoard and checkpoints
def _tensorboard_scalars(log_dir: Path) -> dict[str, list[int]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(log_dir))
    acc.Reload()
    return {tag: [e.step for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_tensorboard_tags_match_eval_callback_and_a_resume_continues_the_run(tmp_path, callbacks_module):
    text = ZOO_SAC.format(count=tmp_path / "count.json")
    train(_sac_config(tmp_path, text, steps=200, checkpoint_every=100))
    out = tmp_path / "run"
    first = _tensorboard_scalars(out / "logs")
    for tag in ("eval/mean_reward", "eval/mean_ep_length", "eval/success_rate", "eval/collision_rate"):
        assert first[tag] == [100, 200], tag
    train(_sac_config(tmp_path, text, steps=400, checkpoint_every=100, resume=True))
    scalars = _tensorboard_scalars(out / "logs")  # one directory: one TensorBoard run
    assert scalars["eval/success_rate"] == [100, 200, 300, 400]
    rows = json.loads((out / "evaluations.json").read_text())
    assert [r["timesteps"] for r in rows] == [100, 200, 300, 400]
    # The figures logged are the evaluations' own.
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(out / "logs"))
    acc.Reload()
    assert [e.value for e in acc.Scalars("eval/mean_ep_length")] == pytest.approx([r["steps_mean"] for r in rows])
    assert [e.value for e in acc.Scalars("eval/mean_reward")] == pytest.approx([r["mean_reward"] for r in rows])
    # SB3's EvalCallback file too, for the Zoo's plotting scripts.
    with np.load(out / "evaluations.npz") as npz:
        assert list(npz["timesteps"]) == [100, 200, 300, 400]
        np.testing.assert_allclose(npz["results"].mean(axis=1), [r["mean_reward"] for r in rows])
        np.testing.assert_allclose(npz["successes"].mean(axis=1), [r["success_rate"] for r in rows])
    # Only the newest checkpoint keeps its replay buffer; every checkpoint keeps its model.
    ckpt = out / "checkpoints"
    assert sorted(p.name for p in ckpt.glob("rl_model_replay_buffer_*")) == ["rl_model_replay_buffer_400_steps.pkl"]
    assert sorted(p.name for p in ckpt.glob("rl_model_*_steps.zip")) == [
        f"rl_model_{n}_steps.zip" for n in (100, 200, 300, 400)]


def test_prune_replay_buffers_keeps_the_newest_and_others_files(tmp_path):
    for n in (100, 200, 300):
        (tmp_path / f"rl_model_replay_buffer_{n}_steps.pkl").write_bytes(b"x")
        (tmp_path / f"rl_model_{n}_steps.zip").write_bytes(b"x")
    (tmp_path / "rl_model_replay_buffer_final.pkl").write_bytes(b"x")
    removed = prune_replay_buffers(tmp_path, keep_steps=300)
    assert [p.name for p in removed] == ["rl_model_replay_buffer_100_steps.pkl", "rl_model_replay_buffer_200_steps.pkl"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "rl_model_100_steps.zip", "rl_model_200_steps.zip", "rl_model_300_steps.zip",
        "rl_model_replay_buffer_300_steps.pkl", "rl_model_replay_buffer_final.pkl"]


def test_zoo_strings_round_trip():
    from agents.hyperparams import parse_zoo_value

    for value in [{"net_arch": [64, 64], "use_sde": False}, {"net_arch": {"pi": [8], "vf": [8]}, "log_std_init": -1.0},
                  {"goal_selection_strategy": "future", "n_sampled_goal": 4}]:
        assert parse_zoo_value("policy_kwargs", zoo_string(value)) == value
    assert zoo_string({"net_arch": [64]}) == "dict(net_arch=[64])"
    assert zoo_string((1,)) == "(1,)"


# ------------------------------------------------------------------ what an export may replace, what a summary takes
def _shipped_copy(tmp_path: Path, name: str, **changes) -> Path:
    """A copy of the shipped sac_her_box agent at ``tmp_path/name``, its metadata changed by ``changes``."""
    import shutil

    run = tmp_path / name
    shutil.copytree(MODELS / "sac" / "NaoReachBox-v0_1", run)
    meta_path = run / "NaoReachBox-v0" / "metadata.json"
    meta_path.write_text(json.dumps({**json.loads(meta_path.read_text()), **changes}))
    return run


def _files(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def test_export_replaces_only_an_earlier_export(tmp_path):
    from agents.artifacts import export_agent

    par = tmp_path / "par"
    par.mkdir()
    (par / "notes.txt").write_text("keep")
    inner = _shipped_copy(par, "agent")
    before = _files(par)
    with pytest.raises(ValueError, match=r"dest='.*par' exists and is not an exported agent directory"):
        export_agent(inner, par)
    from agents.zoo import check_export_dest

    run = _shipped_copy(tmp_path, "run")
    check_export_dest(run)  # an export (with its hyperparameter file) may be replaced
    check_export_dest(tmp_path / "absent")
    (inner / "NaoReachBox-v0" / "notes.txt").write_text("keep")
    with pytest.raises(ValueError, match=r"NaoReachBox-v0/notes.txt"):
        check_export_dest(inner, "--out")
    with pytest.raises(ValueError, match=r"--out='.*par' exists"):
        check_export_dest(par, "--out")
    assert _files(par) == {**before, "agent/NaoReachBox-v0/notes.txt": b"keep"}
    assert sorted(p.name for p in par.iterdir()) == ["agent", "notes.txt"]  # no temporary directory left
    assert export_agent(run, tmp_path / "again").is_dir() and export_agent(run, tmp_path / "again").is_dir()


def test_seed_summary_refuses_a_run_twice_and_runs_of_another_setting(tmp_path):
    from agents.seeds import seed_summary

    a = _shipped_copy(tmp_path, "a")  # seed 11
    b = _shipped_copy(tmp_path, "b", seed=12)
    summary = seed_summary([a, b])
    assert summary["n_runs"] == 2 and [r["seed"] for r in summary["runs"]] == [11, 12]
    for runs, message in (([a, a], "same run directory"), ([a, tmp_path / "b" / ".." / "a"], "same run directory"),
                          ([a, a / "NaoReachBox-v0"], "same run directory"),
                          ([a, _shipped_copy(tmp_path, "twin")], "same seed=11"),
                          ([a, _shipped_copy(tmp_path, "ppo", seed=13, algo="ppo")], "algo='ppo'"),
                          ([a, _shipped_copy(tmp_path, "moving", seed=14, env_id="NaoReachMovingBox-v0")],
                           "env_id='NaoReachMovingBox-v0'")):
        with pytest.raises(ValueError, match=message) as err:
            seed_summary(runs)
        assert str(runs[0]) in str(err.value) and str(runs[1]) in str(err.value)
    # The env id with its module prefix is the same env.
    c = _shipped_copy(tmp_path, "c", seed=15, env_id="nao_reach_env:NaoReachBox-v0")
    assert seed_summary([a, b, c])["n_runs"] == 3
