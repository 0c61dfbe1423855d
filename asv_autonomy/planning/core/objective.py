"""The paper's objective J = alpha*D + (1-alpha)*beta*B, written once (:func:`cost`) and used by the
tree (per edge, :func:`combine`), the path walk of refinement and every polyline check
(core.path), the smoothing's timed candidates and the plan's figures (:meth:`RiskObjective.curve_cost`).

D is length (m); B the integral of the hazard h = sum_i w_i Pr{E_i} over arc length (m).
beta = 1 / H_REF: one metre sailed at hazard H_REF weighs as much as one extra metre of path.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from asv_autonomy.risk.kernels import clearance_at, heading_bin, min_target_distance, point_probs, point_probs_binned

H_REF = 0.1   # hazard at which a metre of risk weighs one metre of length when beta = 10


def cost(alpha: float, beta: float, length_m: float, risk_m: float) -> float:
    """J of a length D and a risk integral B."""
    return alpha * length_m + (1.0 - alpha) * beta * risk_m


_cost = njit(cache=True, inline="always")(cost)


@njit(cache=True, inline="always")
def combine(cfg, length, risk):
    """J of an edge (or a path) of this length and risk integral under ``cfg``'s weights."""
    return _cost(cfg.alpha, cfg.beta, length, risk)


@njit(cache=True)
def edge_risk(rd, cfg, e0, n0, e1, n1, t0):
    """B of one edge: midpoint-rule integral of h over arc length (metres)."""
    length = math.hypot(e1 - e0, n1 - n0)
    if length <= 1e-12:
        return 0.0
    m = int(math.ceil(length / cfg.risk_step_m))
    ds = length / m
    ve = cfg.speed_mps * (e1 - e0) / length
    vn = cfg.speed_mps * (n1 - n0) / length
    kb = heading_bin(ve, vn, rd.grounding_state.shape[0])
    w0 = rd.weights[0]
    w1 = rd.weights[1]
    total = 0.0
    for k in range(m):
        f = (k + 0.5) / m
        pc, pg = point_probs_binned(rd, e0 + f * (e1 - e0), n0 + f * (n1 - n0), t0 + f * length / cfg.schedule_speed_mps, ve, vn, kb)
        total += (w0 * pc + w1 * pg) * ds
    return total


@njit(cache=True, nogil=True)
def path_profile(rd, cfg, e, n, t, heading_ve, heading_vn, out_pc, out_pg, out_dtarget, out_clear):
    """Per-sample probabilities, target distance and land clearance along a timed curve."""
    for i in range(e.shape[0]):
        pc, pg = point_probs(rd, e[i], n[i], t[i], heading_ve[i], heading_vn[i])
        out_pc[i] = pc
        out_pg[i] = pg
        out_dtarget[i] = min_target_distance(rd, e[i], n[i], t[i])
        out_clear[i] = clearance_at(rd, e[i], n[i])


class RiskObjective:
    """J under one problem's weights: of a polyline (arrival times from its own arc length, core.path)
    and of a sampled curve (the trapezoid rule over its samples' hazard)."""

    def __init__(self, rd, cfg):
        self.rd, self.cfg = rd, cfg
        self.alpha, self.beta = cfg.alpha, cfg.beta

    def path_cost(self, path: np.ndarray) -> tuple[float, float, float]:
        """(J, D, B) of a polyline, arrival times from its own arc length."""
        from asv_autonomy.planning.core.path import evaluate_path
        _, j, d, b = evaluate_path(self.rd, self.cfg, np.ascontiguousarray(path, dtype=np.float64))
        return float(j), float(d), float(b)

    def hazard(self, p_collision, p_grounding):
        """h = w_collision * Pr{collision} + w_grounding * Pr{grounding} (per sample)."""
        w = self.rd.weights
        return w[0] * p_collision + w[1] * p_grounding

    def curve_cost(self, length_m: float, arc_length_m, hazard) -> tuple[float, float]:
        """(J, B) of a sampled curve of this length, its hazard given at its arc lengths."""
        b = float(np.sum(0.5 * (hazard[1:] + hazard[:-1]) * np.diff(arc_length_m)))
        return cost(self.alpha, self.beta, length_m, b), b
