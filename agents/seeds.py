"""A learning result over seeds: the mean of each run's last model, with its interval.

Each ``scripts/train.py`` run writes its last model's final evaluation (the 200 final seeds) into
its ``metadata.json``. :func:`seed_summary` reads several runs of one setting, one per training
seed, and gives the mean success and collision rates over the runs with a Student-t 95 %
interval over the runs (the spread between training seeds, which dominates), and the rates of
all their episodes pooled with a Wilson interval (the spread of the evaluation alone). A run
whose metadata says it is a selected checkpoint (``export_agent --best``) is refused: the mean
is of last models only. So is a run given twice (the same directory, or the same training seed
twice), and a run of another algorithm or env id than the first: each run counts once, in one
setting.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np
from scipy import stats

from nao_reach_compare.stats import wilson_interval

from .artifacts import read_metadata
from .zoo import find_zoo_run

__all__ = ["seed_summary"]


def _t_interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Student-t interval of the mean of ``values`` (one value: (nan, nan))."""
    if values.size < 2:
        return (math.nan, math.nan)
    half = stats.t.ppf(0.5 + level / 2, values.size - 1) * values.std(ddof=1) / math.sqrt(values.size)
    mean = float(values.mean())
    return (max(0.0, mean - half), min(1.0, mean + half))


def seed_summary(run_dirs: Sequence[str | Path]) -> dict:
    """Mean over ``run_dirs`` (``scripts/train.py`` runs, one per seed) of each last model's
    final-evaluation success and collision rates, with Student-t intervals over the runs, the
    pooled Wilson intervals, and each run's seed, steps and wall time.

    Raises ValueError, naming the runs, when a run has no final evaluation or is a selected (best)
    checkpoint; when a run is given twice (the same directory, or the same training seed twice);
    or when the runs differ in algorithm, env id, episodes evaluated or steps trained.
    """
    if len(run_dirs) < 1:
        raise ValueError("run_dirs is empty: give at least one training run")
    runs: list[dict] = []
    settings: list[dict[str, str]] = []  # each run's algo and env id
    seen: dict[Path, str] = {}  # resolved run directory -> the run as given
    for directory in run_dirs:
        zoo = find_zoo_run(directory)  # an exported agent keeps its metadata beside the Zoo's files
        meta = read_metadata(zoo.params_dir if zoo is not None else directory)  # FileNotFoundError names it
        resolved = (zoo.run_dir if zoo is not None else Path(directory)).resolve()
        if resolved in seen:
            raise ValueError(f"runs {seen[resolved]!r} and {str(directory)!r} are the same run directory; "
                             "give each run once")
        seen[resolved] = str(directory)
        if meta.get("selected") is not None:
            raise ValueError(f"run {str(directory)!r} is a selected checkpoint ({meta['selected']!r}), "
                             "not a run's last model")
        final = meta.get("final_evaluation")
        if not isinstance(final, dict) or "success_rate" not in final:
            raise ValueError(f"run {str(directory)!r} has no final_evaluation in its metadata.json")
        run = {"run": str(directory), "seed": meta.get("seed"), "total_timesteps": meta.get("total_timesteps"),
               "wall_time_s": meta.get("wall_time_s"), "episodes": int(final["episodes"]),
               "success_rate": float(final["success_rate"]), "collision_rate": float(final["collision_rate"])}
        setting = {"algo": str(meta.get("algo")), "env_id": str(meta.get("env_id")).split(":")[-1]}
        if runs:
            for key, value in setting.items():
                if value != settings[0][key]:
                    raise ValueError(f"run {str(directory)!r} has {key}={value!r} but run {runs[0]['run']!r} has "
                                     f"{key}={settings[0][key]!r}; summarise runs of one setting")
            twin = next((r for r in runs if run["seed"] is not None and r["seed"] == run["seed"]), None)
            if twin is not None:
                raise ValueError(f"runs {twin['run']!r} and {str(directory)!r} have the same seed={run['seed']!r}; "
                                 "give one run per training seed")
        runs.append(run)
        settings.append(setting)
    for key in ("episodes", "total_timesteps"):
        values = {r[key] for r in runs}
        if len(values) > 1:
            raise ValueError(f"the runs differ in {key}: {sorted(values)}; summarise runs of one setting")
    out: dict = {"runs": runs, "n_runs": len(runs), "episodes_per_run": runs[0]["episodes"],
                 "total_timesteps": runs[0]["total_timesteps"]}
    for name in ("success_rate", "collision_rate"):
        values = np.array([r[name] for r in runs])
        count = int(round(float((values * runs[0]["episodes"]).sum())))
        out[name] = {"mean": float(values.mean()), "min": float(values.min()), "max": float(values.max()),
                     "t_interval_95": list(_t_interval(values)),
                     "pooled_wilson_95": list(wilson_interval(count, runs[0]["episodes"] * len(runs)))}
    return out
