"""One picture per vessel: AIS and radar tracks of the same ship as one target.

The monitor fuses the tracks it receives exactly as the node does: the node's
:class:`~asv_autonomy.world.track_store.TrackStore` (its association gates, hysteresis and
expiry on the data's own stamps), with the Kalman filter off so the page shows the sensors'
newest report.  A fused target carries its sources (``ais``, ``radar``) and each source's
message, so the page can show them as badges with their ages and the AIS static data.

:func:`target_view` turns one fused target into what the page draws and lists: position now
(dead-reckoned from its report to the data's clock, at most :data:`MAX_DEAD_RECKON_S`),
range and true bearing from the own ship, CPA/TCPA against the own ship's course and speed
over ground, and its alarm level (:func:`asv_autonomy.monitor.alarms.target_danger`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from asv_autonomy.monitor.alarms import AlarmLimits, target_danger
from asv_autonomy.world.track_store import TrackStore, TrackStoreConfig
from asv_autonomy.world.tracks import TargetState, cpa

MAX_DEAD_RECKON_S = 30.0      # a target not heard for longer is drawn where it was last reported + 30 s
CLOCK_STEP_S = 30.0           # a report this much older than the one held: the source's clock stepped back
AIS_TIMEOUT_S = 60.0          # as the node's default ingest expiry: a target not heard is gone
RADAR_TIMEOUT_S = 10.0


def _r(x, nd: int = 1):
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), nd)


@dataclass
class _Report:
    kind: str            # "ais" | "radar"
    msg: object          # wire.AisTrackMsg | wire.RadarTrackMsg
    arrival_s: float


class TargetPicture:
    """The newest report of every track of one vessel, and their fusion (not thread-safe: the
    monitor state's lock is held)."""

    def __init__(self, ais_timeout_s: float = AIS_TIMEOUT_S, radar_timeout_s: float = RADAR_TIMEOUT_S):
        self.config = TrackStoreConfig(ais_timeout_s=ais_timeout_s, radar_timeout_s=radar_timeout_s, filter=False)
        self._reports: dict[str, _Report] = {}          # "ais/<mmsi>" | "radar/<id>" -> newest report
        self._store = TrackStore(self.config)
        self._datum = None

    def __len__(self) -> int:
        return len(self._reports)

    def keys(self) -> list[str]:
        return sorted(self._reports)

    def _feed(self, r: _Report) -> None:
        m = r.msg
        e, n = self._datum.to_enu(m.lat_deg, m.lon_deg)
        course = math.radians(m.course_deg)
        if r.kind == "ais":
            self._store.update_ais(m.mmsi, e, n, m.speed_mps, course, m.stamp_utc_s, length_m=m.length_m,
                                   beam_m=m.beam_m, name=m.name)
        else:
            self._store.update_radar(m.track_id, e, n, m.speed_mps, course, m.stamp_utc_s, length_m=m.length_m,
                                     beam_m=m.beam_m)

    def update(self, key: str, kind: str, msg, arrival_s: float, datum) -> None:
        r = _Report(kind, msg, arrival_s)
        old = self._reports.get(key)
        stepped = old is not None and msg.stamp_utc_s < old.msg.stamp_utc_s - CLOCK_STEP_S
        if old is not None and msg.stamp_utc_s < old.msg.stamp_utc_s and not stepped:
            return                          # older than the report held: as the node, keep the newer
        self._reports[key] = r
        if datum is not self._datum or stepped:
            # a restarted simulator or a replay from its start: the store would refuse the older
            # stamps, so it starts again from the reports held
            self.rebuild(datum)
        else:
            self._feed(r)

    def remove(self, key: str) -> bool:
        if self._reports.pop(key, None) is None:
            return False
        self.rebuild(self._datum)
        return True

    def rebuild(self, datum) -> None:
        """A fresh store from the reports held (the view datum changed, or a track was deleted)."""
        self._datum = datum
        self._store = TrackStore(self.config)
        if datum is None:
            return
        for r in sorted(self._reports.values(), key=lambda r: r.msg.stamp_utc_s):
            self._feed(r)

    def expire(self, data_now_s: float) -> None:
        """Forget the tracks not heard within their timeout on the data's clock (as the node does)."""
        for key in self._store.expire(data_now_s):
            self._reports.pop(key.replace(":", "/", 1), None)
        # reports the store never took (no datum yet)
        for k in [k for k, r in self._reports.items()
                  if data_now_s - r.msg.stamp_utc_s > (self.config.ais_timeout_s if r.kind == "ais"
                                                       else self.config.radar_timeout_s)]:
            del self._reports[k]

    def fused(self, data_now_s: float) -> list[tuple[TargetState, dict]]:
        """[(fused target, {"ais": msg, "radar": msg} of its sources)], sorted by id."""
        if self._datum is None:
            return []
        assoc = self._store.association()
        by_mmsi = {mmsi: rid for rid, mmsi in assoc.items()}
        out = []
        for st in self._store.targets(data_now_s):
            kind, _, ident = st.track_id.partition(":")
            members = {}
            if kind == "ais":
                members["ais"] = self._reports[f"ais/{ident}"]
                rid = by_mmsi.get(int(ident))
                if rid is not None and f"radar/{rid}" in self._reports and st.source == "fused":
                    members["radar"] = self._reports[f"radar/{rid}"]
            else:
                members["radar"] = self._reports[f"radar/{ident}"]
            out.append((st, members))
        return out


def target_view(st: TargetState, members: dict, data_now_s: float, datum, own: dict | None,
                limits: AlarmLimits, ref_s: float | None = None) -> dict:
    """What the page needs of one fused target (see the module docstring).  ``own``: the own
    ship's {east_m, north_m, ve_mps, vn_mps} or None.  ``ref_s``: the time the target is placed
    at (the own ship's fix, so range and CPA compare the two at one instant; default the data's
    now); ages are at ``data_now_s``."""
    ref = data_now_s if ref_s is None else ref_s
    dt = min(max(ref - st.stamp_s, 0.0), MAX_DEAD_RECKON_S)
    ve, vn = st.velocity_mps
    e, n = st.east_m + ve * dt, st.north_m + vn * dt
    ais = members.get("ais")
    radar = members.get("radar")
    am = ais.msg if ais is not None else None
    heading = getattr(am, "heading_deg", None) if am is not None else None
    lat, lon = datum.to_wgs84(e, n)
    newest = max(r.msg.stamp_utc_s for r in members.values())
    domain = st.domain_radius_m(limits.safety_radius_m)
    out = {
        "key": st.track_id, "kind": "ais" if ais is not None else "radar",
        "sources": [k for k in ("ais", "radar") if k in members],
        "id": str(am.mmsi) if am is not None else radar.msg.track_id,
        "mmsi": am.mmsi if am is not None else None,
        "radar_id": radar.msg.track_id if radar is not None else None,
        "name": getattr(am, "name", None) if am is not None else None,
        "nav_status": getattr(am, "nav_status", None) if am is not None else None,
        "east_m": _r(e, 2), "north_m": _r(n, 2), "lat_deg": round(float(lat), 7), "lon_deg": round(float(lon), 7),
        "course_rad": _r(st.course_rad, 4), "course_deg": _r(math.degrees(st.course_rad) % 360.0),
        "heading_rad": _r(math.radians(heading), 4) if heading is not None else _r(st.course_rad, 4),
        "heading_deg": _r(heading) if heading is not None else None,
        "speed_mps": _r(st.speed_mps, 2), "ve_mps": _r(ve, 3), "vn_mps": _r(vn, 3),
        "length_m": (am.length_m if am is not None else None) or (radar.msg.length_m if radar else None),
        "beam_m": (am.beam_m if am is not None else None) or (radar.msg.beam_m if radar else None),
        "domain_m": _r(domain, 1), "berth_extra_m": _r(st.berth_extra_m, 1) or None,
        "stamp_utc_s": newest, "age_s": _r(data_now_s - newest),
        "ages": {k: _r(data_now_s - r.msg.stamp_utc_s) for k, r in members.items()},
        "range_m": None, "bearing_deg": None, "cpa": None, "danger": None,
    }
    if own is None:
        return out
    re_, rn = e - own["east_m"], n - own["north_m"]
    rng = math.hypot(re_, rn)
    out["range_m"] = _r(rng)
    out["bearing_deg"] = _r(math.degrees(math.atan2(re_, rn)) % 360.0)
    tcpa, dcpa = cpa(re_, rn, ve - own["ve_mps"], vn - own["vn_mps"])
    tcpa, dcpa = float(tcpa), float(dcpa)
    if 0.0 < tcpa <= limits.cpa_horizon_s:
        out["cpa"] = {"tcpa_s": _r(tcpa), "dcpa_m": _r(dcpa),
                      "east_m": _r(e + ve * tcpa, 2), "north_m": _r(n + vn * tcpa, 2),
                      "own_east_m": _r(own["east_m"] + own["ve_mps"] * tcpa, 2),
                      "own_north_m": _r(own["north_m"] + own["vn_mps"] * tcpa, 2)}
    else:
        out["dcpa_now_m"] = _r(dcpa)
    out["danger"] = target_danger(rng, tcpa if tcpa > 0 else None, dcpa, domain, limits)
    return out
