"""The paper reproduction and the planner benchmark, through their library functions."""

import json

import numpy as np

from scp_baseline.benchmark import planner_benchmark
from scp_baseline.reproduction import reproduce_paper


def test_reproduce_paper_writes_json_figures_and_summary(tmp_path):
    data = reproduce_paper(
        tmp_path,
        n_points=20,
        n_samples=20,
        sweep_iterations=12,
        sweep_ratios=np.array([1.4, 1.6]),
        timing_repeats=1,
    )
    on_disk = json.loads((tmp_path / "paper_reproduction.json").read_text())
    assert on_disk["first_feasible_iteration"] == data["first_feasible_iteration"] == 8
    for r in ("0.05", "0.2"):
        a = on_disk["approximation_error"][r]
        assert 0 < a["mean_convex_m"] < a["max_m"] and 0 < a["mean_concave_m"] < a["max_m"]
    assert (
        on_disk["approximation_error"]["0.2"]["mean_convex_m"]
        > on_disk["approximation_error"]["0.05"]["mean_convex_m"]
    )
    its = on_disk["iterations"]
    assert len(its) == 12
    assert all({"true_infeasibility", "true_objective", "solve_s", "convexify_s"} <= set(i) for i in its)
    assert its[-1]["true_infeasibility"] <= 1e-5 < its[0]["true_infeasibility"]
    # The l1 term rises while the path leaves the straight line, then falls once clear (the paper's curve).
    costs = [i["true_cost"] for i in its]
    peak = int(np.argmax(costs))
    assert 5 <= peak <= 8 and costs[-1] < costs[peak]
    assert all("prototype_objective" in i for i in its)
    assert 1.4 < on_disk["stall_ratio"] <= 1.6
    size = on_disk["problem_size"]
    assert size["variables"] == 140 and size["soc_constraints"] == 20 and size["linear_inequalities"] == 252
    assert on_disk["units"]["delta_per_m"] == 15.0 and on_disk["units"]["gamma_per_rad"] == 1.1
    assert on_disk["ecos_cvxpy"]["first_feasible_iteration"] == 8
    for name in on_disk["figures"].values():
        assert (tmp_path / name).stat().st_size > 1000
    md = (tmp_path / "paper_reproduction.md").read_text()
    assert "| first feasible iteration (of 12) | 8 | 8 |" in md


def test_planner_benchmark_reports_every_key():
    r = planner_benchmark(repeats=1)
    for key in ("median_ms", "convexify_ms_per_iteration", "solve_ms_per_iteration"):
        assert r["paper"][key] > 0
    assert set(r["paper"]["backends"]) >= {
        "clarabel_direct_socp",
        "cvxpy_clarabel_socp",
        "cvxpy_ecos_socp",
        "cvxpy_scs_socp",
        "clarabel_direct_qp",
        "osqp_direct_qp",
        "piqp_direct_qp",
    }
    assert r["T50"]["median_ms"] > 0 and r["naive_rebuild"]["median_ms"] > 0
    assert r["convexify_15_knots_ms"] > 0
    # Every backend solved the same problem to a feasible trajectory from iteration 8 (SOCP).
    for name, d in r["paper"]["details"].items():
        assert d["iterations"] == 12
        if name.endswith("socp"):
            assert d["max_difference_from_first_call_rad"] < 1e-6
            assert d["first_feasible_iteration"] == 8 and d["feasible"]
