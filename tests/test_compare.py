"""The comparison (nao_reach_compare, scripts/compare.py): end to end on a small suite, the
intervals, identity across backends and worker counts, and every bad input."""

from __future__ import annotations

import csv
import json
import math
import shutil
import time
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

from nao_reach_compare.cli import main, run_comparison
from nao_reach_compare.policies import PolicySpec, resolve_policies, validate_agents
from nao_reach_compare.report import (CSV_COLUMNS, PLOT_FILES, REPORT_HTML, RESULTS_FILE, TERMINAL_WIDTH,
                                     render_terminal_table)
from nao_reach_compare.runner import make_tasks, run_tasks, without_timing
from nao_reach_compare.stats import bootstrap_mean_ci, wilson_interval
from nao_reach_env.seeds import seed_range

ENV_ID = "NaoReachBox-v0"
N_EPISODES = 3
POLICIES = ["line", "random", "scp"]


def _make_agent(directory: Path) -> Path:
    """A tiny SAC agent directory in the documented format (model.zip, metadata.json)."""
    import gymnasium as gym
    from stable_baselines3 import SAC

    import nao_reach_env  # noqa: F401

    directory.mkdir(parents=True)
    env = gym.make(ENV_ID)
    t0 = time.perf_counter()
    model = SAC("MultiInputPolicy", env, learning_starts=50, seed=0, device="cpu",
                policy_kwargs={"net_arch": [16, 16]})
    model.learn(60)
    model.save(directory / "model.zip")
    env.close()
    meta = {"algo": "sac", "env_id": ENV_ID, "env_kwargs": {}, "total_timesteps": 60,
            "wall_time_s": time.perf_counter() - t0, "seed": 0, "command": "test", "git_revision": None,
            "packages": {}, "hyperparams": {}, "final_evaluation": None}
    (directory / "metadata.json").write_text(json.dumps(meta))
    return directory


@pytest.fixture(scope="module")
def agent_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _make_agent(tmp_path_factory.mktemp("models") / "tiny_sac")


