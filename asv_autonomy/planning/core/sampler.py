"""The risk-biased sampler: uniform over navigable water, thinned where the risk map is high
(acceptance exp(-risk_bias*(1-alpha)*h/H_REF), floored so no navigable region becomes
unreachable), plus the goal bias.  alpha = 1 makes it uniform: classical RRT*."""

from __future__ import annotations

import numpy as np
from numba import njit

from asv_autonomy.risk.kernels import clearance_at
from asv_autonomy.planning.core.objective import H_REF
from asv_autonomy.planning.core.rng import rand01


class RiskBiasedSampler:
    """Sampling weights on a coarse raster: w = exp(-risk_bias*(1-alpha)*h/H_REF), floored so
    that no navigable region becomes unreachable."""

    def __init__(self, hazard: np.ndarray, east_min_m: float, north_min_m: float, resolution_m: float,
                 alpha: float, risk_bias: float, floor: float = 0.05):
        k = risk_bias * (1.0 - alpha)
        self.weights = np.ascontiguousarray(np.maximum(np.exp(-k * hazard / H_REF), floor) if k > 0 else np.ones_like(hazard))
        self.east_min_m, self.north_min_m, self.resolution_m = east_min_m, north_min_m, resolution_m


@njit(cache=True)
def sample(rd, cfg, sw, tree):
    if rand01(tree.rng) < cfg.goal_bias:
        return cfg.goal_east_m, cfg.goal_north_m, True
    ny = sw.shape[0]
    nx = sw.shape[1]
    for _ in range(64):
        e = cfg.east_min_m + rand01(tree.rng) * (cfg.east_max_m - cfg.east_min_m)
        n = cfg.north_min_m + rand01(tree.rng) * (cfg.north_max_m - cfg.north_min_m)
        if clearance_at(rd, e, n) < cfg.land_clearance_m:
            tree.stats[1] += 1
            continue
        c = int((e - cfg.sw_east_min_m) / cfg.sw_resolution_m)
        r = int((n - cfg.sw_north_min_m) / cfg.sw_resolution_m)
        c = min(max(c, 0), nx - 1)
        r = min(max(r, 0), ny - 1)
        if rand01(tree.rng) < sw[r, c]:
            return e, n, True
        tree.stats[1] += 1
    return 0.0, 0.0, False
