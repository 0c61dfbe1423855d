"""The whole planning pipeline as one pure function:

    snapshot --risk--> RiskData --RA-RRT*--> raw path --refine--> path
             --B-spline + re-check--> curve --ruckig--> timed trajectory --> Plan

The offline ``plan`` command, the benchmarks and the online node all call
:func:`plan`.  The only clock is the injected ``clock`` used for the planner's
time budget and to report planning time.
"""

from __future__ import annotations

import functools
import logging
import math
import time
import uuid
from dataclasses import dataclass, replace

import numpy as np

from asv_autonomy.geo import cumulative_length_m, heading_from_vector, polyline_distance, project_arc_length, wrap_angle_rad
from asv_autonomy.risk.map import RiskMapGrid, risk_map
from asv_autonomy.risk.model import RiskModel
from asv_autonomy.world.snapshot import WorldSnapshot
from asv_autonomy.planning import rrt_kernel as K
from asv_autonomy.planning.passing import PassingSide, colreg_sides, passing_sides, side_rays
from asv_autonomy.planning.rrt_star import (ESCAPE_NONE_M, ProblemDefinition, RARRTStar, RiskBiasedSampler, RiskObjective, Termination,
                       START_CORNER_CHECK_RADII, ValidityChecker, check_reachable, escape_mask, escape_window_for,
                       make_cfg, start_course, under_way)
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.turning import (ARC_STEP_M, LEAD_IN_MIN_TURN_RAD, LEAD_IN_S, STANDSTILL_LEAD_M, STANDSTILL_TURN_RADIUS_M,
                      arc_aims_at, braking_distance_m, braking_turn, turn_radius_m, turning_arc)
from asv_autonomy.planning.types import Plan, PlanningError, Trajectory

log = logging.getLogger(__name__)

__all__ = ["plan", "check_plan", "PlanCheck", "risk_map", "RiskMapGrid", "prepare_problem", "profile_curve"]

SAMPLER_RESOLUTION_M = 2.0
SMOOTHING_COST_TOLERANCE = 0.05
# The tree keeps planner.target_margin_m round each target on its constant-cruise schedule, but
# the exact check of the timed curve asks only for the domain itself: smoothing, the slow-downs
# in corners and a followed path re-joined from where the boat is can spend the whole margin
# unnoticed (safety campaign 39, channel-14@0.2: the plans followed from 38 s kept 0.3-1.2 m of
# predicted margin, a fresh search's 2-7 m; estimate and following errors of 1 m took the rest).
# A smoothed curve, a schedule pass or the followed path must not lose more than this of the
# margin a timed alternative keeps ...
SEPARATION_TOLERANCE_M = 0.1
# The escape ramp's domain is swept over the start-up lag and this much more (s): the timed boat
# runs behind the cruise schedule the tree plans on while it gathers speed.
ESCAPE_RAMP_TAU_S = 1.0
ESCAPE_RAMP_SEED = 7919     # the escape ramp's search draws its own samples (not the main try's)
# ... and the followed path gives way to the fresh search's path when that keeps this much more.
KEPT_MARGIN_GAIN_M = 0.5


@dataclass(frozen=True, eq=False)
class PreparedProblem:
    problem: ProblemDefinition
    rd: object
    cfg: K.Cfg
    checker: ValidityChecker
    objective: RiskObjective
    sampler: RiskBiasedSampler
    sampling_map: RiskMapGrid

    @property
    def escaping(self) -> np.ndarray:
        """Targets under the escape rule for this problem's start (as the planner applied it)."""
        return self.cfg.target_sep0_m < ESCAPE_NONE_M


def _finite(*vals) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals)


def prepare_problem(snapshot: WorldSnapshot, settings: PlannerSettings, risk: RiskModel,
                    start_enu_m=None) -> PreparedProblem:
    own, goal = snapshot.ownship, snapshot.goal
    if not _finite(own.east_m, own.north_m, goal.east_m, goal.north_m, goal.radius_m, snapshot.stamp_s):
        raise PlanningError("bad_input", "own-ship state, goal or stamp is not finite")
    for t in snapshot.targets:
        if not _finite(t.east_m, t.north_m, t.speed_mps, t.course_rad, t.stamp_s):
            raise PlanningError("bad_input", f"target {t.track_id!r} has a non-finite state")
    lags = ()
    if (settings.start_turn_lag and snapshot.targets and not under_way(snapshot.ownship)
            and start_course(snapshot.ownship) is not None):
        lags = start_turn_lags_s(snapshot.limits)
    problem = ProblemDefinition.from_snapshot(snapshot, start_enu_m, lags)
    check_reachable(snapshot.chart, problem)
    rd = risk.prepare(snapshot)
    # Never finer than the chart: a 2 m sampler grid over kilometres of chart on a 10 m grid
    # is tens of millions of risk evaluations that only repeat the chart's cells.
    sampler_res = max(SAMPLER_RESOLUTION_M, snapshot.chart.resolution_m)
    smap = risk_map(snapshot, risk, resolution_m=sampler_res, heading_mode="goal")
    sampler = RiskBiasedSampler(smap.hazard, snapshot.chart.bounds.east_min_m, snapshot.chart.bounds.north_min_m,
                                sampler_res, settings.alpha, settings.risk_bias)
    free_area = float(np.count_nonzero(snapshot.chart.clearance_m >= problem.land_clearance_m)) * snapshot.chart.resolution_m ** 2
    lag = startup_lag_s(snapshot.ownship.speed_mps, snapshot.limits)
    cfg = make_cfg(problem, settings, sampler, len(snapshot.targets) > 0, free_area, lag_s=lag, targets=rd.targets)
    K.ensure_compiled(rd, cfg, sampler.weights)
    return PreparedProblem(problem, rd, cfg, ValidityChecker(rd, cfg), RiskObjective(rd, cfg), sampler, smap)


def exact_clearance_required(land_req_m, start_enu_m, start_clearance_m, e, n, resolution_m):
    """Vectorised twin of rrt_kernel.clearance_required without the planning margin."""
    if not start_clearance_m < land_req_m:
        return land_req_m
    d = np.hypot(np.asarray(e) - start_enu_m[0], np.asarray(n) - start_enu_m[1]) - 1.4143 * resolution_m
    ramp = start_clearance_m + K.ESCAPE_SLOPE * np.maximum(d, 0.0)
    return np.minimum(land_req_m, ramp)


def startup_lag_s(start_speed_mps: float, limits) -> float:
    """How far (s) a jerk-limited start from start_speed falls behind a constant-cruise schedule
    (or, braking from above cruise speed - a slower plan of the speed ladder - runs ahead of it)."""
    dv = abs(limits.cruise_speed_mps - max(start_speed_mps, 0.0))
    if dv <= 1e-9:
        return 0.0
    a_eff = dv / (dv / limits.max_accel_mps2 + limits.max_accel_mps2 / limits.max_jerk_mps3)
    return dv * dv / (2.0 * a_eff * limits.cruise_speed_mps)


START_LAG_STEP_DEG = 15.0
START_LAG_TAIL_M = 40.0


def start_turn_lags_s(limits) -> tuple:
    """Extra time (s) a stopped boat needs, beyond a straight start, to reach a point 40 m out
    along a first leg 0, 15, ... 180 degrees off its heading: it sails the standstill lead-in
    (with_heading_lead_in: a run along the heading, then a tight arc) under the same
    jerk-limited timing as a plan.  The tree plans positions on a constant-cruise schedule;
    this is how late each branch really is.  Under way there is none: the start cone keeps
    the first leg within 60 degrees and the lead-in arc is sailed at speed - the boat does not
    wait at the start, so a lag there would let the tree "wait" for a target to pass."""
    return _start_turn_lags(limits)


