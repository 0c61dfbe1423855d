"""Plain data that leaves the planner: the timed trajectory and the validated Plan."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from asv_autonomy.geo import Datum

# The names of the rules a plan may be found only by relaxing (Plan.relaxations), in the order the
# planner relaxes them: a kept or rules-of-the-road passing side (planning.rules.passing_sides), the
# start cone (rules.start_cone), the turning circle near the start (rules.turning_circle); escape:
# no path to the goal at all - the escape manoeuvre, a turn away that ends short of the goal, at
# rest (rules.escape_manoeuvre).  Each rule declares its own (Rule.fallback); they are the values
# of the plan message's "fallbacks".  (Here, not collected from the rules: the wire imports this
# light module.)
FALLBACKS = ("side_released", "start_cone_released", "turning_circle_released", "escape")


class PlanningError(RuntimeError):
    """No validated plan can be produced.  ``code`` is machine-readable:

    start_invalid, start_out_of_bounds, goal_on_land, goal_out_of_bounds,
    goal_unreachable, no_solution, smoothing_failed, timing_failed, bad_input.
    """

    def __init__(self, code: str, message: str):
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Samples of the timed path.  ``t_s`` is on the plan clock (snapshot stamp + offset).

    heading_rad is from north, clockwise; curvature_1pm is signed (positive = turning
    to starboard/clockwise).
    """

    t_s: np.ndarray
    east_m: np.ndarray
    north_m: np.ndarray
    heading_rad: np.ndarray
    speed_mps: np.ndarray
    curvature_1pm: np.ndarray
    arc_length_m: np.ndarray

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self) else 0.0

    def wgs84(self, datum: Datum) -> tuple[np.ndarray, np.ndarray]:
        return datum.to_wgs84(self.east_m, self.north_m)


@dataclass(frozen=True, eq=False)
class Plan:
    plan_id: str
    snapshot_stamp_s: float
    alpha: float
    beta: float
    waypoints_enu_m: np.ndarray        # (K, 2) raw RA-RRT* path, start .. goal
    smoothed_enu_m: np.ndarray         # (M, 2) the validated curve that was timed
    trajectory: Trajectory
    length_m: float                    # D(p*) of the smoothed path
    risk_integral: float               # B(p*): integral of hazard h over arc length (m)
    cost: float                        # J = alpha*D + (1-alpha)*beta*B
    hazard_mean: float                 # mean of h along the smoothed path
    hazard_max: float
    p_collision_max: float
    p_grounding_max: float
    min_clearance_land_m: float
    min_distance_target_m: float       # closest predicted approach to any target's hull centre
    planning_time_s: float
    iterations: int
    tree_size: int
    smoothing: str                     # "bspline", "bspline-relaxed", or "polyline"
    raw_length_m: float = float("nan")
    raw_cost: float = float("nan")
    hazard_along: np.ndarray | None = None      # h at each smoothed sample
    tree_edges_enu_m: np.ndarray | None = None  # (E, 2, 2) for plots/monitors, optional
    # the rules this plan was found only by relaxing (names of FALLBACKS, in that order)
    relaxations: tuple[str, ...] = ()
    # free-form diagnostics and the rule state the node and the mission read (passing sides, the
    # escape window, the slow start, the standstill lead point, the speed fraction)
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        r = tuple(self.relaxations)
        if any(k not in FALLBACKS for k in r) or r != tuple(k for k in FALLBACKS if k in r):
            raise ValueError(f"Plan.relaxations: names of {FALLBACKS} in that order, got {r!r}")
        object.__setattr__(self, "relaxations", r)

    @property
    def fallbacks(self) -> tuple[str, ...]:
        """The rules this plan was found only by relaxing (:data:`FALLBACKS`, in that order)."""
        return self.relaxations

    @property
    def speed_fraction(self) -> float:
        """Fraction of cruise speed the plan was made for (< 1: slowed for traffic, the speed ladder)."""
        return float((self.extra or {}).get("speed_fraction", 1.0))
