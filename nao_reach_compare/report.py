"""The comparison's report, built from the saved results alone: JSON, Markdown, CSV, plots, the
self-contained page (:mod:`.html_report`) and the terminal table.

The results are checked whole (:func:`validate_results`, against the one description of
``results.json``: :data:`RESULTS_SCHEMA` and the schemas after it) before anything is written; then
every file is built in a temporary directory inside the output directory and all of them are
renamed into place, so that a failure midway leaves the output directory as it was.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np

from nao_reach_env.fileio import atomic_write, atomic_write_json, atomic_write_text
from nao_reach_env.box import BOX_SIZE
from nao_reach_env.robot_spec import N_JOINTS

from .html_report import REPORT_HTML, report_html
from .stats import bootstrap_mean_ci, finite_mean, wilson_interval

__all__ = ["RESULTS_FILE", "COMPARISON_JSON", "COMPARISON_MD", "EPISODES_CSV", "PLOT_FILES", "PLOT_TITLES",
           "REPORT_HTML", "CSV_COLUMNS", "SCHEMA", "RESULTS_SCHEMA", "RESULTS_OPTIONAL", "POLICY_SCHEMA",
           "POLICY_OPTIONAL", "EPISODE_SCHEMA", "PATH_SCHEMA", "TERMINAL_WIDTH", "summarise_policy",
           "build_comparison", "markdown_table", "table_rows", "episodes_csv", "rich_table",
           "render_terminal_table", "validate_results", "write_results", "load_results", "write_report"]

SCHEMA = "naoreach-comparison/1"
RESULTS_FILE = "results.json"
COMPARISON_JSON = "comparison.json"
COMPARISON_MD = "comparison.md"
EPISODES_CSV = "episodes.csv"
PLOT_FILES = {
    "rates": "success_collision.png",
    "obstacle_size": "success_vs_obstacle_size.png",
    "distributions": "distributions.png",
    "showcase": "showcase.png",
}
PLOT_TITLES = {
    "rates": "Success and collision rates (95 % Wilson intervals)",
    "obstacle_size": "Success against obstacle size",
    "distributions": "Hand path length and decision time",
    "showcase": "The hand's path on the showcase scenario",
}
TERMINAL_WIDTH = 100  # columns of the table printed by scripts/compare.py
CSV_COLUMNS = ("policy", "seed", "success", "collision", "collision_pairs", "steps", "steps_to_success",
               "final_distance_m", "total_reward", "hand_path_m", "joint_path_rad", "jerk_rms_rad_s3",
               "obstacle_half_extent_m", "decision_ms_median", "decision_ms_p95", "decision_ms_max")
# Per-episode quantities reported as a mean with a bootstrap interval: (record field, summary key).
MEAN_FIELDS = (("final_distance_m", "final_distance_m"), ("hand_path_m", "hand_path_m"),
               ("joint_path_rad", "joint_path_rad"), ("jerk_rms_rad_s3", "jerk_rms_rad_s3"),
               ("steps_to_success", "steps_to_success"), ("steps", "steps"))


def _clean(x: Any) -> Any:
    """NaN and inf -> None, recursively (JSON has no NaN)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def summarise_policy(records: Sequence[dict], spec: dict, bootstrap_seed: int = 0) -> dict[str, Any]:
    """One policy's metrics over its episodes, with 95 % intervals (Wilson for rates, bootstrap for means)."""
    n = len(records)
    successes = sum(r["success"] for r in records)
    collisions = sum(r["collision"] for r in records)
    out: dict[str, Any] = {
        "kind": spec["kind"],
        "description": spec["description"],
        "path": spec.get("path"),
        "episodes": n,
        "successes": successes,
        "success_rate": successes / n if n else math.nan,
        "success_ci95": list(wilson_interval(successes, n)),
        "collisions": collisions,
        "collision_rate": collisions / n if n else math.nan,
        "collision_ci95": list(wilson_interval(collisions, n)),
    }
    for field, key in MEAN_FIELDS:
        values = [math.nan if r[field] is None else float(r[field]) for r in records]
        out[f"{key}_mean"] = finite_mean(values)
        out[f"{key}_ci95"] = list(bootstrap_mean_ci(values, seed=bootstrap_seed))
    decisions = (np.concatenate([np.asarray(r["decision_ms"], dtype=float) for r in records]) if n
                 else np.zeros(0))
    out["decision_ms_median"] = float(np.median(decisions)) if decisions.size else math.nan
    out["decision_ms_p95"] = float(np.percentile(decisions, 95)) if decisions.size else math.nan
    out["decision_ms_mean"] = float(decisions.mean()) if decisions.size else math.nan
    out["decision_ms_max"] = float(decisions.max()) if decisions.size else math.nan
    out["decisions"] = int(decisions.size)
    out["training_timesteps"] = spec.get("training_timesteps")
    out["training_wall_time_s"] = spec.get("training_wall_time_s")
    return out


