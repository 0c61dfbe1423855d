"""An independent safety check of a timed trajectory: land clearance, and every target's domain at
the time the boat passes.

It stands apart from the planner on purpose: its own small code over the world model and the
plan's types, no planner kernels, no planner settings, so a fault in a planning rule is not
passed by the check that decides whether the plan may be followed.  The replanner, the MAVLink
commander's leg guard and the monitor all use it.

What may be relaxed is said by :class:`Relaxations`, which the node's policy grants a plan
(:mod:`asv_autonomy.safety.policy`), never read from the plan's own diagnostics.
"""

from asv_autonomy.safety.check import Relaxations, Verdict, check_trajectory, densify_track

__all__ = ["Relaxations", "Verdict", "check_trajectory", "densify_track"]
