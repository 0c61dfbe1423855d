"""Telemetry bridge: own-ship state from MAVLink telemetry to Zenoh.

Reads GLOBAL_POSITION_INT (position, velocity, heading), ATTITUDE (yaw, as a
fallback heading) and VFR_HUD (ground speed) from any autopilot -- our simulator
or ArduPilot SITL alike -- and publishes ``asv.ownship_state/v1`` on
``asv/@v1/{vessel_id}/ownship/state`` with the node's encoder.

Stamps: the autopilot's SYSTEM_TIME pairs its boot clock with UTC, so each
GLOBAL_POSITION_INT is stamped at the autopilot's time of measurement (which is
the simulated UTC in our simulator, GPS time on ArduPilot).  Without SYSTEM_TIME
the bridge falls back to its own ``utc_clock``.  No position (lat = lon = 0, the
autopilot has no fix yet) is not published.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Callable

from asv_autonomy.geo import Datum
from asv_autonomy.mavlink.dialect import vehicle_motion
from asv_autonomy.mavlink.link import MavlinkLink
from asv_autonomy.interfaces import keys, wire

log = logging.getLogger(__name__)

# What the bridge asks the autopilot to stream (Hz of the autopilot's clock).
BRIDGE_RATES_HZ = {"GLOBAL_POSITION_INT": 10.0, "VFR_HUD": 5.0, "ATTITUDE": 5.0, "SYSTEM_TIME": 1.0,
                   "EKF_STATUS_REPORT": 1.0}


class TelemetryBridge:
    def __init__(self, link: MavlinkLink, session, vessel_id: str, *, rate_hz: float = 5.0,
                 utc_clock: Callable[[], float] = time.time, source: str = "autopilot"):
        self.link = link
        self.session = session
        self.vid = keys.check_id(vessel_id, "vessel_id")
        self.min_interval_s = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self.utc_clock = utc_clock
        self.source = source
        self._boot_to_utc: float | None = None     # utc = boot_s + offset
        self._last_pub_boot_s = -math.inf
        self._lock = threading.Lock()
        self.published = 0
        self.skipped_no_fix = 0
        self.last_state: wire.OwnShipStateMsg | None = None
        self.last_enu: tuple[float, float] | None = None
        self._datum: Datum | None = None
        self._key = keys.ownship_state(self.vid)
        self._encoding = wire.zenoh_encoding("asv.ownship_state/v1")
        link.subscribe(self._on_msg)

    def set_datum(self, datum: Datum) -> None:
        """Optional: also keep the latest position in a local frame (for the traffic radar range)."""
        self._datum = datum

    def _on_msg(self, m) -> None:
        t = m.get_type()
        if t == "SYSTEM_TIME":
            if m.time_unix_usec > 0:
                self._boot_to_utc = m.time_unix_usec * 1e-6 - m.time_boot_ms * 1e-3
        elif t == "GLOBAL_POSITION_INT":
            self._on_position(m)

    def _on_position(self, gp) -> None:
        if gp.lat == 0 and gp.lon == 0:
            self.skipped_no_fix += 1
            return
        boot_s = gp.time_boot_ms * 1e-3
        with self._lock:
            # Rate limit on the autopilot's clock, so the rate holds at any speed-up.
            if boot_s - self._last_pub_boot_s < self.min_interval_s and boot_s >= self._last_pub_boot_s:
                return
            self._last_pub_boot_s = boot_s
        utc = boot_s + self._boot_to_utc if self._boot_to_utc is not None else self.utc_clock()
        if utc is None:         # no time base yet (an external autopilot's clock before SYSTEM_TIME)
            return
        heading, speed, course = vehicle_motion(gp, self.link.last.get("VFR_HUD"), self.link.last.get("ATTITUDE"))
        if heading is None:
            heading = 0.0
        lat, lon = gp.lat * 1e-7, gp.lon * 1e-7
        msg = wire.OwnShipStateMsg(self.vid, round(utc, 3), lat, lon, round(heading, 3) % 360.0,
                                   round(min(speed, 100.0), 3),
                                   round(course, 3) % 360.0 if course is not None else None, self.source)
        try:
            self.session.put(self._key, wire.encode_ownship_state(msg), encoding=self._encoding)
        except Exception:       # zenoh closing during shutdown
            log.debug("own-ship put failed", exc_info=True)
            return
        self.last_state = msg
        if self._datum is not None:
            self.last_enu = self._datum.to_enu(lat, lon)
        self.published += 1
