"""Give way by stopping: compare a plan with taking all way off.

COLREG rule 8(e): "If necessary to avoid collision or allow more time to assess the situation,
a vessel shall slacken her speed or take all way off by stopping or reversing her means of
propulsion."  The tree searches paths at cruise speed (or the speed ladder's slower ones);
it never proposes standing still.  When a target turns onto the track close ahead (safety
campaigns 2-5, ``turning-24``), the best path it finds often swings round the target's stern
a few metres outside the domain - where the boat, turning on its arc and re-planning as the
target moves, ends up inside it - while a boat that simply stopped would have let the target
pass well clear.

So every plan among traffic carries a :class:`WaitAdvice`: the plan's closest approach
beyond any moving target's domain within the horizon, the same for the boat braking to a
stop now on its present course, and the verdict ``wait`` (never, with the default settings:
see ``PlannerSettings.give_way_close_m``).  The node does not follow a plan that advises
waiting: it holds (state ``giving_way``) and re-plans, and follows the first plan that no
longer advises it.  Pure functions over the snapshot and the timed trajectory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# A target slower than this does not count: waiting for it to pass could last for ever.
MIN_TARGET_SPEED_MPS = 0.5
# Seconds from deciding to hold to the boat starting to brake (command, mode change, helm).
HOLD_REACTION_S = 0.5


@dataclass(frozen=True)
class WaitAdvice:
    """The plan against stopping now, within ``horizon_s`` of the plan's start."""
    wait: bool
    target_id: str          # the moving target the plan comes closest to ("" if none counts)
    plan_margin_m: float    # the plan's closest approach minus that target's domain radius (inf: none)
    hold_margin_m: float    # the same for the boat braking to a stop now, over every moving target
    horizon_s: float

    def describe(self) -> str:
        return (f"holding keeps {self.hold_margin_m:.1f} m clear of the domains of moving traffic, the best "
                f"path only {self.plan_margin_m:.1f} m (closest to {self.target_id}) within {self.horizon_s:.0f} s")


def stopping_track(east_m: float, north_m: float, speed_mps: float, course_rad: float, t_rel_s,
                   decel_mps2: float, reaction_s: float = HOLD_REACTION_S):
    """Where a boat at (east, north) making ``speed_mps`` on ``course_rad`` is ``t_rel_s`` after
    the order to stop: on course for ``reaction_s``, then braking at ``decel_mps2`` to rest."""
    t = np.maximum(np.asarray(t_rel_s, dtype=float), 0.0)
    v = max(float(speed_mps), 0.0)
    a = max(float(decel_mps2), 1e-6)
    tb = np.clip(t - reaction_s, 0.0, v / a)
    s = v * np.minimum(t, reaction_s) + v * tb - 0.5 * a * tb * tb
    return east_m + s * math.sin(course_rad), north_m + s * math.cos(course_rad)


def domain_margins_m(east_m, north_m, t_s, targets: np.ndarray) -> np.ndarray:
    """(T,) closest approach of the timed track to each target's constant-velocity prediction,
    minus its domain radius (``targets``: risk.layers.traffic_arrays rows)."""
    tg = np.asarray(targets, dtype=np.float64).reshape(-1, 6)
    if len(tg) == 0 or len(t_s) == 0:
        return np.full(len(tg), math.inf)
    dt = np.asarray(t_s, dtype=float)[None, :] - tg[:, 4:5]
    de = tg[:, 0:1] + tg[:, 2:3] * dt - np.asarray(east_m, dtype=float)[None, :]
    dn = tg[:, 1:2] + tg[:, 3:4] * dt - np.asarray(north_m, dtype=float)[None, :]
    return np.min(np.hypot(de, dn), axis=1) - tg[:, 5]


def advise(trajectory, ownship, limits, targets: np.ndarray, target_ids, *, horizon_s: float,
           close_m: float, gain_m: float, waiting: bool = False, resume_extra_m: float = 0.0) -> WaitAdvice:
    """Wait if the plan passes a moving target's domain by less than ``close_m`` (plus
    ``resume_extra_m`` while already waiting: no stop-go at the threshold) and stopping now
    keeps at least ``gain_m`` more from every moving target's domain.  ``close_m`` <= 0 turns the
    verdict off (the margins are still reported).  ``ownship`` is the state the plan starts
    from; the trajectory starts at its stamp."""
    tg = np.asarray(targets, dtype=np.float64).reshape(-1, 6)
    moving = np.hypot(tg[:, 2], tg[:, 3]) >= MIN_TARGET_SPEED_MPS if len(tg) else np.zeros(0, dtype=bool)
    t = np.asarray(trajectory.t_s, dtype=float)
    if not np.any(moving) or len(t) == 0:
        return WaitAdvice(False, "", math.inf, math.inf, float(horizon_s))
    t0 = float(t[0])
    # The trajectory's samples are 0.2 s apart; extend them to the horizon at the end (a plan
    # that arrives early then sits at the goal, as the boat does).
    t_h = np.arange(t0, t0 + float(horizon_s) + 1e-9, max(float(np.median(np.diff(t))) if len(t) > 1 else 0.2, 0.05))
    e = np.interp(t_h, t, trajectory.east_m)
    n = np.interp(t_h, t, trajectory.north_m)
    ids = [i for i, m in zip(target_ids, moving) if m]
    plan_m = domain_margins_m(e, n, t_h, tg[moving])
    ve, vn = ownship.velocity_mps
    course = math.atan2(ve, vn)
    he, hn = stopping_track(ownship.east_m, ownship.north_m, math.hypot(ve, vn), course, t_h - float(ownship.stamp_s),
                            float(limits.max_accel_mps2))
    hold_m = domain_margins_m(he, hn, t_h, tg[moving])
    j = int(np.argmin(plan_m))
    plan_min, hold_min = float(plan_m[j]), float(np.min(hold_m))
    close = close_m + (resume_extra_m if waiting else 0.0)
    wait = close_m > 0 and plan_min < close and hold_min >= plan_min + gain_m
    return WaitAdvice(bool(wait), str(ids[j]), plan_min, hold_min, float(horizon_s))
