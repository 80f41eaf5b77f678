"""The scripts' command lines: shared conventions, and bad input refused with exit status 2 and one line.

Each bad input is given to a script's ``main(argv)``; it must exit with status 2 before any work,
print one line on stderr naming the argument and its value, and leave the output path as it was
(absent, or unchanged).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import import_script as _script

import nao_reach_env  # noqa: F401
from nao_reach_env import cli
from nao_reach_env.dataset import load_dataset, record_episodes, save_dataset

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / "models" / "sac" / "NaoReachBox-v0_1"  # sac_her_box, in the Zoo's layout
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}


def _snapshot(path: Path) -> object:
    """What is at ``path``: None, a file's bytes, or a directory's files and their bytes."""
    if not path.exists():
        return None
    if path.is_file():
        return path.read_bytes()
    return {str(p.relative_to(path)): p.read_bytes() if p.is_file() else None for p in sorted(path.rglob("*"))}


def _refuses(capsys, script: str, argv: list[str], *names: str, untouched: tuple[Path, ...] = ()) -> str:
    """``script.main(argv)`` exits 2 with one stderr line holding every string of ``names``; paths unchanged."""
    main = _script(script).main
    before = [_snapshot(p) for p in untouched]
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    captured = capsys.readouterr()
    assert exit_info.value.code == 2, captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"{script}.py: error: "), lines[0]
    for name in names:
        assert name in lines[0], (name, lines[0])
    assert [_snapshot(p) for p in untouched] == before
    return lines[0]


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> Path:
    """A small valid demonstration file (two episodes of the line policy)."""
    import gymnasium as gym

    from nao_reach_env.reference_policies import JointSpaceLinePolicy

    env = gym.make("NaoReachBox-v0")
    data = record_episodes(env, JointSpaceLinePolicy(), [3, 4], env_id="NaoReachBox-v0", policy_name="line")
    env.close()
    return save_dataset(tmp_path_factory.mktemp("demos") / "demos.npz", data)


@pytest.fixture
def truncated(tmp_path, demos) -> Path:
    """A demonstration file cut off half-way (numpy raises zipfile.BadZipFile on it)."""
    path = tmp_path / "truncated.npz"
    raw = demos.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    return path


@pytest.fixture
def under_a_file(tmp_path) -> Path:
    """An output path that cannot be created: its parent is a regular file (unwritable even for root)."""
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    return blocker / "out"


def _agent_copy(tmp_path: Path, name: str = "agent") -> Path:
    """The shipped agent as a scripts/train.py run lays it out (model.zip, vecnormalize.pkl, metadata.json)."""
    dest = tmp_path / name
    dest.mkdir()
    params = SHIPPED / "NaoReachBox-v0"
    shutil.copyfile(SHIPPED / "NaoReachBox-v0.zip", dest / "model.zip")
    for file in ("vecnormalize.pkl", "metadata.json"):
        shutil.copyfile(params / file, dest / file)
    shutil.copyfile(SHIPPED / "evaluations.json", dest / "evaluations.json")
    return dest


# ------------------------------------------------------------------------------------ conventions
def test_parser_errors_are_one_line_and_defaults_show(capsys):
    parser = cli.make_parser("demo")
    parser.add_argument("--count", type=cli.positive_int, default=3, help="how many")
    parser.add_argument("--seed", type=cli.non_negative_int, help="a seed")
    parser.add_argument("--flag", action="store_true", help="a switch")
    text = parser.format_help()
    assert "(default: 3)" in text and "(default: None)" not in text and "(default: False)" not in text
    with pytest.raises(SystemExit) as exit_info:
        parser.parse_args(["--count", "0"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and err.count("\n") == 1 and "--count" in err and "0" in err
    with pytest.raises(SystemExit):
        parser.error("several\nlines\n  of text")
    assert capsys.readouterr().err == "demo: error: several lines of text\n".replace("demo", parser.prog)


def test_argument_types_reject_bad_values():
    import argparse

    for kind, bad in ((cli.positive_int, "0"), (cli.non_negative_int, "-1"), (cli.non_negative_float, "nan"),
                      (cli.non_negative_float, "-0.5"), (cli.positive_float, "0"), (cli.env_id, "Nope-v0"),
                      (cli.existing_file, "/nonexistent/file"), (cli.existing_dir, "/nonexistent/dir")):
        with pytest.raises((argparse.ArgumentTypeError, ValueError)):
            kind(bad)
    assert cli.positive_int("5") == 5 and cli.env_id("NaoReachMovingBox-v0") == "NaoReachMovingBox-v0"


def test_env_id_takes_only_this_projects_envs(capsys, tmp_path):
    import argparse

    ids = ["NaoReachBox-v0", "NaoReachBoxSparse-v0", "NaoReachMovingBox-v0"]
    out = tmp_path / "out.json"
    for script in ("run_scp", "collect_demos"):  # another package's env: refused, the valid ids listed
        _refuses(capsys, script, ["--episodes", "1", "--env", "CartPole-v1", "--out", str(out)], "--env",
                 "CartPole-v1", *ids, untouched=(out,))
    for bad in ("CartPole-v1", "gymnasium:NaoReachBox-v0", "NaoReachBox"):
        with pytest.raises(argparse.ArgumentTypeError, match=", ".join(ids)):
            cli.env_id(bad)
    assert [cli.env_id(i) for i in ids] == ids and cli.env_id("nao_reach_env:NaoReachBox-v0")
    assert cli.project_env_ids() == ids


def test_check_output_path_creates_nothing(tmp_path, under_a_file, capsys):
    parser = cli.make_parser("x")
    cli.check_output_path(parser, tmp_path / "new" / "deeper" / "out.json")
    assert not (tmp_path / "new").exists()
    with pytest.raises(SystemExit):
        cli.check_output_path(parser, under_a_file)
    assert "--out=" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.check_output_path(parser, tmp_path, arg="--video")  # a directory where a file goes
    assert "--video=" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == [under_a_file.parent]


def test_progress_prints_lines_when_not_on_a_terminal(capsys):
    assert list(cli.progress(range(3), desc="work", interval_s=0.0)) == [0, 1, 2]
    err = capsys.readouterr().err
    assert "work: 3/3 done" in err and len(err.strip().splitlines()) == 3
    assert list(cli.progress(range(3), desc="work", quiet=True)) == [0, 1, 2]
    assert capsys.readouterr().err == ""


def test_scripts_keep_the_pybullet_banner_off_stdout(tmp_path):
    out = tmp_path / "demo"
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "demo.py"), "--out", str(out), "--seed", "1"],
                            cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "pybullet build time" not in result.stdout and "steps" in result.stdout
    assert (out / "scene.png").is_file() and (out / "demo.json").is_file()
    quiet = subprocess.run([sys.executable, str(ROOT / "scripts" / "demo.py"), "--out", str(out), "--quiet"],
                           cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120)
    assert quiet.returncode == 0 and quiet.stdout == ""


def test_bad_argument_exits_2_in_a_subprocess(tmp_path):
    out = tmp_path / "bench.json"
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "benchmark.py"), "--policy-episodes", "0",
                             "--out", str(out)], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and result.stdout == ""
    errors = [line for line in result.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and "--policy-episodes" in errors[0] and "0" in errors[0]
    assert not out.exists()


# ------------------------------------------------------------------------------------ bad input, script by script
def test_benchmark_refuses_bad_input(capsys, tmp_path, under_a_file):
    out = tmp_path / "b.json"
    _refuses(capsys, "benchmark", ["--policy-episodes", "0", "--out", str(out)], "--policy-episodes", "0",
             untouched=(out,))
    _refuses(capsys, "benchmark", ["--policy-episodes", "-3", "--out", str(out)], "--policy-episodes", "-3",
             untouched=(out,))
    _refuses(capsys, "benchmark", ["--only", "gpu", "--out", str(out)], "--only", "gpu", untouched=(out,))
    _refuses(capsys, "benchmark", ["--out", str(under_a_file)], "--out", str(under_a_file),
             untouched=(under_a_file.parent,))
    _refuses(capsys, "benchmark", ["--out", str(tmp_path)], "--out", "directory")


def test_benchmark_prints_every_number_flat_and_writes_the_whole_result(capsys, tmp_path):
    bench = _script("benchmark")
    tree = {"a": 1, "b": {"c": 2.5, "d": [1, 2], "e": "text", "f": {"g": True, "h": 3}}, "new_key": 0.1}
    assert list(bench.flatten_numbers(tree, "env")) == [("env.a", 1), ("env.b.c", 2.5), ("env.b.f.h", 3),
                                                        ("env.new_key", 0.1)]
    out = tmp_path / "bench.json"
    assert bench.main(["--only", "env", "--quick", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    saved = json.loads(out.read_text())
    assert saved["env"]["steps_per_s"] > 0 and saved["quick"] is True and "planner" not in saved
    lines = captured.out.strip().splitlines()
    assert f"env.steps_per_s: {saved['env']['steps_per_s']:.6g}" in lines
    assert lines[-1] == f"wrote {out}"
    assert "benchmark 1/1: env done" in captured.err


def test_collect_demos_refuses_bad_input(capsys, tmp_path, under_a_file):
    out = tmp_path / "d.npz"
    base = ["--out", str(out)]
    for argv, names in ((["--episodes", "0"], ("--episodes", "0")), (["--episodes", "x"], ("--episodes", "'x'")),
                        (["--episodes", "1", "--seed-start", "-1"], ("--seed-start", "-1")),
                        (["--episodes", "1", "--action-noise", "-0.1"], ("--action-noise", "-0.1")),
                        (["--episodes", "1", "--action-noise", "inf"], ("--action-noise", "inf")),
                        (["--episodes", "1", "--env", "Nope-v0"], ("--env", "Nope-v0")),
                        (["--episodes", "2", "--seed-start", "350000"], ("--seed-start=350000", "agent_eval")),
                        (["--episodes", "5", "--seed-start", "299998"], ("--seed-start=299998", "300000")),
                        (["--episodes", "1", "--seed-start", "1000000"], ("--seed-start=1000000", "comparison"))):
        _refuses(capsys, "collect_demos", argv + base, *names, untouched=(out,))
    _refuses(capsys, "collect_demos", ["--episodes", "1", "--out", str(under_a_file)], "--out", str(under_a_file),
             untouched=(under_a_file.parent,))


def test_collect_demos_reports_progress(capsys, tmp_path):
    out = tmp_path / "d.npz"
    assert _script("collect_demos").main(["--episodes", "1", "--seed-start", "200003", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "episodes: 1/1 done" in captured.err and f"wrote {out}" in captured.out
    assert load_dataset(out).metadata["seeds"] == [200003]


def test_demo_refuses_bad_input(capsys, tmp_path, under_a_file):
    a_file = under_a_file.parent
    _refuses(capsys, "demo", ["--seed", "-1", "--out", str(tmp_path / "d")], "--seed", "-1")
    _refuses(capsys, "demo", ["--out", str(a_file)], "--out", str(a_file), untouched=(a_file,))
    _refuses(capsys, "demo", ["--scenario", "other", "--out", str(tmp_path / "d")], "--scenario", "other")
    assert not (tmp_path / "d").exists()


def test_merge_demos_refuses_bad_input(capsys, tmp_path, demos, truncated, under_a_file):
    out = tmp_path / "merged.npz"
    _refuses(capsys, "merge_demos", ["--out", str(out), str(demos), str(truncated)], "inputs", str(truncated),
             untouched=(out,))
    _refuses(capsys, "merge_demos", ["--out", str(out), str(tmp_path / "absent.npz")], "inputs", "absent.npz",
             untouched=(out,))
    # Two copies of one file share their seeds.
    _refuses(capsys, "merge_demos", ["--out", str(out), str(demos), str(demos)], "inputs", "seeds", untouched=(out,))
    _refuses(capsys, "merge_demos", ["--out", str(under_a_file), str(demos)], "--out", untouched=(under_a_file.parent,))
    out.write_bytes(b"an earlier output")
    _refuses(capsys, "merge_demos", ["--out", str(out), str(truncated)], "inputs", untouched=(out,))


def test_load_dataset_names_the_file_of_any_damaged_archive(tmp_path, demos, truncated):
    with pytest.raises(ValueError, match="truncated.npz"):
        load_dataset(truncated)
    flipped = tmp_path / "flipped.npz"
    raw = bytearray(demos.read_bytes())
    raw[len(raw) // 3: len(raw) // 3 + 64] = bytes(64)  # zeros inside a compressed member
    flipped.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="flipped.npz"):
        load_dataset(flipped)
    np.save(tmp_path / "array.npy", np.zeros(3))
    with pytest.raises(ValueError, match="array.npy"):
        load_dataset(tmp_path / "array.npy")
    with pytest.raises(ValueError, match="absent.npz"):
        load_dataset(tmp_path / "absent.npz")
    data = load_dataset(demos)
    np.savez(tmp_path / "scalar.npz", **{**data.arrays, "action": np.float32(0.0)},
             metadata=np.array(json.dumps(data.metadata)))
    with pytest.raises(ValueError, match=r"scalar.npz: \['action'\] hold a single value"):
        load_dataset(tmp_path / "scalar.npz")


def test_plot_curves_refuses_bad_input(capsys, tmp_path, under_a_file):
    out = tmp_path / "curves.png"
    run = _agent_copy(tmp_path, "run")
    _refuses(capsys, "plot_curves", ["--run", "no_label", "--out", str(out)], "--run", "no_label", untouched=(out,))
    _refuses(capsys, "plot_curves", ["--run", f"a={tmp_path / 'absent'}", "--out", str(out)], "--run", "absent",
             untouched=(out,))
    _refuses(capsys, "plot_curves", ["--run", f"a={run}", "--run", f"a={run}", "--out", str(out)], "--run", "twice",
             untouched=(out,))
    _refuses(capsys, "plot_curves", ["--run", f"a={run}", "--out", str(under_a_file)], "--out",
             untouched=(under_a_file.parent,))
    (run / "evaluations.json").write_text('[{"timesteps": 1}]')
    _refuses(capsys, "plot_curves", ["--run", f"a={run}", "--out", str(out)], "--run", "success_rate",
             untouched=(out,))


def test_reproduce_paper_refuses_bad_input(capsys, tmp_path, under_a_file):
    out = tmp_path / "paper"
    for flag in ("--points", "--samples", "--sweep-iterations"):
        _refuses(capsys, "reproduce_paper", [flag, "0", "--out", str(out)], flag, "0")
        assert not out.exists()
    _refuses(capsys, "reproduce_paper", ["--out", str(under_a_file.parent)], "--out", str(under_a_file.parent),
             untouched=(under_a_file.parent,))


def test_run_scp_refuses_bad_input(capsys, tmp_path, under_a_file):
    out = tmp_path / "scp.json"
    for argv, names in ((["--episodes", "0"], ("--episodes", "0")), (["--seed-start", "-5"], ("--seed-start", "-5")),
                        (["--env", "CartPole-v9"], ("--env", "CartPole-v9")),
                        (["--planning-deadline", "0"], ("--planning-deadline", "0")),
                        (["--n-obstacles", "0"], ("--n-obstacles", "0")), (["--n-obstacles", "9"], ("--n-obstacles", "9")),
                        (["--planning-deadline", "nan"], ("--planning-deadline", "nan")),
                        (["--planning-budget", "0"], ("--planning-budget", "0")),
                        (["--planning-budget", "2.5"], ("--planning-budget", "2.5")),
                        (["--render", "--video", str(tmp_path / "v.gif")], ("--video",)),
                        (["--set", "nosuch=1"], ("--set", "nosuch")),
                        (["--set", "settings.trust_radius_rad=-1"], ("--set", "trust_radius_rad", "-1")),
                        (["--set", "brake_before_turns=2"], ("--set", "brake_before_turns", "2")),
                        (["--set", "first_plan_knot_steps"], ("--set", "first_plan_knot_steps"))):
        _refuses(capsys, "run_scp", argv + ["--out", str(out)], *names, untouched=(out,))
    _refuses(capsys, "run_scp", ["--episodes", "1", "--out", str(under_a_file)], "--out",
             untouched=(under_a_file.parent,))
    _refuses(capsys, "run_scp", ["--episodes", "1", "--video", str(under_a_file)], "--video",
             untouched=(under_a_file.parent,))
    assert not (tmp_path / "v.gif").exists()


def test_train_validates_every_input_before_creating_its_output(capsys, tmp_path, demos, truncated, under_a_file):
    out = tmp_path / "run"
    base = ["--algo", "sac", "--out", str(out), "--timesteps", "10"]
    bad_yaml = tmp_path / "bad.yml"
    bad_yaml.write_text("NaoReachBox-v0: [unclosed\n  : :")
    not_a_mapping = tmp_path / "list.yml"
    not_a_mapping.write_text("NaoReachBox-v0: [1, 2]\n")
    bad_steps = tmp_path / "steps.yml"
    bad_steps.write_text("NaoReachBox-v0:\n  policy: MultiInputPolicy\n  n_timesteps: lots\n")
    bad_kwargs = tmp_path / "kwargs.yml"
    bad_kwargs.write_text("NaoReachBox-v0:\n  policy: MultiInputPolicy\n  env_kwargs:\n    no_such_option: 1\n")
    no_entry = tmp_path / "other.yml"
    no_entry.write_text("SomeOtherEnv-v0:\n  policy: MultiInputPolicy\n")
    cases = [
        (["--demos", str(truncated)], ("--demos", str(truncated))),
        (["--demos", str(tmp_path / "absent.npz")], ("--demos", "absent.npz")),
        (["--conf-file", str(bad_yaml)], ("--conf-file", "bad.yml")),
        (["--conf-file", str(no_entry)], ("--conf-file", "other.yml")),
        (["--conf-file", str(not_a_mapping)], ("--conf-file", "list.yml")),
        (["--conf-file", str(bad_steps)], ("--conf-file", "n_timesteps='lots'")),
        (["--conf-file", str(bad_kwargs)], ("--conf-file", "no_such_option")),
        (["--conf-file", str(tmp_path / "absent.yml")], ("--conf-file", "absent.yml")),
        (["--resume"], ("--resume", "no checkpoint")),
        (["--seed", "-1"], ("--seed", "-1")),
        (["--seed", "99999", "--n-envs", "2"], ("--seed", "99999")),
        (["--timesteps", "0"], ("--timesteps", "0")),
        (["--env", "Nope-v0"], ("--env", "Nope-v0")),
        (["--n-envs", "0"], ("--n-envs", "0")),
        (["--eval-every", "0"], ("--eval-every", "0")),
        (["--eval-episodes", "0"], ("--eval-episodes", "0")),
        (["--final-eval-episodes", "60000"], ("--final-eval-episodes", "60000")),
        (["--checkpoint-every", "-1"], ("--checkpoint-every", "-1")),
        (["--bc-epochs", "-1"], ("--bc-epochs", "-1")),
        (["--critic-warmup", "-1"], ("--critic-warmup", "-1")),
        (["--progress-interval", "0"], ("--progress-interval", "0")),
        (["--all-demos"], ("--all-demos",)),
        (["--demos", str(demos), "--n-envs", "2"], ("--n-envs", "2")),
    ]
    for extra, names in cases:
        _refuses(capsys, "train", base + extra, *names)
        assert not out.exists(), extra
    _refuses(capsys, "train", ["--algo", "dqn", "--out", str(out)], "--algo", "dqn")
    _refuses(capsys, "train", ["--algo", "sac", "--out", str(under_a_file)], "--out", untouched=(under_a_file.parent,))
    # An existing run is not changed by a rejected resume.
    out.mkdir()
    (out / "evaluations.json").write_text("[]")
    _refuses(capsys, "train", base + ["--resume"], "--resume", untouched=(out,))
    # Demonstrations of another env.
    moving = tmp_path / "moving.npz"
    data = load_dataset(demos)
    save_dataset(moving, type(data)(data.arrays, {**data.metadata, "env_id": "NaoReachMovingBox-v0"}))
    _refuses(capsys, "train", ["--algo", "sac", "--out", str(tmp_path / "run2"), "--demos", str(moving)], "--demos",
             "NaoReachMovingBox-v0")
    assert not (tmp_path / "run2").exists()


SMALL_SAC = """
NaoReachBox-v0:
  policy: 'MultiInputPolicy'
  buffer_size: 1000
  batch_size: 32
  learning_starts: 50
  policy_kwargs: "dict(net_arch=[8, 8])"
