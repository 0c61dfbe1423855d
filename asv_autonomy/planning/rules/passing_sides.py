"""Which way round each target a path goes: its passing side, and keeping to it between replans.

Round a moving target a path has two classes - ahead of a crosser or astern of it, port to port
with a head-on vessel or starboard to starboard.  The class is the sign of the angle the own
ship's position *relative to the target* sweeps while it passes (the winding round the target in
the target's frame): +1 counter-clockwise, -1 clockwise.  Near-equal paths of the two classes
swap between replans after a target manoeuvres (every new snapshot and seed draws another way
round), and a boat that answers its helm with a lag follows neither and ends up between them,
in the target's way.  A good watch-keeper, having chosen a side, keeps it while it remains
open: the planner keeps the served plan's side for each target (``PlannerSettings.keep_passing_side``)
by forbidding the other class - a path of the other class must cross, in the target's frame,
the ray opposite the arc the kept path swept (for a crosser passed astern, the ray off its bow)
- and plans freely again when no path keeps the side, or when the target itself changes course
or speed (the old side was chosen against a prediction that no longer holds).

Before any plan has a side for a crosser from starboard, the rules of the road give one
(``PlannerSettings.colreg_sides``, :func:`colreg_sides`): we give way and pass astern (rules
15, 16).  Without it the first side is whatever the tree draws,
and when the two ways round cost about the same the choice flips from replan to replan while
the boat, following each plan's first metres, goes on toward the target
(docs/decisions/214-passing-sides.md).

In the planner: the sides become rays in the kernels' Cfg (``side_rays``) that no edge may cross;
when no path keeps them the side is released (fallback ``side_released``).  A search held to a
side runs without the stall rule (a stalled held search would release the side and the boat
turn the other way), and one held to a rule side gets the short cap (``planner.slow_max_time_s``).

Pure functions over plain arrays and :class:`~asv_autonomy.world.tracks.TargetState`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from asv_autonomy.geo import cumulative_length_m, wrap_angle_rad
from asv_autonomy.world.tracks import cpa
from asv_autonomy.planning.rules.base import Rule

RULE = Rule("passing_sides", settings=("keep_passing_side", "colreg_sides"),
            # (T, 3) rays [unit east, unit north, length] in each target's frame that no edge may
            # cross; (0, 3): none (never in exact checks)
            cfg_fields=(("side_rays", "array", np.zeros((0, 3))),),
            fallback="side_released", relaxable=True, record="214-passing-sides")

# A target counts only if the path comes within this many domain radii of it: the side of a
# target passed far off is no decision anyone needs to keep.
RELEVANCE_DOMAINS = 2.5
# The relative bearing must sweep at least this much for the pass to have a side (a path that
# ends, or turns away, before it draws level with the target has none).
MIN_WINDING_RAD = math.radians(30.0)
# The ray reaches this many domain radii out: a path of the other class that goes round its
# tip passes so far off that it is no near-swap of the kept one.
RAY_DOMAINS = 2.0 * RELEVANCE_DOMAINS
# The side is forgotten when the target's course changes by more than this, or its speed by
# more than SPEED_CHANGE_MPS, since the side was chosen (course ignored below STEADY_SPEED_MPS).
COURSE_CHANGE_RAD = math.radians(20.0)
SPEED_CHANGE_MPS = 0.7
STEADY_SPEED_MPS = 0.3


@dataclass(frozen=True)
class PassingSide:
    """The side a plan passes one target on, and the target's motion it was chosen against."""
    track_id: str
    side: int              # +1 / -1 (winding sign), never 0
    course_rad: float
    speed_mps: float
    # the ray (in the target's frame, from its centre) a path of the other class must cross:
    # opposite the middle of the arc the kept path swept; relative to the target's course
    # (nautical: clockwise from its heading) unless the target lies still, then from north
    ray_rad: float = 0.0
    ray_length_m: float = 0.0


