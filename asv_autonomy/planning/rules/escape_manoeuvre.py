"""The escape manoeuvre (``planner.escape_manoeuvre``): when no path to the goal is valid under way
among traffic and stopping where the boat is - what a HOLD does - would leave it inside a target's
domain within ``planner.escape_hold_s`` of stopping (by the targets' predicted tracks), the way
out: coming round at speed or braking, to port or starboard, back or abeam, that passes the exact
checks of any plan and, held at its end for as long, keeps the widest margin.  It ends short of
the goal, at rest (fallback ``escape``); the node plans for the goal again from there
(docs/decisions/212-escape-manoeuvre.md).  The strategy tries it right after the first search
fails, before the speed ladder: where even stopping leaves the boat in a target's way, slowing
down is no answer.

This module draws the candidates and scores them; the strategy times and checks them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from asv_autonomy.planning.checks import domain_margins_m
from asv_autonomy.planning.core.problem import start_course, under_way
from asv_autonomy.planning.rules.base import Rule
from asv_autonomy.planning.turning import LEAD_IN_S, braking_distance_m, braking_turn, turn_radius_m, turning_arc

RULE = Rule("escape_manoeuvre", settings=("escape_manoeuvre", "escape_hold_s"), fallback="escape",
            relaxable=False, record="212-escape-manoeuvre")


@dataclass(frozen=True)
class _TurnGeometry:
    """How the boat under way comes round: from ``p0`` on ``course_rad``, ``lead_m`` straight on,
    then on a circle of ``radius_m``."""
    p0: np.ndarray
    course_rad: float
    radius_m: float
    lead_m: float

    @property
    def ahead(self) -> np.ndarray:
        return np.array([math.sin(self.course_rad), math.cos(self.course_rad)])

    @property
    def port(self) -> np.ndarray:
        return np.array([-math.cos(self.course_rad), math.sin(self.course_rad)])

    def back_aim(self, side: float, run_m: float) -> np.ndarray:
        """Abeam of the turn's far side (``side`` +1 port, -1 starboard), then ``run_m`` back on
        the reversed course: the arc comes round toward it."""
        return self.p0 + self.lead_m * self.ahead + side * 2.0 * self.radius_m * self.port - run_m * self.ahead

    def abeam_aim(self, side: float, run_m: float) -> np.ndarray:
        """``run_m`` out abeam (``side`` +1 port, -1 starboard) of where a quarter turn ends."""
        return self.p0 + (self.lead_m + self.radius_m) * self.ahead + side * (self.radius_m + run_m) * self.port

    def chain(self, aim: np.ndarray) -> np.ndarray:
        """The start, the arc round toward ``aim`` (turning.turning_arc), ``aim``."""
        arc = turning_arc(self.p0, self.course_rad, aim, lead_m=self.lead_m, radius_m=self.radius_m)
        return np.vstack([self.p0, arc, aim])


def _turn_geometry(snapshot, *, braking: bool) -> _TurnGeometry | None:
    """The boat's turn under way: braking onto its tightest circle (turning.braking_turn), or on
    the circle its speed allows after its helm lag; None at standstill."""
    own = snapshot.ownship
    course = start_course(own)
    if not under_way(own) or course is None:
        return None
    v = float(own.speed_mps)
    if braking:
        radius, lead, _ = braking_turn(v, snapshot.limits)
    else:
        radius = turn_radius_m(v, snapshot.limits.max_lateral_accel_mps2, float(snapshot.limits.min_turn_radius_m))
        lead = v * LEAD_IN_S
    return _TurnGeometry(np.array([own.east_m, own.north_m], dtype=np.float64), float(course), float(radius), float(lead))


# planner.escape_manoeuvre: the ways out it chooses from - turned back this far on the reversed
# course, or this far out abeam of a quarter turn - at speed and braking, to port and starboard.
ESCAPE_BACK_RUNS_M = (10.0, 25.0, 40.0)
ESCAPE_ABEAM_RUNS_M = (15.0,)
ESCAPE_HOLD_STEP_S = 0.5


def escape_paths(snapshot) -> list[np.ndarray]:
    """Under way: the escape manoeuvre's candidates - coming round to port and to starboard, on
    the circle the boat turns on at its speed and braking onto its tightest one, to run
    ESCAPE_BACK_RUNS_M back or ESCAPE_ABEAM_RUNS_M out abeam - each ending where the boat stops
    (once only where the two turns are the same: too slow to brake).  Empty at standstill."""
    out, turns = [], []
    for braking in (False, True):
        g = _turn_geometry(snapshot, braking=braking)
        if g is None:
            return []
        if any(abs(g.radius_m - h.radius_m) < 1e-6 and abs(g.lead_m - h.lead_m) < 1e-6 for h in turns):
            continue        # slow enough that braking changes nothing: the same turns again
        turns.append(g)
        for side in (1.0, -1.0):
            out += [g.chain(g.back_aim(side, run)) for run in ESCAPE_BACK_RUNS_M]
            out += [g.chain(g.abeam_aim(side, run)) for run in ESCAPE_ABEAM_RUNS_M]
    return out


def stop_path(snapshot) -> np.ndarray | None:
    """Under way: straight on along the course to where the boat comes to rest (its helm lag,
    then a jerk-limited stop) - where a HOLD leaves it; None at standstill."""
    g = _turn_geometry(snapshot, braking=True)
    if g is None:
        return None
    lim = snapshot.limits
    v = float(snapshot.ownship.speed_mps)
    run = v * LEAD_IN_S + braking_distance_m(v, 0.0, float(lim.max_accel_mps2), float(lim.max_jerk_mps3))
    return np.vstack([g.p0, g.p0 + max(run, 0.5) * g.ahead])


def held_separation_m(targets: np.ndarray, e, n, t, hold_s: float) -> float:
    """The least margin (m) by which the timed samples - and the boat held at the last one for
    ``hold_s`` after - stay outside every target's domain (its hull + the own safety radius, as
    the exact checks hold it) at the target's predicted position; negative inside, inf with no
    targets."""
    e, n, t = (np.asarray(x, dtype=np.float64) for x in (e, n, t))
    th = t[-1] + np.arange(1, max(int(math.ceil(hold_s / ESCAPE_HOLD_STEP_S)), 0) + 1) * ESCAPE_HOLD_STEP_S
    margins = domain_margins_m(np.r_[e, np.full(len(th), e[-1])], np.r_[n, np.full(len(th), n[-1])], np.r_[t, th],
                               targets)
    return float(np.min(margins)) if len(margins) else math.inf


