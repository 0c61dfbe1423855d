"""The risk map: P(collision), P(grounding) and hazard over the navigation area.

For display, monitors and the planner's sampling bias.  Each cell is evaluated
as if the own ship arrived there at cruise speed in a straight line from where
it is now (arrival-time-indexed), heading toward the goal (``heading_mode="goal"``)
or, with ``"worst"``, taking the worst over all heading bins (a conservative map that
does not depend on an intended direction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from asv_autonomy.world.snapshot import WorldSnapshot
from asv_autonomy.risk.kernels import evaluate_points
from asv_autonomy.risk.layers import N_HEADING_BINS
from asv_autonomy.risk.model import RiskModel


@dataclass(frozen=True, eq=False)
class RiskMapGrid:
    stamp_s: float
    east_m: np.ndarray          # (nx,) cell centres
    north_m: np.ndarray         # (ny,)
    p_collision: np.ndarray     # (ny, nx)
    p_grounding: np.ndarray
    hazard: np.ndarray          # weighted sum (hazard metric: P_col + P_gr)
    resolution_m: float
    heading_mode: str


def evaluate(risk: RiskModel, snapshot: WorldSnapshot, east, north, t_s, ve_mps, vn_mps):
    """Vectorised point evaluation: arrays in, (p_collision, p_grounding) arrays out."""
    rd = risk.prepare(snapshot)
    arrays = [np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=np.float64), np.shape(east))).ravel()
              for a in (east, north, t_s, ve_mps, vn_mps)]
    pc = np.empty(arrays[0].shape[0])
    pg = np.empty(arrays[0].shape[0])
    evaluate_points(rd, *arrays, pc, pg)
    return pc.reshape(np.shape(east)), pg.reshape(np.shape(east))


def risk_map(snapshot: WorldSnapshot, risk: RiskModel, *, resolution_m: float = 2.0,
             heading_mode: str = "goal", speed_mps: float | None = None) -> RiskMapGrid:
    if heading_mode not in ("goal", "worst"):
        raise ValueError("heading_mode must be 'goal' or 'worst'")
    b = snapshot.chart.bounds
    east = np.arange(b.east_min_m + 0.5 * resolution_m, b.east_max_m, resolution_m)
    north = np.arange(b.north_min_m + 0.5 * resolution_m, b.north_max_m, resolution_m)
    ee, nn = np.meshgrid(east, north)
    v = snapshot.limits.cruise_speed_mps if speed_mps is None else speed_mps
    own = snapshot.ownship
    t = snapshot.stamp_s + np.hypot(ee - own.east_m, nn - own.north_m) / max(v, 1e-3)
    w = risk.weights
    if heading_mode == "goal":
        dx, dy = snapshot.goal.east_m - ee, snapshot.goal.north_m - nn
        norm = np.maximum(np.hypot(dx, dy), 1e-9)
        pc, pg = evaluate(risk, snapshot, ee, nn, t, v * dx / norm, v * dy / norm)
    else:
        pc = np.zeros_like(ee)
        pg = np.zeros_like(ee)
        for k in range(N_HEADING_BINS):
            psi = 2 * np.pi * k / N_HEADING_BINS
            a, g = evaluate(risk, snapshot, ee, nn, t, v * np.sin(psi), v * np.cos(psi))
            pc = np.maximum(pc, a)
            pg = np.maximum(pg, g)
    return RiskMapGrid(snapshot.stamp_s, east, north, pc, pg, w[0] * pc + w[1] * pg, resolution_m, heading_mode)
