"""The start cone: under way the first leg leaves within ``planner.max_start_turn_deg`` of the
own ship's course - a boat cannot turn on the spot (docs/decisions/208-start-cone.md).

Not applied at standstill (``ProblemDefinition.start_course_rad`` is None) or in exact checks.
Relaxed - together with the turning circle - only where the start is under the escape rule
(a target's swept domain holds it: any way out beats holding in the target's way).
"""

from __future__ import annotations

import math

from numba import njit

from asv_autonomy.planning.rules.base import Rule

NO_CONE = -2.0      # Cfg.start_cone_cos below -1: no limit

RULE = Rule("start_cone", settings=("max_start_turn_deg",),
            # an edge leaving the start must head within acos(start_cone_cos) of Cfg.start_dir
            cfg_fields=(("start_cone_cos", "float", NO_CONE),),
            fallback="start_cone_released", relaxable=True, record="208-start-cone")


def configure(problem, settings, exact: bool) -> dict:
    if exact or problem.start_course_rad is None or not settings.max_start_turn_deg < 180.0:
        return {}
    return {"start_cone_cos": math.cos(math.radians(settings.max_start_turn_deg))}


def active(cfg) -> bool:
    return cfg.start_cone_cos >= -1.0


def may_relax(prep) -> bool:
    """Only inside a target's swept domain: a way out that starts with a turn the boat cannot make
    on the spot beats holding in the target's way (the lead-in is still tried)."""
    return active(prep.cfg) and bool(prep.escaping.any())


def relaxed() -> dict:
    """Cfg fields without the cone - and without the turning circle near the start, which a way
    out of a target's domain does not wait for either (the lead-in still tries the circle)."""
    return {"start_cone_cos": NO_CONE, "corner_radius_m": 0.0}


RELEASES = ("start_cone_released", "turning_circle_released")


@njit(cache=True, inline="always")
def outside_cone(cfg, e0, n0, e1, n1, length):
    """Does the edge from the start (e0, n0) head further off the start direction than the cone allows?"""
    return (cfg.start_cone_cos >= -1.0 and length > 1e-9
            and (e1 - e0) * cfg.start_dir_east + (n1 - n0) * cfg.start_dir_north < cfg.start_cone_cos * length)
