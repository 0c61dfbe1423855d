"""Is the boat doing what it was told?  Progress against the followed plan's schedule.

A plan is validated against traffic on its *timed* trajectory: a boat seconds behind it is where
that validation no longer holds, and a boat that does not move at all - an autopilot that ignores
its commands, a mode someone else set, a fouled propeller - sits in the way of whatever the plan
was timed to pass.  So the node compares, at every step, where the boat is with where its plan
has it now:

* ``on_plan``: within ``behind_s`` of the schedule;
* ``behind``: later than that - the node re-plans from where the boat really is (trigger
  ``behind``), and the new plan is checked against the traffic from there;
* ``stalled``: over the last ``stall_s`` the plans followed asked for way (``moving_mps`` or
  more, within ``ahead_s``) but the boat made good less than ``stall_speed_mps`` on average: the
  vehicle is not following; the node raises an alarm and commands HOLD (re-planning cannot help a
  boat that does not answer), and tries again after ``retry_s``.  (Measured over a window, not
  per plan: a boat re-planned from rest every second is asked to start every second.)

Pure: the caller passes the plan, the own-ship state and the time.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from asv_autonomy.planning.schedule import schedule_position
from asv_autonomy.planning.types import Plan


@dataclass(frozen=True)
class ProgressSettings:
    behind_s: float = 3.0          # later than this on the schedule: re-plan from where the boat is
    stall_s: float = 8.0           # commanded way but no headway for this long: not following
    moving_mps: float = 0.5        # the plan asks for way at or above this speed ...
    ahead_s: float = 2.0           # ... within this long ...
    stall_speed_mps: float = 0.2   # ... and the boat makes good less than this
    retry_s: float = 20.0          # after a "not following" alarm, plan and command again after this


@dataclass(frozen=True)
class Progress:
    state: str                      # "on_plan", "behind", "stalled"
    lag_s: float                    # later (s) than the plan has the boat now (negative: early)
    xtrack_m: float                 # off the plan's path
    commanded_mps: float            # the plan's speed now
    stalled_s: float                # how long the boat has had no headway while commanded way

    def describe(self) -> str:
        if self.state == "stalled":
            return (f"the vehicle is not following its plan: no headway for {self.stalled_s:.0f} s while "
                    f"commanded {self.commanded_mps:.1f} m/s ({self.lag_s:.0f} s behind the schedule)")
        if self.state == "behind":
            return f"{self.lag_s:.1f} s behind the plan's schedule, {self.xtrack_m:.1f} m off its path"
        return "on the plan"

    def as_dict(self) -> dict:
        return {"state": self.state, "lag_s": round(self.lag_s, 2), "xtrack_m": round(self.xtrack_m, 2),
                "commanded_mps": round(self.commanded_mps, 2), "stalled_s": round(self.stalled_s, 2)}


class ProgressWatch:
    def __init__(self, settings: ProgressSettings = ProgressSettings()):
        self.settings = settings
        self._history: deque[tuple[float, float, float, float]] = deque()   # (t, east, north, asked m/s)

    def reset(self) -> None:
        """Forget a stall in the making (the node held on purpose, or a new goal)."""
        self._history.clear()

    def update(self, plan: Plan, east_m: float, north_m: float, now_s: float) -> Progress:
        s = self.settings
        tr = plan.trajectory
        if len(tr) < 2:
            self.reset()
            return Progress("on_plan", 0.0, 0.0, 0.0, 0.0)
        _, lag = schedule_position(tr, east_m, north_m, now_s)
        xtrack = float(np.min(np.hypot(tr.east_m - east_m, tr.north_m - north_m)))
        window = (tr.t_s >= now_s - 1e-9) & (tr.t_s <= now_s + s.ahead_s)
        asked = float(np.max(tr.speed_mps[window])) if np.any(window) else float(np.interp(now_s, tr.t_s, tr.speed_mps))
        h = self._history
        h.append((now_s, east_m, north_m, asked))
        while len(h) > 2 and h[1][0] <= now_s - s.stall_s:
            h.popleft()
        stalled = 0.0
        span = now_s - h[0][0]
        if span >= s.stall_s and min(x[3] for x in h) >= s.moving_mps:
            made_good = math.hypot(east_m - h[0][1], north_m - h[0][2]) / span
            if made_good < s.stall_speed_mps:
                stalled = span
        if stalled >= s.stall_s:
            state = "stalled"
        elif math.isfinite(lag) and lag > s.behind_s:
            state = "behind"
        else:
            state = "on_plan"
        return Progress(state, float(lag), xtrack, asked, stalled)