@functools.lru_cache(maxsize=64)
def _start_turn_lags(limits) -> tuple:
    from asv_autonomy.planning.smoothing import SmoothedPath
    from asv_autonomy.planning.timing import time_parameterise

    def late_s(theta: float) -> float:
        lead, radius = STANDSTILL_LEAD_M * min(1.0, theta / (0.5 * math.pi)), STANDSTILL_TURN_RADIUS_M
        step = 0.25
        s_lead = np.linspace(0.0, lead, max(2, int(math.ceil(lead / step)) + 1))
        a = np.linspace(0.0, theta, max(2, int(math.ceil(radius * theta / step)) + 1))[1:]
        s_tail = np.linspace(0.0, START_LAG_TAIL_M, int(START_LAG_TAIL_M / step) + 1)[1:]
        arc_end = np.array([radius * (1.0 - math.cos(theta)), lead + radius * math.sin(theta)])
        pts = np.vstack([np.c_[np.zeros_like(s_lead), s_lead],
                         np.c_[radius * (1.0 - np.cos(a)), lead + radius * np.sin(a)],
                         arc_end + np.outer(s_tail, [math.sin(theta), math.cos(theta)])])
        heading = np.r_[np.zeros_like(s_lead), a, np.full(len(s_tail), theta)]
        kappa = np.r_[np.zeros_like(s_lead), np.full(len(a), 1.0 / radius if theta > 0 else 0.0), np.zeros(len(s_tail))]
        s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(pts, axis=0).T))]
        traj = time_parameterise(SmoothedPath(pts, s, heading, kappa, "polyline", float(s[-1])), limits,
                                 start_speed_mps=0.0, end_speed_mps=float(limits.cruise_speed_mps), dt_s=0.5)
        return float(traj.t_s[-1]) - float(np.hypot(*pts[-1])) / float(limits.cruise_speed_mps)

    angles = np.radians(np.arange(0.0, 180.0 + 1e-9, START_LAG_STEP_DEG))
    late = np.array([late_s(float(th)) for th in angles])
    # coming further round never takes less time (the lead-in's length steps at 90 degrees)
    return tuple(float(x) for x in np.maximum.accumulate(np.maximum(late - late[0], 0.0)))


def profile_curve(prep: PreparedProblem, east, north, t_s, heading_rad, speed_mps=None):
    """(p_collision, p_grounding, distance to nearest target, land clearance) per sample."""
    e = np.ascontiguousarray(east, dtype=np.float64)
    n = np.ascontiguousarray(north, dtype=np.float64)
    t = np.ascontiguousarray(t_s, dtype=np.float64)
    v = prep.cfg.speed_mps if speed_mps is None else speed_mps
    # Risk is evaluated at cruise speed along the heading: it describes the intent, and
    # a slow-down near a curve must not make a crossing look safer than it is.
    ve = np.ascontiguousarray(v * np.sin(heading_rad), dtype=np.float64)
    vn = np.ascontiguousarray(v * np.cos(heading_rad), dtype=np.float64)
    out = [np.empty(e.shape[0]) for _ in range(4)]
    K.path_profile(prep.rd, prep.cfg, e, n, t, ve, vn, *out)
    return tuple(out)


def enters_target_domain(targets: np.ndarray, e, n, t, start_enu_m=None, escaping=None) -> bool:
    """Does any timed sample fall inside any target's hard domain (hull + own safety radius)
    at that sample's time?  Each target against its own radius, exactly (no planning margin).
    A target marked in ``escaping`` (under the escape rule for ``start_enu_m``, see
    rrt_star.escape_mask) only requires the separation to be no worse than holding at the
    start (the exact twin of rrt_kernel.targets_clear, without its margin)."""
    return target_domain_entry(targets, e, n, t, start_enu_m, escaping) is not None


def target_domain_entry(targets: np.ndarray, e, n, t, start_enu_m=None, escaping=None) -> tuple[int, int] | None:
    """(target index, first sample inside its domain) for the first target whose domain the
    timed samples enter (as :func:`enters_target_domain`), or None."""
    escape = np.zeros(len(targets), dtype=bool) if escaping is None or start_enu_m is None else escaping
    for j, (tj, esc) in enumerate(zip(targets, escape)):
        tx = tj[0] + tj[2] * (t - tj[4])
        ty = tj[1] + tj[3] * (t - tj[4])
        req = tj[5]
        if esc:
            req = np.minimum(tj[5], np.hypot(tx - start_enu_m[0], ty - start_enu_m[1]))
        inside = (tx - e) ** 2 + (ty - n) ** 2 < req ** 2 - 1e-9
        if np.any(inside):
            return j, int(np.argmax(inside))
    return None


def curve_fault(prep: PreparedProblem, snapshot: WorldSnapshot, e, n, t, heading, settings: PlannerSettings) -> str:
    """Why a timed curve fails the exact check (the first fault, where and when), or ""."""
    pc, pg, dtarget, clear = profile_curve(prep, e, n, t, heading)
    need = exact_clearance_required(prep.problem.land_clearance_m, prep.problem.start_enu_m,
                                    prep.problem.start_clearance_m, e, n, snapshot.chart.resolution_m)
    bad = clear < need                 # exact requirement, without the planning margin
    if np.any(bad):
        i = int(np.argmax(bad))
        return f"land clearance {float(clear[i]):.1f} m < {float(np.broadcast_to(need, bad.shape)[i]):.1f} m " \
               f"at ({float(e[i]):.1f}, {float(n[i]):.1f}) m"
    hit = target_domain_entry(prep.rd.targets, e, n, t, prep.problem.start_enu_m, prep.escaping)
    if hit is not None:
        j, i = hit
        name = snapshot.targets[j].track_id if j < len(snapshot.targets) else f"#{j}"
        return f"enters {name}'s domain {float(t[i] - t[0]):.1f} s in, at ({float(e[i]):.1f}, {float(n[i]):.1f}) m"
    if settings.hard_risk_limit is not None:
        w = prep.rd.weights
        h = w[0] * pc + w[1] * pg
        if np.any(h > settings.hard_risk_limit):
            i = int(np.argmax(h > settings.hard_risk_limit))
            return f"hazard {float(h[i]):.2f} over the hard limit at ({float(e[i]):.1f}, {float(n[i]):.1f}) m"
    b = prep.problem
    out = (e < b.east_min_m) | (e > b.east_max_m) | (n < b.north_min_m) | (n > b.north_max_m)
    if np.any(out):
        i = int(np.argmax(out))
        return f"leaves the chart at ({float(e[i]):.1f}, {float(n[i]):.1f}) m"
    return ""


# A curve whose first metres head further than this off the course the boat is on starts with a
# turn the boat cannot make at speed (no valid lead-in was found): it is timed - and commanded
# (mavlink.mission, Plan.extra["start_turn"]) - at planner.start_turn_speed_mps over its first
# planner.start_turn_leg_m.  Same angle as the mission's max_leg_turn_deg default.
START_TURN_OFF_RAD = math.radians(30.0)


def slow_start(curve, course_rad: float | None, settings: PlannerSettings) -> tuple[float, float] | None:
    """(length_m, speed_mps) of the slow start ``curve`` needs, or None: when the chord over its
    first start_turn_leg_m (at most half the curve) heads more than 30 degrees off ``course_rad``.
    An autopilot told a leg's full speed there accelerates through the turn and sweeps a wide
    circle (safety campaign 7: a stopped boat told 2 m/s on a leg 90 deg off its heading ran
    7 m on, onto the bank); the plan must be validated on the slow start it is sent with."""
    v = float(settings.start_turn_speed_mps)
    if course_rad is None or not math.isfinite(course_rad) or v <= 0.0 or curve.length_m <= 1e-6:
        return None
    leg = min(float(settings.start_turn_leg_m), 0.5 * float(curve.length_m))
    pts, s = curve.points_enu_m, curve.arc_length_m
    e = float(np.interp(leg, s, pts[:, 0])) - float(pts[0, 0])
    n = float(np.interp(leg, s, pts[:, 1])) - float(pts[0, 1])
    if math.hypot(e, n) < 1e-6:
        return None
    if abs(float(wrap_angle_rad(heading_from_vector(e, n) - course_rad))) <= START_TURN_OFF_RAD:
        return None
    return leg, v