"""


def test_training_prints_progress_lines_unless_quiet(capsys, tmp_path):
    conf = tmp_path / "sac.yml"
    conf.write_text(SMALL_SAC)
    train = _script("train")
    argv = ["--algo", "sac", "--conf-file", str(conf), "--timesteps", "120", "--eval-every", "100",
            "--eval-episodes", "1", "--final-eval-episodes", "1", "--progress-interval", "0.001"]
    assert train.main(argv + ["--out", str(tmp_path / "loud")]) == 0
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.startswith("training: ")]
    assert len(lines) >= 2 and lines[-1].startswith("training: 120/120 steps (100 %)") and "steps/s" in lines[-1]
    assert "final evaluation: 1/1 done" in captured.err
    assert "saved" in captured.out
    assert train.main(argv + ["--out", str(tmp_path / "quiet"), "--quiet"]) == 0
    captured = capsys.readouterr()
    assert "training:" not in captured.err and captured.out == ""
    assert (tmp_path / "quiet" / "model.zip").is_file()
    # --no-progress (in the shipped agents' recorded commands) drops the progress, keeps the result.
    assert train.main(argv + ["--out", str(tmp_path / "plain"), "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "training:" not in captured.err and "saved" in captured.out


def test_agent_scripts_refuse_bad_input(capsys, tmp_path, under_a_file):
    agent = _agent_copy(tmp_path)
    out = tmp_path / "eval.json"
    for script in ("evaluate_agent", "diagnose_agent"):
        for argv, names in (([str(tmp_path / "absent")], ("agent", "absent")),
                            ([str(agent), "--episodes", "0"], ("--episodes", "0")),
                            ([str(agent), "--episodes", "60000"], ("--episodes", "60000")),
                            ([str(agent), "--checkpoint", "0"], ("--checkpoint", "0")),
                            ([str(agent), "--checkpoint", "100"], ("--checkpoint", "100"))):
            _refuses(capsys, script, argv + ["--out", str(out)], *names, untouched=(out,))
        _refuses(capsys, script, [str(agent), "--out", str(under_a_file)], "--out", untouched=(under_a_file.parent,))
    _refuses(capsys, "diagnose_agent", [str(agent), "--near", "0", "--out", str(out)], "--near", "0", untouched=(out,))
    meta = json.loads((agent / "metadata.json").read_text())
    (agent / "metadata.json").write_text(json.dumps({k: v for k, v in meta.items() if k != "env_id"}))
    for script in ("evaluate_agent", "diagnose_agent"):
        _refuses(capsys, script, [str(agent), "--out", str(out)], "agent", "env_id", untouched=(out,))
    (agent / "metadata.json").write_text(json.dumps({**meta, "env_id": "Gone-v3"}))
    _refuses(capsys, "evaluate_agent", [str(agent), "--out", str(out)], "agent", "Gone-v3", untouched=(out,))


def test_evaluate_agent_reports_progress_and_writes_out(capsys, tmp_path):
    out = tmp_path / "eval.json"
    assert _script("evaluate_agent").main([str(SHIPPED), "--episodes", "2", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "episodes: 2/2 done" in captured.err and "success" in captured.out
    assert json.loads(out.read_text())["episodes"] == 2
    assert _script("evaluate_agent").main([str(SHIPPED), "--episodes", "1", "--quiet"]) == 0
    assert capsys.readouterr() == ("", "")


def test_export_agent_refuses_bad_input_and_writes_nothing(capsys, tmp_path):
    dest = tmp_path / "exported"
    run = _agent_copy(tmp_path, "run")
    raw = (run / "model.zip").read_bytes()
    (run / "model.zip").write_bytes(raw[: len(raw) // 2])  # a truncated model
    _refuses(capsys, "export_agent", [str(run), "--out", str(dest)], "run", "model.zip", untouched=(dest,))
    # An earlier export is kept as it was.
    shutil.copytree(SHIPPED, dest)
    _refuses(capsys, "export_agent", [str(run), "--out", str(dest)], "run", "model.zip", untouched=(dest,))
    shutil.rmtree(dest)
    (run / "model.zip").write_bytes(raw)
    meta = json.loads((run / "metadata.json").read_text())
    (run / "metadata.json").write_text(json.dumps({k: v for k, v in meta.items() if k != "env_id"}))
    _refuses(capsys, "export_agent", [str(run), "--out", str(dest)], "run", "env_id", untouched=(dest,))
    (run / "metadata.json").write_text(json.dumps(meta))
    _refuses(capsys, "export_agent", [str(tmp_path / "absent"), "--out", str(dest)], "run", "absent",
             untouched=(dest,))
    _refuses(capsys, "export_agent", [str(run), "--out", str(dest), "--best"], "run", "best", untouched=(dest,))
    _refuses(capsys, "export_agent", [str(run), "--out", str(dest), "--best", "--episodes", "0"], "--episodes",
             untouched=(dest,))
    _refuses(capsys, "export_agent", [str(run), "--out", str(run)], "--out", untouched=(run,))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no temporary directory left behind


def test_export_agent_replaces_an_earlier_export(capsys, tmp_path):
    dest = tmp_path / "exported"
    shutil.copytree(SHIPPED, dest)  # an earlier export, with the hyperparameter file it was trained from
    (dest / "evaluations.npz").write_bytes(b"old")
    run = _agent_copy(tmp_path, "run")
    assert _script("export_agent").main([str(run), "--out", str(dest), "--name", "again", "--quiet"]) == 0
    assert sorted(str(p.relative_to(dest)) for p in dest.rglob("*")) == [
        "NaoReachBox-v0", "NaoReachBox-v0.zip", "NaoReachBox-v0/args.yml", "NaoReachBox-v0/config.yml",
        "NaoReachBox-v0/metadata.json", "NaoReachBox-v0/vecnormalize.pkl", "evaluations.json"]
    assert (dest / "NaoReachBox-v0.zip").read_bytes() == (SHIPPED / "NaoReachBox-v0.zip").read_bytes()
    assert json.loads((dest / "NaoReachBox-v0" / "metadata.json").read_text())["name"] == "again"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exported", "run"]
    # An empty directory holds nothing to lose: it is written too.
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _script("export_agent").main([str(run), "--out", str(empty), "--quiet"]) == 0
    assert (empty / "NaoReachBox-v0.zip").is_file()
    assert capsys.readouterr().out == ""


def test_export_agent_refuses_an_out_that_is_not_an_earlier_export(capsys, tmp_path, monkeypatch):
    """An existing --out that is not an exported agent, one holding the run, or one inside it: exit 2
    naming --out and the path before the agent is loaded or evaluated, every file left as it was."""
    export = _script("export_agent")

    def no_work(*args, **kwargs):
        raise AssertionError("work started before --out was checked")

    monkeypatch.setattr(export, "load_agent", no_work)
    monkeypatch.setattr(export, "evaluate_on_final_seeds", no_work)
    # The directory holding the run (and a file of the user's).
    par = tmp_path / "par"
    shutil.copytree(SHIPPED, par / "run")
    (par / "notes.txt").write_text("keep")
    _refuses(capsys, "export_agent", [str(par / "run"), "--out", str(par), "--episodes", "1", "--quiet"],
             "--out", str(par), untouched=(par,))
    run = _agent_copy(tmp_path, "run")
    (run / "best").mkdir()
    for file in ("model.zip", "vecnormalize.pkl", "metadata.json"):
        shutil.copyfile(run / file, run / "best" / file)
    _refuses(capsys, "export_agent", [str(run), "--out", str(tmp_path), "--best", "--episodes", "1"],
             "--out", str(tmp_path), "holds the run", untouched=(tmp_path,))
    # A directory inside the run, existing or not.
    for inside in (run / "best", run / "sub"):
        _refuses(capsys, "export_agent", [str(run), "--out", str(inside), "--best", "--episodes", "1"],
                 "--out", str(inside), "inside the run", untouched=(run,))
    assert not (run / "sub").exists()
    # A folder of agents (a typo like --out models), a folder of the user's, an export with more in it.
    models = tmp_path / "models"
    shutil.copytree(SHIPPED, models / "sac" / "NaoReachBox-v0_1")
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "notes.txt").write_text("keep")
    extra_file, extra_dir = tmp_path / "extra_file", tmp_path / "extra_dir"
    for dest in (extra_file, extra_dir):
        shutil.copytree(SHIPPED, dest)
    (extra_file / "notes.txt").write_text("keep")
    (extra_dir / "NaoReachBox-v0" / "logs").mkdir()
    for dest, why in ((models, "not an exported agent directory"), (notes, "not an exported agent directory"),
                      (extra_file, "'notes.txt'"), (extra_dir, "NaoReachBox-v0/logs")):
        _refuses(capsys, "export_agent", [str(run), "--out", str(dest), "--episodes", "1"], "--out", str(dest), why,
                 untouched=(dest,))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["extra_dir", "extra_file", "models", "notes", "par", "run"]


def test_summarise_seeds_refuses_a_run_given_twice(capsys, tmp_path):
    out = tmp_path / "summary.json"
    run = tmp_path / "sac_a"
    shutil.copytree(SHIPPED, run)
    for argv, names in (([str(run), str(run)], (str(run), "same run directory")),
                        ([str(run), str(run / "NaoReachBox-v0")], (str(run / "NaoReachBox-v0"), "same run directory"))):
        _refuses(capsys, "summarise_seeds", argv + ["--out", str(out)], *names, untouched=(out,))
    twin = tmp_path / "sac_b"
    shutil.copytree(SHIPPED, twin)  # a copy: the same training seed
    _refuses(capsys, "summarise_seeds", [str(run), str(twin), "--out", str(out)], str(run), str(twin), "seed=11",
             untouched=(out,))


def test_merge_demos_and_plot_curves_write_their_outputs(capsys, tmp_path, demos):
    data = load_dataset(demos)
    other = save_dataset(tmp_path / "other.npz", type(data)(data.arrays, {**data.metadata, "seeds": [13, 14]}))
    out = tmp_path / "merged.npz"
    assert _script("merge_demos").main(["--out", str(out), str(demos), str(other)]) == 0
    merged = load_dataset(out)
    assert len(merged) == 2 * len(data) and merged.metadata["seeds"] == [3, 4, 13, 14]
    assert f"wrote {out}" in capsys.readouterr().out
    png = tmp_path / "curves" / "c.png"
    assert _script("plot_curves").main(["--run", f"sac={SHIPPED}", "--out", str(png), "--quiet"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and capsys.readouterr().out == ""


def test_run_scp_writes_its_summary(capsys, tmp_path):
    out = tmp_path / "scp.json"
    assert _script("run_scp").main(["--episodes", "1", "--seed-start", "100003", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    saved = json.loads(out.read_text())
    assert saved["seeds"] == [100003] and saved["summary"]["episodes"] == 1
    assert "seed 100003:" in captured.out and "episodes: 1/1 done" in captured.err
    slowest = saved["summary"]["slowest_decision_ms"]
    assert slowest["max"] == max(saved["episodes"][0]["decision_ms"]) and saved["planning_deadline_s"] is None
    assert "slowest decision of each episode" in captured.out
    # Every planner call of the first plan, by tier and source, and the table that sums them.
    calls = saved["first_plan_attempts"][0]
    assert calls and sum(c["taken"] for c in calls) == 1 and calls[-1]["taken"]
    assert {c["tier"] for c in calls} <= {"first", "fallback", "tight"}
    table = saved["summary"]["first_plan_attempts"]
    assert sum(row["calls"] for row in table.values()) == len(calls)
    last = f"{calls[-1]['tier']}/{calls[-1]['source']}" + ("/rounded" if calls[-1]["rounded"] else "")
    assert table[last]["taken"] == 1 and "first-plan planner calls" in captured.out
    assert sum(row["ms"] for row in table.values()) == pytest.approx(sum(c["ms"] for c in calls))
    # With a deadline the same scenario is planned (the search resumes while the arm holds).
    assert _script("run_scp").main(["--episodes", "1", "--seed-start", "100003", "--planning-deadline", "0.05",
                                    "--set", "brake_before_turns=False", "--out", str(out)]) == 0
    timed = json.loads(out.read_text())
    assert timed["planning_deadline_s"] == 0.05 and timed["summary"]["success_rate"] == saved["summary"]["success_rate"]
    assert saved["config_overrides"] == [] and timed["config_overrides"] == ["brake_before_turns=False"]
