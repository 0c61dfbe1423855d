"""Manoeuvring-target growth: a target that turned recently (the track store's manoeuvre berth)
may go on turning - within ``planner.manoeuvre_course_deg`` of its course its position t seconds
ahead can lie v t sin(manoeuvre_course_deg) off the straight prediction.  Planning keeps that
much more clear of it, capped at ``planner.manoeuvre_growth_cap_m``, so the next track update,
with the course turned on, does not invalidate every plan in turn (docs/decisions/216-target-margins.md).

Planning only (never in exact checks), never relaxed.  ``manoeuvre_course_deg = 0`` turns it off.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from asv_autonomy.planning.rules.base import Rule

RULE = Rule("manoeuvre_growth", settings=("manoeuvre_course_deg", "manoeuvre_growth_cap_m"),
            # (T,) growth (m per s of prediction) of each target's domain, capped at target_growth_cap_m
            cfg_fields=(("target_growth_mps", "array", np.zeros(0)), ("target_growth_cap_m", "float", 0.0)),
            record="216-target-margins")


def configure(problem, settings, exact: bool, n_targets: int) -> dict:
    v = np.asarray(problem.manoeuvring_speeds_mps, dtype=np.float64)
    if exact or n_targets == 0 or len(v) != n_targets or not np.any(v > 0) or settings.manoeuvre_course_deg <= 0:
        return {}
    return {"target_growth_mps": np.ascontiguousarray(v * math.sin(math.radians(settings.manoeuvre_course_deg))),
            "target_growth_cap_m": float(settings.manoeuvre_growth_cap_m)}


@njit(cache=True)
def growth_m(growth_mps, cap_m, j, dt):
    """How much target j's domain grows dt seconds into its prediction (0 if it does not), from
    Cfg.target_growth_mps / target_growth_cap_m (arrays and scalars: rules.escape.escaping_clear)."""
    if growth_mps.shape[0] > j and dt > 0.0:
        return min(growth_mps[j] * dt, cap_m)
    return 0.0
