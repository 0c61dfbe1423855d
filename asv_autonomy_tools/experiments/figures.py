"""Matplotlib figures shared by `plan`, `bench` and reports (Agg backend, files only)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import Circle, Polygon as MplPolygon  # noqa: E402


def _frame(ax, b) -> None:
    """The chart's bounds, metres east and north, to scale."""
    ax.set_xlim(b.east_min_m, b.east_max_m)
    ax.set_ylim(b.north_min_m, b.north_max_m)
    ax.set_aspect("equal")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")


def draw_chart(ax, chart, *, risk=None, risk_label="hazard h = P(collision) + P(grounding)", vmax=0.6):
    b = chart.bounds
    im = None
    if chart.sources:
        return _draw_chart_from_files(ax, chart, risk, risk_label, vmax)
    if risk is not None:
        im = ax.pcolormesh(risk.east_m, risk.north_m, risk.hazard, cmap="magma_r", vmin=0.0, vmax=vmax,
                           shading="auto", alpha=0.85, zorder=0)
        cb = ax.figure.colorbar(im, ax=ax, fraction=0.046, pad=0.02)
        cb.set_label(risk_label)
    for a in chart.depth_areas:
        ax.add_patch(MplPolygon(np.asarray(a.vertices_enu_m), closed=True, fill=False, ec="#3182bd", ls="--", lw=1.0,
                                zorder=2, label=None))
        c = np.mean(np.asarray(a.vertices_enu_m), axis=0)
        ax.text(c[0], c[1], f"{a.depth_m:g} m", color="#08519c", fontsize=7, ha="center", zorder=6)
    for p in chart.land_polygons:
        ax.add_patch(MplPolygon(np.asarray(p.vertices_enu_m), closed=True, fc="#d9c89e", ec="#7a6a3a", lw=1.0, zorder=3))
    _frame(ax, b)
    return im


def _draw_chart_from_files(ax, chart, risk, risk_label, vmax):
    """A chart from ENC / vector files: depth shaded as on a paper chart (shallow blue, deep
    white), water the boat cannot sail hatched, land buff; the risk map over it where h > 1 %."""
    b = chart.bounds
    ext = (b.east_min_m, b.east_min_m + chart.shape[1] * chart.resolution_m,
           b.north_min_m, b.north_min_m + chart.shape[0] * chart.resolution_m)
    depth = np.ma.masked_where(chart.land, chart.depth_m)
    ax.imshow(depth, origin="lower", extent=ext, cmap="Blues_r", vmin=-0.5 * max(chart.draught_m, 1.0),
              vmax=max(20.0, 4.0 * chart.draught_m), interpolation="nearest", zorder=0, alpha=0.55)
    ax.imshow(np.ma.masked_where(~chart.land, np.ones(chart.shape)), origin="lower", extent=ext,
              cmap=matplotlib.colors.ListedColormap(["#d9c89e"]), interpolation="nearest", zorder=1)
    im = None
    if risk is not None:
        im = ax.pcolormesh(risk.east_m, risk.north_m, np.ma.masked_less(risk.hazard, 0.01), cmap="magma_r",
                           vmin=0.0, vmax=vmax, shading="auto", alpha=0.6, zorder=1.5)
        cb = ax.figure.colorbar(im, ax=ax, fraction=0.046, pad=0.02)
        cb.set_label(risk_label)
    for a in chart.depth_areas:
        ax.add_patch(MplPolygon(np.asarray(a.vertices_enu_m), closed=True, fill=False, ec="#08519c", lw=0.6,
                                hatch="///", zorder=2))
    for p in chart.land_polygons:
        ax.add_patch(MplPolygon(np.asarray(p.vertices_enu_m), closed=True, fill=False, ec="#7a6a3a", lw=0.8, zorder=3))
    ax.text(0.01, 0.01, "\n".join(chart.sources) + f"\nhatched: not navigable at draught {chart.draught_m:g} m; "
            f"grid {chart.resolution_m:g} m", transform=ax.transAxes, fontsize=6, color="#333333", va="bottom",
            zorder=9, bbox=dict(fc="white", alpha=0.7, lw=0))
    _frame(ax, b)
    return im


