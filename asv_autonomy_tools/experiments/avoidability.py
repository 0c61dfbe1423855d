"""Could the boat still have kept its safety domain?  An oracle for failing runs.

From the own ship's state at a moment of a recorded run, each of a grid of constant commands
(a speed and a heading, held from then on) is sailed in the simulator's own vessel model
(``sim_bridge.vessel``, the hull ``sim_bridge.runner.vessel_params_for`` gives the scenario)
against the targets' *true* routes (``sim_bridge.traffic``, as the simulator moves them), and
scored as the campaign scores a run: the least distance from the own centre to a target's hull
circle (bench safety's ``min_domain_m``), and whether it grounds.

It knows what no planner can - where every target really goes - so "no command keeps the
domain" means the encounter could not be saved from that moment by anything, while "some
command keeps it" bounds how late a planner may be, not that one must have found it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# The command grid: speeds (m/s) and headings (deg, true) held from the moment on.
SPEEDS_MPS = (0.0, 0.5, 1.0, 1.5, 2.0)
HEADING_STEP_DEG = 15
HORIZON_S = 40.0
# The simulator's own steps (sim_bridge.autopilot.AutopilotConfig.dt_s, SimOptions.traffic_dt_s).
VESSEL_DT_S = 0.05
TRAFFIC_DT_S = 0.1


@dataclass(frozen=True)
class Escape:
    speed_mps: float
    heading_deg: float
    domain_m: float         # least own-centre to target-hull-circle distance over the horizon
    grounded: bool


@dataclass(frozen=True)
class Avoidability:
    at_s: float
    safety_radius_m: float
    escapes: tuple[Escape, ...]

    @property
    def keeping(self) -> tuple[Escape, ...]:
        """The commands that keep the safety domain and stay afloat."""
        return tuple(x for x in self.escapes if not x.grounded and x.domain_m >= self.safety_radius_m)

    @property
    def best(self) -> Escape:
        afloat = [x for x in self.escapes if not x.grounded] or list(self.escapes)
        return max(afloat, key=lambda x: x.domain_m)

    @property
    def stop(self) -> Escape:
        return next(x for x in self.escapes if x.speed_mps == 0.0)

    def describe(self) -> str:
        b, s = self.best, self.stop
        return (f"from t={self.at_s:g} s, {len(self.keeping)} of {len(self.escapes)} constant commands (speed, heading) "
                f"keep the {self.safety_radius_m:g} m safety domain for {HORIZON_S:g} s against the targets' true "
                f"routes: best {b.domain_m:.1f} m at {b.speed_mps:g} m/s heading {b.heading_deg:g} deg; "
                f"stopping {s.domain_m:.1f} m" + (" (aground)" if s.grounded else ""))


def _traffic_at(scenario, at_s: float):
    from sim_bridge.traffic import TrafficModel
    model = TrafficModel.from_scenario(scenario)
    for _ in range(int(round(at_s / TRAFFIC_DT_S))):
        model.advance(TRAFFIC_DT_S)
    return model


def avoidability(scenario, own_east_m: float, own_north_m: float, heading_rad: float, speed_mps: float,
                 at_s: float, *, horizon_s: float = HORIZON_S, speeds_mps=SPEEDS_MPS,
                 heading_step_deg: int = HEADING_STEP_DEG) -> Avoidability:
    """Every command of the grid from the own ship's state at ``at_s`` simulated seconds (pure:
    the scenario's targets are moved from t = 0 as the simulator moves them)."""
    import copy

    from sim_bridge.runner import vessel_params_for
    from sim_bridge.vessel import VesselState, step

    if not all(math.isfinite(v) for v in (own_east_m, own_north_m, heading_rad, speed_mps, at_s)) or at_s < 0:
        raise ValueError("avoidability: the own ship's state and the time must be finite (time >= 0)")
    vp = vessel_params_for(scenario.limits)
    chart = scenario.chart
    start = VesselState(float(own_east_m), float(own_north_m), float(heading_rad) % (2 * math.pi),
                        max(float(speed_mps), 0.0), 0.0, 0.0)
    traffic0 = _traffic_at(scenario, at_s)
    per_traffic = max(1, int(round(TRAFFIC_DT_S / VESSEL_DT_S)))
    n_traffic = int(math.ceil(horizon_s / TRAFFIC_DT_S))
    out = []
    for v in speeds_mps:
        # stopped, the heading command does not matter: one "stop" (hold the heading)
        headings = [math.degrees(start.heading_rad)] if v == 0.0 else range(0, 360, int(heading_step_deg))
        for hd in headings:
            s, model = start, copy.deepcopy(traffic0)
            least, grounded = math.inf, False
            for _ in range(n_traffic):
                for _ in range(per_traffic):
                    s = step(s, vp, float(v), math.radians(float(hd)), VESSEL_DT_S)
                model.advance(TRAFFIC_DT_S)
                for tg in model.targets:
                    least = min(least, math.hypot(tg.east_m - s.east_m, tg.north_m - s.north_m) - tg.radius_m)
                if float(chart.clearance_at(s.east_m, s.north_m)) <= 0.0:
                    grounded = True
            out.append(Escape(float(v), float(hd), least, grounded))
    return Avoidability(float(at_s), float(scenario.limits.safety_radius_m), tuple(out))


def at_recorded_moment(point) -> Avoidability:
    """The oracle from a replayed moment (experiments.replay_plan.ReplayPoint): the own ship as
    the node knew it then (its last state message)."""
    o = point.snapshot.ownship
    return avoidability(point.scenario, o.east_m, o.north_m, o.heading_rad, o.speed_mps, point.at_s)