def _smooth_and_time(prep: PreparedProblem, snapshot: WorldSnapshot, settings: PlannerSettings, path: np.ndarray,
                     start_direction=None):
    """B-spline ladder + ruckig timing with the exact re-check.  Returns (curve, trajectory, timed J)."""
    from asv_autonomy.planning.smoothing import polyline_path, smooth_path
    from asv_autonomy.planning.timing import time_parameterise

    limits = snapshot.limits
    start_speed = float(min(max(snapshot.ownship.speed_mps, 0.0), limits.max_speed_mps))
    t0 = float(snapshot.stamp_s)
    course = start_course(snapshot.ownship)

    faults: dict = {}
    horizon_s = float(settings.keep_target_horizon_s)

    def timed_cost(curve):
        """(valid, J, trajectory) of a candidate curve under its own ruckig timing."""
        traj = time_parameterise(curve, limits, t0_s=t0, start_speed_mps=start_speed, dt_s=settings.dt_s,
                                 slow_start=slow_start(curve, course, settings))
        fault = curve_fault(prep, snapshot, traj.east_m, traj.north_m, traj.t_s, traj.heading_rad, settings)
        if fault:
            faults[curve.method] = fault
            return False, math.inf, traj
        t_at_s = np.interp(curve.arc_length_m, traj.arc_length_m, traj.t_s)
        pc_, pg_, _, _ = profile_curve(prep, curve.points_enu_m[:, 0], curve.points_enu_m[:, 1], t_at_s, curve.heading_rad)
        h_ = prep.rd.weights[0] * pc_ + prep.rd.weights[1] * pg_
        b_ = float(np.sum(0.5 * (h_[1:] + h_[:-1]) * np.diff(curve.arc_length_m)))
        return True, settings.alpha * curve.length_m + (1 - settings.alpha) * settings.beta * b_, traj

    # Smoothing must not buy comfort with risk: a spline is accepted only if its timed cost stays
    # within SMOOTHING_COST_TOLERANCE of the (timed) polyline it smooths - nor with separation:
    # it keeps the margin round targets the timed polyline keeps (keeps_separation).
    _, j_poly, traj_poly = timed_cost(polyline_path(path, settings.sample_step_m))
    m_poly = timed_target_margin_m(prep, traj_poly, horizon_s) if math.isfinite(j_poly) else -math.inf
    timed: dict = {}

    def is_valid(curve) -> bool:
        ok, j_c, traj = timed_cost(curve)
        if ok and curve.method != "polyline" and math.isfinite(j_poly):
            ok = j_c <= j_poly * (1.0 + SMOOTHING_COST_TOLERANCE) + 1e-9 and \
                keeps_separation(timed_target_margin_m(prep, traj, horizon_s), m_poly, settings)
        if ok:
            timed[id(curve)] = (traj, j_c)
        return ok

    # the boat's turning circle bounds the curvature it can follow: among valid rungs, one within it
    try:
        curve = smooth_path(path, is_valid, sample_step_m=settings.sample_step_m, start_direction=start_direction,
                            max_curvature_1pm=1.0 / float(limits.min_turn_radius_m))
    except PlanningError as exc:
        # say why the last resort failed: the tree's path, timed from the boat's speed, is checked
        # exactly (no planning margin) at the times the boat would really be there
        if exc.code == "smoothing_failed" and "polyline" in faults:
            raise PlanningError(exc.code, f"{exc.message}; the polyline timed from {start_speed:.2f} m/s "
                                          f"{faults['polyline']}") from None
        raise
    if id(curve) not in timed:   # the ladder returned a candidate it did not validate last; check it here
        ok, j_c, traj = timed_cost(curve)
        if not ok:
            raise PlanningError("smoothing_failed", "smoothed curve failed its final validity check")
        timed[id(curve)] = (traj, j_c)
    traj, j_c = timed[id(curve)]
    return curve, traj, j_c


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


def _turn_geometry(snapshot: WorldSnapshot, *, braking: bool) -> _TurnGeometry | None:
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


def escape_paths(snapshot: WorldSnapshot) -> list[np.ndarray]:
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


def stop_path(snapshot: WorldSnapshot) -> np.ndarray | None:
    """Under way: straight on along the course to where the boat comes to rest (its helm lag,
    then a jerk-limited stop) - where a HOLD leaves it; None at standstill."""
    g = _turn_geometry(snapshot, braking=True)
    if g is None:
        return None
    lim = snapshot.limits
    v = float(snapshot.ownship.speed_mps)
    run = v * LEAD_IN_S + braking_distance_m(v, 0.0, float(lim.max_accel_mps2), float(lim.max_jerk_mps3))
    return np.vstack([g.p0, g.p0 + max(run, 0.5) * g.ahead])


def timed_target_margin_m(prep: PreparedProblem, traj: Trajectory, horizon_s: float) -> float:
    """The least margin (m) by which the timed samples within ``horizon_s`` of the trajectory's
    start stay outside the exact domain (hull + own safety radius) of every target, at its
    predicted position; inf with none.  A target under the escape rule counts too: the exact
    check only asks a way out to beat holding, and where holding is itself a collision (its
    track crosses the start) the candidate that keeps more of the domain is the one to take
    (safety campaign 42, multi-20@0.2: plans that beat holding went 0.7 m into the domain)."""
    tg = prep.rd.targets
    if len(tg) == 0 or len(traj.t_s) == 0:
        return math.inf
    soon = traj.t_s <= traj.t_s[0] + float(horizon_s)
    if not np.any(soon):
        return math.inf
    return float(np.min(domain_margins_m(traj.east_m[soon], traj.north_m[soon], traj.t_s[soon], tg)))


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


def keeps_separation(margin_m: float, other_margin_m: float, settings: PlannerSettings) -> bool:
    """Does a timed candidate keep, round the targets, the planning margin - or, where the
    alternative it replaces keeps less than that, as much as the alternative does (to within
    SEPARATION_TOLERANCE_M)?"""
    return margin_m >= min(other_margin_m, float(settings.target_margin_m)) - SEPARATION_TOLERANCE_M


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


def escape_plan(snapshot: WorldSnapshot, settings: PlannerSettings, risk: RiskModel, *, plan_id: str | None = None,
                clock=time.perf_counter, t_begin: float | None = None) -> Plan | None:
    """The escape manoeuvre (planner.escape_manoeuvre), for when no path to the goal is valid
    under way among traffic: None if stopping where the boat is (what a HOLD does) keeps it
    outside every target's domain for ``settings.escape_hold_s`` after it stops (by the targets'
    predicted tracks); otherwise the candidate of :func:`escape_paths` that passes the exact
    checks of any plan and, held at its end for as long, keeps the widest margin - or None if
    none keeps one.  The plan ends short of the goal, at rest (Plan.extra "escape"); the node
    follows it like any plan and plans for the goal again from wherever it gets to."""
    t_begin = clock() if t_begin is None else t_begin
    stop = stop_path(snapshot)
    if stop is None or not snapshot.targets:
        return None
    try:
        prep = prepare_problem(snapshot, settings, risk)
    except PlanningError:
        return None     # (the tree's tries prepared the same problem: not expected)
    ahead = np.array([math.sin(start_course(snapshot.ownship)), math.cos(start_course(snapshot.ownship))])
    hold_s = float(settings.escape_hold_s)

    def timed(path):
        try:
            curve, traj, _ = _smooth_and_time(prep, snapshot, settings, path, ahead)
        except PlanningError:
            return None
        return curve, traj, held_separation_m(prep.rd.targets, traj.east_m, traj.north_m, traj.t_s, hold_s)

    stopped = timed(stop)
    if stopped is not None and stopped[2] >= 0.0:
        return None
    best = None
    for path in escape_paths(snapshot):
        r = timed(path)
        if r is not None and r[2] >= 0.0 and (best is None or r[2] > best[3]):
            best = (path, *r)
    if best is None:
        return None
    path, curve, traj, margin = best
    raw_j, raw_d, _ = prep.objective.path_cost(path)
    return _finish_plan(prep, snapshot, settings, plan_id=plan_id, path=path, raw_path=path, raw_j=raw_j, raw_d=raw_d,
                        curve=curve, traj=traj, sides=(), planning_time_s=clock() - t_begin, iterations=0, tree_size=0,
                        tree_edges=None,
                        extra={"escape": True, "escape_held_margin_m": float(margin),
                               "stop_held_margin_m": -math.inf if stopped is None else float(stopped[2]),
                               "speed_fraction": 1.0, "kept_reference": False, "stats": {}})


