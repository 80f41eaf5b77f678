"""Reproduce the paper's experiment: numbers to a JSON-ready dict, figures and a Markdown summary.

``reproduce_paper(out_dir)`` does the work for ``scripts/reproduce_paper.py``; every figure and
table it writes comes from the dict it also writes as ``paper_reproduction.json``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import numpy as np

from nao_reach_env.fileio import atomic_write, atomic_write_json, atomic_write_text
from nao_reach_env.kinematics import ELBOW, HAND, WRIST, joint_frames, point_position

from .arm import subproblem_shape
from .optimizer import Planner, PlanResult
from .paper import (
    DELTA_PER_M,
    GAMMA_PER_RAD,
    PAPER_OBSTACLE,
    approximation_error,
    paper_obstacle_problem,
    paper_problem,
    paper_settings,
    stall_sweep,
)
from .solvers.clarabel_direct import problem_size
from .terms import build_terms

__all__ = ["PAPER_REPORTED", "reproduction_data", "reproduce_paper", "write_figures", "summary_markdown"]

PAPER_REPORTED = {
    "approximation_error": {
        "0.05": {"mean_convex_m": 0.038, "mean_concave_m": 0.0388, "max_m": 0.11},
        "0.2": {"mean_convex_m": 0.15, "mean_concave_m": 0.15, "max_m": 0.45},
    },
    "first_feasible_iteration": 8,
    "stall_ratio": 1.8,
    "problem_size": {"variables": 165, "linear_inequalities": 285, "soc_constraints": 120},
    "solve_s_per_iteration": 0.4,
    "convexify_s_per_iteration": 1.66,
    "total_s": 25.0,
    "iterations": 12,
}


def _history_rows(res: PlanResult) -> list[dict]:
    return [
        {
            "iteration": h.iteration,
            "true_infeasibility": h.true_infeasibility,
            "true_objective": h.true_objective,
            "true_cost": h.true_cost,
            "model_objective": h.model_objective,
            "trust_radius_rad": h.trust_radius_rad,
            "solver_status": h.solver_status,
            "solve_s": h.solve_s,
            "convexify_s": h.convexify_s,
        }
        for h in res.history
    ]


def _iterate(planner: Planner, problem, k: int) -> np.ndarray:
    """The k-th iterate of the paper's loop (a fixed trust region makes runs prefixes of each other)."""
    from dataclasses import replace

    sub = Planner(replace(planner.settings, max_iterations=k))
    return sub.plan(problem).trajectory_rad


def _prototype_objective(problem, corridor, theta: np.ndarray) -> float:
    """delta * (y violations at knots 2, 4, ... + z violations at knots 3, 6, ...) + gamma * l1."""
    pos = point_position(theta, HAND)
    viol = np.maximum(pos - corridor.upper_m, 0) + np.maximum(corridor.lower_m - pos, 0)  # (T, 3)
    knot = np.arange(1, len(theta) + 1)
    sampled = viol[knot % 2 == 0, 1].sum() + viol[knot % 3 == 0, 2].sum()
    w = problem.weights
    return float(w.slack_per_m * sampled + w.l1_reference * np.abs(theta - problem.reference_rad).sum())


