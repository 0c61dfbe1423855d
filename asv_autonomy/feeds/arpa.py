"""ARPA radar targets (IEC 61162-1 ``$--TTM``, ``$--TLL``) -> radar track reports.

Pure: sentences in (already framed by :mod:`.nmea`), :class:`RadarReport` out, the time
passed in.  A radar tracker says where its targets are in one of two ways:

* ``TTM``: range and bearing from the radar, with the target's speed and course; bearing,
  speed and course either true or relative to the own ship.  Turning that into a position
  needs the own ship's position (and its heading for a relative bearing, its course and speed
  for relative motion): :class:`OwnReference` keeps the newest ``RMC``/``GGA``/``GNS``
  position, ``HDT``/``OSD`` heading and ``OSD``/``RMC``/``VTG`` course and speed of the same
  stream.  The position is moved along the geodesic (pyproj.Geod).
* ``TLL``: the target's latitude and longitude.  Its velocity comes from the target's newest
  ``TTM`` (radars send both each scan), or from its previous ``TLL``.

While a stream gives ``TLL`` for a target, its ``TTM`` only refreshes the velocity, so one
scan makes one report.  Status ``L`` (lost) and ``Q`` (acquiring) are not tracks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from asv_autonomy.feeds.nmea import Framed, NmeaError

KNOT_MPS = 1852.0 / 3600.0
_DIST_M = {"N": 1852.0, "K": 1000.0, "S": 1609.344}
_SPEED_MPS = {"N": KNOT_MPS, "K": 1.0 / 3.6, "S": 0.44704}
RADAR_SENTENCES = frozenset({"TTM", "TLL", "OSD"})
REFERENCE_SENTENCES = frozenset({"RMC", "GGA", "GNS", "HDT", "VTG"})


@dataclass(frozen=True)
class RadarReport:
    track_id: str
    lat_deg: float
    lon_deg: float
    course_deg: float
    speed_mps: float
    stamp_utc_s: float
    name: str | None = None


@dataclass
class OwnReference:
    """The own ship as the radar's stream tells it (newest of each, with its time)."""

    lat_deg: float | None = None
    lon_deg: float | None = None
    position_utc_s: float = -math.inf
    heading_deg: float | None = None
    heading_utc_s: float = -math.inf
    course_deg: float | None = None
    speed_mps: float | None = None
    motion_utc_s: float = -math.inf


