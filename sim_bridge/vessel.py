"""3-DOF surface-vessel model (surge, sway, yaw) and the autopilot's guidance law.

Pure numerics, stepped with an explicit dt; no clock.  Frame: local ENU metres,
heading_rad from north clockwise, so the bow points along (sin psi, cos psi) and
starboard along (cos psi, -sin psi).

The model is deliberately simple but honest about the limits that matter to a
planner: surge speed is rate limited (accel/decel), the yaw rate follows the
commanded rate with a first-order lag and saturates (less rudder authority at low
speed), turning induces a little sway (drift angle), and an optional current and
wind push the hull over ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class VesselParams:
    max_speed_mps: float = 5.0
    max_accel_mps2: float = 0.8
    max_decel_mps2: float = 1.2
    max_turn_rate_rad_s: float = math.radians(40.0)
    yaw_time_constant_s: float = 0.6
    heading_gain_1ps: float = 1.5          # commanded yaw rate per radian of heading error
    sway_time_constant_s: float = 1.5
    sway_coupling: float = 0.05            # sway induced per (surge * yaw rate)
    full_authority_speed_mps: float = 1.0  # below this the rudder is less effective
    current_east_mps: float = 0.0
    current_north_mps: float = 0.0
    wind_drift_east_mps: float = 0.0       # leeway from wind, already as a drift velocity
    wind_drift_north_mps: float = 0.0


@dataclass(frozen=True)
class VesselState:
    east_m: float = 0.0
    north_m: float = 0.0
    heading_rad: float = 0.0
    surge_mps: float = 0.0
    sway_mps: float = 0.0
    yaw_rate_rad_s: float = 0.0

    def ground_velocity(self, p: VesselParams) -> tuple[float, float]:
        s, c = math.sin(self.heading_rad), math.cos(self.heading_rad)
        ve = self.surge_mps * s + self.sway_mps * c + p.current_east_mps + p.wind_drift_east_mps
        vn = self.surge_mps * c - self.sway_mps * s + p.current_north_mps + p.wind_drift_north_mps
        return ve, vn

    def speed_over_ground(self, p: VesselParams) -> float:
        return math.hypot(*self.ground_velocity(p))

    def course_over_ground(self, p: VesselParams) -> float:
        ve, vn = self.ground_velocity(p)
        if math.hypot(ve, vn) < 1e-6:
            return self.heading_rad % (2 * math.pi)
        return math.atan2(ve, vn) % (2 * math.pi)


def step(state: VesselState, p: VesselParams, speed_cmd_mps: float, heading_cmd_rad: float | None,
         dt_s: float) -> VesselState:
    """Advance by dt.  ``heading_cmd_rad`` None means rudder amidships (no turn command)."""
    u_cmd = min(max(speed_cmd_mps, 0.0), p.max_speed_mps)
    du = u_cmd - state.surge_mps
    du = min(du, p.max_accel_mps2 * dt_s) if du > 0 else max(du, -p.max_decel_mps2 * dt_s)
    u = state.surge_mps + du
    authority = min(1.0, max(0.25, abs(u) / p.full_authority_speed_mps))
    r_max = p.max_turn_rate_rad_s * authority
    if heading_cmd_rad is None:
        r_cmd = 0.0
    else:
        r_cmd = max(-r_max, min(r_max, p.heading_gain_1ps * wrap_pi(heading_cmd_rad - state.heading_rad)))
    r = state.yaw_rate_rad_s + (r_cmd - state.yaw_rate_rad_s) * min(1.0, dt_s / p.yaw_time_constant_s)
    v = state.sway_mps + (-state.sway_mps / p.sway_time_constant_s - p.sway_coupling * u * r) * dt_s
    psi = (state.heading_rad + r * dt_s) % (2.0 * math.pi)
    mid = replace(state, heading_rad=psi, surge_mps=u, sway_mps=v, yaw_rate_rad_s=r)
    ve, vn = mid.ground_velocity(p)
    return replace(mid, east_m=state.east_m + ve * dt_s, north_m=state.north_m + vn * dt_s)


# --------------------------------------------------------------------------- guidance
@dataclass(frozen=True)
class GuidanceParams:
    lookahead_min_m: float = 3.0
    lookahead_time_s: float = 1.5          # look-ahead grows with speed (L1-like)
    turn_slowdown_min: float = 0.45        # fraction of WP_SPEED kept in a 90+ degree turn
    turn_slowdown_dist_m: float = 8.0      # start slowing this far before a turning waypoint
    hold_radius_m: float = 1.0             # HOLD/LOITER: correct position beyond this
    hold_speed_mps: float = 0.6


def lookahead_heading(e: float, n: float, prev: tuple[float, float], target: tuple[float, float],
                      lookahead_m: float) -> tuple[float, float, float]:
    """(heading to the look-ahead point, along-track distance left to the target,
    cross-track error) for the leg prev -> target."""
    ax, ay = prev
    bx, by = target
    dx, dy = bx - ax, by - ay
    L = math.hypot(dx, dy)
    if L < 1e-6:
        return math.atan2(bx - e, by - n) % (2 * math.pi), math.hypot(bx - e, by - n), 0.0
    ux, uy = dx / L, dy / L
    s = (e - ax) * ux + (n - ay) * uy
    xtrack = (e - ax) * uy - (n - ay) * ux
    s_aim = min(L, max(0.0, s) + lookahead_m)
    px, py = ax + ux * s_aim, ay + uy * s_aim
    if math.hypot(px - e, py - n) < 1e-6:
        px, py = bx, by
    return math.atan2(px - e, py - n) % (2 * math.pi), L - s, xtrack


def turn_speed_factor(prev: tuple[float, float], target: tuple[float, float], nxt: tuple[float, float] | None,
                      gp: GuidanceParams) -> float:
    """Fraction of the cruise speed to keep at a waypoint given the turn there."""
    if nxt is None:
        return gp.turn_slowdown_min
    a = math.atan2(target[0] - prev[0], target[1] - prev[1])
    b = math.atan2(nxt[0] - target[0], nxt[1] - target[1])
    turn = abs(wrap_pi(b - a))
    return max(gp.turn_slowdown_min, 1.0 - (1.0 - gp.turn_slowdown_min) * min(1.0, turn / (math.pi / 2)))
