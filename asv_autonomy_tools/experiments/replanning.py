"""The paper's replanning figure: the path re-planned every 10 s as the dynamic obstacle moves.

Open loop and deterministic: the own ship is advanced along the previous plan's timed
trajectory (as a perfect autopilot would), the targets along their constant-velocity
tracks, and a new plan is made from each new snapshot with the same core the node uses.
"""

from __future__ import annotations

import math

import numpy as np

from asv_autonomy.planning.pipeline import plan
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.types import PlanningError
from asv_autonomy.world.snapshot import OwnShipState


def replanning_sequence(scenario, risk, *, alpha: float = 0.2, period_s: float = 10.0, steps: int = 4, seed: int = 0):
    """[(snapshot, plan)] at t = 0, period, 2 period, ... until the goal or `steps` plans."""
    settings = PlannerSettings.from_dict(scenario.planner, alpha=alpha)
    snap = scenario.snapshot(0.0)
    out = []
    for k in range(steps):
        try:
            p = plan(snap, settings, risk, seed=seed + k)
        except PlanningError:
            break
        out.append((snap, p))
        tr = p.trajectory
        t_next = snap.stamp_s + period_s
        if t_next >= tr.t_s[-1]:
            break
        i = int(np.searchsorted(tr.t_s, t_next))
        own = OwnShipState(float(tr.east_m[i]), float(tr.north_m[i]), float(tr.heading_rad[i]),
                           float(tr.speed_mps[i]), None, float(tr.t_s[i]))
        snap = scenario.snapshot(float(tr.t_s[i])).with_ownship(own)
    return out


def plot_replanning(path_png: str, scenario, risk, sequence) -> None:
    from asv_autonomy.risk.map import risk_map
    from asv_autonomy_tools.experiments.figures import draw_chart, draw_targets, plt

    n = len(sequence)
    cols = min(n, 2)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6.2 * cols, 5.6 * rows), squeeze=False)
    done = []
    for ax, (snap, p) in zip(axes.ravel(), sequence):
        draw_chart(ax, snap.chart, risk=risk_map(snap, risk, resolution_m=1.0))
        draw_targets(ax, snap.targets, snap.stamp_s, horizon_s=20.0)
        for q in done:
            ax.plot(q[:, 0], q[:, 1], color="#999999", lw=1.2, ls="--", zorder=6)
        ax.plot(p.trajectory.east_m, p.trajectory.north_m, color="#d62728", lw=2.2, zorder=7)
        ax.plot(snap.ownship.east_m, snap.ownship.north_m, "s", color="#1a9850", ms=7, zorder=9)
        ax.plot(snap.goal.east_m, snap.goal.north_m, "*", color="#1a9850", ms=11, zorder=9)
        ax.set_title(f"t = {snap.stamp_s:.0f} s   D = {p.length_m:.0f} m   max h = {p.hazard_max:.2f}")
        done.append(np.column_stack([p.trajectory.east_m, p.trajectory.north_m]))
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    fig.suptitle(f"{scenario.name}: re-planned every 10 s as the target moves (alpha = {sequence[0][1].alpha:g}); "
                 "dashed = earlier plans")
    fig.tight_layout()
    fig.savefig(path_png, dpi=110)
    plt.close(fig)