@pytest.fixture(scope="module")
def serial_run(agent_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The CLI, one worker, on the small suite; returns DIR."""
    out = tmp_path_factory.mktemp("compare") / "out"
    rc = main(["--episodes", str(N_EPISODES), "--out", str(out), "--policies", *POLICIES, str(agent_dir),
               "--quiet"])
    assert rc == 0
    return out


def _listing(path: Path) -> list[str]:
    return sorted(p.name for p in path.iterdir()) if path.exists() else []


# ------------------------------------------------------------------ intervals
def test_wilson_interval_known_values() -> None:
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=5e-4) and hi == pytest.approx(0.9433, abs=5e-4)
    assert wilson_interval(0, 10) == (0.0, pytest.approx(0.2775, abs=5e-4))
    assert wilson_interval(10, 10) == (pytest.approx(0.7225, abs=5e-4), 1.0)
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=5e-4) and hi == pytest.approx(0.5962, abs=5e-4)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    with pytest.raises(ValueError, match="successes=11"):
        wilson_interval(11, 10)


def test_bootstrap_mean_ci_on_known_samples() -> None:
    assert bootstrap_mean_ci([2.0, 2.0, 2.0]) == (2.0, 2.0)
    assert bootstrap_mean_ci([5.0, float("nan")]) == (5.0, 5.0)
    assert all(math.isnan(v) for v in bootstrap_mean_ci([float("nan")]))
    sample = np.random.default_rng(1).normal(10.0, 2.0, size=400)
    lo, hi = bootstrap_mean_ci(sample, seed=3)
    half = 1.96 * sample.std(ddof=1) / math.sqrt(sample.size)
    assert lo < sample.mean() < hi
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.1)
    assert lo == pytest.approx(sample.mean() - half, abs=0.05)
    assert hi == pytest.approx(sample.mean() + half, abs=0.05)
    assert bootstrap_mean_ci(sample, seed=3) == (lo, hi)  # seeded: a pure function
    # 0/1 data: the bootstrap interval of a mean of 8 ones in 10 is about the normal one.
    lo, hi = bootstrap_mean_ci([1] * 8 + [0] * 2, n_resamples=20000)
    assert lo == pytest.approx(0.5, abs=0.11) and hi == pytest.approx(1.0, abs=1e-12)


# ------------------------------------------------------------------ end to end
def test_end_to_end_files_schema_and_intervals(serial_run: Path, agent_dir: Path) -> None:
    names = POLICIES + ["tiny_sac"]
    expected = {"results.json", "comparison.json", "comparison.md", "episodes.csv", REPORT_HTML,
                *PLOT_FILES.values()}
    assert set(_listing(serial_run)) == expected  # nothing else (no temporary files)
    for plot in PLOT_FILES.values():
        assert (serial_run / plot).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    comparison = json.loads((serial_run / "comparison.json").read_text())
    for key in ("schema", "env_id", "episodes", "seeds", "showcase_seed", "policies", "intervals", "run"):
        assert key in comparison, key
    machine = comparison["run"]["machine"]
    assert machine["cpus"] >= 1 and machine["python"] and machine["platform"] and "cpu_model" in machine
    assert comparison["run"]["backend"] == "serial" and comparison["run"]["workers"] == 1
    assert comparison["run"]["command"].startswith("python scripts/compare.py --episodes 3 ")
    assert comparison["env_id"] == ENV_ID
    assert comparison["episodes"] == N_EPISODES
    assert comparison["seeds"] == seed_range("comparison", N_EPISODES)
    assert list(comparison["policies"]) == names

    with (serial_run / "episodes.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == len(names) * N_EPISODES
    pairs = {(n, s) for n in names for s in comparison["seeds"]}
    assert {(r["policy"], int(r["seed"])) for r in rows} == pairs

    per_policy_keys = ("success_rate", "collision_rate", "success_ci95", "collision_ci95",
                       "decision_ms_median", "decision_ms_p95", "final_distance_m_mean",
                       "final_distance_m_ci95", "hand_path_m_mean",
                       "joint_path_rad_mean", "jerk_rms_rad_s3_mean", "steps_to_success_mean",
                       "training_timesteps", "training_wall_time_s", "successes", "collisions", "episodes")
    for name in names:
        p = comparison["policies"][name]
        for key in per_policy_keys:
            assert key in p, (name, key)
        mine = [r for r in rows if r["policy"] == name]
        k = sum(int(r["success"]) for r in mine)
        c = sum(int(r["collision"]) for r in mine)
        assert p["successes"] == k and p["success_rate"] == pytest.approx(k / N_EPISODES)
        assert p["collisions"] == c and p["collision_rate"] == pytest.approx(c / N_EPISODES)
        assert p["success_ci95"] == pytest.approx(list(wilson_interval(k, N_EPISODES)))
        assert p["collision_ci95"] == pytest.approx(list(wilson_interval(c, N_EPISODES)))
        distances = [float(r["final_distance_m"]) for r in mine]
        assert p["final_distance_m_mean"] == pytest.approx(np.mean(distances))
        assert p["final_distance_m_ci95"] == pytest.approx(list(bootstrap_mean_ci(distances, seed=0)))
        assert p["decision_ms_median"] > 0 and p["decision_ms_p95"] >= p["decision_ms_median"]
    agent = comparison["policies"]["tiny_sac"]
    meta = json.loads((agent_dir / "metadata.json").read_text())
    assert agent["training_timesteps"] == 60
    assert agent["training_wall_time_s"] == pytest.approx(meta["wall_time_s"])
    assert comparison["policies"]["line"]["training_timesteps"] is None
    # The obstacle-blind line hits the box in the sampled scenarios (the sampler makes sure it would).
    assert comparison["policies"]["line"]["collision_rate"] > 0

    md = (serial_run / "comparison.md").read_text()
    for name in names:
        assert f"| {name} |" in md

    results = json.loads((serial_run / "results.json").read_text())
    for name in names:  # each policy's decisions in all, and where the report says so
        total = sum(sum(r["decision_ms"]) for r in results["episodes"] if r["policy"] == name) / 1e3
        p = comparison["policies"][name]
        assert p["decision_ms_mean"] * p["decisions"] / 1e3 == pytest.approx(total) and total > 0
        assert f"{name} {total:.1f} s" in md
    wall = comparison["run"]["wall_time_s"]
    assert f"of the run's {wall:.0f} s ({wall:.0f} s on 1 worker)" in md
    showcase = [r for r in results["episodes"] if r["seed"] == comparison["showcase_seed"]]
    assert len(showcase) == len(names) and all(len(r["hand_positions_m"]) == r["steps"] + 1 for r in showcase)
    assert all(len(r["joint_rad"]) == r["steps"] + 1 for r in showcase)


def test_report_only_rebuilds_the_report(serial_run: Path, tmp_path: Path) -> None:
    before = (serial_run / "comparison.json").read_text()
    (serial_run / "comparison.md").unlink()
    (serial_run / PLOT_FILES["showcase"]).unlink()
    assert main(["--report-only", str(serial_run), "--quiet"]) == 0
    assert (serial_run / "comparison.md").is_file() and (serial_run / PLOT_FILES["showcase"]).is_file()
    assert (serial_run / "comparison.json").read_text() == before
    assert main(["--report-only", str(tmp_path / "nowhere"), "--quiet"]) != 0


def test_report_only_writes_where_out_says(serial_run: Path, tmp_path: Path) -> None:
    listing = _listing(serial_run)
    stamps = {name: (serial_run / name).stat().st_mtime_ns for name in listing}
    out = tmp_path / "elsewhere"
    assert main(["--report-only", str(serial_run), "--out", str(out), "--quiet"]) == 0
    assert _listing(out) == listing  # results.json too, so that OUT can be rebuilt in turn
    assert (out / "comparison.json").read_text() == (serial_run / "comparison.json").read_text()
    assert json.loads((out / "results.json").read_text()) == json.loads((serial_run / "results.json").read_text())
    assert {name: (serial_run / name).stat().st_mtime_ns for name in listing} == stamps  # SRC untouched


def _broken_copy(serial_run: Path, tmp_path: Path, change: Callable[[dict], None]) -> Path:
    src = tmp_path / "src"
    src.mkdir()
    results = json.loads((serial_run / "results.json").read_text())
    change(results)
    (src / "results.json").write_text(json.dumps(results))
    (src / "comparison.md").write_text("the old report")
    return src


@pytest.mark.parametrize("change, needle", [
    (lambda r: r.update(episodes=[]), "episodes=[]"),
    (lambda r: r["episodes"][1].pop("steps"), "episodes[1] lacks the fields ['steps']"),
    (lambda r: r["episodes"][0].update(policy="nobody"), "episodes[0].policy='nobody'"),
    (lambda r: r.update(episodes=[e for e in r["episodes"] if e["policy"] != "line"]), "no episodes of the policies ['line']"),
    (lambda r: r["episodes"][2].update(decision_ms=[]), "episodes[2].decision_ms=[]"),
    (lambda r: r.pop("seeds"), "lacks the fields ['seeds']"),
])
def test_report_only_checks_the_results_before_writing(serial_run: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture, change: Callable[[dict], None],
                                                       needle: str) -> None:
    src = _broken_copy(serial_run, tmp_path, change)
    before = {p.name: p.read_bytes() for p in src.iterdir()}
    for args in (["--report-only", str(src)], ["--report-only", str(src), "--out", str(src)]):
        assert main(args + ["--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err and "--report-only=" in err, err
        assert {p.name: p.read_bytes() for p in src.iterdir()} == before
    out = tmp_path / "out"
    assert main(["--report-only", str(src), "--out", str(out), "--quiet"]) == 2
    assert not out.exists()


def test_report_only_with_unreadable_results(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    src = tmp_path / "src"
    src.mkdir()
    (src / "results.json").write_text("{truncated")
    assert main(["--report-only", str(src), "--quiet"]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    (src / "results.json").write_text("[1, 2]")
    assert main(["--report-only", str(src), "--quiet"]) == 2
    assert "not an object" in capsys.readouterr().err
    assert _listing(src) == ["results.json"]



def _snapshot(path: Path) -> dict[str, tuple[bytes, int]]:
    """Every entry of ``path`` (hidden ones too): its bytes and modification time."""
    return {p.name: (p.read_bytes() if p.is_file() else b"", p.stat().st_mtime_ns) for p in path.iterdir()}


def _set(where: Callable[[dict], dict], field: str, value: object) -> Callable[[dict], None]:
    return lambda r: where(r).__setitem__(field, value)


@pytest.mark.parametrize("change, needles", [
    (_set(lambda r: r["episodes"][0], "goal_m", [1]), ("episodes[0].goal_m=[1]", "(policy 'line', seed ")),
    (_set(lambda r: r["episodes"][1], "steps", "x"), ("episodes[1].steps='x'", "integer")),
    (_set(lambda r: r["episodes"][2], "success", "yes"), ("episodes[2].success='yes'", "true or false")),
    (_set(lambda r: r["episodes"][3], "final_distance_m", None),
     ("episodes[3].final_distance_m=None", "finite")),
    (_set(lambda r: r["episodes"][0], "final_distance_m", math.nan),
     ("episodes[0].final_distance_m=nan", "finite")),
    (_set(lambda r: r, "control_dt_s", -1), ("control_dt_s=-1", "positive")),
    (_set(lambda r: r["episodes"][0], "seed", [1]), ("episodes[0].seed=[1]", "integer")),
    (_set(lambda r: r["episodes"][0], "hand_positions_m", [[0.1, 0.2]]),
     ("episodes[0].hand_positions_m=[[0.1, 0.2]]",)),
    (_set(lambda r: r["policies"][0], "training_timesteps", "many"),
     ("policies[0].training_timesteps='many'",)),
], ids=["goal_m", "steps", "success", "final_distance_null", "final_distance_nan", "control_dt_s", "seed",
        "hand_positions_m", "training_timesteps"])
def test_report_only_rejects_bad_values_and_leaves_src_as_it_was(serial_run: Path, tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture,
                                                                 change: Callable[[dict], None],
                                                                 needles: tuple[str, ...]) -> None:
    src = tmp_path / "src"
    shutil.copytree(serial_run, src)  # a whole earlier report beside the results
    results = json.loads((src / "results.json").read_text())
    change(results)
    (src / "results.json").write_text(json.dumps(results))
    before = _snapshot(src)
    out = tmp_path / "out"
    for args in (["--report-only", str(src)], ["--report-only", str(src), "--out", str(out)]):
        assert main(args + ["--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--report-only=" in err, err
        for needle in needles:
            assert needle in err, (needle, err)
        assert _snapshot(src) == before
    assert not out.exists()


def test_a_report_that_fails_midway_keeps_the_results_and_nothing_else(serial_run: Path, tmp_path: Path,
                                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """Every file of the report is built before any is moved into place: a failure on the last one
    (the page) changes nothing in SRC; a run, or a report into a new --out, keeps only its
    results.json, from which --report-only builds the report again."""
    import nao_reach_compare.report as report

    def fail(*args: object, **kwargs: object) -> str:
        raise RuntimeError("the page cannot be built")

    monkeypatch.setattr(report, "report_html", fail)
    src = tmp_path / "src"
    shutil.copytree(serial_run, src)
    before = _snapshot(src)
    out = tmp_path / "new" / "out"
    for args in (["--report-only", str(src)], ["--report-only", str(src), "--out", str(out)]):
        with pytest.raises(RuntimeError, match="the page cannot be built"):
            main(args + ["--quiet"])
        assert _snapshot(src) == before
    assert _listing(out) == [RESULTS_FILE]
    assert json.loads((out / RESULTS_FILE).read_text()) == json.loads((src / RESULTS_FILE).read_text())
    run_out = tmp_path / "run"
    run_out.mkdir()
    (run_out / "keep.txt").write_text("untouched")
    with pytest.raises(RuntimeError, match="the page cannot be built"):
        main(["--episodes", "1", "--policies", "line", "--out", str(run_out), "--quiet"])
    assert _listing(run_out) == ["keep.txt", RESULTS_FILE] and (run_out / "keep.txt").read_text() == "untouched"
    monkeypatch.undo()
    assert main(["--report-only", str(run_out), "--quiet"]) == 0
    assert REPORT_HTML in _listing(run_out)


# ------------------------------------------------------------------ terminal output
def test_terminal_output_fits_100_columns_with_full_names(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "out"
    assert main(["--episodes", "2", "--policies", "line", "random", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    # The table and its notes fit; the lines naming the files written carry the (temporary) path.
    table = [ln for ln in lines if not ln.startswith(("wrote ", "report: "))]
    assert len(table) >= 8 and max(len(ln) for ln in table) <= TERMINAL_WIDTH
    for name in ("line", "random"):
        assert any(ln.split()[:1] == [name] for ln in lines), name
    assert lines[-1] == f"report: {out / REPORT_HTML}"
    # Not a terminal: progress as lines on stderr, the last one when every episode is done.
    assert "episodes: 4/4 done" in captured.err

    comparison = json.loads((out / "comparison.json").read_text())
    long_names = {"bc_sac_her_moving_box_long_run_3": "line", "x" * 70: "random"}
    for long_name, like in long_names.items():
        comparison["policies"][long_name] = comparison["policies"][like]
    text = render_terminal_table(comparison)
    assert max(len(ln) for ln in text.splitlines()) <= TERMINAL_WIDTH
    for name in list(comparison["policies"]):
        assert name in text  # whole, on one line
    del comparison["policies"]["x" * 70]
    text = render_terminal_table(comparison)
    assert any(ln.split()[:1] == ["bc_sac_her_moving_box_long_run_3"] for ln in text.splitlines())


# ------------------------------------------------------------------ identity across backends
def test_identical_records_for_1_and_2_workers_and_ray(serial_run: Path, agent_dir: Path) -> None:
    import ray

    serial = json.loads((serial_run / "results.json").read_text())
    specs = [PolicySpec.from_dict(d) for d in serial["policies"]]
    seeds = serial["seeds"]
    tasks = make_tasks(specs, seeds, serial["showcase_seed"])
    reference = [without_timing(r) for r in serial["episodes"]]
    assert len(reference) == len(specs) * len(seeds)
    assert [(r["policy"], r["seed"]) for r in reference] == [(s.name, seed) for s in specs for seed in seeds]

    two = run_tasks(ENV_ID, specs, tasks, workers=2, backend="process")
    assert [without_timing(r) for r in two] == reference

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        on_ray = run_tasks(ENV_ID, specs, tasks, workers=2, backend="ray")
    finally:
        ray.shutdown()
    assert [without_timing(r) for r in on_ray] == reference
    # Something differs between episodes, so the identity is not vacuous.
    outcomes = [{k: v for k, v in r.items() if k not in ("policy", "seed")} for r in reference]
    assert len({json.dumps(r, sort_keys=True) for r in outcomes}) > 1


def test_run_comparison_records_depend_only_on_policy_and_seed() -> None:
    """The same seed run after different episodes gives the same record (no state leaks between episodes)."""
    specs = resolve_policies(["line", "random"])
    seeds = seed_range("comparison", 3)
    forward = run_comparison(ENV_ID, specs, seeds)["episodes"]
    backward = run_tasks(ENV_ID, specs, list(reversed(make_tasks(specs, seeds, seeds[0]))), backend="serial")
    assert [without_timing(r) for r in backward] == [without_timing(r) for r in forward]


# ------------------------------------------------------------------ bad input
@pytest.fixture()
def out_dir(tmp_path: Path) -> Path:
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("untouched")
    return out


def _fails(args: list[str], out: Path, capsys: pytest.CaptureFixture, *needles: str) -> None:
    try:
        rc = main(args)
    except SystemExit as stop:
        rc = stop.code
    err = capsys.readouterr().err
    assert rc == 2, (rc, err)
    assert len(err.strip().splitlines()) == 1, err
    for needle in needles:
        assert needle in err, (needle, err)
    assert _listing(out) == ["keep.txt"] and (out / "keep.txt").read_text() == "untouched"


def test_unknown_policy(out_dir: Path, capsys: pytest.CaptureFixture) -> None:
    _fails(["--episodes", "2", "--out", str(out_dir), "--policies", "line", "no_such_policy"], out_dir,
           capsys, "'no_such_policy'", "unknown policy")


def test_missing_model_file(out_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    agent = tmp_path / "agent_without_model"
    agent.mkdir()
    meta = {"algo": "sac", "total_timesteps": 1, "wall_time_s": 1.0}
    (agent / "metadata.json").write_text(json.dumps(meta))
    _fails(["--episodes", "2", "--out", str(out_dir), "--policies", "line", str(agent)], out_dir, capsys,
           "model.zip", "agent_without_model")
    absent = str(tmp_path / "absent" / "agent")
    _fails(["--episodes", "2", "--out", str(out_dir), "--policies", absent], out_dir, capsys, "absent")


def test_corrupt_model_file(out_dir: Path, agent_dir: Path, tmp_path: Path,
                            capsys: pytest.CaptureFixture) -> None:
    agent = tmp_path / "corrupt_agent"
    agent.mkdir()
    (agent / "metadata.json").write_text((agent_dir / "metadata.json").read_text())
    (agent / "model.zip").write_bytes(b"this is not a zip file")
    _fails(["--episodes", "2", "--out", str(out_dir), "--policies", str(agent)], out_dir, capsys,
           "corrupt_agent", "cannot load")
    # A corrupt agent among those discovered under --models-dir is an error too.
    models = tmp_path / "models"
    models.mkdir()
    agent.rename(models / "corrupt_agent")
    _fails(["--episodes", "2", "--out", str(out_dir), "--models-dir", str(models)], out_dir, capsys,
           "corrupt_agent")


@pytest.mark.parametrize("env_id", ["NoSuchEnv-v9", "CartPole-v1"])
def test_an_env_id_not_of_this_project_is_refused(env_id: str, out_dir: Path, capsys: pytest.CaptureFixture) -> None:
    _fails(["--episodes", "2", "--out", str(out_dir), "--env", env_id, "--policies", "line"], out_dir,
           capsys, f"'{env_id}'", "not one of this project's env ids")


def test_zero_episodes(out_dir: Path, capsys: pytest.CaptureFixture) -> None:
    _fails(["--episodes", "0", "--out", str(out_dir), "--policies", "line"], out_dir, capsys, "--episodes", " 0 ")
    _fails(["--episodes", "-3", "--out", str(out_dir), "--policies", "line"], out_dir, capsys,
           "--episodes", "-3")


@pytest.mark.parametrize("args, needles", [
    (["--episodes", "two"], ("--episodes", "'two'")),
    (["--episodes", "2", "--workers", "0"], ("--workers", "0")),
    (["--episodes", "2", "--workers", "many"], ("--workers", "'many'")),
    (["--episodes", "2", "--showcase-seed", "5"], ("--showcase-seed=5", "not in the suite")),
    (["--episodes", "2", "--no-such-flag"], ("--no-such-flag",)),
    ([], ("--episodes",)),
])
def test_bad_arguments_exit_2_with_one_line(args: list[str], needles: tuple[str, ...], out_dir: Path,
                                            capsys: pytest.CaptureFixture) -> None:
    _fails(args + ["--out", str(out_dir), "--policies", "line"], out_dir, capsys, *needles)


def test_bad_output_directory(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    a_file = tmp_path / "a_file"
    a_file.write_text("untouched")
    for args in (["--episodes", "2", "--policies", "line", "--out", str(a_file)],
                 ["--report-only", str(tmp_path), "--out", str(a_file)]):
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"--out={a_file}" in err, err
        assert a_file.read_text() == "untouched"
    assert main(["--episodes", "2", "--policies", "line"]) == 2
    assert "--out" in capsys.readouterr().err


def test_report_only_refuses_run_arguments(serial_run: Path, capsys: pytest.CaptureFixture) -> None:
    stamps = {p.name: p.stat().st_mtime_ns for p in serial_run.iterdir()}
    assert main(["--report-only", str(serial_run), "--episodes", "3"]) == 2
    assert "--episodes cannot be given" in capsys.readouterr().err
    assert {p.name: p.stat().st_mtime_ns for p in serial_run.iterdir()} == stamps


def test_ray_uses_every_cpu_of_the_cluster_by_default(tmp_path: Path) -> None:
    import ray

    out = tmp_path / "out"
    assert main(["--episodes", "2", "--policies", "line", "--ray-address", "local", "--out", str(out),
                 "--quiet"]) == 0
    assert not ray.is_initialized()
    run = json.loads((out / "comparison.json").read_text())["run"]
    assert run["backend"] == "ray"
    assert run["machine"]["cluster_cpus"] >= 1 and run["workers"] == run["machine"]["cluster_cpus"]


def test_ray_address_that_does_not_answer(out_dir: Path, capsys: pytest.CaptureFixture) -> None:
    t0 = time.perf_counter()
    _fails(["--episodes", "2", "--out", str(out_dir), "--policies", "line", "--ray-address", "127.0.0.1:1"],
           out_dir, capsys, "'127.0.0.1:1'", "does not answer")
    _fails(["--episodes", "2", "--out", str(out_dir), "--policies", "line", "--ray-address",
            "not-an-address"], out_dir, capsys, "'not-an-address'")
    assert time.perf_counter() - t0 < 30


def test_agent_for_another_observation_space_is_rejected(agent_dir: Path) -> None:
    import gymnasium as gym

    env = gym.make(ENV_ID, n_obstacles=2)
    try:
        with pytest.raises(ValueError, match="tiny_sac.*expects observations"):
            validate_agents(resolve_policies([str(agent_dir)]), env)
    finally:
        env.close()


def test_agent_behind_an_observation_wrapper_is_checked_after_it() -> None:
    """The shipped SAC agents see the arm features: their spaces fit the env once transformed."""
    import gymnasium as gym

    shipped = Path(__file__).resolve().parent.parent / "models" / "sac" / "NaoReachBox-v0_2"
    env = gym.make(ENV_ID)
    try:
        (spec,) = validate_agents(resolve_policies([str(shipped)]), env)
        assert spec.training_timesteps and spec.algo == "sac"
    finally:
        env.close()
    env = gym.make(ENV_ID, n_obstacles=2)
    try:
        with pytest.raises(ValueError, match="bc_sac_her_box.*expects observations.*after the agent's observation wrapper"):
            validate_agents(resolve_policies([str(shipped)]), env)
    finally:
        env.close()