def resample(path_enu_m: np.ndarray, step_m: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(points (K, 2), arc length (K,)) of a polyline at about ``step_m`` spacing."""
    p = np.asarray(path_enu_m, dtype=np.float64).reshape(-1, 2)
    s = cumulative_length_m(p)
    if len(p) < 2 or s[-1] <= 0.0:
        return p[:1], s[:1]
    q = np.linspace(0.0, s[-1], max(2, int(math.ceil(s[-1] / step_m)) + 1))
    return np.column_stack([np.interp(q, s, p[:, 0]), np.interp(q, s, p[:, 1])]), q


def passing_sides(east_m, north_m, t_s, targets, safety_radius_m: float) -> tuple[PassingSide, ...]:
    """The side the timed track (east_m, north_m at t_s) passes each relevant target on."""
    e, n, t = (np.asarray(x, dtype=np.float64) for x in (east_m, north_m, t_s))
    out = []
    if len(e) < 2:
        return ()
    for tg in targets:
        te, tn = tg.position_at(t)
        re, rn = e - te, n - tn
        if float(np.min(np.hypot(re, rn))) > RELEVANCE_DOMAINS * tg.domain_radius_m(safety_radius_m):
            continue
        theta = np.arctan2(rn, re)
        winding = float(np.sum((np.diff(theta) + math.pi) % (2.0 * math.pi) - math.pi))
        if abs(winding) >= MIN_WINDING_RAD:
            # opposite the middle of the swept arc, as a nautical bearing from the target
            ray_math = float(theta[0]) + 0.5 * winding + math.pi
            bearing = 0.5 * math.pi - ray_math
            out.append(PassingSide(tg.track_id, 1 if winding > 0 else -1, float(tg.course_rad), float(tg.speed_mps),
                                   float(wrap_angle_rad(bearing - _ray_reference_rad(tg))),
                                   RAY_DOMAINS * tg.domain_radius_m(safety_radius_m)))
    return tuple(out)


def _ray_reference_rad(target) -> float:
    """What a ray's bearing is relative to: the target's course, or north for a target lying still."""
    return float(target.course_rad) if float(target.speed_mps) >= STEADY_SPEED_MPS else 0.0


# Encounter sectors (COLREG rules 13-15), on the relative bearing of the target from the own
# ship's intended course and on the two courses.
HEAD_ON_COURSE_RAD = math.radians(30.0)      # a course this near the reciprocal: meeting, not crossing
ABAFT_BEAM_RAD = math.radians(112.5)         # 22.5 deg abaft the beam: the overtaking sector


def colreg_sides(start_enu_m, goal_enu_m, speed_mps: float, targets, safety_radius_m: float,
                 t0_s: float) -> tuple[PassingSide, ...]:
    """The side the rules of the road give for each target crossing from starboard - we give
    way and pass astern (rules 15, 16) - judged on the straight course from ``start_enu_m`` to
    ``goal_enu_m`` at ``speed_mps`` (the voyage's intended course, not the heading of the
    moment: an avoiding turn does not change the encounter).

    Only targets under way whose closest approach on that course comes within the relevance
    distance (RELEVANCE_DOMAINS domain radii) before the goal.  The side is +1 - the target on
    the own ship's left of its track relative to the target - with the ray to the left of the
    relative track (off the crosser's bow), which a path crossing ahead must cross.  The ray is
    as long as a kept side's (RAY_DOMAINS domain radii): a shorter one lets the tree cross
    ahead just beyond its tip, so wide that the pass records no side, and the next replan may
    go astern again - the swap the rule is there to stop.

    Overtaking, being overtaken, a crosser from port (we stand on) and a vessel met head-on
    give none (head-on port to port did harm: docs/decisions/214-passing-sides.md)."""
    p0 = np.asarray(start_enu_m, dtype=np.float64)
    leg = np.asarray(goal_enu_m, dtype=np.float64) - p0
    dist = float(math.hypot(leg[0], leg[1]))
    if dist < 1e-6 or not speed_mps > 0.0:
        return ()
    course = math.atan2(leg[0], leg[1])                  # nautical: clockwise from north
    v_own = np.array([math.sin(course), math.cos(course)]) * float(speed_mps)
    horizon_s = dist / float(speed_mps)
    out = []
    for tg in targets:
        if float(tg.speed_mps) < STEADY_SPEED_MPS:
            continue
        te, tn = tg.position_at(t0_s)
        r = np.array([float(te), float(tn)]) - p0        # target relative to the own ship
        v_rel = v_own - np.array(tg.velocity_mps)        # own ship relative to the target
        tcpa, dcpa = (float(x) for x in cpa(r[0], r[1], -v_rel[0], -v_rel[1]))   # 0 when opening
        if not 0.0 < tcpa <= horizon_s or dcpa > RELEVANCE_DOMAINS * tg.domain_radius_m(safety_radius_m):
            continue
        bearing = float(wrap_angle_rad(math.atan2(r[0], r[1]) - course))       # + starboard
        reciprocal = abs(float(wrap_angle_rad(float(tg.course_rad) - course - math.pi)))
        # Courses within 30 deg of the reciprocal do not cross, wherever the target bears: a
        # vessel met head-on - or one on a reciprocal course drawing abeam to starboard at close
        # range - is no crosser to be passed astern (its "astern" is across its bow).
        # We overtake it when we come up from more than 22.5 deg abaft its beam.
        aspect = float(wrap_angle_rad(math.atan2(-r[0], -r[1]) - float(tg.course_rad)))
        if reciprocal <= HEAD_ON_COURSE_RAD or not (0.0 < bearing < ABAFT_BEAM_RAD and abs(aspect) <= ABAFT_BEAM_RAD):
            continue
        left = (-v_rel[1], v_rel[0])                     # v_rel turned 90 deg to the left
        ray_bearing = math.atan2(left[0], left[1])
        out.append(PassingSide(tg.track_id, 1, float(tg.course_rad), float(tg.speed_mps),
                               float(wrap_angle_rad(ray_bearing - _ray_reference_rad(tg))),
                               RAY_DOMAINS * tg.domain_radius_m(safety_radius_m)))
    return tuple(out)


def side_rays(kept_sides, targets) -> tuple[np.ndarray, tuple[str, ...]]:
    """((T, 3) rays [unit east, unit north, length m] in ``targets`` order - length 0 for a
    target with no side to keep - and the ids of the targets that have one)."""
    rays = np.zeros((len(targets), 3))
    by_id = {k.track_id: k for k in kept_sides or ()}
    ids = []
    for j, tg in enumerate(targets):
        k = by_id.get(tg.track_id)
        if k is None or k.ray_length_m <= 0.0 or not still_applies(k, tg):
            continue
        b = _ray_reference_rad(tg) + k.ray_rad
        rays[j] = (math.sin(b), math.cos(b), k.ray_length_m)
        ids.append(tg.track_id)
    return rays, tuple(ids)


def path_sides(path_enu_m, t0_s: float, speed_mps: float, targets, safety_radius_m: float) -> tuple[PassingSide, ...]:
    """Passing sides of an untimed polyline on the constant-speed schedule t = t0 + s / v."""
    pts, s = resample(path_enu_m)
    return passing_sides(pts[:, 0], pts[:, 1], t0_s + s / max(float(speed_mps), 1e-6), targets, safety_radius_m)


def still_applies(kept: PassingSide, target) -> bool:
    """Is a side chosen against ``kept``'s view of the target still meaningful for ``target``?"""
    if abs(float(target.speed_mps) - kept.speed_mps) > SPEED_CHANGE_MPS:
        return False
    if min(float(target.speed_mps), kept.speed_mps) < STEADY_SPEED_MPS:
        return True
    return abs(float(wrap_angle_rad(float(target.course_rad) - kept.course_rad))) <= COURSE_CHANGE_RAD


def sides_to_keep(problem, escaping: np.ndarray, snapshot, settings):
    """(rays or None, ids of the targets whose followed side is kept, rule sides): the side the
    plan being followed passes each target on, and for a target it has none for, the side the
    rules of the road give - not for a target whose domain the start is already in (getting out
    comes before the rules).  None: no side to keep."""
    if not snapshot.targets:
        return None, (), ()
    kept = tuple(snapshot.reference_sides) if settings.keep_passing_side else ()
    _, kept_ids = side_rays(kept, snapshot.targets)
    rules = ()
    if settings.colreg_sides:
        out = {t.track_id for t, e in zip(snapshot.targets, escaping) if e}
        rules = tuple(c for c in colreg_sides(problem.start_enu_m, problem.goal_enu_m, problem.speed_mps,
                                              snapshot.targets, float(snapshot.limits.safety_radius_m), problem.t0_s)
                      if c.track_id not in kept_ids and c.track_id not in out)
    if not kept_ids and not rules:
        return None, (), ()
    rays, _ = side_rays(kept + rules, snapshot.targets)      # a rule side only where none is kept
    return np.ascontiguousarray(rays), kept_ids, rules


def active(cfg) -> bool:
    return cfg.side_rays.shape[0] > 0


def may_relax(prep) -> bool:
    return active(prep.cfg)


def relaxed() -> dict:
    return {"side_rays": np.zeros((0, 3))}


RELEASES = ("side_released",)


def record(traj, snapshot, kept_ids, rule_sides, released: bool) -> dict:
    """Plan.extra's passing sides of a timed plan (the next replan keeps them) and their basis."""
    sides = passing_sides(traj.east_m, traj.north_m, traj.t_s, snapshot.targets, float(snapshot.limits.safety_radius_m))
    if rule_sides and not released:
        # A rule side the path kept but passes too wide to show (no winding within the relevance
        # distance) is recorded all the same: the next replan keeps it instead of judging afresh
        # from wherever the avoiding turn has taken the boat.
        shown = {x.track_id for x in sides}
        sides = sides + tuple(r for r in rule_sides if r.track_id not in shown)
    return {"passing_sides": sides, "side_kept": () if released else kept_ids,
            "side_colreg": () if released else tuple(r.track_id for r in rule_sides)}


@njit(cache=True)
def crosses_side_ray(rd, cfg, e0, n0, e1, n1, t0, t1):
    """Does the edge, seen from a target (own position minus the target's predicted position:
    a straight segment, both move uniformly), cross that target's side ray?"""
    for j in range(cfg.side_rays.shape[0]):
        length = cfg.side_rays[j, 2]
        if length <= 0.0:
            continue
        ue = cfg.side_rays[j, 0]
        un = cfg.side_rays[j, 1]
        ve = rd.targets[j, 2]
        vn = rd.targets[j, 3]
        ts = rd.targets[j, 4]
        x0 = e0 - (rd.targets[j, 0] + ve * (t0 - ts))
        y0 = n0 - (rd.targets[j, 1] + vn * (t0 - ts))
        dx = e1 - (rd.targets[j, 0] + ve * (t1 - ts)) - x0
        dy = n1 - (rd.targets[j, 1] + vn * (t1 - ts)) - y0
        den = dx * un - dy * ue
        if abs(den) < 1e-12:
            continue
        s = -(x0 * un - y0 * ue) / den
        if s < 0.0 or s > 1.0:
            continue
        lam = (x0 + s * dx) * ue + (y0 + s * dy) * un
        if 0.0 <= lam <= length:
            return True
    return False