def build_comparison(results: dict) -> dict[str, Any]:
    """The content of ``comparison.json`` from the saved results (see :func:`write_results`)."""
    by_policy: dict[str, list[dict]] = {s["name"]: [] for s in results["policies"]}
    for r in results["episodes"]:
        by_policy[r["policy"]].append(r)
    policies = {s["name"]: summarise_policy(by_policy[s["name"]], s) for s in results["policies"]}
    return _clean({
        "schema": SCHEMA,
        "env_id": results["env_id"],
        "episodes": len(results["seeds"]),
        "seeds": list(results["seeds"]),
        "seed_range": results.get("seed_range"),
        "showcase_seed": results.get("showcase_seed"),
        "intervals": {"rates": "Wilson score, 95 %",
                      "means": "percentile bootstrap of the mean, 2000 resamples, seed 0, 95 %"},
        "jerk": "RMS over steps and joints of the third difference of joint angles / dt^3 (rad/s^3)",
        "run": results.get("run", {}),
        "policies": policies,
    })


def _fmt(x: Optional[float], spec: str) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def _percent(x: Optional[float], spec: str) -> str:
    return _fmt(None if x is None else x * 100, spec)


def _rate(p: dict, key: str) -> str:
    lo, hi = p[f"{key}_ci95"]
    return f"{_percent(p[f'{key}_rate'], '.1f')} % ({_percent(lo, '.0f')}-{_percent(hi, '.0f')})"


def _mean(p: dict, key: str, spec: str, ci: bool = True) -> str:
    lo, hi = p[f"{key}_ci95"]
    if p[f"{key}_mean"] is None:
        return "-"
    if not ci:
        return _fmt(p[f"{key}_mean"], spec)
    return f"{_fmt(p[f'{key}_mean'], spec)} ({_fmt(lo, spec)}-{_fmt(hi, spec)})"


def _training(p: dict) -> str:
    steps, wall = p.get("training_timesteps"), p.get("training_wall_time_s")
    if steps is None and wall is None:
        return "-"
    return f"{_fmt(steps, ',d') if steps is not None else '-'} / {_fmt(wall, '.0f')} s"


TABLE_COLUMNS = ("policy", "success", "collision", "final distance m", "hand path m", "joint path rad",
                 "jerk rad/s^3", "steps to success", "decision ms median / p95", "training steps / wall")


def _rows(comparison: dict, ci: bool = True) -> list[list[str]]:
    rows = []
    for name, p in comparison["policies"].items():
        decision = f"{_fmt(p['decision_ms_median'], '.2f')} / {_fmt(p['decision_ms_p95'], '.1f')}"
        rows.append([name, _rate(p, "success"), _rate(p, "collision"),
                     _mean(p, "final_distance_m", ".3f", ci), _mean(p, "hand_path_m", ".3f", ci), _mean(p, "joint_path_rad", ".2f", ci),
                     _mean(p, "jerk_rms_rad_s3", ".0f", ci), _mean(p, "steps_to_success", ".1f", ci),
                     decision, _training(p)])
    return rows


def table_rows(comparison: dict) -> tuple[tuple[str, ...], list[list[str]]]:
    """The table's header and rows (one per policy, 95 % intervals in brackets), as text."""
    return TABLE_COLUMNS, _rows(comparison)


