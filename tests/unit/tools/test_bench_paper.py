"""The paper's trade-off, asserted on a small N with fixed seeds; and the plan command end to end."""

import json
import math
import subprocess
import sys

import numpy as np

from asv_autonomy_tools.experiments.bench_paper import markdown_table, run, write_outputs


def test_alpha_sweep_shows_the_papers_tradeoff(tmp_path):
    scenario, snapshot, risk, rows, records = run("harbour", [0.0, 0.5, 1.0], trials=4, seed0=100, progress=False)
    by = {r["alpha"]: r for r in rows}
    assert all(r["success"] == 4 for r in rows)
    # shorter paths buy risk
    assert by[1.0]["D_mean"] < by[0.5]["D_mean"] < by[0.0]["D_mean"]
    assert by[1.0]["Pr_mean"] > by[0.5]["Pr_mean"] > by[0.0]["Pr_mean"]
    # minimum-risk mode cuts mean risk by about an order of magnitude versus shortest-path mode
    assert by[0.0]["Pr_mean"] * 10 <= by[1.0]["Pr_mean"]
    # near-optimal against the dense-grid reference on the mixed objective
    assert by[0.5]["J_ratio_median"] < 1.10
    write_outputs(tmp_path, scenario, snapshot, risk, rows, records, plots=True)
    for f in ("table.md", "results.csv", "trials.csv", "boxplots.png", "paths.png"):
        assert (tmp_path / f).stat().st_size > 100
    assert "| 0.5 |" in markdown_table(rows)


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "asv_autonomy_tools", *args], capture_output=True, text=True, timeout=240, cwd=cwd)


def test_plan_command_writes_json_geojson_png(tmp_path):
    out = tmp_path / "h"
    r = _cli("plan", "harbour", "--alpha", "0.5", "--seed", "1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "plan.json").read_text())
    m = doc["metrics"]
    assert m["D_m"] > 100 and 0 <= m["hazard_mean"] <= m["hazard_max"] <= 2
    assert abs(m["J"] - (0.5 * m["D_m"] + 0.5 * doc["beta"] * m["B_m"])) < 1e-6 * m["J"]
    tr = doc["trajectory"]
    assert len(tr["t_s"]) == len(tr["lat_deg"]) > 10 and np.all(np.diff(tr["t_s"]) > 0)
    assert abs(tr["lat_deg"][0] - 63.44) < 0.01
    gj = json.loads((out / "plan.geojson").read_text())
    kinds = {f["properties"]["kind"] for f in gj["features"]}
    assert {"land", "trajectory", "waypoint", "goal", "target"} <= kinds
    assert (out / "plan.png").read_bytes()[:4] == b"\x89PNG"


def test_plan_command_errors_are_clear_not_tracebacks(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[datum]\nlat_deg = 63.0\nlon_deg = 10.0\n[bounds]\neast_min_m=0\neast_max_m=100\nnorth_min_m=0\nnorth_max_m=100\n'
                   '[start]\neast_m=10\nnorth_m=10\n[goal]\neast_m=50\nnorth_m=50\n'
                   '[[chart.land]]\npolygon=[[40,40],[60,40],[60,60],[40,60]]\n')
    r = _cli("plan", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "goal" in r.stderr and "on land" in r.stderr and "Traceback" not in r.stderr
    r = _cli("plan", "no_such_scene")
    assert r.returncode == 2 and "no such file" in r.stderr


def test_replanning_sequence_follows_the_moving_target(tmp_path):
    from asv_autonomy_tools.experiments.replanning import plot_replanning, replanning_sequence
    from asv_autonomy.risk.model import load_risk_model
    from asv_autonomy.scenario import load_scenario

    sc, risk = load_scenario("harbour"), load_risk_model()
    seq = replanning_sequence(sc, risk, alpha=0.2, period_s=10.0, steps=3)
    assert len(seq) == 3
    stamps = [s.stamp_s for s, _ in seq]
    assert stamps[0] == 0.0 and all(9.0 < b - a < 11.0 for a, b in zip(stamps, stamps[1:]))
    for snap, p in seq:
        assert abs(p.trajectory.east_m[0] - snap.ownship.east_m) < 1e-6
        assert abs(p.trajectory.t_s[0] - snap.stamp_s) < 1e-9
        tg = snap.targets[0]
        assert tg.stamp_s == snap.stamp_s            # the target has moved on with time
    # the ship makes progress toward the goal: each plan starts closer to it than the last
    # (not "each plan is shorter": an anytime planner may find a longer way round a moved target)
    to_goal = [math.hypot(s.goal.east_m - s.ownship.east_m, s.goal.north_m - s.ownship.north_m) for s, _ in seq]
    assert to_goal[0] > to_goal[1] + 5.0 and to_goal[1] > to_goal[2] + 5.0
    for (s0, p0), (s1, _) in zip(seq, seq[1:]):
        # and it starts where the previous plan had the ship at that time
        i = int(np.searchsorted(p0.trajectory.t_s, s1.stamp_s))
        assert math.hypot(p0.trajectory.east_m[i] - s1.ownship.east_m, p0.trajectory.north_m[i] - s1.ownship.north_m) < 1e-6
    plot_replanning(str(tmp_path / "r.png"), sc, risk, seq)
    assert (tmp_path / "r.png").stat().st_size > 1000
