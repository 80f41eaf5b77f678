"""Learning curves: success rate against environment steps, from a run's periodic evaluations.

A run is a ``scripts/train.py`` run or exported agent (``evaluations.json``: success and
collision rates), or a Zoo run directory or any SB3 ``EvalCallback`` log (``evaluations.npz``:
``timesteps`` and ``successes``, no collision record, so its collision rates are NaN).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["read_curve", "plot_learning_curves"]


def _read_npz(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as data:
            if "successes" not in data.files or "timesteps" not in data.files:
                raise ValueError(f"{str(path)!r} has no timesteps and successes (SB3's EvalCallback records "
                                 f"successes only for an env whose info has is_success)")
            steps = np.asarray(data["timesteps"], dtype=np.int64)
            successes = np.asarray(data["successes"], dtype=np.float64)
    except (OSError, zipfile.BadZipFile, EOFError) as err:
        raise ValueError(f"{str(path)!r} is not an EvalCallback log: {type(err).__name__}: {err}") from None
    if successes.ndim != 2 or successes.shape[0] != steps.shape[0]:
        raise ValueError(f"{str(path)!r}: successes of shape {successes.shape} do not match {steps.shape[0]} "
                         f"evaluations")
    success = successes.mean(axis=1) if successes.shape[1] else np.full(len(steps), np.nan)
    return steps, success, np.full(len(steps), np.nan)


def read_curve(run_dir: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps, success rates and collision rates of a run's periodic evaluations (``ValueError`` if malformed).

    ``evaluations.json`` if the run has one, else ``evaluations.npz`` (collision rates NaN).
    """
    path = Path(run_dir) / "evaluations.json"
    if not path.is_file():
        if (Path(run_dir) / "evaluations.npz").is_file():
            return _read_npz(Path(run_dir) / "evaluations.npz")
        raise FileNotFoundError(f"run directory {str(run_dir)!r} has neither evaluations.json nor the Zoo's "
                                f"evaluations.npz")
    try:
        rows = json.loads(path.read_text())
        return (np.array([r["timesteps"] for r in rows], dtype=np.int64),
                np.array([r["success_rate"] for r in rows], dtype=np.float64),
                np.array([r["collision_rate"] for r in rows], dtype=np.float64))
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as err:
        raise ValueError(f"{str(path)!r} is not a list of evaluations with timesteps, success_rate and "
                         f"collision_rate: {type(err).__name__}: {err}") from None


def plot_learning_curves(runs: dict[str, str | Path], out_path: str | Path, title: str = "") -> Path:
    """Success and collision rates of each labelled run against environment steps, on shared axes.

    A run without a collision record (a Zoo run's ``evaluations.npz``) has no collision curve.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nao_reach_env.fileio import atomic_write

    fig, (ax_s, ax_c) = plt.subplots(1, 2, figsize=(10, 3.8), sharex=True)
    for label, run_dir in runs.items():
        steps, success, collision = read_curve(run_dir)
        line, = ax_s.plot(steps, 100 * success, marker="o", ms=3, label=label)
        if not np.all(np.isnan(collision)):
            ax_c.plot(steps, 100 * collision, marker="o", ms=3, label=label, color=line.get_color())
    ax_s.set(xlabel="environment steps", ylabel="success (%)", ylim=(-2, 102), title="success")
    ax_c.set(xlabel="environment steps", ylabel="collisions (%)", ylim=(-2, 102), title="collisions")
    for ax in (ax_s, ax_c):
        ax.grid(alpha=0.3)
    ax_s.legend(loc="upper left", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out_path = Path(out_path)
    atomic_write(out_path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    plt.close(fig)
    return out_path