def reproduction_data(
    n_points: int = 200,
    n_samples: int = 200,
    sweep_iterations: int = 30,
    sweep_ratios: Optional[np.ndarray] = None,
    timing_repeats: int = 5,
) -> dict:
    """Run the paper's problem and studies; a JSON-ready dict (numpy arrays kept for figures)."""
    data: dict = {
        "units": {
            "lengths": "metres (the prototype used decimetres)",
            "delta_per_m": DELTA_PER_M,
            "gamma_per_rad": GAMMA_PER_RAD,
            "scaling": "delta = 1.5 per decimetre in the paper = 15 per metre here; gamma = 1.1 "
            "per rad unchanged; "
            "gamma/delta ratios are quoted in the paper's units, ratio_paper = gamma / (delta_SI / 10)",
        },
        "paper": PAPER_REPORTED,
    }
    # Fig. 1: approximation error.
    approx = {}
    for r in (0.05, 0.2):
        approx[str(r)] = approximation_error(r, n_points=n_points, n_samples=n_samples)
    data["approximation_error"] = approx
    # Fig. 3: the paper's 12 iterations (direct Clarabel), and the same on ECOS through CVXPY.
    problem = paper_problem()
    settings = paper_settings()
    planner = Planner(settings)
    walls = []
    res = None
    for _ in range(timing_repeats):
        t0 = time.perf_counter()
        res = planner.plan(problem)
        walls.append(time.perf_counter() - t0)
    data["status"] = res.status.value
    data["feasible"] = res.feasible
    data["iterations"] = _history_rows(res)
    # The prototype's "true objective" counted y violations only at knots (1-based) divisible by 2 and
    # z violations only at those divisible by 3; recompute it on every iterate to show what it hid.
    corridor = problem.corridors[0]
    for row in data["iterations"]:
        theta_k = _iterate(planner, problem, row["iteration"])
        row["prototype_objective"] = _prototype_objective(problem, corridor, theta_k)
    data["initial_prototype_objective"] = _prototype_objective(problem, corridor, problem.initial_guess())
    data["first_feasible_iteration"] = res.first_feasible_iteration()
    data["initial_infeasibility"] = res.initial_infeasibility
    data["initial_objective"] = res.initial_objective
    data["trajectory_rad"] = res.full_trajectory().tolist()
    data["timing"] = {
        "backend": "direct Clarabel SOCP",
        "median_total_s": float(np.median(walls)),
        "median_solve_s_per_iteration": float(np.median([h.solve_s for h in res.history])),
        "median_convexify_s_per_iteration": float(np.median([h.convexify_s for h in res.history])),
    }
    ecos = Planner(paper_settings(interface="cvxpy", solver="ecos"))
    t0 = time.perf_counter()
    res_ecos = ecos.plan(problem)
    data["ecos_cvxpy"] = {
        "first_build_and_solve_s": time.perf_counter() - t0,
        "first_feasible_iteration": res_ecos.first_feasible_iteration(),
        "max_trajectory_difference_rad": float(np.abs(res_ecos.trajectory_rad - res.trajectory_rad).max()),
        "median_solve_s_per_iteration": float(np.median([h.solve_s for h in res_ecos.history])),
        "final_true_objective": res_ecos.true_objective,
    }
    terms = build_terms(problem)
    size = problem_size(subproblem_shape(problem, settings, terms))
    size["rows_with_slack"] = terms.n_rows
    data["problem_size"] = size
    # Converged run (convergence test on) for the status.
    conv = Planner(paper_settings(stop_on_convergence=True, max_iterations=50)).plan(problem)
    data["converged_run"] = {
        "status": conv.status.value,
        "iterations": conv.n_iterations,
        "true_objective": conv.true_objective,
        "feasible": conv.feasible,
    }
    # The obstacle as a box with faces picked per iteration (no hand-made corridor).
    obst_planner = Planner(paper_settings(stop_on_convergence=True, max_iterations=50))
    obst = obst_planner.plan(paper_obstacle_problem())
    t0 = time.perf_counter()
    multi = obst_planner.plan_multistart(paper_obstacle_problem())
    multi_s = time.perf_counter() - t0
    data["obstacle_box_variant"] = {
        "status": obst.status.value,
        "iterations": obst.n_iterations,
        "position_violation_m": obst.position_violation_m,
        "feasible": obst.feasible,
        "multistart": {
            "status": multi.status.value,
            "face_hints": multi.face_hints,
            "feasible": multi.feasible,
            "true_objective": multi.true_objective,
            "between_knots_violation_m": multi.between_knots_violation_m,
            "wall_s": multi_s,
        },
    }
    # The gamma/delta sweep.
    if sweep_ratios is None:
        sweep_ratios = np.round(np.arange(0.2, 3.01, 0.1), 3)
    sweep = stall_sweep(sweep_ratios, iterations=sweep_iterations)
    if sweep["stall_ratio"] is not None:
        # Refine between the last ratio that avoided and the first that stalled.
        ok = [
            r["ratio_paper_units"]
            for r in sweep["rows"]
            if r["avoided"] and r["ratio_paper_units"] < sweep["stall_ratio"]
        ]
        lo = max(ok) if ok else sweep["stall_ratio"]
        fine = stall_sweep(
            np.round(np.arange(lo + 0.01, sweep["stall_ratio"], 0.01), 3), iterations=sweep_iterations
        )
        merged = {r["ratio_paper_units"]: r for r in sweep["rows"] + fine["rows"]}
        sweep["rows"] = [merged[k] for k in sorted(merged)]
        first_fail = [r["ratio_paper_units"] for r in sweep["rows"] if not r["avoided"]]
        sweep["stall_ratio"] = min(first_fail)
    never = [r["ratio_paper_units"] for r in sweep["rows"] if r["slacks_never_move"]]
    sweep["full_stall_ratio"] = min(never) if never else None
    data["stall_sweep"] = sweep
    data["stall_ratio"] = sweep["stall_ratio"]
    data["stall_ratio_si"] = None if sweep["stall_ratio"] is None else sweep["stall_ratio"] / 10.0
    return data


