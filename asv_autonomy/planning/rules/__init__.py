"""The planner's rules beyond the paper's RA-RRT*, each a unit of its own: its settings, the Cfg
fields it contributes at problem set-up (and, where it must act in the inner loop, the compiled
check the core calls), its name in ``Plan.fallbacks`` and whether it may be relaxed.

Relaxed by the strategy (:mod:`asv_autonomy.planning.strategy`), in this order, when a search
under them finds nothing:

* :mod:`.passing_sides`   - the side a followed plan (or the rules of the road) passes a target on; ``side_released``
* :mod:`.start_cone`      - under way, the first leg within the cone round the course (only under the escape rule); ``start_cone_released``
* :mod:`.turning_circle`  - under way, corners near the start the boat can round; ``turning_circle_released``

Never relaxed:

* :mod:`.escape`            - a start inside a target's swept domain may leave it (and the escape ramp)
* :mod:`.start_turn_lag`    - a stopped boat's branches scheduled as late as it comes round
* :mod:`.manoeuvre_growth`  - a turning target's domain grows with the prediction time
* :mod:`.followed_path`     - the plan being followed is kept unless clearly beaten
* :mod:`.slow_start`        - a plan that must turn first is timed (and sent) slow over its first metres

A recovery of its own, tried by the strategy when no path to the goal is valid:

* :mod:`.escape_manoeuvre`  - the way out when holding would leave the boat in a target's domain; ``escape``
"""

from __future__ import annotations

# (module name, in the order the rules are listed above)
RULE_MODULES = ("passing_sides", "start_cone", "turning_circle", "escape", "start_turn_lag", "manoeuvre_growth",
                "followed_path", "slow_start", "escape_manoeuvre")


def all_rules() -> tuple:
    """Each rule's :class:`Rule` record, in RULE_MODULES order (imports the rules' kernels)."""
    import importlib
    return tuple(importlib.import_module(f"{__name__}.{m}").RULE for m in RULE_MODULES)