def markdown_table(comparison: dict) -> str:
    """``comparison.md``: the table of every policy, 95 % intervals in brackets."""
    lines = [f"# Comparison on {comparison['env_id']}, {comparison['episodes']} scenarios", "",
             f"Scenario seeds {comparison['seeds'][0]}-{comparison['seeds'][-1]} (the `comparison` range), "
             "the same for every policy. In brackets: 95 % intervals (Wilson for rates, bootstrap for "
             "means). Means are over every episode, steps to success over successful ones; jerk is the RMS "
             "joint jerk; decision time is per step over every step of every episode.", "",
             "| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "---|" * len(TABLE_COLUMNS)]
    lines += ["| " + " | ".join(row) + " |" for row in _rows(comparison)]
    lines += ["", decision_time_line(comparison)]
    return "\n".join(lines) + "\n"


def decision_time_line(comparison: dict) -> str:
    """Each policy's decisions summed over every step of every episode (seconds of CPU), beside
    the run's wall time times its workers: where a comparison's time goes."""
    run = comparison.get("run") or {}
    shares = ", ".join(f"{name} {_fmt(p['decision_ms_mean'] * p['decisions'] / 1e3, '.1f')} s"
                       for name, p in comparison["policies"].items())
    wall, workers = run.get("wall_time_s"), run.get("workers")
    total = (f" of the run's {_fmt(wall * workers, '.0f')} s ({_fmt(wall, '.0f')} s on {workers} "
             f"worker{'s' if workers != 1 else ''})" if wall is not None and workers else "")
    return f"Decision time in all: {shares}{total}; the rest is the simulation, the resets and the workers' traffic."


# The terminal table: (header, cell) per column, the header's words free to wrap; the policy
# names are never wrapped nor cut.
def _terminal_rows(comparison: dict) -> list[list[str]]:
    rows = []
    for name, p in comparison["policies"].items():
        rows.append([name, _terminal_rate(p, "success"), _terminal_rate(p, "collision"),
                     _mean(p, "final_distance_m", ".3f", ci=False), _mean(p, "hand_path_m", ".2f", ci=False),
                     _mean(p, "jerk_rms_rad_s3", ".0f", ci=False), _mean(p, "steps_to_success", ".1f", ci=False),
                     f"{_fmt(p['decision_ms_median'], '.2f')} / {_fmt(p['decision_ms_p95'], '.1f')}"])
    return rows


def _terminal_rate(p: dict, key: str) -> str:
    lo, hi = p[f"{key}_ci95"]
    return f"{_percent(p[f'{key}_rate'], '.0f')} ({_percent(lo, '.0f')}-{_percent(hi, '.0f')})"


TERMINAL_COLUMNS = ("policy", "success %", "collision %", "dist m", "path m", "jerk", "steps", "decision ms")
TERMINAL_CAPTION = ("success and collision in % with 95 % Wilson intervals; means of the final distance (m), "
                    "the hand's path (m), the RMS jerk (rad/s^3) and the steps to success; decision time per "
                    "step: median / p95 (ms)")


def _fits(rows: list[list[str]], width: int) -> bool:
    """Whether the terminal table fits ``width`` columns with every cell on one line."""
    cells = [TERMINAL_COLUMNS] + [tuple(r) for r in rows]
    needed = 0
    for i in range(len(TERMINAL_COLUMNS)):
        words = max(len(w) for w in TERMINAL_COLUMNS[i].split())
        needed += max([words] + [len(c[i]) for c in cells[1:]]) + 2
    return needed <= width


def rich_table(comparison: dict, width: int = TERMINAL_WIDTH) -> Any:
    """The table for a terminal ``width`` columns wide, as a ``rich.table.Table``: rates with their
    intervals, means without (``comparison.md`` and ``report.html`` have them all).

    Policy names are shown whole, never wrapped nor cut: in the first column when the table then
    fits ``width`` with every cell on one line; else the rows are numbered and the caption lists
    the full name of each number.
    """
    from rich import box
    from rich.table import Table

    rows = _terminal_rows(comparison)
    caption = TERMINAL_CAPTION
    if not _fits(rows, width):
        caption = "".join(f"#{i}: {r[0]}\n" for i, r in enumerate(rows, 1)) + caption
        rows = [[f"#{i}"] + r[1:] for i, r in enumerate(rows, 1)]
    table = Table(title=f"{comparison['env_id']}: {comparison['episodes']} scenarios per policy",
                  caption=caption, caption_justify="left", box=box.SIMPLE_HEAD, pad_edge=False, padding=(0, 1))
    for i, column in enumerate(TERMINAL_COLUMNS):
        if i == 0:
            table.add_column(column, justify="left", no_wrap=True)
        else:
            table.add_column(column, justify="right", overflow="fold")
    for row in rows:
        table.add_row(*row)
    return table


def render_terminal_table(comparison: dict, width: int = TERMINAL_WIDTH) -> str:
    """:func:`rich_table` rendered as plain text, ``width`` columns wide."""
    from rich.console import Console

    console = Console(width=width, file=io.StringIO(), color_system=None, force_terminal=False)
    console.print(rich_table(comparison, width))
    return console.file.getvalue()


def episodes_csv(results: dict) -> str:
    """One row per episode (policy x seed), the columns of :data:`CSV_COLUMNS`."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for r in results["episodes"]:
        row = []
        for c in CSV_COLUMNS:
            v = r.get(c)
            if c == "collision_pairs":
                v = "|".join(v)
            elif isinstance(v, bool):
                v = int(v)
            elif v is None:
                v = ""
            elif isinstance(v, float):
                v = repr(v)
            row.append(v)
        writer.writerow(row)
    return buf.getvalue()


def write_results(out_dir: Path | str, results: dict) -> Path:
    """Save the raw results (every episode record, the policies, the suite) as ``results.json``."""
    return atomic_write_json(Path(out_dir) / RESULTS_FILE, _clean(results))


# ------------------------------------------------------------------ what results.json holds
# Each field the report reads, as (test, what it must be): the one description of results.json,
# checked by validate_results before anything is written.
_Rule = tuple[Callable[[Any], bool], str]


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_finite(x: Any) -> bool:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:  # an integer too large for a float
        return False


def _is_non_negative(x: Any) -> bool:
    return _is_finite(x) and x >= 0


def _or_null(test: Callable[[Any], bool]) -> Callable[[Any], bool]:
    return lambda x: x is None or test(x)


def _list_of(test: Callable[[Any], bool], non_empty: bool = False) -> Callable[[Any], bool]:
    return lambda x: isinstance(x, list) and (bool(x) or not non_empty) and all(test(v) for v in x)


def _vector(width_ok: Callable[[int], bool]) -> Callable[[Any], bool]:
    return lambda x: isinstance(x, list) and width_ok(len(x)) and all(_is_finite(v) for v in x)


def _per_step(width_ok: Callable[[int], bool]) -> Callable[[Any], bool]:
    """A non-empty list of rows of finite numbers, all of one width that ``width_ok`` accepts."""
    row = _vector(width_ok)
    return lambda x: (isinstance(x, list) and bool(x) and all(row(r) for r in x)
                      and len({len(r) for r in x}) == 1)


_NON_NEGATIVE_INT: _Rule = (lambda x: _is_int(x) and x >= 0, "a non-negative integer")
_NON_NEGATIVE: _Rule = (_is_non_negative, "a finite non-negative number")
_NON_NEGATIVE_OR_NULL: _Rule = (_or_null(_is_non_negative), "a finite non-negative number or null")

# The top level (the items of seeds, policies and episodes are checked one by one below).
RESULTS_SCHEMA: dict[str, _Rule] = {
    "env_id": (lambda x: isinstance(x, str) and bool(x), "a non-empty string"),
    "seeds": (lambda x: isinstance(x, list) and bool(x), "a non-empty list"),
    "policies": (lambda x: isinstance(x, list) and bool(x), "a non-empty list"),
    "episodes": (lambda x: isinstance(x, list) and bool(x), "a non-empty list"),
}
RESULTS_OPTIONAL: dict[str, _Rule] = {
    "seed_range": (_or_null(lambda x: isinstance(x, str)), "a string or null"),
    "showcase_seed": (_or_null(_is_int), "an integer or null"),
    "control_dt_s": (lambda x: _is_finite(x) and x > 0, "a positive finite number"),
    "run": (lambda x: isinstance(x, dict) and isinstance(x.get("machine") or {}, dict),
            "an object (its machine an object or null)"),
}
POLICY_SCHEMA: dict[str, _Rule] = {
    "name": (lambda x: isinstance(x, str) and bool(x), "a non-empty string"),
    "kind": (lambda x: isinstance(x, str), "a string"),
    "description": (lambda x: isinstance(x, str), "a string"),
}
POLICY_OPTIONAL: dict[str, _Rule] = {
    "path": (_or_null(lambda x: isinstance(x, str)), "a string or null"),
    "training_timesteps": (_or_null(_NON_NEGATIVE_INT[0]), "a non-negative integer or null"),
    "training_wall_time_s": _NON_NEGATIVE_OR_NULL,
}
# Every episode record (policy and seed are also checked against the policies and the seeds).
EPISODE_SCHEMA: dict[str, _Rule] = {
    "policy": (lambda x: isinstance(x, str), "a string"),
    "seed": (_is_int, "an integer"),
    "success": (lambda x: isinstance(x, bool), "true or false"),
    "collision": (lambda x: isinstance(x, bool), "true or false"),
    "collision_pairs": (_list_of(lambda x: isinstance(x, str)), "a list of strings"),
    "steps": _NON_NEGATIVE_INT,
    "steps_to_success": (_or_null(_NON_NEGATIVE_INT[0]), "a non-negative integer or null"),
    "final_distance_m": _NON_NEGATIVE,
    "total_reward": (_is_finite, "a finite number"),
    "hand_path_m": _NON_NEGATIVE,
    "joint_path_rad": _NON_NEGATIVE,
    "jerk_rms_rad_s3": _NON_NEGATIVE_OR_NULL,
    "obstacle_half_extent_m": _NON_NEGATIVE_OR_NULL,
    "decision_ms_median": _NON_NEGATIVE,
    "decision_ms_p95": _NON_NEGATIVE,
    "decision_ms_max": _NON_NEGATIVE,
    "decision_ms": (_list_of(_is_non_negative, non_empty=True),
                    "a non-empty list of finite non-negative numbers"),
    "goal_m": (_vector(lambda n: n == 3), "a list of 3 finite numbers"),
}
# The path of an episode on the showcase scenario: all three fields, or none.
PATH_SCHEMA: dict[str, _Rule] = {
    "hand_positions_m": (_per_step(lambda n: n == 3),
                         "a non-empty list of rows of 3 finite numbers, one per step"),
    "boxes_m": (_per_step(lambda n: n > 0 and n % BOX_SIZE == 0),
                f"a non-empty list of rows of {BOX_SIZE} finite numbers per box, one per step"),
    "joint_rad": (_per_step(lambda n: n == N_JOINTS),
                  f"a non-empty list of rows of {N_JOINTS} finite numbers, one per step"),
}
EPISODE_FIELDS = tuple(EPISODE_SCHEMA)  # the fields every episode record needs for the report
assert set(CSV_COLUMNS) <= set(EPISODE_FIELDS), "every column of episodes.csv is checked"


def _check_fields(obj: dict, where: str, required: dict[str, _Rule], optional: dict[str, _Rule],
                  context: str = "", top: bool = False) -> None:
    """ValueError naming ``where`` (the object, or with ``top`` the file), the missing fields, or
    the first field (and its value) that is not what its rule says; ``context`` ends the message."""
    absent = [k for k in required if k not in obj]
    if absent:
        raise ValueError(f"{where} lacks the fields {absent}{context}")
    for rules, present_only in ((required, False), (optional, True)):
        for key, (test, what) in rules.items():
            if present_only and key not in obj:
                continue
            if not test(obj[key]):
                field = f"{where}: {key}" if top else f"{where}.{key}"
                raise ValueError(f"{field}={_short(obj[key])} is not {what}{context}")


def validate_results(results: Any, source: str = RESULTS_FILE) -> dict:
    """``results`` if it is a complete set of results (see :func:`write_results`); else ValueError
    naming ``source``, the episode or policy (index, policy name and seed), the first field that
    is missing or wrong, and its value.

    The fields and what each must be are :data:`RESULTS_SCHEMA`, :data:`POLICY_SCHEMA`,
    :data:`EPISODE_SCHEMA` and :data:`PATH_SCHEMA` (with their optional ones).
    """
    if not isinstance(results, dict):
        raise ValueError(f"{source} holds a {type(results).__name__}, not an object")
    _check_fields(results, source, RESULTS_SCHEMA, RESULTS_OPTIONAL, top=True)
    seeds: set[int] = set()
    for i, seed in enumerate(results["seeds"]):
        if not _is_int(seed):
            raise ValueError(f"{source}: seeds[{i}]={_short(seed)} is not an integer")
        if seed in seeds:
            raise ValueError(f"{source}: seeds[{i}]={seed} repeats an earlier seed")
        seeds.add(seed)
    names: list[str] = []
    for i, spec in enumerate(results["policies"]):
        where = f"{source}: policies[{i}]"
        if not isinstance(spec, dict):
            raise ValueError(f"{where}={_short(spec)} is not an object")
        _check_fields(spec, where, POLICY_SCHEMA, POLICY_OPTIONAL)
        if spec["name"] in names:
            raise ValueError(f"{where}.name={spec['name']!r} repeats an earlier policy")
        names.append(spec["name"])
    counts = dict.fromkeys(names, 0)
    done: dict[tuple[str, int], int] = {}
    for i, rec in enumerate(results["episodes"]):
        where = f"{source}: episodes[{i}]"
        if not isinstance(rec, dict):
            raise ValueError(f"{where}={_short(rec)} is not an object")
        _check_fields(rec, where, {k: EPISODE_SCHEMA[k] for k in ("policy", "seed")}, {})
        if rec["policy"] not in counts:
            raise ValueError(f"{where}.policy={rec['policy']!r} is not among the policies {names}")
        if rec["seed"] not in seeds:
            raise ValueError(f"{where}.seed={rec['seed']!r} is not among the seeds")
        context = f" (policy {rec['policy']!r}, seed {rec['seed']})"
        _check_fields(rec, where, EPISODE_SCHEMA, {}, context)
        if any(k in rec for k in PATH_SCHEMA):
            _check_fields(rec, where, PATH_SCHEMA, {}, context)
        key = (rec["policy"], rec["seed"])
        if key in done:
            raise ValueError(f"{where} repeats episodes[{done[key]}]{context}")
        done[key] = i
        counts[rec["policy"]] += 1
    empty = [n for n, c in counts.items() if c == 0]
    if empty:
        raise ValueError(f"{source}: no episodes of the policies {empty}")
    return results


def _short(x: Any, limit: int = 60) -> str:
    text = repr(x)
    return text if len(text) <= limit else text[:limit] + "..."


def load_results(out_dir: Path | str) -> dict:
    """Read ``results.json`` back and check it whole (:func:`validate_results`); ValueError naming
    the file when it is missing, unreadable, not valid JSON or incomplete."""
    path = Path(out_dir) / RESULTS_FILE
    if not path.is_file():
        raise ValueError(f"{str(path)!r} does not exist: nothing to rebuild a report from")
    try:
        results = json.loads(path.read_text())
    except OSError as err:
        raise ValueError(f"{str(path)!r} cannot be read: {err.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{str(path)!r} is not valid JSON: {err}") from None
    return validate_results(results, repr(str(path)))


# ------------------------------------------------------------------ plots
def _figure_writer(fig: Any) -> Any:
    def write(tmp: str) -> None:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    return write


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    try:
        atomic_write(path, _figure_writer(fig))
    finally:
        plt.close(fig)
    return path


def _plot_rates(comparison: dict, path: Path) -> Path:
    import matplotlib.pyplot as plt

    names = list(comparison["policies"])
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.3 * len(names) + 2), 3.6))
    for offset, key, colour in ((-0.2, "success", "tab:green"), (0.2, "collision", "tab:red")):
        pols = [comparison["policies"][n] for n in names]
        rates = np.array([np.nan if p[f"{key}_rate"] is None else p[f"{key}_rate"] for p in pols])
        ci = np.array([[np.nan if v is None else v for v in p[f"{key}_ci95"]] for p in pols])
        err = np.clip(np.vstack([rates - ci[:, 0], ci[:, 1] - rates]), 0.0, None)
        ax.bar(x + offset, rates, width=0.4, color=colour, label=f"{key} rate", yerr=err, capsize=4)
    ax.set_xticks(x, names, rotation=20, ha="right")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("rate (95 % Wilson interval)")
    ax.set_title(f"{comparison['env_id']}, {comparison['episodes']} scenarios")
    ax.legend(loc="upper right", fontsize=8)
    return _save(fig, path)


def _plot_obstacle_size(results: dict, path: Path, n_bins: int = 4) -> Path:
    import matplotlib.pyplot as plt

    sizes = np.array([r["obstacle_half_extent_m"] if r["obstacle_half_extent_m"] is not None else np.nan
                      for r in results["episodes"]], dtype=float)
    finite = sizes[np.isfinite(sizes)]
    fig, ax = plt.subplots(figsize=(6, 3.6))
    if finite.size:
        edges = np.quantile(finite, np.linspace(0, 1, n_bins + 1))
        edges = np.unique(edges)
        if edges.size < 2:
            edges = np.array([finite.min() - 1e-6, finite.max() + 1e-6])
        centres = 0.5 * (edges[:-1] + edges[1:])
        width = float(np.min(np.diff(edges))) if edges.size > 1 else 1e-3
        n_pol = len(results["policies"])
        for i_pol, spec in enumerate(results["policies"]):
            recs = [r for r in results["episodes"] if r["policy"] == spec["name"]]
            s = np.array([r["obstacle_half_extent_m"] if r["obstacle_half_extent_m"] is not None else np.nan
                          for r in recs], dtype=float)
            ok = np.array([r["success"] for r in recs], dtype=bool)
            idx = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, len(centres) - 1)
            rates, lo, hi = [], [], []
            for b in range(len(centres)):
                m = (idx == b) & np.isfinite(s)
                k, n = int(ok[m].sum()), int(m.sum())
                rate = k / n if n else np.nan
                ci = wilson_interval(k, n)
                rates.append(rate)
                lo.append(max(rate - ci[0], 0.0) if n else np.nan)
                hi.append(max(ci[1] - rate, 0.0) if n else np.nan)
            dodge = (i_pol - (n_pol - 1) / 2) * 0.6 * width / max(n_pol, 1)
            ax.errorbar((centres + dodge) * 1e3, rates, yerr=[lo, hi], marker="o", capsize=3,
                        label=spec["name"])
    ax.set_xlabel("mean box half extent (mm), bins of equal count")
    ax.set_ylabel("success rate (95 % Wilson)")
    ax.set_ylim(-0.02, 1.05)
    ax.set_title("Success against obstacle size")
    ax.legend(fontsize=8)
    return _save(fig, path)


def _plot_distributions(results: dict, path: Path) -> Path:
    import matplotlib.pyplot as plt

    names = [s["name"] for s in results["policies"]]
    paths = [[r["hand_path_m"] for r in results["episodes"] if r["policy"] == n] for n in names]
    times = [np.concatenate([np.asarray(r["decision_ms"], dtype=float)
                             for r in results["episodes"] if r["policy"] == n]) for n in names]
    fig, (a, b) = plt.subplots(1, 2, figsize=(max(8.0, 1.8 * len(names) + 4), 3.8))
    a.boxplot(paths, showfliers=True)
    a.set_xticks(range(1, len(names) + 1), names, rotation=20, ha="right")
    a.set_ylabel("hand path length per episode (m)")
    a.set_title("Hand path length")
    b.boxplot([np.maximum(t, 1e-4) for t in times], showfliers=True, whis=(5, 95))
    b.set_yscale("log")
    b.set_xticks(range(1, len(names) + 1), names, rotation=20, ha="right")
    b.set_ylabel("decision time per step (ms, log)")
    b.set_title("Decision time (whiskers 5-95 %)")
    fig.tight_layout()
    return _save(fig, path)


def _box_outline(ax: Any, centre: Sequence[float], half: Sequence[float], i: int, j: int, **kw: Any) -> None:
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((centre[i] - half[i], centre[j] - half[j]), 2 * half[i], 2 * half[j], **kw))


def _plot_showcase(results: dict, path: Path) -> Path:
    import matplotlib.pyplot as plt

    seed = results.get("showcase_seed")
    recs = {r["policy"]: r for r in results["episodes"] if r["seed"] == seed and "hand_positions_m" in r}
    names = [s["name"] for s in results["policies"] if s["name"] in recs]
    cols = max(1, len(names))
    fig, axes = plt.subplots(2, cols, figsize=(2.8 * cols + 0.5, 5.6), squeeze=False)
    views = (("side view (x-z)", 0, 2), ("top view (x-y)", 0, 1))
    labels = "xyz"
    for c, name in enumerate(names):
        r = recs[name]
        hand = np.asarray(r["hand_positions_m"], dtype=float)
        boxes = np.asarray(r["boxes_m"], dtype=float).reshape(len(r["boxes_m"]), -1, 6)
        goal = np.asarray(r["goal_m"])
        outcome = "success" if r["success"] else ("collision" if r["collision"] else "no success")
        for row, (title, i, j) in enumerate(views):
            ax = axes[row][c]
            for b in range(boxes.shape[1]):
                if (boxes[0, b, 3:] > 0).all():
                    _box_outline(ax, boxes[0, b, :3], boxes[0, b, 3:], i, j, color="tab:gray", alpha=0.4)
                    if np.abs(boxes[-1, b, :3] - boxes[0, b, :3]).max() > 1e-6:
                        _box_outline(ax, boxes[-1, b, :3], boxes[-1, b, 3:], i, j, fill=False, ls="--",
                                     color="tab:gray")
            ax.plot(hand[:, i], hand[:, j], "-", color="tab:blue", lw=1.5)
            ax.plot(hand[0, i], hand[0, j], "o", color="black", ms=4, label="start")
            ax.plot(goal[i], goal[j], "*", color="tab:green", ms=10, label="target")
            ax.plot(hand[-1, i], hand[-1, j], "x", color="tab:red" if r["collision"] else "tab:blue", ms=6)
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xlabel(f"{labels[i]} (m)")
            ax.set_ylabel(f"{labels[j]} (m)")
            ax.tick_params(labelsize=7)
            if row == 0:
                ax.set_title(f"{name}\n{outcome}, {r['steps']} steps", fontsize=9)
    if names:
        axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle(f"Scenario seed {seed}: the hand's path (grey: box at the start, dashed: at the end)",
                 fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def _make_dirs(path: Path) -> list[Path]:
    """Create ``path`` and its missing parents; return those created, outermost first."""
    created = []
    probe = path
    while not probe.exists():
        created.append(probe)
        if probe.parent == probe:
            break
        probe = probe.parent
    path.mkdir(parents=True, exist_ok=True)
    return created[::-1]


def _build_report(staging: Path, results: dict, comparison: dict) -> list[Path]:
    """Write every file of the report into ``staging``; return their paths (the page last)."""
    written = [
        atomic_write_json(staging / COMPARISON_JSON, comparison),
        atomic_write_text(staging / COMPARISON_MD, markdown_table(comparison)),
        atomic_write_text(staging / EPISODES_CSV, episodes_csv(results)),
    ]
    plots = {
        "rates": _plot_rates(comparison, staging / PLOT_FILES["rates"]),
        "obstacle_size": _plot_obstacle_size(results, staging / PLOT_FILES["obstacle_size"]),
        "distributions": _plot_distributions(results, staging / PLOT_FILES["distributions"]),
        "showcase": _plot_showcase(results, staging / PLOT_FILES["showcase"]),
    }
    written += list(plots.values())
    page = report_html(results, comparison, {PLOT_TITLES[k]: path.read_bytes() for k, path in plots.items()},
                       table_rows(comparison))
    written.append(atomic_write_text(staging / REPORT_HTML, page))
    return written


def write_report(out_dir: Path | str, results: dict, with_results: bool = False) -> tuple[dict, list[Path]]:
    """Write ``comparison.json``, ``comparison.md``, ``episodes.csv``, the plots and ``report.html``
    (and ``results.json`` first if ``with_results``) into ``out_dir``; return the comparison and
    the paths written (the page last).

    ``results`` is checked (:func:`validate_results`) and the comparison built before the first
    file is written. ``results.json`` is written first and kept whatever follows, so that a report
    that fails can be built again from it (``--report-only``). The other files are built in a
    temporary directory inside ``out_dir`` and renamed into place only once all of them are
    complete: a failure midway leaves them as they were (and, without ``with_results``, removes
    ``out_dir`` again if this call created it).
    """
    import matplotlib

    matplotlib.use("Agg")
    out = Path(out_dir)
    validate_results(results)
    comparison = build_comparison(results)
    created = _make_dirs(out)
    written = []
    if with_results:  # first, and kept: the run's episodes are the costly part
        written.append(write_results(out, results))
        created = []
    staging = Path(tempfile.mkdtemp(dir=out, prefix=".report.", suffix=".tmp"))
    try:
        built = _build_report(staging, results, comparison)
        for path in built:
            os.replace(path, out / path.name)
            written.append(out / path.name)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        for directory in reversed(created):
            try:
                directory.rmdir()
            except OSError:
                break
        raise
    shutil.rmtree(staging, ignore_errors=True)
    return comparison, written
