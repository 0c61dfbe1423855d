"""The MAVLink 2 dialect used everywhere in the project (ArduPilot's), and the
small tables of names we surface in logs and status.

Importing the v20 dialect module directly gives MAVLink 2 framing regardless of
the ``MAVLINK20`` environment variable that ``mavutil`` consults.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

# ArduPilot Rover custom modes (HEARTBEAT.custom_mode when base_mode has CUSTOM_MODE_ENABLED).
ROVER_MODES: dict[str, int] = {"MANUAL": 0, "ACRO": 1, "STEERING": 3, "HOLD": 4, "LOITER": 5,
                               "FOLLOW": 6, "SIMPLE": 7, "DOCK": 8, "CIRCLE": 9, "AUTO": 10,
                               "RTL": 11, "SMART_RTL": 12, "GUIDED": 15, "INITIALISING": 16}
ROVER_MODE_NAMES: dict[int, str] = {v: k for k, v in ROVER_MODES.items()}

# MISSION_CURRENT.mission_state
MISSION_STATE_NAMES = {0: "UNKNOWN", 1: "NO_MISSION", 2: "NOT_STARTED", 3: "ACTIVE", 4: "PAUSED", 5: "COMPLETE"}

# Our own identity on the link: an onboard (companion) computer.
OWN_COMPONENT_ID = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER


def enum_name(enum: str, value: int) -> str:
    """Name of an enum value, e.g. ``enum_name('MAV_MISSION_RESULT', 1) == 'MAV_MISSION_ERROR'``."""
    entry = mavlink2.enums.get(enum, {}).get(int(value))
    return entry.name if entry is not None else f"{enum}({int(value)})"


def mission_result_name(value: int) -> str:
    return enum_name("MAV_MISSION_RESULT", value)


def command_result_name(value: int) -> str:
    return enum_name("MAV_RESULT", value)


def vehicle_motion(gp, hud=None, att=None) -> tuple[float | None, float, float | None]:
    """(heading_deg or None, speed_mps, course_deg or None) of a GLOBAL_POSITION_INT, with VFR_HUD's
    ground speed where it is a finite, non-negative number and ATTITUDE's yaw where ``hdg`` is
    unknown (65535); the
    course over ground only above 0.2 m/s.  Degrees in [0, 360), from north clockwise."""
    vn, ve = gp.vx * 0.01, gp.vy * 0.01
    speed = math.hypot(ve, vn)
    if hud is not None and math.isfinite(hud.groundspeed) and hud.groundspeed >= 0:
        speed = float(hud.groundspeed)
    if gp.hdg != 65535:
        heading = (gp.hdg * 0.01) % 360.0
    else:
        heading = math.degrees(att.yaw) % 360.0 if att is not None else None
    course = math.degrees(math.atan2(ve, vn)) % 360.0 if math.hypot(ve, vn) > 0.2 else None
    return heading, speed, course


def mode_name(custom_mode: int) -> str:
    return ROVER_MODE_NAMES.get(int(custom_mode), f"MODE({int(custom_mode)})")
