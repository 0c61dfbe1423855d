"""Target domains at the predicted time: the one check every edge, path and candidate passes."""

from __future__ import annotations

from numba import njit

from asv_autonomy.risk.kernels import swept_distance_sq
from asv_autonomy.planning.rules.escape import escaping_clear, ramp_clear
from asv_autonomy.planning.rules.manoeuvre_growth import growth_m


@njit(cache=True)
def targets_clear(rd, cfg, e, n, t):
    """Clear of every target's domain (+ Cfg.target_margin_m, grown for a manoeuvring target:
    rules.manoeuvre_growth) swept over [t - tau, t + tau] (Cfg.time_margin_s).  A target whose
    swept domain holds the start is under the escape rule instead (rules.escape)."""
    # beyond the horizon (Cfg.target_horizon_s, rules.followed_path) only the exact domain: no
    # margin, growth or sweep
    far = t - cfg.t0_s > cfg.target_horizon_s
    tau = 0.0 if far else cfg.time_margin_s
    margin = 0.0 if far else cfg.target_margin_m
    for j in range(rd.targets.shape[0]):
        req = rd.targets[j, 5] + margin
        if cfg.target_sep0_m[j] < req:
            # (rules.escape's checks take arrays and scalars: a call numba does not inline - one
            # loaded from its on-disk cache never is - copies every struct argument, and with the Cfg
            # and the risk data this check, made for every sample of every edge, ran ten times slower)
            if not escaping_clear(rd.targets, j, e, n, t, req, cfg.start_east_m, cfg.start_north_m):
                return False
            if cfg.escape_ramp_mps > 0.0 and not ramp_clear(rd.targets, j, e, n, t, req, cfg.start_east_m,
                                                            cfg.start_north_m, cfg.t0_s, cfg.escape_ramp_after_s,
                                                            cfg.escape_ramp_mps, cfg.escape_ramp_tau_s):
                return False
            continue
        if not far:
            req += growth_m(cfg.target_growth_mps, cfg.target_growth_cap_m, j, t - rd.targets[j, 4])
        if swept_distance_sq(rd, j, e, n, t, tau) < req * req:
            return False
    return True