def plot_chart(path_png: str, chart, *, title: str = "", points=()) -> None:
    """The chart alone (``asv-autonomy plot`` of chart files); ``points``: (east, north, label)."""
    fig, ax = plt.subplots(figsize=(8.5, 7.5))
    draw_chart(ax, chart)
    for e, n, label in points:
        ax.plot(e, n, "o", color="#1a9850", ms=7, zorder=8)
        ax.text(e, n, f" {label}", color="#1a9850", fontsize=9, zorder=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path_png, dpi=130)
    plt.close(fig)


def draw_targets(ax, targets, t_s: float, *, horizon_s: float = 60.0, color="#ff7f0e"):
    for tg in targets:
        e, n = tg.position_at(t_s)
        e1, n1 = tg.position_at(t_s + horizon_s)
        ax.add_patch(Circle((float(e), float(n)), tg.radius_m, color=color, zorder=7))
        ax.annotate("", xy=(float(e1), float(n1)), xytext=(float(e), float(n)),
                    arrowprops=dict(arrowstyle="->", color=color, lw=1.2), zorder=7)
        ax.text(float(e) + 2, float(n) + 2, tg.track_id, color=color, fontsize=8, zorder=8)


def plot_plan(path_png: str, scenario, snapshot, plan, risk_grid, *, title: str | None = None,
              followed=None) -> None:
    """The chart, risk, tree and plan; ``followed`` (a Plan) is drawn dashed: the plan being
    followed when this one was made (a re-planned recording)."""
    fig, ax = plt.subplots(figsize=(8.5, 7.5))
    draw_chart(ax, snapshot.chart, risk=risk_grid)
    if plan.tree_edges_enu_m is not None and len(plan.tree_edges_enu_m):
        ax.add_collection(LineCollection(plan.tree_edges_enu_m, colors="#4c72b0", linewidths=0.3, alpha=0.35, zorder=4))
    raw = plan.extra.get("raw_path_enu_m")
    if raw is not None:
        ax.plot(raw[:, 0], raw[:, 1], color="#555555", lw=1.0, ls=":", label="RA-RRT* tree path", zorder=5)
    ax.plot(plan.waypoints_enu_m[:, 0], plan.waypoints_enu_m[:, 1], "o-", color="#2b8cbe", ms=2.5, lw=1.0,
            label="refined waypoints", zorder=5)
    if followed is not None:
        ft = followed.trajectory
        ax.plot(ft.east_m, ft.north_m, color="#7b3294", lw=1.6, ls="--", label=f"followed ({followed.plan_id})",
                zorder=6)
    tr = plan.trajectory
    ax.plot(tr.east_m, tr.north_m, color="#d62728", lw=2.2, label=f"smoothed ({plan.smoothing})", zorder=6)
    draw_targets(ax, snapshot.targets, snapshot.stamp_s)
    own = snapshot.ownship
    ax.plot(own.east_m, own.north_m, "s", color="#1a9850", ms=8, label="start", zorder=8)
    g = snapshot.goal
    ax.add_patch(Circle((g.east_m, g.north_m), g.radius_m, fc="none", ec="#1a9850", lw=2, zorder=8))
    ax.plot(g.east_m, g.north_m, "*", color="#1a9850", ms=12, label="goal", zorder=8)
    ax.set_title(title or f"{scenario.name}: alpha={plan.alpha:g}  D={plan.length_m:.1f} m  "
                          f"mean h={plan.hazard_mean:.3f}  max h={plan.hazard_max:.3f}")
    ax.legend(loc="lower right", fontsize=8, framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path_png, dpi=130)
    plt.close(fig)