def ending_at_goal(prep: PreparedProblem, path: np.ndarray) -> np.ndarray:
    """``path`` on to the goal itself where it stops short of it (the tree's cheapest goal node
    lies on the near edge of the goal circle) and that last leg is valid.  A mission that ends
    on the circle's edge stops the boat its acceptance radius short of it, outside the circle:
    the node never sees the goal reached, and every new plan - the followed path, kept - ends
    at the same point (campaign 35's multi-20@0.2#3 sat 3.5 m from the goal for 66 s)."""
    goal = np.asarray(prep.problem.goal_enu_m, dtype=np.float64)
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    if len(p) < 2 or float(np.hypot(*(p[-1] - goal))) < 1e-6:
        return path
    # its last vertex moved onto the goal (no sliver of a last leg), else the goal added
    for cand in (np.vstack([p[:-1], goal]), np.vstack([p, goal])):
        cand = np.ascontiguousarray(cand)
        if K.evaluate_path(prep.rd, prep.cfg, cand)[0]:
            return cand
    return path


# How many vertices beyond the rejoin point a re-joined followed path may aim at instead.
REJOIN_MAX_VERTICES = 3


def _reference_candidate(snapshot: WorldSnapshot, prep: PreparedProblem, settings: PlannerSettings, rng):
    """The path being followed, re-joined from the own ship and refined on the new snapshot:
    (path, J) if it is still valid, else None."""
    ref = snapshot.reference_path_enu_m
    if ref is None or settings.path_hysteresis <= 0.0:
        return None
    ref = np.asarray(ref, dtype=np.float64).reshape(-1, 2)
    if len(ref) < 2 or not np.all(np.isfinite(ref)):
        return None
    if math.hypot(ref[-1, 0] - snapshot.goal.east_m, ref[-1, 1] - snapshot.goal.north_m) > snapshot.goal.radius_m:
        return None     # an escape manoeuvre (it ends short of the goal): nothing to keep
    o = np.array(prep.problem.start_enu_m)
    if float(polyline_distance(o, ref)[0]) > 2.0 * settings.step_m:
        return None     # far off the old path: rejoining it is not "keeping" it
    # The planning margins round targets (margin, growth, time sweep) only within the horizon the
    # node's own check uses, the exact domain beyond: a margin conflict a minute out must not
    # throw away the path being followed (the boat swung between two ways round).
    cfg = prep.cfg._replace(target_horizon_s=float(settings.keep_target_horizon_s))
    for cand in _rejoin_candidates(ref, o, settings.step_m):
        if K.evaluate_path(prep.rd, cfg, cand)[0]:
            path, j = K.refine_path(prep.rd, cfg, cand, int(settings.refine_iterations), rng)
            return (path, float(j)) if math.isfinite(j) else None
    return None


def _rejoin_candidates(ref: np.ndarray, o: np.ndarray, step_m: float):
    """Ways from ``o`` back onto the polyline ``ref``, a step ahead of the closest point (not
    at it: no turn back toward the old track): at that point, then at the vertices beyond it.
    The point alone can leave a leg of centimetres before the next corner of ``ref``, a corner
    no turning circle fits into (the followed path was dropped for that while the boat sailed
    along it, safety campaign 31's multi-20@0.5)."""
    s_seg = cumulative_length_m(ref)
    s_ahead = project_arc_length(ref, float(o[0]), float(o[1])) + step_m
    if s_ahead >= s_seg[-1]:
        yield np.ascontiguousarray(np.vstack([o, ref[-1]]))
        return
    k = int(np.searchsorted(s_seg, s_ahead, side="right"))   # ref[k] is the first vertex beyond
    p = ref[k - 1] + (s_ahead - s_seg[k - 1]) / max(s_seg[k] - s_seg[k - 1], 1e-12) * (ref[k] - ref[k - 1])
    yield np.ascontiguousarray(np.vstack([o, p, ref[k:]]))
    for i in range(k, min(k + REJOIN_MAX_VERTICES, len(ref))):
        yield np.ascontiguousarray(np.vstack([o, ref[i:]]))


# The turning model (lead-in, standstill lead, turning_arc) lives in planning.turning: the
# commander's join check (mavlink.join) predicts the boat's turn with the same one.
# How many vertices beyond the start the turning circle may aim at to join a path.
JOIN_MAX_VERTICES = 8


def with_heading_lead_in(prep: PreparedProblem, snapshot: WorldSnapshot, path: np.ndarray):
    """(path, start direction): ``path`` with a first stretch along the own ship's current
    course when the path turns away from it at the start - under way, the arc the boat turns on
    (:func:`turning_arc`), else (or if the arc is not valid) a short straight leg - and that
    course as the smoothing's start tangent, so the curve leaves the start the way the boat
    actually does (the tree plans positions only).  Under way, a path whose corners near the
    start are still tighter than the boat's turning circle is joined on that circle further out
    (:func:`_join_on_turning_circle`).  Kept only if the new legs are valid under the planner's
    own checks; otherwise (path, None)."""
    own = snapshot.ownship
    v = float(own.speed_mps)
    if not math.isfinite(v) or len(path) < 2:
        return path, None
    moving = under_way(own)
    course = start_course(own)
    if course is None:
        return path, None
    d = path[1] - path[0]
    if math.hypot(*d) < 1e-6:
        return path, None
    u = np.array([math.sin(course), math.cos(course)])
    turn = abs(float(wrap_angle_rad(heading_from_vector(d[0], d[1]) - course)))
    r_min = float(snapshot.limits.min_turn_radius_m)
    radius = turn_radius_m(v, snapshot.limits.max_lateral_accel_mps2, r_min)
    # the band near the start whose corners must fit the circle (also with the circle released
    # in the tree's checks: the lead-in is still joined on it where that is valid)
    near = START_CORNER_CHECK_RADII * r_min
    cfg = prep.cfg

    def sailable(cand: np.ndarray) -> np.ndarray:       # (cfg as it is when called)
        return _sailable_start(prep, cfg, cand, path, course, v, radius, r_min, near) if moving else cand

    if turn < LEAD_IN_MIN_TURN_RAD:
        # leaves along the course - but a corner just ahead can still be a turn on the spot
        return sailable(path), u
    if len(cfg.start_lag_s):
        # the lead-in starts along the heading, but the boat is as late as the turn the tree
        # scheduled for the path's first leg: judge the candidates on that schedule
        lag = float(K.path_lag(cfg, np.ascontiguousarray(path, dtype=np.float64)))
        cfg = cfg._replace(start_lag_s=np.array([lag, lag]))
    if moving:
        # The boat comes round on an arc, not on the spot: at speed v with lateral acceleration
        # a it turns on a radius of about v^2 / a (10 m at 2 m/s), and a plan drawn as a sharp
        # corner is judged (land, targets) where the boat does not go - a hard turn toward a
        # shore 5 m off ran it aground in the safety campaign.  Try the arc first.
        arc = turning_arc(path[0], course, path[1], lead_m=v * LEAD_IN_S, radius_m=radius)
        cand = np.ascontiguousarray(np.vstack([path[:1], arc, path[1:]]))
        valid, _, _, _ = K.evaluate_path(prep.rd, cfg, cand)
        # An arc that never comes to head at a first vertex inside its circle loops round it
        # (a 36 m detour for a vertex 7.5 m off, safety campaign 34's multi-20@0.2, and the
        # next plan dropped it again): joined on the circle further along first, the loop after.
        loop = None
        if valid:
            if arc_aims_at(arc, path[1], radius):
                return sailable(cand), u
            loop = cand
        if loop is not None:
            # (sailable(loop) would only try this same join again)
            joined = _join_on_turning_circle(prep, cfg, path, course, v, radius, r_min, near)
            return (joined if joined is not None else loop), u
        leads = (v * LEAD_IN_S, 0.5 * v * LEAD_IN_S)
    else:
        full = STANDSTILL_LEAD_M * min(1.0, turn / (0.5 * math.pi))
        leads = (full, 0.5 * full)
        anchored = _followed_standstill_lead_m(snapshot, path[0], u)
        if anchored is not None:
            # the boat is still on its way to the lead point of the plan it follows: keep that
            # point rather than draw it again 2.5 m ahead of the crawling boat - redrawn at every
            # replan, it was never reached (safety campaign 33, turning-24: 180 s at 0.14 m/s)
            leads = (anchored,) + leads
    for lead_m in leads:
        lead = path[0] + lead_m * u
        cand = np.ascontiguousarray(np.vstack([path[:1], lead[None, :], path[1:]]))
        valid, _, _, _ = K.evaluate_path(prep.rd, cfg, cand)
        if valid:
            return sailable(cand), u
    if moving:
        joined = _join_on_turning_circle(prep, cfg, path, course, v, radius, r_min, near)
        if joined is not None:
            return joined, u
    return path, None


