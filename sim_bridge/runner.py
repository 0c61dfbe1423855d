"""Compose the simulator: autopilot + traffic + telemetry bridge + truth recorder,
all on one :class:`SimClock`.

The telemetry bridge talks to the autopilot over a real loopback MAVLink link,
exactly as it would to ArduPilot SITL; with ``autopilot_url`` set no simulated
autopilot is started and the bridge (and the radar range check) use that
autopilot's telemetry instead.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from dataclasses import dataclass, field

from asv_autonomy.mavlink.link import MavlinkLink

from sim_bridge.autopilot import AutopilotConfig, SimAutopilot
from sim_bridge.clock import AutopilotClock, SimClock
from asv_autonomy.feeds.telemetry import BRIDGE_RATES_HZ, TelemetryBridge
from sim_bridge.traffic import SensorConfig, TrafficModel, TrafficPublisher
from sim_bridge.truth import TruthRecorder
from sim_bridge.vessel import VesselParams, VesselState

log = logging.getLogger(__name__)

# A jump of the wall clock against the monotonic one larger than this is a step, not jitter.
WALL_STEP_S = 0.5


@dataclass
class SimOptions:
    vessel_id: str = "asv1"
    ports: tuple[int, ...] = (5760,)
    udp_ports: tuple[int, ...] = ()
    autopilot_url: str | None = None          # run against an external autopilot (ArduPilot SITL)
    zenoh: dict | None = None                 # loopback_config(...) dict; None: no Zenoh at all
    traffic: bool = True
    bridge: bool = True
    sensors: SensorConfig = field(default_factory=SensorConfig)
    autopilot: AutopilotConfig = field(default_factory=AutopilotConfig)
    vessel: VesselParams | None = None
    signing_key: bytes | None = None
    bridge_rate_hz: float = 5.0
    seed: int = 0
    traffic_dt_s: float = 0.1


def vessel_params_for(limits, current=(0.0, 0.0), wind=(0.0, 0.0)) -> VesselParams:
    """A hull that can do what the scenario's own-ship limits promise (a little more,
    as a real boat has margin over its planning limits)."""
    v = max(limits.max_speed_mps, limits.cruise_speed_mps)
    turn = min(math.radians(30.0), 1.5 * limits.max_lateral_accel_mps2 / max(limits.cruise_speed_mps, 0.5))
    return VesselParams(max_speed_mps=1.2 * v, max_accel_mps2=1.5 * limits.max_accel_mps2,
                        max_decel_mps2=2.0 * limits.max_accel_mps2, max_turn_rate_rad_s=max(turn, math.radians(12)),
                        current_east_mps=current[0], current_north_mps=current[1],
                        wind_drift_east_mps=wind[0], wind_drift_north_mps=wind[1])


class SimRunner:
    def __init__(self, scenario, clock: SimClock, options: SimOptions = SimOptions()):
        self.scenario = scenario
        self.clock = clock
        self.opt = options
        self.autopilot: SimAutopilot | None = None
        self.session = None
        self.token = None
        self.bridge_link: MavlinkLink | None = None
        self.bridge: TelemetryBridge | None = None
        self.model = TrafficModel.from_scenario(scenario)
        self.publisher: TrafficPublisher | None = None
        lim = scenario.limits
        self.truth = TruthRecorder(scenario.chart, (scenario.goal.east_m, scenario.goal.north_m), scenario.goal.radius_m,
                                   0.5 * math.hypot(lim.length_m, lim.beam_m), lim.safety_radius_m)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self.wall_clock_steps: list[dict] = []    # {"sim_t_s", "step_s"} seen while running

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "SimRunner":
        sc, o = self.scenario, self.opt
        if o.autopilot_url is None:
            start = VesselState(sc.start.east_m, sc.start.north_m, sc.start.heading_rad % (2 * math.pi),
                                sc.start.speed_mps)
            self.autopilot = SimAutopilot(self.clock, sc.datum, start, vessel=o.vessel or vessel_params_for(sc.limits),
                                          config=o.autopilot, ports=o.ports, udp_ports=o.udp_ports,
                                          signing_key=o.signing_key).start()
        if o.zenoh is not None:
            from asv_autonomy.interfaces import keys
            from asv_autonomy.interfaces.zenoh_util import open_session
            self.session = open_session(o.zenoh)
            self.token = self.session.liveliness().declare_token(keys.alive(o.vessel_id, "sim"))
        if o.autopilot_url is not None:
            # One time base: the external autopilot's clock (SITL runs at whatever speed it manages,
            # not exactly --speedup), the scenario starting ekf_delay_s before it can sail.
            self.clock = AutopilotClock(rate=self.clock.speedup, lead_s=o.autopilot.ekf_delay_s)
        if o.bridge and self.session is not None:
            url = o.autopilot_url or self.autopilot.url(0)
            # The bridge is a second companion component: it only listens.
            self.bridge_link = MavlinkLink(url, source_component=192, signing_key=o.signing_key,
                                           signing_link_id=2, name="bridge", message_rates_hz=BRIDGE_RATES_HZ).start()
            self.bridge = TelemetryBridge(self.bridge_link, self.session, o.vessel_id, rate_hz=o.bridge_rate_hz,
                                          utc_clock=self.clock.utc_s, source="sim" if self.autopilot else "autopilot")
            self.bridge.set_datum(sc.datum)
            if isinstance(self.clock, AutopilotClock):
                self.bridge_link.subscribe(self.clock.observe)
        if o.traffic and self.session is not None:
            self.publisher = TrafficPublisher(self.session, o.vessel_id, sc.datum, self.model, self.clock, o.sensors,
                                              ownship_enu=self.ownship_enu, seed=o.seed)
        self._thread = threading.Thread(target=self._loop, name="sim-traffic", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        if self.bridge_link is not None:
            self.bridge_link.close()
        if self.token is not None:
            try:
                self.token.undeclare()
            except Exception:
                log.debug("token undeclare failed", exc_info=True)
        if self.session is not None:
            self.session.close()
            self.session = None
        if self.autopilot is not None:
            self.autopilot.stop()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # ------------------------------------------------------------------ state
    def ownship_enu(self) -> tuple[float, float] | None:
        if self.autopilot is not None:
            s = self.autopilot.state
            return s.east_m, s.north_m
        if self.bridge is not None:
            return self.bridge.last_enu
        return None

    @property
    def ports(self) -> list[int]:
        return list(self.autopilot.ports) if self.autopilot is not None else []

    @property
    def udp_ports(self) -> list[int]:
        return list(self.autopilot.udp_ports) if self.autopilot is not None else []

    def _loop(self) -> None:
        dt = self.opt.traffic_dt_s
        sim_t = None
        stepped = self.clock.wall_step_s()
        while not self._stop.is_set():
            target = self.clock.now_s()
            if target is None:          # an external autopilot not ready to sail yet
                time.sleep(0.02)
                continue
            if sim_t is None:
                # The scene begins when the autopilot's clock does: our simulator's with its first
                # client (as SITL's clock starts with its first client on SERIAL0), an external
                # autopilot's at its AutopilotClock's 0.  The targets are where the scene puts them
                # at t = 0 and move from there.
                if self.autopilot is not None:
                    start = self.autopilot.first_client_sim_t
                    if start is None:
                        time.sleep(0.02)
                        continue
                    sim_t = float(start)
                else:
                    sim_t = 0.0
            # the machine's wall clock stepping (NTP, a VM's clock sync) no longer moves
            # simulated time (sim_bridge.clock), but a campaign should still know it happened
            now_stepped = self.clock.wall_step_s()
            if abs(now_stepped - stepped) > WALL_STEP_S:
                with self._lock:
                    self.wall_clock_steps.append({"sim_t_s": round(target, 2), "step_s": round(now_stepped - stepped, 3)})
                stepped = now_stepped
            steps = 0
            while sim_t + dt <= target and steps < 100:
                sim_t += dt
                steps += 1
                with self._lock:
                    self.model.advance(dt)
                    own = self.ownship_enu()
                    ready = self.autopilot is None or self.autopilot.ekf_ready
                    if own is not None and ready:
                        self.truth.update(sim_t, own[0], own[1], self.model.targets)
                if self.publisher is not None:
                    try:
                        self.publisher.tick(sim_t)
                    except Exception:
                        log.exception("traffic publish failed")
            time.sleep(min(0.02, self.clock.wall_delay_s(dt)))

    def report(self) -> dict:
        with self._lock:
            rep = self.truth.report()
        if self.autopilot is not None:
            snap = self.autopilot.snapshot()
            rep["autopilot"] = {"uploads": snap["uploads"], "reached": len(snap["reached"]),
                                "mission_state": snap["mission_state"], "mode": snap["mode"],
                                "armed": snap["armed"], "final_enu_m": [round(snap["east_m"], 2), round(snap["north_m"], 2)],
                                "dropped": self.autopilot.dropped_total}
        if self.publisher is not None:
            rep["traffic"] = dict(self.publisher.counts)
        if self.bridge is not None:
            rep["bridge"] = {"published": self.bridge.published, "skipped_no_fix": self.bridge.skipped_no_fix}
        rep["sim_time_s"] = round(self.clock.now_s() or 0.0, 3)
        with self._lock:
            rep["wall_clock_steps"] = list(self.wall_clock_steps)
        return rep

    def write_report(self, path: str) -> None:
        with open(path, "w") as f:
            json.dump(self.report(), f, indent=2)