def _arm_points(theta: np.ndarray) -> np.ndarray:
    """Shoulder, elbow, wrist, hand (K, 4, 3) for configurations (K, 4)."""
    _, origin = joint_frames(theta)
    return np.stack(
        [
            origin[:, 0],
            point_position(theta, ELBOW),
            point_position(theta, WRIST),
            point_position(theta, HAND),
        ],
        axis=1,
    )


def write_figures(data: dict, out: Path) -> dict:
    """Figures 1, 3, 4 and the sweep as PNG files in ``out``; returns their file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = {}
    # Fig. 1
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key in zip(axes, ("0.05", "0.2")):
        a = data["approximation_error"][key]
        bins = np.linspace(0, max(a["errors_convex_m"].max(), a["errors_concave_m"].max()) * 1000, 60)
        ax.hist(
            a["errors_convex_m"] * 1000,
            bins=bins,
            alpha=0.6,
            label=f"convex, mean {a['mean_convex_m'] * 1000:.2f} mm",
        )
        ax.hist(
            a["errors_concave_m"] * 1000,
            bins=bins,
            alpha=0.6,
            label=f"concave, mean {a['mean_concave_m'] * 1000:.2f} mm",
        )
        p = data["paper"]["approximation_error"][key]
        ax.set_title(
            f"r = {key} rad (paper: means {p['mean_convex_m'] * 100:.1f} / "
            f"{p['mean_concave_m'] * 100:.1f} cm, max {p['max_m'] * 100:.0f} cm)"
        )
        ax.set_xlabel("|model - true| averaged over x, y, z (mm)")
        ax.set_ylabel("count")
        ax.legend()
    fig.tight_layout()
    files["fig1"] = "fig1_approximation_error.png"
    atomic_write(out / files["fig1"], lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    plt.close(fig)
    # Fig. 3
    it = data["iterations"]
    k = [r["iteration"] for r in it]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    axes[0].plot([0] + k, [data["initial_infeasibility"]] + [r["true_infeasibility"] for r in it], "o-")
    axes[0].set_title("true infeasibility (sum of violations, m)")
    axes[1].plot(
        [0] + k,
        [data["initial_objective"]] + [r["true_objective"] for r in it],
        "o-",
        label="true objective, every knot",
    )
    axes[1].plot(
        [0] + k,
        [data["initial_prototype_objective"]] + [r["prototype_objective"] for r in it],
        "s--",
        label="the prototype's (some knots only)",
    )
    l1_0 = data["initial_objective"] - DELTA_PER_M * data["initial_infeasibility"]
    axes[1].plot([0] + k, [l1_0] + [r["true_cost"] for r in it], "^:", label="gamma * l1 term alone")
    axes[1].set_title("objective (delta * violation + gamma * l1)")
    for ax in axes:
        ax.set_xlabel("iteration")
        ax.axvline(
            data["paper"]["first_feasible_iteration"], color="grey", ls=":", label="paper: feasible from 8"
        )
        ax.legend()
    fig.tight_layout()
    files["fig3"] = "fig3_iterations.png"
    atomic_write(out / files["fig3"], lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    plt.close(fig)
    # Fig. 4: time lapse in 3D and the hand path in the y-z plane.
    theta = np.asarray(data["trajectory_rad"])
    pts = _arm_points(theta)
    fig = plt.figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    cmap = plt.get_cmap("viridis")
    for i, p in enumerate(pts):
        ax.plot(p[:, 0], p[:, 1], p[:, 2], "-o", color=cmap(i / (len(pts) - 1)), ms=2, lw=1.2)
    c = np.array(PAPER_OBSTACLE.center_m)
    r = PAPER_OBSTACLE.inflated_radius_m
    ang = np.linspace(0, 2 * np.pi, 40)
    for x in np.linspace(0.0, 0.25, 6):
        ax.plot(
            np.full_like(ang, x),
            c[1] + r * np.cos(ang),
            c[2] + r * np.sin(ang),
            color="red",
            lw=0.6,
            alpha=0.6,
        )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title("arm at each knot (shoulder-elbow-wrist-hand), obstacle in red")
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.plot(pts[:, 3, 1], pts[:, 3, 2], "o-", label="hand, planned")
    lin = _arm_points(np.vstack([theta[0], np.asarray(paper_problem().reference_rad)]))
    ax2.plot(lin[:, 3, 1], lin[:, 3, 2], "x--", color="grey", label="hand, straight line in joint space")
    ax2.add_patch(plt.Circle((c[1], c[2]), r, color="red", alpha=0.25, label="inflated obstacle"))
    ax2.set_aspect("equal")
    ax2.set_xlabel("y (m)")
    ax2.set_ylabel("z (m)")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    files["fig4"] = "fig4_timelapse.png"
    atomic_write(out / files["fig4"], lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    plt.close(fig)
    # Sweep
    rows = data["stall_sweep"]["rows"]
    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    ax.semilogy(
        [q["ratio_paper_units"] for q in rows],
        [max(q["final_infeasibility_m"], 1e-9) for q in rows],
        "o-",
        ms=3,
    )
    ax.axvline(1.8, color="grey", ls=":", label="paper: 1.8")
    ax.set_xlabel("gamma / delta (paper units, delta per dm)")
    ax.set_ylabel(f"violation after {data['stall_sweep']['iterations']} iterations (m)")
    ax.legend()
    fig.tight_layout()
    files["sweep"] = "stall_sweep.png"
    atomic_write(out / files["sweep"], lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    plt.close(fig)
    return files


def summary_markdown(data: dict, files: dict) -> str:
    """A Markdown table of our figures beside the paper's."""
    a05, a2 = data["approximation_error"]["0.05"], data["approximation_error"]["0.2"]
    size = data["problem_size"]
    t = data["timing"]
    sweep = data["stall_sweep"]
    e = data["ecos_cvxpy"]
    ob = data["obstacle_box_variant"]
    ms = ob["multistart"]
    cr = data["converged_run"]

    def mm(v: float) -> str:
        return f"{v * 1000:.2f} mm"

    rows = [
        ("mean error, convex model, r = 0.05 rad", "3.8 cm", mm(a05["mean_convex_m"])),
        ("mean error, concave model, r = 0.05 rad", "3.88 cm", mm(a05["mean_concave_m"])),
        ("max error, r = 0.05 rad", "11 cm", mm(a05["max_m"])),
        (
            "mean error, convex / concave, r = 0.2 rad",
            "about 15 cm",
            f"{mm(a2['mean_convex_m'])} / {mm(a2['mean_concave_m'])}",
        ),
        ("max error, r = 0.2 rad", "about 45 cm", mm(a2["max_m"])),
        ("first feasible iteration (of 12)", "8", str(data["first_feasible_iteration"])),
        (
            "stall ratio gamma/delta, paper units: smallest with residual violation",
            "1.8",
            f"{data['stall_ratio']} (SI: {data['stall_ratio_si']})",
        ),
        ("... smallest at which the slacks never move", "", str(sweep["full_stall_ratio"])),
        ("variables per subproblem", "165", str(size["variables"])),
        ("linear inequalities", "285", f"{size['linear_inequalities']} (+ {size['equalities']} equalities)"),
        ("second-order cones", "120", f"{size['soc_constraints']} (dimension {size['soc_dimension']})"),
        ("solve per iteration", "0.4 s", f"{t['median_solve_s_per_iteration'] * 1000:.2f} ms"),
        (
            "re-approximation per iteration",
            "1.66 s",
            f"{t['median_convexify_s_per_iteration'] * 1000:.3f} ms",
        ),
        ("whole problem (12 iterations)", "25 s", f"{t['median_total_s'] * 1000:.1f} ms"),
    ]
    approx = " ".join(
        [
            "The prototype compared the expansion at each sample with the true position at the expansion",
            "point, not at the sample, and used the concave part for every coordinate; its figure "
            "measures how",
            "far the hand moves within the trust region, not the model's error. Measured that way here: mean",
            f"{mm(a05['prototype_measure_mean_m'])}, max {mm(a05['prototype_measure_max_m'])} at r "
            "= 0.05 rad.",
            f"The real mean error of the convex and concave models is {mm(a05['mean_convex_m'])} and",
            f"{mm(a05['mean_concave_m'])} at r = 0.05 rad. The convex model lies above the true "
            "coordinate in",
            f"{a05['convex_over_fraction'] * 100:.1f} % of samples and the concave one below it in",
            f"{a05['concave_under_fraction'] * 100:.1f} % (r = 0.05 rad); the rest are within the "
            "third-order",
            "Taylor remainder. The prototype's measure, in metres, has means",
            f"{a05['prototype_measure_mean_m'] * 100:.2f} cm (r = 0.05) and",
            f"{a2['prototype_measure_mean_m'] * 100:.2f} cm (r = 0.2): a tenth of the paper's 3.8 "
            "cm and 15 cm,",
            "as if the prototype's decimetre values were read as metres.",
        ]
    )
    costs = [r["true_cost"] for r in data["iterations"]]
    peak = int(np.argmax(costs))
    shape = " ".join(
        [
            "The paper's objective curve (rising until the trajectory clears the obstacle, then falling and",
            "flattening) is here the shape of the gamma * l1 term alone: it rises to",
            f"{costs[peak]:.3f} at iteration {data['iterations'][peak]['iteration']} and falls after, to",
            f"{costs[-1]:.3f}. The full objective, with every knot's violation weighted by delta, falls",
            "at every",
            "iteration; the prototype's version, which counted y only at even knots and z only at knots",
            "divisible by 3, falls too (column 'prototype').",
        ]
    )
    status = " ".join(
        [
            f"Status after the paper's fixed 12 iterations: `{data['status']}` (feasible: "
            f"{data['feasible']}).",
            f"With the convergence test on: `{cr['status']}` after {cr['iterations']} iterations.",
            "On ECOS through CVXPY (the paper's solver): first feasible iteration "
            f"{e['first_feasible_iteration']},",
            "largest difference from the direct Clarabel trajectory "
            f"{e['max_trajectory_difference_rad']:.2e} rad,",
            f"{e['median_solve_s_per_iteration'] * 1000:.2f} ms per solve.",
        ]
    )
    hint = ms["face_hints"][0] if ms["face_hints"] else "no"
    obstacle = " ".join(
        [
            "The obstacle as a box (infinite along x), with the face picked per knot and "
            "iteration instead of",
            f"the hand-made corridor: `{ob['status']}`, residual violation "
            f"{ob['position_violation_m']:.4f} m.",
            "Face selection is local: the middle knots take the nearest exit, towards +y, which "
            "the right arm",
            "cannot reach at those heights (the hand's largest reachable y there is about 0.034 "
            "m, the inflated",
            "face is at 0.036 m); the hand-made corridor routes the hand round -y. Trying each "
            "face as a hint",
            f"(`Planner.plan_multistart`) gives `{ms['status']}` passing by the `{hint}` face, "
            "true objective",
            f"{ms['true_objective']:.4f} (the corridor run to convergence: {cr['true_objective']:.4f}), in",
            f"{ms['wall_s'] * 1000:.0f} ms for all starts. Like the paper's, these constraints "
            "hold at the knots",
            "only: between knots the hand cuts into the obstacle by",
            f"{ms['between_knots_violation_m']:.3f} m in all (3 samples per step). Passing over or "
            "under in one",
            "step (the +z and -z hints) is feasible at the knots but cuts deeper, and the "
            "multistart prefers the",
            "route that cuts least. A step limit or more knots shortens the cut.",
        ]
    )
    sizes = " ".join(
        [
            "Problem size counts our direct Clarabel form: variables are theta (nT), one slack "
            "per bounded row",
            "and the l1 epigraph (nT); linear inequalities are the trust-region/limit box, the "
            "slacks' signs and",
            "the epigraph; each bounded row is one 6-dimensional second-order cone. The paper "
            "counted a slack per",
            "coordinate and knot (3T: 165 = 3T + nT + nT); here only bounded rows carry a slack (20: the",
            "corridor bounds y and z in the first third, y in the second and z in the last).",
        ]
    )
    lines = [
        "# Paper reproduction: SCP for the Nao right arm",
        "",
        f"Units: SI. {data['units']['scaling']}.",
        "",
        "| quantity | paper | here |",
        "|---|---|---|",
        *[f"| {a} | {b} | {c} |" for a, b, c in rows],
        "",
        "## Why the approximation errors differ",
        "",
        approx,
        "",
        "## Iterations (Fig. 3)",
        "",
        shape,
        "",
        "| iteration | true infeasibility (m) | true objective | gamma * l1 | prototype | solve (ms) "
        "| convexify (ms) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in data["iterations"]:
        lines.append(
            f"| {r['iteration']} | {r['true_infeasibility']:.5f} | {r['true_objective']:.4f} | "
            f"{r['true_cost']:.4f} | {r['prototype_objective']:.4f} | "
            f"{r['solve_s'] * 1000:.2f} | {r['convexify_s'] * 1000:.3f} |"
        )
    lines += [
        "",
        status,
        "",
        obstacle,
        "",
        sizes,
        "",
        *[f"![{k}]({v})" for k, v in files.items()],
        "",
    ]
    return "\n".join(lines)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items() if not (isinstance(v, np.ndarray) and v.size > 64)}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    return obj


def reproduce_paper(out_dir, **kwargs) -> dict:
    """Run everything, write ``paper_reproduction.json``, the figures and ``paper_reproduction.md``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = reproduction_data(**kwargs)
    files = write_figures(data, out)
    data["figures"] = files
    clean = _jsonable(data)
    atomic_write_json(out / "paper_reproduction.json", clean)
    atomic_write_text(out / "paper_reproduction.md", summary_markdown(data, files))
    return clean