# A stopped boat's lead point is kept from the followed plan while the boat is on its way to it:
# within this of the line along its heading through the point, and no further past it.
STANDSTILL_LEAD_XTRACK_M = 1.0
# ... keeping at least this much of the lead (the first corner must fit: turning_arc's half step).
STANDSTILL_MIN_LEAD_M = 0.5 * ARC_STEP_M


def standstill_lead_point(snapshot: WorldSnapshot, path: np.ndarray) -> tuple[float, float] | None:
    """The lead point of ``path`` as with_heading_lead_in draws it for a stopped boat (its first
    vertex after the start, along the heading, at most STANDSTILL_LEAD_M out), or None.  A plan
    records it (Plan.extra "standstill_lead_enu_m") so the next plan can keep it."""
    own = snapshot.ownship
    course = start_course(own)
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    if under_way(own) or course is None or len(p) < 3:
        return None
    d = p[1] - p[0]
    along = float(d[0] * math.sin(course) + d[1] * math.cos(course))
    cross = float(d[0] * math.cos(course) - d[1] * math.sin(course))
    if not 1e-6 < along <= STANDSTILL_LEAD_M + 1e-6 or abs(cross) > 1e-6:
        return None
    return float(p[1, 0]), float(p[1, 1])


def _followed_standstill_lead_m(snapshot: WorldSnapshot, p0: np.ndarray, u: np.ndarray) -> float | None:
    """How far ahead of a stopped boat at ``p0`` heading ``u`` the lead point of the plan it
    follows (snapshot.reference_lead_enu_m) still is, when the boat is on its way to it; else None."""
    lead = snapshot.reference_lead_enu_m
    if lead is None:
        return None
    rel = np.asarray(lead, dtype=np.float64).reshape(2) - np.asarray(p0, dtype=np.float64)
    if not np.all(np.isfinite(rel)):
        return None
    along = float(rel @ u)
    if abs(float(rel[0] * u[1] - rel[1] * u[0])) > STANDSTILL_LEAD_XTRACK_M or not -STANDSTILL_LEAD_XTRACK_M <= along <= STANDSTILL_LEAD_M:
        return None     # not on the way to it (the boat has come round, or drifted off)
    return max(along, STANDSTILL_MIN_LEAD_M)


def start_corner_too_sharp(path: np.ndarray, radius_m: float, near_m: float) -> bool:
    """Is any corner of ``path`` within ``near_m`` (along it) of the start too sharp for a boat
    whose tightest circle is ``radius_m`` (rrt_kernel.corner_fits)?"""
    p = np.asarray(path, dtype=np.float64)
    s = 0.0
    for j in range(1, len(p) - 1):
        s += math.hypot(*(p[j] - p[j - 1]))
        if s > near_m:
            break
        if not K.corner_fits(radius_m, p[j - 1, 0], p[j - 1, 1], p[j, 0], p[j, 1], p[j + 1, 0], p[j + 1, 1]):
            return True
    return False


def _sailable_start(prep: PreparedProblem, cfg, cand: np.ndarray, path: np.ndarray, course: float, v: float,
                    radius: float, r_min: float, near_m: float) -> np.ndarray:
    """``cand`` (``path`` with its lead-in), or - when its first corners are tighter than the
    boat's turning circle (the tree plans positions only: a short first leg and then a reversal
    is a pirouette the boat cannot make, and the crawl the timing would give it leaves it in a
    target's way; safety campaign 12) - ``path`` joined on that circle further out, if valid."""
    if not start_corner_too_sharp(cand, r_min, near_m):
        return cand
    joined = _join_on_turning_circle(prep, cfg, path, course, v, radius, r_min, near_m)
    return cand if joined is None else joined


def _join_on_turning_circle(prep: PreparedProblem, cfg, path: np.ndarray, course: float, v: float, radius: float,
                            r_min: float, near_m: float) -> np.ndarray | None:
    """The boat's turning arc from the start toward the first vertex of ``path`` it can aim at
    and then follow with no corner too sharp near the start (:func:`start_corner_too_sharp`),
    joined to the rest of ``path``; valid under the planner's checks, or None."""
    for k in range(1, min(len(path), 1 + JOIN_MAX_VERTICES)):
        arc = turning_arc(path[0], course, path[k], lead_m=v * LEAD_IN_S, radius_m=radius)
        if not arc_aims_at(arc, path[k], radius):
            continue            # loops round a vertex inside the circle: aim further along
        cand = np.ascontiguousarray(np.vstack([path[:1], arc, path[k:]]))
        if start_corner_too_sharp(cand, r_min, near_m):
            continue
        valid, _, _, _ = K.evaluate_path(prep.rd, cfg, cand)
        if valid:
            return cand
    return None


def with_side_rays(prep: PreparedProblem, snapshot: WorldSnapshot, settings: PlannerSettings
                   ) -> tuple[PreparedProblem, tuple[str, ...], tuple[PassingSide, ...]]:
    """``prep`` with side rays (planning.passing) in its planning checks: the side the plan being
    followed passes each target on, and for a target it has none for, the side the rules of the
    road give (``settings.colreg_sides``).  Also the ids of the kept sides' targets and the rule
    sides."""
    if not snapshot.targets:
        return prep, (), ()
    kept = tuple(snapshot.reference_sides) if settings.keep_passing_side else ()
    _, kept_ids = side_rays(kept, snapshot.targets)
    rules = ()
    if settings.colreg_sides:
        pb = prep.problem
        # a target whose domain the start is already in: getting out comes before the rules
        escaping = {t.track_id for t, e in zip(snapshot.targets, prep.escaping) if e}
        rules = tuple(c for c in colreg_sides(pb.start_enu_m, pb.goal_enu_m, pb.speed_mps, snapshot.targets,
                                              float(snapshot.limits.safety_radius_m), pb.t0_s)
                      if c.track_id not in kept_ids and c.track_id not in escaping)
    if not kept_ids and not rules:
        return prep, (), ()
    rays, _ = side_rays(kept + rules, snapshot.targets)      # a rule side only where none is kept
    return with_cfg(prep, prep.cfg._replace(side_rays=np.ascontiguousarray(rays))), kept_ids, rules


def with_escape_ramp(prep: PreparedProblem, snapshot: WorldSnapshot, settings: PlannerSettings) -> PreparedProblem:
    """``prep`` whose escaping targets (if any) must also be left behind: after the escape
    window the separation from each is no less than the start's now and opens up to its domain
    (+ the planning margin) at ``settings.escape_ramp_mps`` (rrt_kernel.Cfg.escape_ramp_*);
    ``prep`` itself with none or the ramp off."""
    if not prep.escaping.any() or settings.escape_ramp_mps <= 0.0:
        return prep
    lag = startup_lag_s(snapshot.ownship.speed_mps, snapshot.limits)
    return with_cfg(prep, prep.cfg._replace(escape_ramp_after_s=float(escape_window_for(prep.problem, settings, lag)),
                                            escape_ramp_mps=float(settings.escape_ramp_mps),
                                            escape_ramp_tau_s=float(lag) + ESCAPE_RAMP_TAU_S))


def without_start_cone(prep: PreparedProblem) -> PreparedProblem:
    """``prep`` with no start cone and no turning circle for the corners near the start."""
    return with_cfg(prep, prep.cfg._replace(start_cone_cos=-2.0, corner_radius_m=0.0))


def without_turning_circle(prep: PreparedProblem) -> PreparedProblem:
    """``prep`` with no turning circle for the corners near the start (the start cone stays)."""
    return with_cfg(prep, prep.cfg._replace(corner_radius_m=0.0))


def with_cfg(prep: PreparedProblem, cfg: K.Cfg) -> PreparedProblem:
    """``prep`` planning under ``cfg``: its validity checker and objective rebuilt on it."""
    cfg = K.typed_cfg(cfg)      # a _replace'd field of another type would compile every kernel again
    return replace(prep, cfg=cfg, checker=ValidityChecker(prep.rd, cfg), objective=RiskObjective(prep.rd, cfg))


