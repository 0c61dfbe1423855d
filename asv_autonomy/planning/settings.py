"""Planner settings with documented defaults; validated with errors that name the field."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace


# The true/false settings (every other scalar setting is a finite number).
_SWITCHES = ("start_turn_lag", "keep_passing_side", "colreg_sides", "escape_manoeuvre")


# Settings of experiments that were measured no better and deleted: refused with their record.
_RECORDS = {
    "start_arc_check": "201-start-arc-check",
    "release_manoeuvre_berth": "202-manoeuvre-berth-release",
    "turn_back": "203-turn-back",
    "give_way_close_m": "204-give-way-by-stopping", "give_way_gain_m": "204-give-way-by-stopping",
    "give_way_horizon_s": "204-give-way-by-stopping", "give_way_resume_m": "204-give-way-by-stopping",
    "deadline_s": "205-plan-deadline",
    "kept_side_retries": "206-kept-side-retries",
}
REMOVED = {name: f"measured no better and deleted (docs/decisions/{rec}.md)" for name, rec in _RECORDS.items()}


@dataclass(frozen=True)
class PlannerSettings:
    # Objective J = alpha*D + (1-alpha)*beta*B.  D in metres; B = integral of hazard h over
    # arc length (metres).  beta = 1 / h_ref with h_ref = 0.1: one metre sailed at hazard 0.1
    # weighs as much as one extra metre of path.  With the default BBN, open water has
    # h ~ 1e-4 and the worst cells h ~ 0.5, so beta = 10 puts both terms on one scale.
    alpha: float = 0.5
    beta: float = 10.0
    # Budgets.  The planner stops at whichever comes first once a solution exists; without a
    # solution it keeps going up to max_iterations / max_time_s (then "no_solution").
    iterations: int = 1000
    time_budget_s: float = 0.25
    max_iterations: int = 20000
    max_time_s: float = 2.0
    # Without a solution, stop once this many iterations in a row have added no node: the tree
    # is boxed in (a start hemmed in by traffic) and more samples will not free it.  Not in a try
    # held to a passing side: there stalling released the side (safety campaign 19).  0 = off.
    stall_iterations: int = 3000
    # Tree growth.
    step_m: float = 8.0               # steer: longest new edge
    goal_bias: float = 0.05           # probability of sampling the goal point
    risk_bias: float = 4.0            # sampling acceptance exp(-risk_bias*(1-alpha)*h/h_ref); 0 = uniform
    gamma_m: float | None = None      # RRT* radius constant; None -> from the free area (Karaman & Frazzoli)
    max_neighbour_radius_m: float | None = None   # None -> 1.75 * step_m (caps the early, huge RRT* radius)
    edge_step_m: float = 0.5          # hard-validity sampling along edges (<= chart resolution)
    risk_step_m: float = 1.0          # risk integration step along edges (midpoint rule)
    hard_risk_limit: float | None = None   # reject edges whose hazard exceeds this anywhere
    # Margins the planner keeps so that the smoothed, *timed* trajectory (which accelerates,
    # slows in turns and cuts corners) still passes the exact checks afterwards.
    clearance_margin_m: float = 1.0   # extra land clearance while planning
    time_margin_s: float = 3.0        # target domains swept over +-this (plus the start-up lag)
    # ... and grown by this: tracks are noisy and a target may turn, so plan to pass a little
    # wider than the domain the exact checks (and the safety campaign) hold the result to.  The
    # boat sails the mission, not the curve: the mission polyline may lie up to its cross-track
    # tolerance (1 m) off the curve and the autopilot tracks it to about a metre, so 1 m of
    # margin left close passes 0.1-0.3 m inside the domain (safety campaign 5a: four channel runs).
    target_margin_m: float = 2.0
    # A boat under way cannot turn on the spot: the first leg of a path may leave the start at
    # most this far off the own ship's course (a larger turn is planned as legs, each within
    # it, which the smoothing rounds and the timing slows for).  Without it the tree joined the
    # start straight to points behind the boat; the plan, drawn as a sharp corner the boat
    # cannot sail, was validated where the boat does not go (safety campaign 7: plans starting
    # 90-160 degrees off the heading at 1.5-2 m/s in the runs that violated a target's domain,
    # none in runs that passed).  Not applied at standstill (speed <= 0.3 m/s), nor when the start
    # is already inside a target's swept domain (the escape rule: any way out).  180 = off.
    max_start_turn_deg: float = 60.0
    # Among traffic the tree schedules each branch as late as the boat will be after coming round
    # onto its first leg (pipeline.start_turn_lags_s): a stopped boat turning 170 degrees runs
    # ~9 s behind a cruise schedule, more than the time margin sweeps, so plans checked on that
    # schedule met the ferry in the exact check (smoothing_failed) or ran into it.  False = off.
    start_turn_lag: bool = True
    # A plan whose first metres head more than 30 degrees off the boat's course (no valid
    # lead-in) is timed - and the mission commands it - at start_turn_speed_mps over its first
    # start_turn_leg_m: turn first, then go.  0 = off.
    start_turn_speed_mps: float = 0.5
    start_turn_leg_m: float = 3.0
    # A target that turned recently (the track store's manoeuvre berth) may go on turning: its
    # domain grows with the prediction time by v * sin(manoeuvre_course_deg) per second, up to
    # manoeuvre_growth_cap_m (planning only).  0 turns it off.
    manoeuvre_course_deg: float = 20.0
    manoeuvre_growth_cap_m: float = 6.0
    # Post-optimisation of the extracted path on the same objective (shortcuts + vertex moves).
    refine_iterations: int = 400
    # Re-refinements on the arrival schedule fitted to the timed trajectory (traffic only).
    schedule_passes: int = 1
    # Smoothing / timing.
    sample_step_m: float = 0.5
    dt_s: float = 0.2
    # Speed ladder.  The tree plans a path at one speed; when no valid path exists at cruise
    # speed among traffic (every route meets a target - a ferry in the narrows ahead, a boat
    # crossing), the planner tries again at these fractions of cruise speed, in order, and
    # the first validated plan wins: give way by slowing down rather than stop (HOLD) in the
    # target's way.  Each slower try gets at most ``slow_max_time_s``.  () turns it off.
    speed_fractions: tuple = (0.6, 0.35)
    slow_max_time_s: float = 0.5
    # When no path to the goal is valid at cruise speed under way among traffic and stopping
    # where the boat is - what a HOLD does - would leave it inside a target's domain within
    # escape_hold_s of stopping (by the targets' predicted tracks), plan the escape manoeuvre
    # before the speed ladder (slowing down is no answer then): the way out (coming round at
    # speed or braking, to port or starboard, back or abeam; pipeline.escape_paths) that passes
    # the exact checks of any plan and, held at its end for escape_hold_s, keeps the widest
    # margin.  It ends short of the goal, at rest (Plan.extra "escape"); the node plans for the
    # goal again from there.  Safety campaign 30's turning-24: a target turned across the bow
    # 20 m ahead, no path to the goal kept its berth, and the boat held 12 m short of the
    # target's track (4 m into its domain), where turning back to port at speed kept 10-13 m.
    # On by default since safety campaign 35 (three hard encounters five times each at both
    # alphas, side by side): no violation in 30 runs with it against 6 (and 1 hull contact,
    # 1 run that never arrived) without; turning-24 0 in 10 against 6.  It costs time (median
    # time overhead 80-101 % against 48-60 % there).  Campaign 33's stuck run after an escape
    # (the standstill lead-in redrawn ahead of the crawling boat) is fixed (reference_lead_enu_m).
    escape_manoeuvre: bool = True
    escape_hold_s: float = 30.0
    # A start whose target's swept domain holds it is under the escape rule: a way out must only
    # beat holding there (rrt_kernel.targets_clear).  Where the target's track crosses the start,
    # holding is itself a collision, and a path that only beats it may still run into the
    # domain while another keeps it (safety campaign 42, multi-20@0.2: 8 of 97 constant commands
    # kept the domain, the plans beat holding by about 1 m and went 0.74 m into it).  So where
    # the plan spends the margin round a target, a second search (at most slow_max_time_s) also
    # asks the way out, after the escape window, to be no closer to an escaping target than the
    # start is now and to open up to its domain (+ target_margin_m) at this rate (m/s); timed,
    # its path is taken if it keeps clearly more.  0 turns it off.
    escape_ramp_mps: float = 1.0
    # Plan consistency: with a reference path in the snapshot (the plan being followed), a new
    # path replaces it only if its cost is lower by more than this fraction.  0 turns it off.
    path_hysteresis: float = 0.15
    # ... judging the followed path with the planning margins round targets (margin, growth,
    # time sweep) only this far ahead (s), with the exact domain beyond: a margin conflict a
    # constant-velocity prediction puts 30-80 s out moves with every track update, and where it
    # disqualified the followed path the boat swung between two ways round at almost every
    # replan (safety campaign 31, multi-20@0.5, hull contact).  The node sets it to
    # replan.check_horizon_s unless [planner] gives it.
    keep_target_horizon_s: float = 20.0
    # ... and keeps, round each target, the side the plan being followed passes it on (ahead /
    # astern, port / starboard; planning.passing) while any path on that side is valid.
    keep_passing_side: bool = True
    # ... and, round a target no followed plan has a side for yet, the side the rules of the road
    # give (planning.passing.colreg_sides): a vessel crossing from starboard is passed astern.
    # Released like a kept side when no path on it is valid.
    colreg_sides: bool = True

    def __post_init__(self):
        def bad(name, msg):
            raise ValueError(f"planner.{name}: {msg}")
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None or f.name == "speed_fractions" or f.name in _SWITCHES:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                bad(f.name, f"expected a finite number, got {v!r}")
        if not 0.0 <= self.alpha <= 1.0:
            bad("alpha", f"must be in [0, 1], got {self.alpha}")
        if self.beta < 0:
            bad("beta", "must be >= 0")
        for name in ("iterations", "max_iterations"):
            if int(getattr(self, name)) < 1:
                bad(name, "must be >= 1")
        for name in ("time_budget_s", "max_time_s", "step_m", "edge_step_m", "risk_step_m", "sample_step_m", "dt_s",
                     "max_neighbour_radius_m"):
            if getattr(self, name) is not None and getattr(self, name) <= 0:
                bad(name, "must be > 0")
        if not 0.0 <= self.goal_bias < 1.0:
            bad("goal_bias", "must be in [0, 1)")
        if self.risk_bias < 0:
            bad("risk_bias", "must be >= 0")
        for name in ("clearance_margin_m", "time_margin_s", "target_margin_m"):
            if getattr(self, name) < 0:
                bad(name, "must be >= 0")
        if not 0.0 <= self.manoeuvre_course_deg <= 90.0:
            bad("manoeuvre_course_deg", f"must be in [0, 90], got {self.manoeuvre_course_deg}")
        if self.manoeuvre_growth_cap_m < 0:
            bad("manoeuvre_growth_cap_m", "must be >= 0")
        if not 0.0 < self.max_start_turn_deg <= 180.0:
            bad("max_start_turn_deg", f"must be in (0, 180], got {self.max_start_turn_deg}")
        if self.schedule_passes < 0:
            bad("schedule_passes", "must be >= 0")
        if self.refine_iterations < 0:
            bad("refine_iterations", "must be >= 0")
        if self.stall_iterations < 0:
            bad("stall_iterations", "must be >= 0 (0 = off)")
        if self.hard_risk_limit is not None and not 0 < self.hard_risk_limit <= 2.0:
            bad("hard_risk_limit", "must be in (0, 2]")
        fr = self.speed_fractions
        if isinstance(fr, (str, bytes)) or not isinstance(fr, (tuple, list)):
            bad("speed_fractions", f"expected a list of fractions of cruise speed, got {fr!r}")
        for x in fr:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not 0.05 <= float(x) < 1.0:
                bad("speed_fractions", f"each fraction must be a number in [0.05, 1), got {x!r}")
        if list(fr) != sorted(fr, reverse=True) or len(set(fr)) != len(fr):
            bad("speed_fractions", f"fractions must be distinct and decreasing, got {list(fr)}")
        object.__setattr__(self, "speed_fractions", tuple(float(x) for x in fr))
        if not 0.0 <= self.path_hysteresis < 1.0:
            bad("path_hysteresis", "must be in [0, 1)")
        if not self.keep_target_horizon_s > 0.0:
            bad("keep_target_horizon_s", "must be > 0")
        if self.start_turn_speed_mps < 0.0 or self.start_turn_leg_m <= 0.0:
            bad("start_turn_speed_mps", "start_turn_speed_mps must be >= 0 and start_turn_leg_m > 0")
        for name in _SWITCHES:
            if not isinstance(getattr(self, name), bool):
                bad(name, f"expected true or false, got {getattr(self, name)!r}")
        if self.slow_max_time_s <= 0:
            bad("slow_max_time_s", "must be > 0")
        if not 0.0 <= self.escape_ramp_mps <= 100.0:
            bad("escape_ramp_mps", f"must be in [0, 100] m/s, got {self.escape_ramp_mps}")
        if not 0.0 <= self.escape_hold_s <= 600.0:
            bad("escape_hold_s", f"must be in [0, 600] s, got {self.escape_hold_s}")

    @classmethod
    def from_dict(cls, data: dict, **overrides) -> "PlannerSettings":
        known = {f.name for f in fields(cls)}
        for name in sorted(set(data) & set(REMOVED)):
            raise ValueError(f"planner.{name}: removed - {REMOVED[name]}")
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"planner.{unknown[0]}: unknown setting (known: {', '.join(sorted(known))})")
        merged = {**data, **{k: v for k, v in overrides.items() if v is not None}}
        for k in ("iterations", "max_iterations", "refine_iterations", "schedule_passes", "stall_iterations"):
            if k in merged and isinstance(merged[k], float) and merged[k].is_integer():
                merged[k] = int(merged[k])
        return cls(**merged)

    def with_(self, **kw) -> "PlannerSettings":
        return replace(self, **kw)


def parse_overrides(items) -> dict:
    """``planner.KEY=VALUE`` (or ``KEY=VALUE``) items of a command line -> {KEY: value}, the value
    read as TOML (``0.5``, ``true``, ``[0.6, 0.35]``; a bare word is a string).  Raises ValueError
    on an item without ``=``; the keys are checked where the settings are built."""
    return parse_section_overrides(items, sections=("planner",))["planner"]


def parse_section_overrides(items, sections=("planner", "replan")) -> dict[str, dict]:
    """``SECTION.KEY=VALUE`` items of a command line -> {SECTION: {KEY: value}} for each of
    ``sections`` (a bare ``KEY=VALUE`` is the first section's), the value read as TOML (``0.5``,
    ``true``, ``[0.6, 0.35]``; a bare word is a string).  Raises ValueError on an item without
    ``=`` or naming another section; the keys are checked where the settings are built."""
    import tomllib
    out: dict[str, dict] = {s: {} for s in sections}
    wanted = " or ".join(f"{s}.KEY=VALUE" for s in sections)
    for item in items or ():
        key, sep, value = str(item).partition("=")
        key = key.strip()
        section, dot, rest = key.partition(".")
        if dot and section in sections:
            key = rest
        elif dot:
            raise ValueError(f"--set {item!r}: expected {wanted} ({section!r} is not a section this command sets)")
        else:
            section = sections[0]
        if not sep or not key:
            raise ValueError(f"--set {item!r}: expected {wanted}")
        try:
            out[section][key] = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[section][key] = value.strip()
    return out
