"""Watching an autopilot over MAVLink from a test: the imitation and ArduPilot SITL alike.

A :class:`MavProbe` is one more MAVLink client (its own port: SITL takes one client per serial
port) that keeps the autopilot's newest state: mode, armed, position in a local frame, speed,
mission progress, the EKF's state and STATUSTEXT lines.
"""

from __future__ import annotations

import math
import time

from asv_autonomy.mavlink.dialect import mavlink2
from asv_autonomy.mavlink.link import MavlinkLink

PROBE_RATES_HZ = {"GLOBAL_POSITION_INT": 10.0, "VFR_HUD": 5.0, "MISSION_CURRENT": 4.0, "EKF_STATUS_REPORT": 2.0,
                  "SYSTEM_TIME": 1.0, "HOME_POSITION": 0.5}


class MavProbe:
    def __init__(self, url: str, datum, *, source_component: int = 195):
        self.datum = datum
        self.texts: list[str] = []
        self.link = MavlinkLink(url, source_component=source_component, name="probe",
                                message_rates_hz=PROBE_RATES_HZ, heartbeat_timeout_s=2.0)
        self.link.subscribe(self._on)
        self.link.start()

    def _on(self, m) -> None:
        if m.get_type() == "STATUSTEXT":
            self.texts.append(str(m.text))

    def close(self) -> None:
        self.link.close()

    def ekf_ready(self) -> bool:
        e = self.link.last.get("EKF_STATUS_REPORT")
        return e is not None and bool(e.flags & 16) and not (e.flags & 128)

    def snapshot(self) -> dict:
        last = self.link.last
        hb, gp, mc, hud = (last.get(k) for k in ("HEARTBEAT", "GLOBAL_POSITION_INT", "MISSION_CURRENT", "VFR_HUD"))
        east = north = speed = None
        if gp is not None and (gp.lat or gp.lon):
            east, north = self.datum.to_enu(gp.lat * 1e-7, gp.lon * 1e-7)
            speed = math.hypot(gp.vx, gp.vy) * 0.01
        if hud is not None:
            speed = float(hud.groundspeed)
        return {"mode": getattr(hb, "custom_mode", None),
                "armed": bool(getattr(hb, "base_mode", 0) & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED),
                "east_m": east, "north_m": north, "speed_mps": speed,
                "mission_state": getattr(mc, "mission_state", None), "current_seq": getattr(mc, "seq", None),
                "items": None if mc is None else int(mc.total) + 1,
                "boot_s": None if gp is None else gp.time_boot_ms * 1e-3}

    def wait(self, pred, timeout_s: float, what: str, period_s: float = 0.05) -> dict:
        """Poll ``pred(snapshot)``; the snapshot that satisfied it, or AssertionError naming ``what``
        with the last snapshot and the autopilot's recent STATUSTEXTs."""
        end = time.monotonic() + timeout_s
        snap = self.snapshot()
        while time.monotonic() < end:
            snap = self.snapshot()
            try:
                if pred(snap):
                    return snap
            except TypeError:        # a field not reported yet (None)
                pass
            time.sleep(period_s)
        raise AssertionError(f"{what}: not within {timeout_s} s; last {snap}; autopilot said {self.texts[-8:]}")
