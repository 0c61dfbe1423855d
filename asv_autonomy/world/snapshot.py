"""The immutable world snapshot that flows from ingest to the planner.

Everything the pure core needs is in here; nothing in the core reads a clock.
``stamp_s`` is the plan clock (seconds): the scenario's t=0 offline, the node's
monotonic clock online.  Targets carry their own stamps and are predicted from
them, so a snapshot may mix fresh and slightly older tracks honestly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from asv_autonomy.geo import Datum
from asv_autonomy.world.chart import Chart
from asv_autonomy.world.tracks import TargetState


@dataclass(frozen=True)
class OwnShipLimits:
    cruise_speed_mps: float = 2.0
    max_speed_mps: float = 3.0
    max_accel_mps2: float = 0.5
    max_jerk_mps3: float = 0.5
    max_lateral_accel_mps2: float = 0.4
    safety_radius_m: float = 5.0      # own ship domain vs targets (added to the target's hull radius)
    land_clearance_m: float = 2.0     # minimum distance to land / non-navigable water
    draught_m: float = 0.5
    length_m: float = 2.0
    beam_m: float = 1.0
    # The tightest circle the boat sails at low speed (ArduPilot Rover's TURN_RADIUS): a
    # rudder-steered hull loses authority as it slows, so below some speed the circle stops
    # shrinking.  Paths whose first corners are tighter are re-drawn on this circle
    # (planning.pipeline.with_heading_lead_in); at speed v the circle is v^2 /
    # max_lateral_accel_mps2 where that is larger.  The simulator's hull sails 3.3 m.
    min_turn_radius_m: float = 3.5


@dataclass(frozen=True)
class OwnShipState:
    east_m: float
    north_m: float
    heading_rad: float = 0.0
    speed_mps: float = 0.0
    course_rad: float | None = None   # over ground; None -> heading
    stamp_s: float = 0.0

    @property
    def velocity_mps(self) -> tuple[float, float]:
        c = self.heading_rad if self.course_rad is None else self.course_rad
        return self.speed_mps * math.sin(c), self.speed_mps * math.cos(c)


@dataclass(frozen=True)
class Goal:
    east_m: float
    north_m: float
    radius_m: float = 3.0


@dataclass(frozen=True, eq=False)
class WorldSnapshot:
    stamp_s: float
    datum: Datum
    chart: Chart
    limits: OwnShipLimits
    ownship: OwnShipState
    goal: Goal
    targets: tuple[TargetState, ...] = field(default=())
    # The path the vessel is following (the last validated plan's waypoints), or None.  The
    # planner keeps to it unless a new path is clearly cheaper (settings.path_hysteresis):
    # without it, two near-equal ways round a target (ahead / astern) can swap at every
    # replan and the boat, unable to follow either, ends up between them.
    reference_path_enu_m: object = None
    # ... and the fraction of cruise speed it was planned at (the planner's speed ladder): while
    # the boat is slowed for traffic, the cruise-speed try gets only the short budget of a
    # slower try, so the answer still comes in time.
    reference_speed_fraction: float = 1.0
    # ... and the side it passes each target on (planning.passing.PassingSide, with the target's
    # motion then): the planner keeps to those sides while any path on them is valid.
    reference_sides: tuple = ()
    # ... and, if it was planned with the boat stopped, the point its lead-in runs to along the
    # heading (Plan.extra "standstill_lead_enu_m"): a new plan keeps that point while the boat is
    # on its way to it, rather than draw it again ahead of a boat that crawls toward it.
    reference_lead_enu_m: object = None
    # ... and whether the boat is holding to give way (planning.give_way): a plan must then pass
    # traffic by a wider margin to be followed.
    giving_way: bool = False

    def with_targets(self, targets) -> "WorldSnapshot":
        return replace(self, targets=tuple(targets))

    def with_ownship(self, ownship: OwnShipState, stamp_s: float | None = None) -> "WorldSnapshot":
        return replace(self, ownship=ownship, stamp_s=ownship.stamp_s if stamp_s is None else stamp_s)

    def with_goal(self, goal: Goal) -> "WorldSnapshot":
        return replace(self, goal=goal)
