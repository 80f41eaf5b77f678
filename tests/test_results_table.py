"""scripts/results_table.py (nao_reach_compare.readme): the README's results block rewritten from a
real comparison's JSON, the rest of the README untouched, and every bad input refused."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from nao_reach_compare.cli import run_comparison
from nao_reach_compare.policies import resolve_policies
from nao_reach_compare.readme import END_MARKER, START_MARKER, main, readme_table, replace_block
from nao_reach_compare.report import build_comparison
from nao_reach_compare.stats import wilson_interval
from nao_reach_env.seeds import seed_range

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
BEFORE = "# Project\n\nSome text.\n\n"
AFTER = "\nMore text after the table.\n"


@pytest.fixture(scope="module")
def comparison_json(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """comparison.json of a tiny real comparison (the straight line and random actions, 3 scenarios)."""
    results = run_comparison("NaoReachBox-v0", resolve_policies(["line", "random"]),
                             seed_range("comparison", 3),
                             command="python scripts/compare.py --episodes 3 --policies line random --out X")
    path = tmp_path_factory.mktemp("cmp") / "comparison.json"
    path.write_text(json.dumps(build_comparison(results)))
    return path


def _readme(tmp_path: Path, inner: str = "old table\n") -> Path:
    path = tmp_path / "README.md"
    path.write_text(f"{BEFORE}{START_MARKER}\n{inner}{END_MARKER}\n{AFTER}")
    return path


def _block(text: str) -> str:
    return text.split(START_MARKER + "\n", 1)[1].split(END_MARKER, 1)[0]


def test_rewrites_only_the_block(comparison_json: Path, tmp_path: Path,
                                 capsys: pytest.CaptureFixture) -> None:
    readme = _readme(tmp_path)
    assert main(["--json", str(comparison_json), "--out", str(readme)]) == 0
    text = readme.read_text()
    assert text.startswith(BEFORE + START_MARKER + "\n") and text.endswith(END_MARKER + "\n" + AFTER)
    block = _block(text)
    assert "old table" not in block
    comparison = json.loads(comparison_json.read_text())
    rows = [ln for ln in block.splitlines() if ln.startswith("| ") and not ln.startswith("| policy")]
    assert [r.split(" | ")[0][2:] for r in rows] == list(comparison["policies"])
    for row, (name, p) in zip(rows, comparison["policies"].items()):
        lo, hi = wilson_interval(p["successes"], p["episodes"])
        assert row.split(" | ")[1] == f"{100 * p['success_rate']:.1f} % ({100 * lo:.0f}-{100 * hi:.0f})"
        c_lo, c_hi = wilson_interval(p["collisions"], p["episodes"])
        assert row.split(" | ")[2] == f"{100 * p['collision_rate']:.1f} % ({100 * c_lo:.0f}-{100 * c_hi:.0f})"
    # The line that says how the numbers were made: the command and the machine from the JSON.
    machine = comparison["run"]["machine"]
    assert machine["cpu_model"] and machine["cpus"] and machine["python"] and machine["platform"]
    assert f"`{comparison['run']['command']}`" in block
    assert machine["cpu_model"] in block and f"{machine['cpus']} CPUs" in block and machine["python"] in block
    assert "rewrote" in capsys.readouterr().out
    # A second run changes nothing; no temporary file is left beside the README.
    assert main(["--json", str(comparison_json), "--out", str(readme), "--quiet"]) == 0
    assert readme.read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["README.md"]


def test_the_block_is_readme_table(comparison_json: Path) -> None:
    comparison = json.loads(comparison_json.read_text())
    text = replace_block(f"a\n{START_MARKER}\nx\ny\n{END_MARKER}\nb\n", readme_table(comparison))
    assert text == f"a\n{START_MARKER}\n{readme_table(comparison)}{END_MARKER}\nb\n"


def _refused(args: list[str], readme: Path, capsys: pytest.CaptureFixture, *needles: str) -> None:
    before = readme.read_text() if readme.exists() else None
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for needle in needles:
        assert needle in err, (needle, err)
    assert (readme.read_text() if readme.exists() else None) == before


@pytest.mark.parametrize("text", ["no markers at all\n", f"{START_MARKER}\nonly the start\n",
                                  f"{END_MARKER}\n{START_MARKER}\n",
                                  f"{START_MARKER}\n{END_MARKER}\n{START_MARKER}\n{END_MARKER}\n"])
def test_missing_or_misplaced_markers(text: str, comparison_json: Path, tmp_path: Path,
                                      capsys: pytest.CaptureFixture) -> None:
    readme = tmp_path / "README.md"
    readme.write_text(text)
    _refused(["--json", str(comparison_json), "--out", str(readme)], readme, capsys, "--out=", "README.md",
             "results-table")


def test_bad_json(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    readme = _readme(tmp_path)
    absent = tmp_path / "absent.json"
    _refused(["--json", str(absent), "--out", str(readme)], readme, capsys, "--json=", "absent.json",
             "does not exist")
    garbage = tmp_path / "garbage.json"
    garbage.write_text("{not json")
    _refused(["--json", str(garbage), "--out", str(readme)], readme, capsys, "garbage.json", "not valid JSON")
    incomplete = tmp_path / "incomplete.json"
    incomplete.write_text(json.dumps({"env_id": "NaoReachBox-v0", "episodes": 3}))
    _refused(["--json", str(incomplete), "--out", str(readme)], readme, capsys, "incomplete.json",
             "'policies'")
    broken = tmp_path / "broken.json"
    broken.write_text(json.dumps({"env_id": "NaoReachBox-v0", "episodes": 3, "policies": {"line": {}}}))
    _refused(["--json", str(broken), "--out", str(readme)], readme, capsys, "broken.json", "policies")
    _refused(["--json", str(broken), "--out", str(tmp_path / "no_readme.md")], tmp_path / "no_readme.md",
             capsys)


def _script(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "results_table.py"), *args],
                          capture_output=True, text=True, cwd=ROOT, env=ENV)


def test_script_is_the_module(comparison_json: Path, tmp_path: Path) -> None:
    readme = _readme(tmp_path)
    done = _script("--json", str(comparison_json), "--out", str(readme), "--quiet")
    assert done.returncode == 0, done.stderr
    assert done.stdout == ""
    assert "| line |" in readme.read_text()
    missing = tmp_path / "plain.md"
    missing.write_text("no markers\n")
    done = _script("--json", str(comparison_json), "--out", str(missing))
    assert done.returncode == 2 and "results-table:start" in done.stderr.splitlines()[-1]
    assert missing.read_text() == "no markers\n"