def fitted_schedule(traj: Trajectory) -> tuple[float, float]:
    """(t0_s, mean speed) of the least-squares line t = t0 + s / v through a timed trajectory."""
    s, t = traj.arc_length_m, traj.t_s
    if len(s) < 3 or s[-1] - s[0] < 1.0:
        return float(t[0]), 1.0
    slope, intercept = np.polyfit(s, t, 1)
    return float(intercept), float(1.0 / max(slope, 1e-6))


# Failures a slower speed can cure: every route meets traffic at cruise speed.
SPEED_LADDER_CODES = frozenset({"no_solution", "smoothing_failed"})


def at_speed_fraction(snapshot: WorldSnapshot, fraction: float) -> WorldSnapshot:
    """The snapshot with the own ship's cruise speed scaled by ``fraction`` (speed ladder)."""
    lim = snapshot.limits
    return replace(snapshot, limits=replace(lim, cruise_speed_mps=float(lim.cruise_speed_mps) * float(fraction)))


def plan(snapshot: WorldSnapshot, settings: PlannerSettings, risk: RiskModel, *, seed: int = 0,
         termination=None, termination_factory=None, plan_id: str | None = None, clock=time.perf_counter,
         keep_tree: bool = False) -> Plan:
    """Plan from the own ship to the goal.  Raises PlanningError with a reason code.

    At cruise speed first; among traffic, when that finds no valid plan, at each of
    ``settings.speed_fractions`` of cruise speed in turn (each try capped at
    ``settings.slow_max_time_s``): the first validated plan wins, and
    ``plan.speed_fraction`` says which.  ``termination_factory(settings)`` makes
    each try's termination condition (default: from the settings' budgets);
    ``termination``, if given, is used for the cruise try only.  With
    ``settings.escape_manoeuvre``, a cruise try that fails where stopping would leave the boat in
    a target's domain gives the escape manoeuvre instead (:func:`escape_plan`), if one is valid.
    """
    make_term = termination_factory or (lambda st: Termination.from_settings(st, clock))
    t_begin = clock()
    ladder = bool(snapshot.targets) and bool(settings.speed_fractions)
    slow = settings.with_(max_time_s=min(settings.max_time_s, settings.slow_max_time_s),
                          time_budget_s=min(settings.time_budget_s, settings.slow_max_time_s))
    # Already slowed for traffic (the followed plan was a slow one): cruise speed is likely still
    # blocked, so its try gets the short budget too and the slow answer comes in time.
    slowed = float(snapshot.reference_speed_fraction) < 1.0 and bool(settings.speed_fractions)
    try:
        cruise = slow if slowed else settings
        return _plan_at_speed(snapshot, cruise, risk, seed, (lambda cap_s=None: termination) if termination else
                              (lambda cap_s=None: make_term(_capped(cruise, cap_s))), plan_id, clock, keep_tree,
                              1.0, t_begin)
    except PlanningError as exc:
        if exc.code not in SPEED_LADDER_CODES or not snapshot.targets:
            raise
        first = exc
    if settings.escape_manoeuvre:
        # Where even stopping leaves the boat in a target's way, slowing down is no answer and
        # the ladder's tries (seconds of sailing at a demo's speed-up) are time it does not have
        # (safety campaign 31: the escape found after the ladder came 2.4 s late, the boat held
        # meanwhile).  No escape needed or none valid: down the ladder as before.
        p = escape_plan(snapshot, settings, risk, plan_id=plan_id, clock=clock, t_begin=t_begin)
        if p is not None:
            log.warning("plan %s is an escape manoeuvre, not a path to the goal (held %.1f m clear of the "
                        "domains, stopping here %.1f m): %s", p.plan_id, p.extra["escape_held_margin_m"],
                        p.extra["stop_held_margin_m"], first.message)
            return p
    if not ladder:
        raise first

    def down_the_ladder(snap: WorldSnapshot, fractions, tried: list):
        """The first plan of the slow tries at these fractions of cruise speed, or None; each
        fraction tried is appended to ``tried``."""
        for fraction in fractions:
            tried.append(fraction)
            try:
                return _plan_at_speed(at_speed_fraction(snap, fraction), slow, risk, seed,
                                      lambda cap_s=None: make_term(_capped(slow, cap_s)),
                                      plan_id, clock, keep_tree, fraction, t_begin)
            except PlanningError as exc:
                if exc.code not in SPEED_LADDER_CODES:
                    raise
        return None

    tried = []
    p = down_the_ladder(snapshot, settings.speed_fractions, tried)
    if p is not None:
        return p
    also = f" (also at {', '.join(f'{f:g}' for f in tried)} x cruise speed)" if tried else ""
    raise PlanningError(first.code, first.message + also)


def _capped(settings: PlannerSettings, max_time_s: float | None) -> PlannerSettings:
    if max_time_s is None or max_time_s >= settings.max_time_s:
        return settings
    # the soft budget too: a termination never stops before it (Termination.from_settings)
    return settings.with_(max_time_s=float(max_time_s), time_budget_s=min(settings.time_budget_s, float(max_time_s)))


