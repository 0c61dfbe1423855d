"""Following a timed plan in GUIDED mode: heading and speed setpoints from the validated trajectory.

ArduPilot Rover restarts a waypoint leg from its stopping point whenever the destination changes
before it is reached (``AR_WPNav::set_desired_location``), so a mission replaced at every replan
makes the boat stop and go (interfaces/mavlink.md, "Why GUIDED").  In GUIDED, a
SET_POSITION_TARGET_GLOBAL_INT carrying only a velocity becomes a heading and speed target
(``ModeGuided::set_desired_heading_and_speed``), held until the next one or for 3 s, after which
the boat stops by itself.  So the node steers the boat along the plan it validated, 5-10 times a
(simulated) second:

* **where**: pure pursuit on the validated curve - aim at the point ``lookahead`` metres ahead of
  the boat's projection (at least ``lookahead_min_m``, growing with speed);
* **when**: the plan's speed where the schedule has the boat now, plus ``lag_gain_1ps`` per metre
  the boat is behind (minus, ahead), never faster than ``1 + catch_up_fraction`` times the top
  speed the plan sails over the stretch ahead, never backwards;
* **progress**: the boat's arc position, how far it is behind the schedule (metres and seconds)
  and off the curve - what the node watches to tell whether the boat does what it was told.

Pure: a :class:`PathFollower` holds one trajectory and the boat's last arc position (so a path
that comes back near itself is not matched on its other pass); no clock, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from asv_autonomy.geo import cumulative_length_m, nearest_segment
from asv_autonomy.planning.types import Trajectory


@dataclass(frozen=True)
class FollowerSettings:
    lookahead_min_m: float = 3.0        # pure pursuit aim point at least this far ahead
    lookahead_time_s: float = 1.5       # ... and this many seconds at the boat's speed
    lag_gain_1ps: float = 0.3           # extra speed (m/s) per metre behind the schedule
    catch_up_fraction: float = 0.25     # may exceed the plan's top speed ahead by this fraction
    ahead_window_m: float = 10.0        # "the stretch ahead" for that top speed, at least
    search_window_m: float = 30.0       # the boat's projection is looked for this far around its last one
    end_tolerance_m: float = 0.5        # within this of the end, the plan is done


@dataclass(frozen=True)
class Setpoint:
    heading_rad: float                  # from north, clockwise
    speed_mps: float                    # >= 0
    arc_m: float                        # the boat's projection on the plan's curve
    schedule_arc_m: float               # where the schedule has the boat now
    lag_m: float                        # schedule_arc_m - arc_m (negative: ahead)
    lag_s: float                        # now - the time the plan passes arc_m (negative: early)
    xtrack_m: float                     # distance of the boat from the curve
    done: bool                          # the boat is at the plan's end (and the plan ends at rest)


class PathFollower:
    """Setpoints along one timed trajectory (see the module docstring)."""

    def __init__(self, trajectory: Trajectory, settings: FollowerSettings = FollowerSettings()):
        if len(trajectory) < 2:
            raise ValueError("a trajectory to follow needs at least two samples")
        self.settings = settings
        self.t_s = np.asarray(trajectory.t_s, dtype=float)
        self.poly = np.column_stack([trajectory.east_m, trajectory.north_m]).astype(float)
        self.cum_m = cumulative_length_m(self.poly)
        self.speed_mps = np.asarray(trajectory.speed_mps, dtype=float)
        self.heading_rad = np.asarray(trajectory.heading_rad, dtype=float)
        self.length_m = float(self.cum_m[-1])
        self._arc_m: float | None = None

    # ------------------------------------------------------------------ geometry on the curve
    def point_at(self, arc_m: float) -> tuple[float, float]:
        a = min(max(arc_m, 0.0), self.length_m)
        return float(np.interp(a, self.cum_m, self.poly[:, 0])), float(np.interp(a, self.cum_m, self.poly[:, 1]))

    def schedule_arc_m(self, now_s: float) -> float:
        """Where the plan has the boat at ``now_s`` (arc length)."""
        return float(np.interp(now_s, self.t_s, self.cum_m))

    def time_at_arc_s(self, arc_m: float) -> float:
        """When the plan first passes ``arc_m`` (a stop on the way counts from its start)."""
        j = int(np.clip(np.searchsorted(self.cum_m, arc_m, side="left"), 1, len(self.cum_m) - 1))
        ds = self.cum_m[j] - self.cum_m[j - 1]
        f = 0.0 if ds <= 1e-9 else float(np.clip((arc_m - self.cum_m[j - 1]) / ds, 0.0, 1.0))
        return float(self.t_s[j - 1] + f * (self.t_s[j] - self.t_s[j - 1]))

    def project(self, east_m: float, north_m: float, now_s: float) -> tuple[float, float]:
        """(arc length of the boat's projection, its distance from the curve), searched around the
        last projection (or, first, around where the schedule has the boat)."""
        w = self.settings.search_window_m
        centre = self._arc_m if self._arc_m is not None else self.schedule_arc_m(now_s)
        lo = int(np.clip(np.searchsorted(self.cum_m, centre - w, side="right") - 1, 0, len(self.cum_m) - 2))
        hi = int(np.clip(np.searchsorted(self.cum_m, centre + w, side="left"), lo + 1, len(self.cum_m) - 1))
        near = nearest_segment(self.poly, east_m, north_m, segments=range(lo, hi))
        i, f, d = near
        arc = float(self.cum_m[i] + f * (self.cum_m[i + 1] - self.cum_m[i]))
        return arc, d

    # ------------------------------------------------------------------ the setpoint
    def step(self, east_m: float, north_m: float, speed_mps: float, now_s: float) -> Setpoint:
        """The heading and speed to command now for a boat at (east_m, north_m) going ``speed_mps``."""
        s = self.settings
        arc, xtrack = self.project(east_m, north_m, now_s)
        self._arc_m = arc
        sched = self.schedule_arc_m(now_s)
        lag_m = sched - arc
        lag_s = float(now_s - self.time_at_arc_s(arc))
        remaining = self.length_m - arc
        ends_at_rest = float(self.speed_mps[-1]) < 0.05
        done = remaining <= s.end_tolerance_m and ends_at_rest
        # where: pure pursuit on the curve
        look = max(s.lookahead_min_m, s.lookahead_time_s * max(speed_mps, 0.0))
        if remaining > s.end_tolerance_m:
            ae, an = self.point_at(arc + look)
            heading = math.atan2(ae - east_m, an - north_m) % (2.0 * math.pi)
            if math.hypot(ae - east_m, an - north_m) < 1e-6:
                heading = float(self.heading_rad[-1]) % (2.0 * math.pi)
        else:
            heading = float(self.heading_rad[-1]) % (2.0 * math.pi)
        # when: the schedule's speed, corrected by the lag
        if done:
            speed = 0.0
        else:
            v_sched = float(np.interp(now_s, self.t_s, self.speed_mps))
            ahead = (self.cum_m >= arc - 1e-6) & (self.cum_m <= arc + max(s.ahead_window_m, 3.0 * v_sched))
            top = float(np.max(self.speed_mps[ahead])) if np.any(ahead) else v_sched
            speed = v_sched + s.lag_gain_1ps * lag_m
            speed = min(max(speed, 0.0), (1.0 + s.catch_up_fraction) * max(top, v_sched))
            if ends_at_rest:
                # arrive at rest: no faster than braking at the plan's own final deceleration allows
                speed = min(speed, math.sqrt(2.0 * _final_decel_mps2(self) * max(remaining, 0.0)) + 0.2)
        return Setpoint(heading, float(speed), arc, sched, float(lag_m), lag_s, float(xtrack), bool(done))


def _final_decel_mps2(f: PathFollower) -> float:
    """The mean deceleration of the plan's final braking (its last stretch of falling speed),
    at least 0.2 m/s^2."""
    v, t = f.speed_mps, f.t_s
    k = len(v) - 1
    while k > 0 and v[k - 1] >= v[k]:
        k -= 1
    if k >= len(v) - 1 or t[-1] - t[k] <= 1e-6:
        return 0.5
    return max(0.2, float(v[k] - v[-1]) / float(t[-1] - t[k]))
