"""Compatibility: the names node.replanner (Termination) and mavlink.mission (escape_mask) import
from here.  The planner itself is planning.core (tree, problem, ...) and planning.rules; import from
there.  To go once those two callers import from planning.core.tree and planning.rules.escape."""

from asv_autonomy.planning.core.tree import Termination  # noqa: F401
from asv_autonomy.planning.rules.escape import escape_mask  # noqa: F401