def _plan_at_speed(snapshot: WorldSnapshot, settings: PlannerSettings, risk: RiskModel, seed: int, make_term,
                   plan_id, clock, keep_tree: bool, speed_fraction: float, t_begin: float) -> Plan:
    prep = prepare_problem(snapshot, settings, risk)
    if speed_fraction == 1.0:
        t_begin = clock()   # after preparation: a one-off JIT compile is not planning time
    rng = np.array([np.uint64((seed * 0x5851F42D4C957F2D + 7) % (1 << 64) or 1)], dtype=np.uint64)
    # Keep to the side of each target the plan being followed passes it on; when no path on
    # that side is valid any more (the target's move closed it), plan freely.
    free_prep = prep
    prep, side_kept, side_rule = with_side_rays(prep, snapshot, settings)
    side_released = False
    cone_released = False
    circle_released = False
    while True:
        # The stall rule is for a start no edge leaves; a try held to a side (kept or by rule)
        # that stalls would release the side, and the free try then takes the other one: the boat
        # turns the other way (campaign 17's channel-23@0.5 flipped sides four times in 27 s;
        # replayed at t = 53.7 s, 2 of 12 seeds released its kept side with the rule, 0 without).
        sided = bool(side_kept or side_rule) and not side_released
        planner = RARRTStar(prep.problem, prep.checker, prep.objective, prep.sampler,
                            settings.with_(stall_iterations=0) if sided else settings, seed)
        # made after preparation: the compile does not eat the budget.  A try under a rule-of-the-
        # road side or the turning circle searches for its first path no longer than a slow try:
        # a rule that closes every way (no room astern of the crosser), or a circle no path fits,
        # must not cost the full max_time_s before the try without it (the result would be stale).
        capped = (side_rule and not side_released) or prep.cfg.corner_radius_m > 0.0
        cap = settings.slow_max_time_s if capped else None
        result = planner.solve(make_term(cap))
        kept = _reference_candidate(snapshot, prep, settings, rng)      # (path, J) of the path being followed
        if result.solved or kept is not None:
            break
        if (side_kept or side_rule) and not side_released:
            prep, side_released = free_prep, True
        elif not cone_released and prep.escaping.any() and prep.cfg.start_cone_cos >= -1.0:
            # Inside a target's swept domain, a way out that starts with a turn the boat cannot
            # make on the spot beats holding in the target's way; the lead-in is still tried.
            prep, free_prep, cone_released = without_start_cone(prep), without_start_cone(free_prep), True
            circle_released = True
        elif not circle_released and prep.cfg.corner_radius_m > 0.0:
            # No path whose first corners fit the turning circle: one with a tighter turn (timed
            # slow, and joined on the circle where that is valid) beats no plan - as before the
            # circle was modelled.  The start cone stays.
            prep, free_prep, circle_released = without_turning_circle(prep), without_turning_circle(free_prep), True
        else:
            break
    if not result.solved and kept is None:
        boxed = " - the tree stopped growing (planner.stall_iterations)" if planner.stalled else ""
        raise PlanningError("no_solution", f"no valid path to the goal after {result.iterations} iterations "
                            f"({result.tree_size} nodes{boxed}); the goal may be blocked by traffic or too tight")
    j_ref = math.inf
    if result.solved:
        raw_path = result.path_enu_m
        path, j_ref = _refined(prep, raw_path, settings, rng)
    tree = (path, raw_path, j_ref) if result.solved else None
    kept_reference = kept is not None and not (j_ref < (1.0 - settings.path_hysteresis) * kept[1])
    if kept_reference:
        path, j_ref = kept
        raw_path = path

    horizon_s = float(settings.keep_target_horizon_s)

    def sailed(path):
        """(path, curve, trajectory, timed J): on to the goal, with the lead-in, smoothed, timed."""
        path, start_dir = with_heading_lead_in(prep, snapshot, ending_at_goal(prep, path))
        return (path, *_smooth_and_time(prep, snapshot, settings, path, start_dir))

    def sailed_margin(path):
        """(sailed(path), its timed margin round targets), or (None, -inf) where it fails the checks."""
        try:
            cand = sailed(path)
        except PlanningError:
            return None, -math.inf
        return cand, timed_target_margin_m(prep, cand[2], horizon_s)

    try:
        path, curve, traj, j_timed = sailed(path)
    except PlanningError:
        if not (kept_reference and tree is not None):
            raise
        # the followed path carries the planning margins round targets only within
        # keep_target_horizon_s; the smoothed curve's exact check may still fail further out
        kept_reference = False
        path, raw_path, j_ref = tree
        path, curve, traj, j_timed = sailed(path)
    margin = timed_target_margin_m(prep, traj, horizon_s)      # of traj, kept in step with it below
    if kept_reference and tree is not None and not keeps_separation(margin, math.inf, settings):
        # The followed path, re-joined and timed from where the boat is now, has spent the
        # margin round a target: the fresh search's path is taken if it keeps clearly more.
        fresh, m_fresh = sailed_margin(tree[0])
        if m_fresh >= margin + KEPT_MARGIN_GAIN_M:
            log.info("plan %s: the followed path keeps %.1f m of the %.1f m margin round targets, the fresh "
                     "search's path more: it is taken", plan_id, margin, settings.target_margin_m)
            kept_reference = False
            _, raw_path, j_ref = tree
            path, curve, traj, j_timed = fresh
            margin = m_fresh
    elif not kept_reference and kept is not None and tree is not None and not keeps_separation(margin, math.inf,
                                                                                                   settings):
        # ... and the other way round: a fresh path cheaper by the hysteresis that spends the margin
        # round a target the followed path keeps clearly more of does not replace it (safety
        # campaign 42, multi-20@0.2: a shorter fresh way out of an escaping target's domain kept
        # 4.6 m less of it than the path being followed).
        followed, m_followed = sailed_margin(kept[0])
        if m_followed >= margin + KEPT_MARGIN_GAIN_M:
            log.info("plan %s: the fresh search's path keeps %.1f m of the %.1f m margin round targets, the "
                     "followed path more: it is kept", plan_id, margin, settings.target_margin_m)
            kept_reference = True
            path, j_ref = kept
            raw_path = path
            path, curve, traj, j_timed = followed
            margin = m_followed
    escape_ramp = False
    if not keeps_separation(margin, math.inf, settings):
        # Under the escape rule a way out need only beat holding; where that spends the margin
        # round a target, a search that must also get clear of its domain (with_escape_ramp)
        # may find one that keeps clearly more - timed, it is taken if it does.
        alt = _escape_ramp_search(prep, snapshot, settings, seed, make_term, rng)
        cand, m_alt = (None, -math.inf) if alt is None else sailed_margin(alt[0])
        if m_alt >= margin + KEPT_MARGIN_GAIN_M:
            log.info("plan %s: the way out keeps %.1f m of the %.1f m margin round targets, one that leaves "
                     "the escaping target's domain %.1f m: it is taken", plan_id, margin, settings.target_margin_m,
                     m_alt)
            kept_reference, escape_ramp = False, True
            _, raw_path, j_ref = alt
            path, curve, traj, j_timed = cand
            margin = m_alt
    raw_j, raw_d, _ = prep.objective.path_cost(raw_path)
    schedule_passes = 0
    if snapshot.targets and settings.schedule_passes > 0:
        # The tree assumed a constant-cruise schedule; the timed trajectory accelerates and slows in
        # turns, which moves every encounter in time.  Re-refine once on the schedule fitted to the
        # timed trajectory and keep whichever timed result is cheaper (both exactly evaluated).
        for _ in range(settings.schedule_passes):
            cfg2 = make_cfg(prep.problem, settings, prep.sampler, True, 1.0, lag_s=startup_lag_s(
                snapshot.ownship.speed_mps, snapshot.limits), schedule=fitted_schedule(traj), targets=prep.rd.targets,
                            side_rays=prep.cfg.side_rays if len(prep.cfg.side_rays) else None)
            cfg2 = cfg2._replace(gamma_m=prep.cfg.gamma_m, start_cone_cos=prep.cfg.start_cone_cos,
                                 corner_radius_m=prep.cfg.corner_radius_m)
            path2, j2 = K.refine_path(prep.rd, cfg2, np.ascontiguousarray(path), int(settings.refine_iterations), rng)
            if not math.isfinite(j2):
                break
            path2, start_dir2 = with_heading_lead_in(prep, snapshot, path2)   # a shortcut may have cut it
            try:
                curve2, traj2, j_timed2 = _smooth_and_time(prep, snapshot, settings, path2, start_dir2)
            except PlanningError:
                break
            schedule_passes += 1
            if j_timed2 >= j_timed:
                break
            margin2 = timed_target_margin_m(prep, traj2, horizon_s)
            if not keeps_separation(margin2, margin, settings):
                break
            path, curve, traj, j_timed, margin = path2, curve2, traj2, j_timed2, margin2

    sides = passing_sides(traj.east_m, traj.north_m, traj.t_s, snapshot.targets, float(snapshot.limits.safety_radius_m))
    if side_rule and not side_released:
        # A rule side the path kept but passes too wide to show (no winding within the relevance
        # distance) is recorded all the same: the next replan keeps it instead of judging afresh
        # from wherever the avoiding turn has taken the boat.
        shown = {x.track_id for x in sides}
        sides = sides + tuple(r for r in side_rule if r.track_id not in shown)
    return _finish_plan(
        prep, snapshot, settings, plan_id=plan_id, path=path, raw_path=raw_path, raw_j=raw_j, raw_d=raw_d,
        curve=curve, traj=traj, sides=sides, planning_time_s=clock() - t_begin, iterations=result.iterations,
        tree_size=result.tree_size, tree_edges=result.edges() if keep_tree else None,
        # refined_cost: the RA-RRT* output after refinement, on the planner's (cruise) schedule -
        # the quantity the grid reference J* is comparable with.
        extra={"speed_fraction": float(speed_fraction), "kept_reference": bool(kept_reference),
               "standstill_lead_enu_m": standstill_lead_point(snapshot, path),
               "refined_cost": float(j_ref), "schedule_passes": schedule_passes,
               "side_kept": () if side_released else side_kept,
               "side_colreg": () if side_released else tuple(r.track_id for r in side_rule),
               "side_released": side_released, "start_cone_released": cone_released,
               "turning_circle_released": circle_released, "escape_ramp": escape_ramp, "stats": result.stats})


def _refined(prep: PreparedProblem, raw_path: np.ndarray, settings: PlannerSettings, rng) -> tuple[np.ndarray, float]:
    """(path, J) of a search's path refined under ``prep``; the raw path and inf where refining fails."""
    path, j = K.refine_path(prep.rd, prep.cfg, np.ascontiguousarray(raw_path), int(settings.refine_iterations), rng)
    return (path, float(j)) if math.isfinite(j) else (raw_path, j)


