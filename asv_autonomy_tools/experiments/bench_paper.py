"""`asv-autonomy bench paper`: reproduce the paper's Table (Kaya et al., ESREL 2026).

For each alpha, N seeded RA-RRT* trials on the harbour scene; per trial the smoothed path's
length D(p*) and the hazard h = P(collision) + P(grounding) sampled along it.  Table columns
as in the paper (D mean/std; Pr mean/std over trials of the per-path mean, Pr max over all
samples) plus J/J* against the dense-grid reference and planning time median/p95.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import numpy as np

from asv_autonomy_tools.experiments.stats import median, p95

DEFAULT_ALPHAS = (0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0)
# The paper's figures for comparison (alpha 0.1 .. 0.9; alpha 0 and 1 not tabulated there).
PAPER = {0.1: (141.6, 1.634, 0.000, 0.000, 0.000), 0.3: (118.1, 5.201, 0.04102, 0.09666, 0.4985),
         0.5: (115.0, 2.088, 0.05390, 0.1026, 0.4985), 0.7: (111.4, 1.453, 0.09414, 0.1265, 0.5115),
         0.9: (109.0, 1.038, 0.1536, 0.1561, 0.5115)}


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trials", "-n", type=int, default=50, help="seeded trials per alpha (default 50)")
    p.add_argument("--alphas", type=str, default=",".join(str(a) for a in DEFAULT_ALPHAS),
                   help="comma-separated alpha values (default 0,0.1,0.3,0.5,0.7,0.9,1)")
    p.add_argument("--scenario", default="harbour", help="scene name or file (default harbour)")
    p.add_argument("--seed0", type=int, default=0, help="first seed; trial k uses seed0 + k")
    p.add_argument("--out", default="out/bench_paper", help="output directory")
    p.add_argument("--no-reference", action="store_true", help="skip the grid reference (no J/J*)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--replanning-alpha", type=float, default=0.2,
                   help="alpha of the replanning-snapshots figure (paper: 0.2, every 10 s)")


def run(scenario_name: str, alphas, trials: int, seed0: int = 0, reference: bool = True, progress: bool = True):
    """The experiment as a function (tests call it with a small N).  Returns (rows, per-trial records)."""
    from tqdm import tqdm

    from asv_autonomy.planning.grid_reference import solve_reference
    from asv_autonomy.planning.pipeline import plan
    from asv_autonomy.planning.settings import PlannerSettings
    from asv_autonomy.planning.types import PlanningError
    from asv_autonomy.risk.model import load_risk_model
    from asv_autonomy.scenario import load_scenario

    scenario = load_scenario(scenario_name)
    snapshot = scenario.snapshot(0.0)
    risk = load_risk_model()
    records, rows = [], []
    bar = tqdm(total=len(alphas) * trials, desc="bench paper", unit="plan", disable=not progress)
    for alpha in alphas:
        # the paper's planner and the grid reference J* schedule without a start-turn lag and
        # know no rules of the road (a side constraint J* cannot hold)
        settings = PlannerSettings.from_dict(scenario.planner, alpha=alpha, start_turn_lag=False,
                                              colreg_sides=False)
        j_star = float("nan")
        if reference:
            j_star = solve_reference(snapshot, settings, risk).cost
        per = []
        for k in range(trials):
            seed = seed0 + k
            try:
                p = plan(snapshot, settings, risk, seed=seed)
            except PlanningError as exc:
                per.append({"alpha": alpha, "seed": seed, "ok": False, "error": exc.code})
                bar.update(1)
                continue
            h = p.hazard_along
            rec = {"alpha": alpha, "seed": seed, "ok": True, "D_m": p.length_m, "B_m": p.risk_integral, "J": p.cost,
                   "J_path": p.extra["refined_cost"], "J_star": j_star,
                   "J_ratio": p.extra["refined_cost"] / j_star if j_star > 0 else float("nan"),
                   "pr_mean": float(np.mean(h)), "pr_max": float(np.max(h)), "time_s": p.planning_time_s,
                   "path_x": p.trajectory.east_m[::5].tolist(), "path_y": p.trajectory.north_m[::5].tolist()}
            per.append(rec)
            bar.update(1)
        ok = [r for r in per if r["ok"]]
        d = np.array([r["D_m"] for r in ok])
        pm = np.array([r["pr_mean"] for r in ok])
        rows.append({
            "alpha": alpha, "trials": trials, "success": len(ok),
            "D_mean": float(d.mean()) if len(ok) else float("nan"), "D_std": float(d.std()) if len(ok) else float("nan"),
            "Pr_mean": float(pm.mean()) if len(ok) else float("nan"), "Pr_std": float(pm.std()) if len(ok) else float("nan"),
            "Pr_max": float(max(r["pr_max"] for r in ok)) if ok else float("nan"),
            "J_star": j_star, "J_ratio_median": median([r["J_ratio"] for r in ok]),
            "time_median_s": median([r["time_s"] for r in ok]), "time_p95_s": p95([r["time_s"] for r in ok]),
        })
        records.extend(per)
    bar.close()
    return scenario, snapshot, risk, rows, records


def markdown_table(rows) -> str:
    head = ("| alpha | D(p*) mean [m] | D(p*) std | Pr mean | Pr std | Pr max | J/J* median | plan time median [ms] | p95 [ms] | success |\n"
            "|---|---|---|---|---|---|---|---|---|---|\n")
    body = "".join(
        f"| {r['alpha']:g} | {r['D_mean']:.1f} | {r['D_std']:.2f} | {r['Pr_mean']:.3e} | {r['Pr_std']:.3e} | "
        f"{r['Pr_max']:.3e} | {r['J_ratio_median']:.3f} | {1000 * r['time_median_s']:.0f} | {1000 * r['time_p95_s']:.0f} | "
        f"{r['success']}/{r['trials']} |\n" for r in rows)
    paper = ("\nPaper (Kaya et al. 2026, Table 1): " + "; ".join(
        f"alpha {a:g}: D {v[0]:.1f}±{v[1]:.1f} m, Pr {v[2]:.3f}±{v[3]:.3f}, max {v[4]:.3f}" for a, v in PAPER.items()) + "\n")
    return head + body + paper


def write_outputs(out: Path, scenario, snapshot, risk, rows, records, plots: bool = True) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(markdown_table(rows))
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    with open(out / "trials.csv", "w", newline="") as fh:
        keys = ["alpha", "seed", "ok", "D_m", "B_m", "J", "J_path", "J_star", "J_ratio", "pr_mean", "pr_max", "time_s", "error"]
        w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(records)
    if not plots:
        return
    from asv_autonomy.risk.map import risk_map
    from asv_autonomy_tools.experiments.figures import draw_chart, draw_targets, plt

    alphas = [r["alpha"] for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    data_d = [[r["D_m"] for r in records if r["ok"] and r["alpha"] == a] for a in alphas]
    data_p = [[r["pr_mean"] for r in records if r["ok"] and r["alpha"] == a] for a in alphas]
    axes[0].boxplot(data_d, tick_labels=[f"{a:g}" for a in alphas])
    axes[0].set_xlabel("alpha")
    axes[0].set_ylabel("D(p*) after smoothing [m]")
    axes[0].set_title("path length")
    axes[1].boxplot(data_p, tick_labels=[f"{a:g}" for a in alphas])
    axes[1].set_xlabel("alpha")
    axes[1].set_ylabel("mean hazard along path (1/n) sum Pr{E_i}")
    axes[1].set_yscale("symlog", linthresh=1e-3)
    axes[1].set_title("risk")
    fig.suptitle(f"RA-RRT* on {scenario.name}: {rows[0]['trials']} seeded trials per alpha")
    fig.tight_layout()
    fig.savefig(out / "boxplots.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8.5, 7.5))
    draw_chart(ax, snapshot.chart, risk=risk_map(snapshot, risk, resolution_m=1.0))
    draw_targets(ax, snapshot.targets, snapshot.stamp_s)
    cmap = plt.get_cmap("viridis")
    for i, a in enumerate(alphas):
        rec = next((r for r in records if r["ok"] and r["alpha"] == a), None)
        if rec:
            ax.plot(rec["path_x"], rec["path_y"], color=cmap(i / max(len(alphas) - 1, 1)), lw=2, label=f"alpha={a:g}", zorder=9)
    ax.plot(snapshot.ownship.east_m, snapshot.ownship.north_m, "s", color="#1a9850", ms=8, zorder=10)
    ax.plot(snapshot.goal.east_m, snapshot.goal.north_m, "*", color="#1a9850", ms=12, zorder=10)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(f"{scenario.name}: smoothed paths for several alpha (first seed each)")
    fig.tight_layout()
    fig.savefig(out / "paths.png", dpi=120)
    plt.close(fig)


def main(args) -> int:
    alphas = [float(a) for a in args.alphas.split(",") if a.strip()]
    t0 = time.perf_counter()
    scenario, snapshot, risk, rows, records = run(args.scenario, alphas, args.trials, args.seed0, not args.no_reference)
    out = Path(args.out)
    write_outputs(out, scenario, snapshot, risk, rows, records, plots=not args.no_plots)
    if not args.no_plots:
        from asv_autonomy_tools.experiments.replanning import plot_replanning, replanning_sequence

        plot_replanning(str(out / "replanning.png"), scenario, risk,
                        replanning_sequence(scenario, risk, alpha=args.replanning_alpha))
    print(markdown_table(rows))
    print(f"wrote {out}/table.md, results.csv, trials.csv" + ("" if args.no_plots else ", boxplots.png, paths.png, replanning.png")
          + f"  ({time.perf_counter() - t0:.0f} s)")
    (out / "meta.json").write_text(json.dumps({"alphas": alphas, "trials": args.trials, "seed0": args.seed0,
                                               "wall_s": time.perf_counter() - t0}))
    return 0