def _num(s: str, what: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise NmeaError("bad_radar", f"{what} {s[:12]!r} is not a number") from None
    if not math.isfinite(v):
        raise NmeaError("bad_radar", f"{what} is not finite")
    return v


def _opt(s: str, what: str) -> float | None:
    return None if s == "" else _num(s, what)


def parse_latlon(lat: str, ns: str, lon: str, ew: str) -> tuple[float, float]:
    """NMEA ddmm.mmm,N,dddmm.mmm,E -> degrees."""
    if not lat or not lon or ns not in ("N", "S") or ew not in ("E", "W"):
        raise NmeaError("bad_radar", "position fields missing")
    a, o = _num(lat, "latitude"), _num(lon, "longitude")
    la = int(a // 100) + (a % 100) / 60.0
    lo = int(o // 100) + (o % 100) / 60.0
    if not (0 <= la <= 90 and 0 <= lo <= 180 and a % 100 < 60 and o % 100 < 60):
        raise NmeaError("bad_radar", f"position {lat},{lon} out of range")
    return (-la if ns == "S" else la), (-lo if ew == "W" else lo)


def utc_of_day(hhmmss: str, receipt_utc_s: float) -> float | None:
    """A sentence's hhmmss.ss time on the day that puts it nearest the receipt time."""
    if len(hhmmss) < 6:
        return None
    try:
        h, m, s = int(hhmmss[:2]), int(hhmmss[2:4]), float(hhmmss[4:])
    except ValueError:
        return None
    if not (h < 24 and m < 60 and 0 <= s < 61):
        return None
    day0 = math.floor(receipt_utc_s / 86400.0) * 86400.0
    t = day0 + 3600 * h + 60 * m + s
    return min((t - 86400.0, t, t + 86400.0), key=lambda x: abs(x - receipt_utc_s))


class ArpaTracker:
    """One radar stream's sentences -> reports.  ``feed`` returns a report, None (the sentence
    was used but made no report: a reference, an OSD, a TTM whose TLL will follow), or raises
    :class:`NmeaError` (rejected, or ignored with reason ``radar_lost``, ``radar_acquiring``,
    ``no_reference``: see :data:`IGNORED`)."""

    IGNORED = frozenset({"radar_lost", "radar_acquiring", "no_reference"})

    def __init__(self, prefix: str = "arpa", max_reference_age_s: float = 5.0, plausible_s: float = 120.0):
        from pyproj import Geod
        self.prefix = prefix
        self.max_reference_age_s = max_reference_age_s
        self.plausible_s = plausible_s
        self.own = OwnReference()
        self._geod = Geod(ellps="WGS84")
        self._ttm: dict[str, tuple[float, float, float]] = {}       # target -> (course, speed, utc)
        self._tll: dict[str, tuple[float, float, float]] = {}       # target -> (lat, lon, utc)

    # ------------------------------------------------------------------ input
    def feed(self, f: Framed, receipt_utc_s: float) -> RadarReport | None:
        k = f.kind
        if k == "TTM":
            return self._ttm_sentence(f.fields, self._stamp(f, 13, receipt_utc_s))
        if k == "TLL":
            return self._tll_sentence(f.fields, self._stamp(f, 6, receipt_utc_s))
        if k == "OSD":
            self._osd(f.fields, receipt_utc_s)
        elif k in ("RMC", "GGA", "GNS"):
            self._fix(k, f.fields, receipt_utc_s)
        elif k == "HDT":
            if f.fields and f.fields[0]:
                self.own.heading_deg = _num(f.fields[0], "heading") % 360.0
                self.own.heading_utc_s = receipt_utc_s
        elif k == "VTG":
            fl = f.fields
            if len(fl) >= 7 and fl[0] and fl[4]:
                self.own.course_deg = _num(fl[0], "course") % 360.0
                self.own.speed_mps = _num(fl[4], "speed") * KNOT_MPS
                self.own.motion_utc_s = receipt_utc_s
        return None

    def _stamp(self, f: Framed, time_field: int, receipt_utc_s: float) -> float:
        """Tag-block c:, else the sentence's own UTC time, where plausible; else the receipt."""
        for t in ((f.tag.time_utc_s if f.tag is not None else None),
                  utc_of_day(f.fields[time_field], receipt_utc_s) if len(f.fields) > time_field else None):
            if t is not None and receipt_utc_s - self.plausible_s <= t <= receipt_utc_s + 2.0:
                return min(t, receipt_utc_s)
        return receipt_utc_s

    def _fresh(self, t: float, now: float) -> bool:
        return now - t <= self.max_reference_age_s

    def _target_id(self, num: str) -> str:
        n = num.strip()
        if not n or not n.isalnum() or len(n) > 20:
            raise NmeaError("bad_radar", f"target number {num[:12]!r}")
        return f"{self.prefix}-{n}"

    # ------------------------------------------------------------------ own ship
    def _fix(self, kind: str, fl: tuple[str, ...], now: float) -> None:
        if kind == "RMC":
            if len(fl) < 8 or fl[1] != "A":
                return
            lat, lon = parse_latlon(fl[2], fl[3], fl[4], fl[5])
            if fl[6] and fl[7]:
                self.own.speed_mps = _num(fl[6], "SOG") * KNOT_MPS
                self.own.course_deg = _num(fl[7], "COG") % 360.0
                self.own.motion_utc_s = now
        else:               # GGA / GNS: time, lat, N/S, lon, E/W, quality or mode
            if len(fl) < 6 or fl[5] in ("", "0", "N", "NN"):
                return
            lat, lon = parse_latlon(fl[1], fl[2], fl[3], fl[4])
        self.own.lat_deg, self.own.lon_deg, self.own.position_utc_s = lat, lon, now

    def _osd(self, fl: tuple[str, ...], now: float) -> None:
        if len(fl) < 9:
            raise NmeaError("bad_radar", f"OSD with {len(fl)} fields")
        if fl[0] and fl[1] == "A":
            self.own.heading_deg = _num(fl[0], "heading") % 360.0
            self.own.heading_utc_s = now
        if fl[2] and fl[4] and fl[8] in _SPEED_MPS and fl[3] in ("B", "P", "W", "R"):
            self.own.course_deg = _num(fl[2], "course") % 360.0
            self.own.speed_mps = _num(fl[4], "speed") * _SPEED_MPS[fl[8]]
            self.own.motion_utc_s = now

    # ------------------------------------------------------------------ targets
    def _status(self, s: str) -> None:
        if s == "L":
            raise NmeaError("radar_lost", "target lost")
        if s == "Q":
            raise NmeaError("radar_acquiring", "target being acquired")
        if s not in ("T", ""):
            raise NmeaError("bad_radar", f"target status {s[:3]!r}")

    def _ttm_sentence(self, fl: tuple[str, ...], stamp: float) -> RadarReport | None:
        if len(fl) < 12:
            raise NmeaError("bad_radar", f"TTM with {len(fl)} fields")
        tid = self._target_id(fl[0])
        self._status(fl[11])
        units = fl[9] or "N"
        if units not in _DIST_M:
            raise NmeaError("bad_radar", f"units {units!r}")
        rng = _num(fl[1], "range") * _DIST_M[units]
        brg = _num(fl[2], "bearing")
        spd = _num(fl[4], "speed") * _SPEED_MPS[units]
        crs = _num(fl[5], "course")
        if rng < 0 or spd < 0 or not (0 <= brg <= 360) or not (0 <= crs <= 360):
            raise NmeaError("bad_radar", f"range {rng:g} m, bearing {brg:g}, speed {spd:g}, course {crs:g}")
        if fl[3] == "R":
            if self.own.heading_deg is None or not self._fresh(self.own.heading_utc_s, stamp):
                raise NmeaError("no_reference", f"{tid}: relative bearing without a recent own heading")
            brg = (brg + self.own.heading_deg) % 360.0
        if fl[6] == "R":        # relative motion (its direction over the bow): add the own ship's velocity
            if (self.own.speed_mps is None or not self._fresh(self.own.motion_utc_s, stamp)
                    or self.own.heading_deg is None or not self._fresh(self.own.heading_utc_s, stamp)):
                raise NmeaError("no_reference", f"{tid}: relative motion without a recent own heading, "
                                "course and speed")
            crs = (crs + self.own.heading_deg) % 360.0
            ve = spd * math.sin(math.radians(crs)) + self.own.speed_mps * math.sin(math.radians(self.own.course_deg))
            vn = spd * math.cos(math.radians(crs)) + self.own.speed_mps * math.cos(math.radians(self.own.course_deg))
            spd, crs = math.hypot(ve, vn), math.degrees(math.atan2(ve, vn)) % 360.0
        self._ttm[tid] = (crs % 360.0, spd, stamp)
        name = fl[10].strip() or None
        last_tll = self._tll.get(tid)
        if last_tll is not None and stamp - last_tll[2] <= 10.0:
            return None         # this stream gives TLL for the target: that one reports it
        if self.own.lat_deg is None or not self._fresh(self.own.position_utc_s, stamp):
            raise NmeaError("no_reference", f"{tid}: no recent own position to place the target from")
        lon, lat, _ = self._geod.fwd(self.own.lon_deg, self.own.lat_deg, brg, rng)
        return RadarReport(tid, float(lat), float(lon), crs % 360.0, spd, stamp, name)

    def _tll_sentence(self, fl: tuple[str, ...], stamp: float) -> RadarReport | None:
        if len(fl) < 8:
            raise NmeaError("bad_radar", f"TLL with {len(fl)} fields")
        tid = self._target_id(fl[0])
        self._status(fl[7])
        lat, lon = parse_latlon(fl[1], fl[2], fl[3], fl[4])
        prev = self._tll.get(tid)
        self._tll[tid] = (lat, lon, stamp)
        ttm = self._ttm.get(tid)
        if ttm is not None and stamp - ttm[2] <= 10.0:
            crs, spd = ttm[0], ttm[1]
        elif prev is not None and 0.5 <= stamp - prev[2] <= 60.0:
            az, _, dist = self._geod.inv(prev[1], prev[0], lon, lat)
            crs, spd = float(az) % 360.0, float(dist) / (stamp - prev[2])
        else:
            raise NmeaError("no_reference", f"{tid}: no velocity yet (no TTM, first TLL)")
        return RadarReport(tid, lat, lon, crs, spd, stamp, fl[5].strip() or None)
