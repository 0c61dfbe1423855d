"""Plain data that leaves the planner: the timed trajectory and the validated Plan."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from asv_autonomy.geo import Datum

# Plan.extra flags saying a plan was found only by relaxing a rule, in the order the planner tries
# them: a kept or rules-of-the-road passing side, the start cone, the turning circle near the start;
# escape: no path to the goal at all - the escape manoeuvre, a turn away that ends short of the
# goal, at rest (planner.escape_manoeuvre).  The names are the Plan.extra keys and the values of
# the plan message's "fallbacks".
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
    extra: dict = field(default_factory=dict)

    @property
    def fallbacks(self) -> tuple[str, ...]:
        """The rules this plan was found only by relaxing (:data:`FALLBACKS`, in that order)."""
        extra = self.extra or {}
        return tuple(k for k in FALLBACKS if extra.get(k))

    @property
    def speed_fraction(self) -> float:
        """Fraction of cruise speed the plan was made for (< 1: slowed for traffic, the speed ladder)."""
        return float((self.extra or {}).get("speed_fraction", 1.0))
