"""Planner settings: every field with its group, a one-line description, its unit and its range
(``Setting``), validated with errors that name the field.  The reasoning behind a default is in
the decision record a description cites (docs/decisions/2NN-*.md).  Each rule names the settings it
owns (``planning.rules.*.RULE.settings``); the rest belong to the core and the strategy.

Groups: budget (how long a search may take), tree (the search, its steps and resolutions - and
those of the curve it becomes), margins (kept while planning so the timed result passes the exact
checks), start manoeuvre (how a boat leaves the start), traffic (consistency among other
vessels), recovery (what is tried when a search finds nothing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

GROUPS = ("budget", "tree", "margins", "start manoeuvre", "traffic", "recovery")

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
class Setting:
    """What a field of PlannerSettings is: group, description, unit, and the range it must lie in
    (``lo`` / ``hi``, each inclusive unless ``open_lo`` / ``open_hi``; None: unbounded).  ``kind``:
    "number", "count" (a whole number), "switch" (true / false), "optional" (a number or absent:
    None), "fractions" (a list of fractions of cruise speed)."""
    group: str
    doc: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    open_lo: bool = False
    open_hi: bool = False
    kind: str = "number"

    def range_text(self) -> str:
        if self.kind == "switch":
            return "true / false"
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"{'(' if self.open_lo or self.lo is None else '['}{lo}, {hi}{')' if self.open_hi or self.hi is None else ']'}"

    def out_of_range(self, v) -> bool:
        x = float(v)
        return ((self.lo is not None and (x < self.lo or (self.open_lo and x == self.lo)))
                or (self.hi is not None and (x > self.hi or (self.open_hi and x == self.hi))))


def _s(default, group, doc, unit="", lo=None, hi=None, *, open_lo=False, open_hi=False, kind="number"):
    return field(default=default, metadata={"setting": Setting(group, doc, unit, lo, hi, open_lo, open_hi, kind)})


@dataclass(frozen=True)
class PlannerSettings:
    # --- budget: a search stops at whichever budget comes first once it has a solution; without
    # one it goes on to the hard caps (then "no_solution")
    iterations: int = _s(1000, "budget", "iterations once a solution exists", "", 1, kind="count")
    time_budget_s: float = _s(0.25, "budget", "wall time once a solution exists", "s", 0, open_lo=True)
    max_iterations: int = _s(20000, "budget", "hard cap on iterations without a solution", "", 1, kind="count")
    max_time_s: float = _s(2.0, "budget", "hard cap on wall time without a solution", "s", 0, open_lo=True)
    stall_iterations: int = _s(3000, "budget", "without a solution, stop after this many iterations in a row "
                               "add no node (a start boxed in; 0 = off; decision 209)", "", 0, kind="count")
    refine_iterations: int = _s(400, "budget", "moves of the refinement of the search's path on the same "
                                "objective (post.refine)", "", 0, kind="count")
    schedule_passes: int = _s(1, "budget", "re-refinements on the schedule fitted to the timed trajectory, "
                              "among traffic", "", 0, kind="count")
    # --- tree: J = alpha*D + (1-alpha)*beta*B (core.objective)
    alpha: float = _s(0.5, "tree", "weight of length against risk: 1 shortest path, 0 least risk", "", 0.0, 1.0)
    beta: float = _s(10.0, "tree", "risk scale: 1 / h_ref, one metre at hazard 0.1 weighs one metre of length",
                     "1/hazard", 0.0)
    step_m: float = _s(8.0, "tree", "steer: the longest new edge", "m", 0, open_lo=True)
    goal_bias: float = _s(0.05, "tree", "probability of sampling the goal point", "", 0.0, 1.0, open_hi=True)
    risk_bias: float = _s(4.0, "tree", "sampling acceptance exp(-risk_bias (1-alpha) h / 0.1); 0 uniform", "", 0.0)
    gamma_m: float | None = _s(None, "tree", "RRT* radius constant; absent: from the free area (Karaman & "
                               "Frazzoli)", "m", 0, open_lo=True, kind="optional")
    max_neighbour_radius_m: float | None = _s(None, "tree", "cap on the RRT* radius; absent: 1.75 step_m", "m", 0,
                                              open_lo=True, kind="optional")
    edge_step_m: float = _s(0.5, "tree", "hard-validity sampling step along edges (<= the chart's resolution)",
                            "m", 0, open_lo=True)
    risk_step_m: float = _s(1.0, "tree", "risk integration step along edges (midpoint rule)", "m", 0, open_lo=True)
    hard_risk_limit: float | None = _s(None, "tree", "no edge whose hazard exceeds this anywhere; absent: none",
                                       "hazard", 0, 2.0, open_lo=True, kind="optional")
    sample_step_m: float = _s(0.5, "tree", "sample spacing of the smoothed curve", "m", 0, open_lo=True)
    dt_s: float = _s(0.2, "tree", "sample interval of the timed trajectory", "s", 0, open_lo=True)
    # --- margins: kept while planning, so the smoothed, timed trajectory (which accelerates, slows
    # in turns and cuts corners) still passes the exact checks (decision 216)
    clearance_margin_m: float = _s(1.0, "margins", "extra land clearance while planning", "m", 0.0)
    time_margin_s: float = _s(3.0, "margins", "target domains swept over +- this (plus the start-up lag)", "s", 0.0)
    target_margin_m: float = _s(2.0, "margins", "target domains grown by this while planning", "m", 0.0)
    manoeuvre_course_deg: float = _s(20.0, "margins", "a target that just turned may turn this much more: its "
                                     "domain grows v sin(this) per second of prediction (0 = off)", "deg", 0.0, 90.0)
    manoeuvre_growth_cap_m: float = _s(6.0, "margins", "... up to this", "m", 0.0)
    # --- start manoeuvre
    max_start_turn_deg: float = _s(60.0, "start manoeuvre", "under way, the first leg within this of the course "
                                   "(180 = off; decision 208)", "deg", 0, 180.0, open_lo=True)
    start_turn_lag: bool = _s(True, "start manoeuvre", "schedule a stopped boat's branches as late as it comes "
                              "round (decision 210)", kind="switch")
    start_turn_speed_mps: float = _s(0.5, "start manoeuvre", "a plan that must turn first is timed and sent "
                                     "this slow over its first start_turn_leg_m (0 = off; decision 218)", "m/s", 0.0)
    start_turn_leg_m: float = _s(3.0, "start manoeuvre", "... over this", "m", 0, open_lo=True)
    # --- traffic
    keep_passing_side: bool = _s(True, "traffic", "keep the side the followed plan passes each target on "
                                 "(decision 214)", kind="switch")
    colreg_sides: bool = _s(True, "traffic", "before any, the side the rules of the road give: a crosser from "
                            "starboard passed astern (decision 214)", kind="switch")
    path_hysteresis: float = _s(0.15, "traffic", "a fresh path replaces the followed one only if cheaper by more "
                                "than this fraction (0 = off; decision 217)", "", 0.0, 1.0, open_hi=True)
    keep_target_horizon_s: float = _s(20.0, "traffic", "the followed path carries the planning margins round "
                                      "targets this far ahead, the exact domain beyond (decision 217)", "s", 0,
                                      open_lo=True)
    # --- recovery: the strategy's attempts after the first search
    speed_fractions: tuple = _s((0.6, 0.35), "recovery", "the speed ladder: fractions of cruise speed tried in "
                                "turn among traffic, distinct and decreasing (() = off; decision 215)", "",
                                0.05, 1.0, open_hi=True, kind="fractions")
    slow_max_time_s: float = _s(0.5, "recovery", "the cap of every attempt after the first search (and of a "
                                "search held to a rule side or the turning circle)", "s", 0, open_lo=True)
    escape_manoeuvre: bool = _s(True, "recovery", "where holding would leave the boat in a target's domain, the "
                                "way out before the ladder (decision 212)", kind="switch")
    escape_hold_s: float = _s(30.0, "recovery", "... judged held this long at its end", "s", 0.0, 600.0)
    escape_ramp_mps: float = _s(1.0, "recovery", "a way out of a target's domain must open up to it at this rate "
                                "after the escape window (0 = off; decision 213)", "m/s", 0.0, 100.0)

    def __post_init__(self):
        def bad(name, msg):
            raise ValueError(f"planner.{name}: {msg}")
        for f in fields(self):
            spec: Setting = f.metadata["setting"]
            v = getattr(self, f.name)
            if spec.kind == "switch":
                if not isinstance(v, bool):
                    bad(f.name, f"expected true or false, got {v!r}")
                continue
            if spec.kind == "fractions":
                if isinstance(v, (str, bytes)) or not isinstance(v, (tuple, list)):
                    bad(f.name, f"expected a list of fractions of cruise speed, got {v!r}")
                for x in v:
                    if isinstance(x, bool) or not isinstance(x, (int, float)) or spec.out_of_range(x):
                        bad(f.name, f"each fraction must be a number in {spec.range_text()}, got {x!r}")
                if list(v) != sorted(v, reverse=True) or len(set(v)) != len(v):
                    bad(f.name, f"fractions must be distinct and decreasing, got {list(v)}")
                object.__setattr__(self, f.name, tuple(float(x) for x in v))
                continue
            if v is None and spec.kind == "optional":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                bad(f.name, f"expected a finite number, got {v!r}")
            if spec.kind == "count":
                v = int(v)
            if spec.out_of_range(v):
                bad(f.name, f"must be in {spec.range_text()}{' ' + spec.unit if spec.unit else ''}, got {v!r}")

    @classmethod
    def from_dict(cls, data: dict, **overrides) -> "PlannerSettings":
        known = {f.name for f in fields(cls)}
        for name in sorted((set(data) | set(overrides)) & set(REMOVED)):
            raise ValueError(f"planner.{name}: removed - {REMOVED[name]}")
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"planner.{unknown[0]}: unknown setting (known: {', '.join(sorted(known))})")
        merged = {**data, **{k: v for k, v in overrides.items() if v is not None}}
        for f in fields(cls):     # a count written 700.0 (JSON, an override) is 700
            k = f.name
            if f.metadata["setting"].kind == "count" and isinstance(merged.get(k), float) and merged[k].is_integer():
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
