"""The compiled kernels' parameters: one flat, typed tuple (numba compiles a kernel once per
typing of its arguments), composed of the core's fields and those each rule contributes
(``Rule.cfg_fields``).  Every rule field's default leaves the rule out: exact checks, a boat at
standstill, a rule switched off all run on the defaults.  :func:`asv_autonomy.planning.setup.make_cfg`
fills it at problem set-up."""

from __future__ import annotations

import collections

import numpy as np

from asv_autonomy.planning.rules import escape, followed_path, manoeuvre_growth, passing_sides, start_cone, \
    start_turn_lag, turning_circle

# (name, kind, doc) of the core's fields: the paper's RA-RRT* on its problem
CORE_FIELDS = (
    ("alpha", "float", "J = alpha*D + (1-alpha)*beta*B"),
    ("beta", "float", ""),
    ("step_m", "float", "steer: longest new edge"),
    ("goal_bias", "float", "probability of sampling the goal point"),
    ("gamma_m", "float", "RRT* radius constant"),
    ("max_radius_m", "float", "cap on the RRT* neighbourhood radius"),
    ("edge_step_m", "float", "hard-validity sampling step along edges"),
    ("risk_step_m", "float", "risk integration step along edges (midpoint rule)"),
    ("hard_risk_limit", "float", "<= 0: none"),
    ("land_clearance_m", "float", "required clearance incl. lookup margin (+ the planning margin)"),
    ("speed_mps", "float", "own speed used in the risk evidence (DCPA along the edge)"),
    ("t0_s", "float", "schedule: arrival at distance-to-come d is t0_s + d / schedule_speed_mps"),
    ("east_min_m", "float", ""), ("east_max_m", "float", ""), ("north_min_m", "float", ""), ("north_max_m", "float", ""),
    ("goal_east_m", "float", ""), ("goal_north_m", "float", ""), ("goal_radius_m", "float", ""),
    ("start_east_m", "float", ""), ("start_north_m", "float", ""),
    ("start_clearance_m", "float", "clearance at the start (the land escape ramp), 1e9 when the start is clear"),
    ("time_dependent", "bool", "targets present: edge risk depends on arrival time"),
    ("time_margin_s", "float", "target domains are swept over +-this around the predicted time"),
    ("schedule_speed_mps", "float", "mean speed of the schedule (cruise, or fitted to a timed trajectory)"),
    ("sw_east_min_m", "float", "sampling-weight raster origin / resolution"),
    ("sw_north_min_m", "float", ""), ("sw_resolution_m", "float", ""),
)
# ... with defaults: the planning margin round targets (0 in exact checks) and the start
# direction the start cone and the start-turn lag measure from
CORE_DEFAULTS = (("target_margin_m", "float", 0.0), ("start_dir_east", "float", 0.0),
                 ("start_dir_north", "float", 0.0))
RULE_FIELDS = tuple(f for rule in (passing_sides, start_cone, turning_circle, escape, start_turn_lag,
                                   manoeuvre_growth, followed_path)
                    for f in rule.RULE.cfg_fields)

_DEFAULTED = CORE_DEFAULTS + RULE_FIELDS
Cfg = collections.namedtuple("Cfg", [f[0] for f in CORE_FIELDS + _DEFAULTED], defaults=[f[2] for f in _DEFAULTED],
                             module=__name__)
Cfg.__doc__ = "Compiled-kernel parameters (core.cfg): the core's fields, then those the rules contribute."

_CASTS = {"float": float, "bool": bool, "array": lambda v: np.ascontiguousarray(v, dtype=np.float64)}
_CFG_CASTS = tuple(_CASTS[f[1]] for f in CORE_FIELDS + _DEFAULTED)
assert len(set(Cfg._fields)) == len(Cfg._fields), "two units declare the same Cfg field"


def typed_cfg(cfg: Cfg) -> Cfg:
    """``cfg`` with every field of its declared type: floats as float, flags as bool, arrays as
    C-contiguous float64.  numba compiles a kernel once per typing of its arguments, so one int
    where a float is declared (integer chart bounds, a setting written ``1`` in a TOML file) had
    every kernel that takes a Cfg compiled again - seconds to minutes inside a planning call
    with a deadline.  The values are unchanged."""
    return Cfg(*(cast(v) for cast, v in zip(_CFG_CASTS, cfg)))