def _escape_ramp_search(prep: PreparedProblem, snapshot: WorldSnapshot, settings: PlannerSettings, seed: int,
                        make_term, rng):
    """(path, raw path, J) of a search under ``prep``'s rules that must also get clear of every
    escaping target's domain (with_escape_ramp), refined; None with no escaping target, the ramp
    off, or no such path found within planner.slow_max_time_s."""
    ramp = with_escape_ramp(prep, snapshot, settings)
    if ramp is prep:
        return None
    cap = float(settings.slow_max_time_s)
    result = RARRTStar(ramp.problem, ramp.checker, ramp.objective, ramp.sampler, settings,
                       seed + ESCAPE_RAMP_SEED).solve(make_term(cap))
    if not result.solved:
        return None
    path, j = _refined(ramp, result.path_enu_m, settings, rng)
    return path, result.path_enu_m, j


def _finish_plan(prep: PreparedProblem, snapshot: WorldSnapshot, settings: PlannerSettings, *, plan_id, path, raw_path,
                 raw_j: float, raw_d: float, curve, traj, sides, planning_time_s: float, iterations: int, tree_size: int,
                 tree_edges, extra: dict) -> Plan:
    """The Plan of a validated, timed curve: its statistics along the curve (hazard over arc
    length) and ``extra`` on top of the keys every plan carries."""
    pts = curve.points_enu_m
    s = curve.arc_length_m
    t_at_s = np.interp(s, traj.arc_length_m, traj.t_s)
    pc, pg, dtarget, clear = profile_curve(prep, pts[:, 0], pts[:, 1], t_at_s, curve.heading_rad)
    h = prep.rd.weights[0] * pc + prep.rd.weights[1] * pg
    ds = np.diff(s)
    b_smooth = float(np.sum(0.5 * (h[1:] + h[:-1]) * ds)) if len(ds) else 0.0
    d_smooth = float(curve.length_m)
    j_smooth = settings.alpha * d_smooth + (1 - settings.alpha) * settings.beta * b_smooth
    return Plan(
        plan_id=plan_id or uuid.uuid4().hex[:12],
        snapshot_stamp_s=float(snapshot.stamp_s), alpha=settings.alpha, beta=settings.beta,
        waypoints_enu_m=np.asarray(path), smoothed_enu_m=pts, trajectory=traj,
        length_m=d_smooth, risk_integral=b_smooth, cost=j_smooth,
        hazard_mean=float(np.mean(h)), hazard_max=float(np.max(h)),
        p_collision_max=float(np.max(pc)), p_grounding_max=float(np.max(pg)),
        min_clearance_land_m=float(np.min(clear)),
        min_distance_target_m=float(np.min(dtarget)) if snapshot.targets else float("inf"),
        planning_time_s=float(planning_time_s), iterations=int(iterations), tree_size=int(tree_size),
        smoothing=curve.method, raw_length_m=float(raw_d), raw_cost=float(raw_j), hazard_along=h,
        tree_edges_enu_m=tree_edges,
        # the course the boat was on (None if unknown); start_turn: the slow start the trajectory
        # was timed with ({"leg_m", "speed_mps"}, None if none) - plan_to_mission commands it
        extra={"start_course_rad": start_course(snapshot.ownship),
               "start_turn": _start_turn_extra(curve, snapshot, settings),
               "cruise_speed_mps": float(snapshot.limits.cruise_speed_mps), "passing_sides": sides,
               "escape_window_s": escape_window_for(prep.problem, settings, startup_lag_s(
                   snapshot.ownship.speed_mps, snapshot.limits)), "escape_margin_m": float(settings.target_margin_m),
               "raw_path_enu_m": raw_path, "p_collision_along": pc, "p_grounding_along": pg,
               **extra},
    )


def _start_turn_extra(curve, snapshot: WorldSnapshot, settings: PlannerSettings) -> dict | None:
    slow = slow_start(curve, start_course(snapshot.ownship), settings)
    return None if slow is None else {"leg_m": float(slow[0]), "speed_mps": float(slow[1])}


@dataclass(frozen=True)
class PlanCheck:
    valid: bool
    reason: str
    hazard_max: float
    min_target_distance_m: float
    # a valid plan whose trajectory enters a target's domain beyond the target horizon: follow
    # it, but replan now ("target_domain_later"; "" otherwise)
    later: str = ""


def check_plan(plan_: Plan, snapshot: WorldSnapshot, risk: RiskModel, settings: PlannerSettings, *,
               from_time_s: float | None = None, target_horizon_s: float | None = None) -> PlanCheck:
    """Re-validate what is left of a plan against a newer snapshot.

    Checks the remaining timed samples (t >= from_time_s, default the snapshot stamp)
    for land clearance, target safety domains at their predicted positions at those
    times, and the hard risk limit.  ``reason`` is "" when valid.

    With ``target_horizon_s``, a target's domain makes the plan invalid only where it is
    entered within that horizon: a conflict predicted further ahead (a constant-velocity
    prediction a minute out, which the next track update moves by metres) is reported in
    ``later`` and the plan stays valid - the caller replans now, and the plan becomes invalid
    in earnest when the conflict comes within the horizon.  Land is checked to the end.
    """
    traj = plan_.trajectory
    t_from = snapshot.stamp_s if from_time_s is None else from_time_s
    fraction = plan_.speed_fraction
    if fraction != 1.0:   # risk of a slow plan is evaluated at its own speed, as it was planned
        snapshot = at_speed_fraction(snapshot, fraction)
    keep = traj.t_s >= t_from
    if not np.any(keep):
        return PlanCheck(False, "plan_expired", 0.0, float("inf"))
    b = snapshot.chart.bounds
    land_req = snapshot.limits.land_clearance_m + snapshot.chart.lookup_margin_m
    problem = ProblemDefinition((traj.east_m[0], traj.north_m[0]), (snapshot.goal.east_m, snapshot.goal.north_m),
                                snapshot.goal.radius_m, b.east_min_m, b.east_max_m, b.north_min_m, b.north_max_m,
                                float(snapshot.stamp_s), float(snapshot.limits.cruise_speed_mps), float(land_req),
                                float(snapshot.chart.clearance_at(traj.east_m[0], traj.north_m[0])))
    rd = risk.prepare(snapshot)
    dummy = RiskBiasedSampler(np.zeros((1, 1)), b.east_min_m, b.north_min_m, 1.0, 1.0, 0.0)
    # the escape window the planner used for this plan's start (rrt_star.escape_window_for;
    # plans made before it was recorded: time margin + start-up lag)
    window = (plan_.extra or {}).get("escape_window_s")
    if window is None:
        window = settings.time_margin_s + startup_lag_s(float(traj.speed_mps[0]), snapshot.limits)
    window = float(window)
    cfg = make_cfg(problem, settings, dummy, len(snapshot.targets) > 0, 1.0, exact=True, targets=rd.targets,
                   escape_window_s=window)
    prep = PreparedProblem(problem, rd, cfg, ValidityChecker(rd, cfg), RiskObjective(rd, cfg), dummy, None)
    e, n, t, hd = traj.east_m[keep], traj.north_m[keep], traj.t_s[keep], traj.heading_rad[keep]
    pc, pg, dtarget, clear = profile_curve(prep, e, n, t, hd)
    h = rd.weights[0] * pc + rd.weights[1] * pg
    hmax = float(np.max(h))
    dmin = float(np.min(dtarget)) if snapshot.targets else float("inf")
    if np.any(clear < exact_clearance_required(land_req, problem.start_enu_m, problem.start_clearance_m, e, n,
                                               snapshot.chart.resolution_m)):
        return PlanCheck(False, "land_clearance", hmax, dmin)
    # escape rule for the plan's own start at its own start time, as the planner applied it
    escaping = escape_mask(rd.targets, problem.start_enu_m, float(plan_.trajectory.t_s[0]), window,
                           settings.target_margin_m)
    later = ""
    soon = t <= t_from + (math.inf if target_horizon_s is None else float(target_horizon_s))
    if enters_target_domain(rd.targets, e[soon], n[soon], t[soon], problem.start_enu_m, escaping):
        return PlanCheck(False, "target_domain", hmax, dmin)
    if not np.all(soon) and enters_target_domain(rd.targets, e[~soon], n[~soon], t[~soon],
                                                 problem.start_enu_m, escaping):
        later = "target_domain_later"
    if settings.hard_risk_limit is not None and hmax > settings.hard_risk_limit:
        return PlanCheck(False, "hard_risk_limit", hmax, dmin)
    return PlanCheck(True, "", hmax, dmin, later)
