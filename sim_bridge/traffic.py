"""Traffic simulator: target ships move (constant velocity or along their own
waypoints) and are reported like real sensors would report them:

* AIS tracks (``asv.ais_track/v1`` on ``.../tracks/ais/{mmsi}``), exact positions
  at the AIS reporting period, and the same reports as raw ``!AIVDM`` sentences
  (pyais-encoded; type 1 position, type 5 static now and then) on ``.../ais/nmea``;
* radar tracks (``asv.radar_track/v1`` on ``.../tracks/radar/{track_id}``) with
  Gaussian noise, a limited range around the own ship and random dropouts.

Each output has its own period on the simulated clock.  The motion model
(:class:`TrafficModel`) is pure; :class:`TrafficPublisher` does the Zenoh I/O with
the node's wire encoders and key builders (asv_autonomy.interfaces.wire / keys).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from asv_autonomy.geo import Datum
from asv_autonomy.interfaces import keys, wire
from asv_autonomy.feeds.ais import encode_position_nmea, encode_static_nmea

log = logging.getLogger(__name__)


@dataclass
class SimTarget:
    track_id: str
    mmsi: int
    east_m: float
    north_m: float
    course_rad: float
    speed_mps: float
    length_m: float = 10.0
    beam_m: float = 3.0
    route_enu_m: tuple[tuple[float, float], ...] = ()
    route_index: int = 0
    route_radius_m: float = 3.0

    @property
    def radius_m(self) -> float:
        return 0.5 * math.hypot(self.length_m, self.beam_m)

    @property
    def velocity_mps(self) -> tuple[float, float]:
        return self.speed_mps * math.sin(self.course_rad), self.speed_mps * math.cos(self.course_rad)


class TrafficModel:
    """Moves the targets on the simulated clock (pure; call :meth:`advance`)."""

    def __init__(self, targets: list[SimTarget]):
        self.targets = targets

    @classmethod
    def from_scenario(cls, scenario) -> "TrafficModel":
        out = []
        for i, t in enumerate(scenario.targets):
            mmsi = t.mmsi if t.mmsi is not None else 257_900_000 + i
            out.append(SimTarget(t.track_id, int(mmsi), t.east_m, t.north_m, t.course_rad, t.speed_mps,
                                 t.length_m, t.beam_m, tuple(t.route_enu_m)))
        return cls(out)

    def advance(self, dt_s: float) -> None:
        for t in self.targets:
            if t.route_index < len(t.route_enu_m):
                we, wn = t.route_enu_m[t.route_index]
                d = math.hypot(we - t.east_m, wn - t.north_m)
                if d <= max(t.route_radius_m, t.speed_mps * dt_s):
                    t.route_index += 1
                else:
                    t.course_rad = math.atan2(we - t.east_m, wn - t.north_m) % (2 * math.pi)
            ve, vn = t.velocity_mps
            t.east_m += ve * dt_s
            t.north_m += vn * dt_s


@dataclass(frozen=True)
class SensorConfig:
    ais_period_s: float = 2.0
    ais_static_period_s: float = 30.0
    nmea: bool = True
    ais_tracks: bool = True
    radar: bool = True
    radar_period_s: float = 1.0
    radar_range_m: float = 1000.0
    radar_position_sigma_m: float = 1.0
    radar_speed_sigma_mps: float = 0.1
    radar_course_sigma_deg: float = 2.0
    radar_dropout: float = 0.1


@dataclass
class _Due:
    ais: float = 0.0
    static: float = 0.0
    radar: float = 0.0


class TrafficPublisher:
    """Publishes the model's targets on Zenoh.  ``ownship_enu`` is a callable giving
    the own ship's (east, north) for the radar range check (None: unknown)."""

    def __init__(self, session, vessel_id: str, datum: Datum, model: TrafficModel, clock,
                 sensors: SensorConfig = SensorConfig(), *, ownship_enu=None, seed: int = 0):
        self.session = session
        self.vid = keys.check_id(vessel_id, "vessel_id")
        self.datum = datum
        self.model = model
        self.clock = clock
        self.cfg = sensors
        self.ownship_enu = ownship_enu
        self.rng = np.random.default_rng(seed)
        self._due: dict[str, _Due] = {}
        self.counts = {"ais": 0, "nmea": 0, "radar": 0, "radar_dropped": 0, "radar_out_of_range": 0}
        for i, t in enumerate(model.targets):
            # Stagger the first reports so targets do not all speak at once.
            self._due[t.track_id] = _Due(ais=0.1 * i, static=0.1 * i, radar=0.05 * i)

    def delay_first_reports(self, seconds: float) -> None:
        """No report of any target before ``seconds`` of simulated time (a late detection)."""
        for due in self._due.values():
            due.ais += seconds
            due.static += seconds
            due.radar += seconds

    def _put(self, key: str, payload: bytes, encoding: str) -> None:
        self.session.put(key, payload, encoding=encoding)

    def tick(self, sim_t: float) -> None:
        """Publish whatever is due at simulated time ``sim_t``."""
        utc = self.clock.epoch_utc_s + sim_t
        for i, t in enumerate(self.model.targets):
            due = self._due[t.track_id]
            if sim_t >= due.ais:
                due.ais = sim_t + self.cfg.ais_period_s
                self._publish_ais(t, utc)
            if self.cfg.nmea and sim_t >= due.static:
                due.static = sim_t + self.cfg.ais_static_period_s
                lines = encode_static_nmea(t.mmsi, t.track_id.upper()[:20], t.length_m, t.beam_m, seq_id=i % 10)
                self._put(keys.ais_nmea(self.vid), "\n".join(lines).encode(), "text/plain")
                self.counts["nmea"] += 1
            if self.cfg.radar and sim_t >= due.radar:
                due.radar = sim_t + self.cfg.radar_period_s
                self._publish_radar(i, t, utc)

    def _publish_ais(self, t: SimTarget, utc: float) -> None:
        lat, lon = self.datum.to_wgs84(t.east_m, t.north_m)
        cog = math.degrees(t.course_rad) % 360.0
        if self.cfg.ais_tracks:
            msg = wire.AisTrackMsg(self.vid, utc, t.mmsi, round(lat, 8), round(lon, 8), round(cog, 3),
                                   round(t.speed_mps, 3), heading_deg=round(cog, 3), length_m=t.length_m,
                                   beam_m=t.beam_m, name=t.track_id[:64], nav_status=0)
            self._put(keys.ais_track(self.vid, t.mmsi), wire.encode_ais_track(msg),
                      wire.zenoh_encoding("asv.ais_track/v1"))
            self.counts["ais"] += 1
        if self.cfg.nmea:
            lines = encode_position_nmea(t.mmsi, lat, lon, t.speed_mps, cog, cog)
            self._put(keys.ais_nmea(self.vid), "\n".join(lines).encode(), "text/plain")
            self.counts["nmea"] += 1

    def _publish_radar(self, index: int, t: SimTarget, utc: float) -> None:
        own = self.ownship_enu() if self.ownship_enu is not None else None
        if own is not None and math.hypot(t.east_m - own[0], t.north_m - own[1]) > self.cfg.radar_range_m:
            self.counts["radar_out_of_range"] += 1
            return
        if self.rng.random() < self.cfg.radar_dropout:
            self.counts["radar_dropped"] += 1
            return
        c = self.cfg
        e = t.east_m + self.rng.normal(0.0, c.radar_position_sigma_m)
        n = t.north_m + self.rng.normal(0.0, c.radar_position_sigma_m)
        sog = max(0.0, t.speed_mps + self.rng.normal(0.0, c.radar_speed_sigma_mps))
        cog = (math.degrees(t.course_rad) + self.rng.normal(0.0, c.radar_course_sigma_deg)) % 360.0
        lat, lon = self.datum.to_wgs84(e, n)
        track_id = f"R{index + 1:03d}"
        msg = wire.RadarTrackMsg(self.vid, utc, track_id, round(lat, 8), round(lon, 8), round(cog, 3), round(sog, 3),
                                 length_m=t.length_m, beam_m=t.beam_m)
        self._put(keys.radar_track(self.vid, track_id), wire.encode_radar_track(msg),
                  wire.zenoh_encoding("asv.radar_track/v1"))
        self.counts["radar"] += 1
