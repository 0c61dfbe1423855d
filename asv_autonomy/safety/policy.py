"""What the node allows a plan to relax, decided on the node's side from the world - not read from
what the plan says about itself.

* **Escape**: a target whose track, swept over the ``escape_window_s`` before and after the plan's
  start, comes within its domain + ``escape_margin_m`` of where the plan starts, is one the boat
  cannot keep clear of from there: the plan need only do better than holding (the check's escape
  relaxation).  The window is the one the plan was made with (the planner's start-up lag plus its
  time margin), capped by the policy's ``max_escape_window_s``; a plan that names no window gets
  ``default_escape_window_s``.
* **Leaving a shore**: a plan starting where the chart's clearance is below what is asked may
  leave it, the requirement growing away from the start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from asv_autonomy.safety.check import Relaxations


@dataclass(frozen=True)
class SafetyPolicy:
    allow_escape: bool = True
    escape_margin_m: float = 2.0           # the planner's target margin: near the domain counts as in it
    default_escape_window_s: float = 3.0   # (the planner's time margin)
    max_escape_window_s: float = 10.0
    allow_shore_start: bool = True


def swept_separation_m(tg, start_enu_m, t0_s: float, window_s: float) -> float:
    """The least distance from ``start_enu_m`` of target ``tg`` (constant velocity) over
    [t0 - window, t0 + window]: the distance from the point to the segment the target sweeps."""
    e0, n0 = (float(x) for x in tg.position_at(t0_s - window_s))
    e1, n1 = (float(x) for x in tg.position_at(t0_s + window_s))
    de, dn = e1 - e0, n1 - n0
    L2 = de * de + dn * dn
    f = 0.0 if L2 <= 1e-18 else min(1.0, max(0.0, ((start_enu_m[0] - e0) * de + (start_enu_m[1] - n0) * dn) / L2))
    return float(np.hypot(e0 + f * de - start_enu_m[0], n0 + f * dn - start_enu_m[1]))


def grant(plan, snapshot, policy: SafetyPolicy = SafetyPolicy(), *, declared_window_s: float | None = None) -> Relaxations:
    """The relaxations the node grants ``plan`` in the world of ``snapshot``."""
    tr = plan.trajectory
    if len(tr) == 0:
        return Relaxations()
    start = (float(tr.east_m[0]), float(tr.north_m[0]))
    t0 = float(tr.t_s[0])
    escape = frozenset()
    if policy.allow_escape and snapshot.targets:
        w = policy.default_escape_window_s if declared_window_s is None else float(declared_window_s)
        w = min(max(w, 0.0), policy.max_escape_window_s)
        r = snapshot.limits.safety_radius_m
        escape = frozenset(t.track_id for t in snapshot.targets
                           if swept_separation_m(t, start, t0, w) < t.domain_radius_m(r) + policy.escape_margin_m)
    start_clear = None
    if policy.allow_shore_start:
        c = float(snapshot.chart.clearance_at(*start))
        if c < snapshot.limits.land_clearance_m + snapshot.chart.lookup_margin_m:
            start_clear = c
    return Relaxations(escape, start, start_clear)
