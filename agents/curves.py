"""Learning curves: success rate against environment steps, from the runs' ``evaluations.json``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["read_curve", "plot_learning_curves"]


def read_curve(run_dir: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps, success rates and collision rates of a run's periodic evaluations (``ValueError`` if malformed)."""
    path = Path(run_dir) / "evaluations.json"
    if not path.is_file():
        raise FileNotFoundError(f"run directory {str(run_dir)!r} has no evaluations.json")
    try:
        rows = json.loads(path.read_text())
        return (np.array([r["timesteps"] for r in rows], dtype=np.int64),
                np.array([r["success_rate"] for r in rows], dtype=np.float64),
                np.array([r["collision_rate"] for r in rows], dtype=np.float64))
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as err:
        raise ValueError(f"{str(path)!r} is not a list of evaluations with timesteps, success_rate and "
                         f"collision_rate: {type(err).__name__}: {err}") from None


def plot_learning_curves(runs: dict[str, str | Path], out_path: str | Path, title: str = "") -> Path:
    """Success and collision rates of each labelled run against environment steps, on shared axes."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nao_reach_env.fileio import atomic_write

    fig, (ax_s, ax_c) = plt.subplots(1, 2, figsize=(10, 3.8), sharex=True)
    for label, run_dir in runs.items():
        steps, success, collision = read_curve(run_dir)
        ax_s.plot(steps, 100 * success, marker="o", ms=3, label=label)
        ax_c.plot(steps, 100 * collision, marker="o", ms=3, label=label)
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
