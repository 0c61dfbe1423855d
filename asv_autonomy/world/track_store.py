"""Online track store: AIS + radar fusion by id, expiry, CV prediction, CPA.

Thread-safe (one lock, O(tracks) work per update at most), keep-latest: an update
overwrites the track's previous state, so a burst of messages never builds a
queue -- memory is bounded by the number of live tracks.  No clock is read here:
every call takes the time (plan clock, seconds) from the caller.

Ids of the fused targets handed to the planner: ``ais:<mmsi>`` for AIS targets
(fused with an associated radar track, if any) and ``radar:<track_id>`` for
radar tracks not associated with an AIS target.

Kinematics: by default every target's reports - its AIS reports and those of the radar
track associated with it - go through a constant-velocity Kalman filter
(:mod:`.track_filter`) with each sensor's noise, and the planner gets the filter's
estimate.  With ``filter = False`` the newest report of either sensor wins (as before
safety campaign 37).  Association, expiry and manoeuvre detection use the reports as they
came.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass, field, replace

from asv_autonomy.world.snapshot import OwnShipState
from asv_autonomy.world.track_filter import CvFilter, SensorNoise
from asv_autonomy.world.tracks import RelevanceConfig, TargetState, closest_within_s, cpa, distance_to_box_m, worst_case_gap_m


@dataclass(frozen=True)
class TrackStoreConfig:
    ais_timeout_s: float = 60.0         # class A reports every 2-10 s underway, class B up to 30 s
    radar_timeout_s: float = 10.0       # a radar track unseen for a few scans is gone
    gate_m: float = 30.0                # radar <-> AIS association: position gate...
    gate_speed_mps: float = 2.0         # ...and velocity-difference gate
    release_factor: float = 2.0         # an association is dropped only beyond factor*gate (hysteresis)
    default_length_m: float = 10.0
    default_beam_m: float = 3.0
    max_tracks: int = 2000              # bounded memory: beyond it the least recently heard track goes
    # Manoeuvre berth: a target whose course over ground changed by more than
    # manoeuvre_course_change_deg within the last manoeuvre_window_s (while making at least
    # manoeuvre_min_speed_mps: a slow target's course is mostly noise) gets manoeuvre_berth_m
    # on top of the own safety radius.  A constant-velocity prediction of a turning ship is the
    # least trustworthy one, and a ship that just turned may turn again.  0 turns it off.
    manoeuvre_window_s: float = 30.0
    manoeuvre_course_change_deg: float = 30.0
    manoeuvre_min_speed_mps: float = 0.5
    manoeuvre_berth_m: float = 3.0
    # Kalman filtering of each target's reports (see the module docstring).  The sensors'
    # 1-sigma noise: set them to your sensors' figures.  AIS: the GNSS fix of a ship's antenna,
    # which is not its hull's centre; radar: a tracker's plot (the simulator's radar is 1 m,
    # 0.1 m/s, 2 deg).  target_accel_sigma_mps2: how hard targets change their velocity between
    # reports (a sharp turn restarts the filter instead).
    filter: bool = True
    ais_position_sigma_m: float = 2.0
    ais_speed_sigma_mps: float = 0.1
    ais_course_sigma_deg: float = 2.0
    radar_position_sigma_m: float = 1.0
    radar_speed_sigma_mps: float = 0.1
    radar_course_sigma_deg: float = 2.0
    target_accel_sigma_mps2: float = 0.2
    # which tracks the planner and the risk map get (tracks.RelevanceConfig)
    relevance: RelevanceConfig = field(default_factory=RelevanceConfig)

    @property
    def ais_noise(self) -> SensorNoise:
        return SensorNoise(self.ais_position_sigma_m, self.ais_speed_sigma_mps, math.radians(self.ais_course_sigma_deg))

    @property
    def radar_noise(self) -> SensorNoise:
        return SensorNoise(self.radar_position_sigma_m, self.radar_speed_sigma_mps,
                           math.radians(self.radar_course_sigma_deg))

    def __post_init__(self):
        for name in ("ais_timeout_s", "radar_timeout_s", "gate_m", "gate_speed_mps", "default_length_m",
                     "default_beam_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a number > 0, got {v!r}")
        if not self.release_factor >= 1.0:
            raise ValueError(f"release_factor: expected >= 1, got {self.release_factor!r}")
        if self.max_tracks < 1:
            raise ValueError(f"max_tracks: expected >= 1, got {self.max_tracks!r}")
        for name in ("ais_position_sigma_m", "ais_speed_sigma_mps", "ais_course_sigma_deg", "radar_position_sigma_m",
                     "radar_speed_sigma_mps", "radar_course_sigma_deg", "target_accel_sigma_mps2"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a number > 0, got {v!r}")
        for name in ("manoeuvre_window_s", "manoeuvre_course_change_deg", "manoeuvre_min_speed_mps",
                     "manoeuvre_berth_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: expected a number >= 0, got {v!r}")


# A sensor's reports of one track closer together than this (stamp time) are kept as its newest
# state but not filtered: no real sensor reports a ship at 20 Hz, and a flood (6,000 messages/s
# in `bench node`) must not spend the CPU the planner needs (one run lost 17 % of it with every
# report filtered, none with this limit).
FILTER_MIN_INTERVAL_S = 0.05

# Course history kept per track for manoeuvre detection: bounded, one entry per update
# (AIS every 2-10 s, radar about 1 Hz), older entries beyond the window are dropped.
COURSE_HISTORY_MAX = 64


@dataclass
class _Track:
    key: str                 # "ais:<mmsi>" or "radar:<id>"
    state: TargetState       # the newest report as it came
    updates: int = 1
    # the estimate from every report of this target (an AIS target's: its own and its radar
    # track's while associated); None with TrackStoreConfig.filter off
    kf: CvFilter | None = None
    filtered_s: dict = field(default_factory=dict)      # sensor -> stamp of its last filtered report
    # (stamp_s, course_rad) of recent updates made under way
    courses: deque = field(default_factory=lambda: deque(maxlen=COURSE_HISTORY_MAX))
    # largest course change between the latest of them and any other; kept at update time
    # because the store is queried (every snapshot) far more often than a track is updated
    course_change_rad: float = 0.0
    sar: str | None = None   # "ais_sart", "mob", "epirb": never evicted, always relevant
    heard_s: float = 0.0     # stamp of the newest report of any kind (eviction order)

    def update(self, st: TargetState, c: "TrackStoreConfig") -> None:
        self.state = st
        self.updates += 1
        self.heard_s = max(self.heard_s, st.stamp_s)
        self.record(st, c)

    def record(self, st: TargetState, c: "TrackStoreConfig") -> None:
        if st.speed_mps >= c.manoeuvre_min_speed_mps:
            self.courses.append((st.stamp_s, st.course_rad))
        while self.courses and self.courses[0][0] < st.stamp_s - c.manoeuvre_window_s:
            self.courses.popleft()
        if len(self.courses) < 2:
            self.course_change_rad = 0.0
        else:
            c_now = self.courses[-1][1]
            self.course_change_rad = max(abs(math.remainder(c_now - x, 2.0 * math.pi)) for _, x in self.courses)


@dataclass(frozen=True)
class Encounter:
    """CPA of one target w.r.t. the own ship, both predicted with constant velocity."""

    track_id: str
    range_m: float
    tcpa_s: float
    dcpa_m: float


class TrackStore:
    def __init__(self, config: TrackStoreConfig | None = None):
        self.config = config or TrackStoreConfig()
        # each sensor's noise, built once (the config is frozen; _filter runs per report)
        self._noise = {"ais": self.config.ais_noise, "radar": self.config.radar_noise}
        self._lock = threading.Lock()
        self._ais: dict[int, _Track] = {}
        self._radar: dict[str, _Track] = {}
        self._static: dict[int, tuple[float | None, float | None, str | None]] = {}
        self._radar_to_mmsi: dict[str, int] = {}
        self._mmsi_to_radar: dict[int, str] = {}
        self.structure_version = 0      # bumps whenever a fused target appears or disappears
        self.evicted = 0                # tracks dropped for a new one at max_tracks
        # the last relevance selection (own ship, time, ids, counts), for the status and for
        # matters(): an update of a track nobody plans with need not wake the replanner
        self._reference: tuple | None = None      # (own ship, time, planning area box or None, own speed)
        self._relevant_ids: frozenset[str] = frozenset()
        self.relevance_stats: dict = {"relevant": 0, "held": 0, "over_cap": 0, "sar": []}

    @property
    def dropped_full(self) -> int:
        """Tracks evicted at the cap (the old name of :attr:`evicted`)."""
        return self.evicted

    # ------------------------------------------------------------------ updates
    def update_ais(self, mmsi: int, east_m: float, north_m: float, speed_mps: float, course_rad: float,
                   stamp_s: float, *, length_m: float | None = None, beam_m: float | None = None,
                   name: str | None = None, sar: str | None = None) -> str:
        """Position report.  Returns "new", "update", "stale" (older than held) or "full" (the
        store is full of search-and-rescue devices; anything else makes room by eviction).
        ``sar`` marks an AIS-SART / MOB / EPIRB: never evicted, always relevant."""
        with self._lock:
            if length_m is not None or beam_m is not None or name is not None:
                self._merge_static(mmsi, length_m, beam_m, name)
            old = self._ais.get(mmsi)
            if old is not None and stamp_s < old.state.stamp_s:
                return "stale"
            if old is None and self._full() and not self._evict():
                return "full"
            ln, bm, _ = self._static.get(mmsi, (None, None, None))
            st = TargetState(f"ais:{mmsi}", float(east_m), float(north_m), float(speed_mps), float(course_rad),
                             float(stamp_s), ln or self.config.default_length_m, bm or self.config.default_beam_m,
                             "ais", int(mmsi))
            if old is None:
                self._ais[mmsi] = tr = _Track(f"ais:{mmsi}", st, sar=sar, heard_s=float(stamp_s))
                tr.record(st, self.config)
                self._filter(tr, st, "ais")
                self._associate_ais(mmsi)
                self.structure_version += 1
                return "new"
            old.update(st, self.config)
            old.sar = old.sar or sar
            self._filter(old, st, "ais")
            return "update"

    def update_ais_static(self, mmsi: int, *, length_m: float | None = None, beam_m: float | None = None,
                          name: str | None = None) -> None:
        """Static data (AIS 5 / 24) may come before or after the first position."""
        with self._lock:
            self._merge_static(mmsi, length_m, beam_m, name)
            t = self._ais.get(mmsi)
            if t is not None:
                ln, bm, _ = self._static[mmsi]
                t.state = replace(t.state, length_m=ln or t.state.length_m, beam_m=bm or t.state.beam_m)

    def update_radar(self, track_id: str, east_m: float, north_m: float, speed_mps: float, course_rad: float,
                     stamp_s: float, *, length_m: float | None = None, beam_m: float | None = None) -> str:
        with self._lock:
            old = self._radar.get(track_id)
            if old is not None and stamp_s < old.state.stamp_s:
                return "stale"
            if old is None and self._full() and not self._evict():
                return "full"
            st = TargetState(f"radar:{track_id}", float(east_m), float(north_m), float(speed_mps),
                             float(course_rad), float(stamp_s), length_m or self.config.default_length_m,
                             beam_m or self.config.default_beam_m, "radar", None)
            if old is None:
                self._radar[track_id] = tr = _Track(f"radar:{track_id}", st, heard_s=float(stamp_s))
                tr.record(st, self.config)
                event = "new"
            else:
                tr = old
                old.update(st, self.config)
                event = "update"
            self._filter(tr, st, "radar")
            was = self._radar_to_mmsi.get(track_id)
            self._associate_radar(track_id)
            now = self._radar_to_mmsi.get(track_id)
            if now is not None:
                # the AIS target's estimate takes its radar track's reports too
                self._filter(self._ais[now], st, "radar")
            if event == "new" and now is None:
                self.structure_version += 1          # a new, separate target
            elif event == "update" and was != now:
                self.structure_version += 1          # merged into / split from an AIS target
            return event

    def expire(self, now_s: float) -> list[str]:
        """Drop tracks not updated within their timeout; returns the removed keys."""
        removed = []
        with self._lock:
            for t in list(self._ais.values()):
                if now_s - t.state.stamp_s > self.config.ais_timeout_s:
                    self._remove(t.key)
                    removed.append(t.key)
            for t in list(self._radar.values()):
                if now_s - t.state.stamp_s > self.config.radar_timeout_s:
                    self._remove(t.key)
                    removed.append(t.key)
            if removed:
                self.structure_version += 1
        return removed

    # ------------------------------------------------------------------ queries
    def targets(self, now_s: float | None = None, keep=None) -> tuple[TargetState, ...]:
        """Fused targets, sorted by id.  With ``now_s`` expired tracks are left out
        (without removing them; call :meth:`expire` for that).  ``keep(track)``, if given,
        is asked first, with the track's newest report, whether to build the target at all."""
        c = self.config
        out = []
        with self._lock:
            for mmsi, t in self._ais.items():
                if now_s is not None and now_s - t.state.stamp_s > c.ais_timeout_s:
                    continue
                if keep is not None and not keep(t):
                    continue
                st = _estimate(t)
                turned = t.course_change_rad
                rid = self._mmsi_to_radar.get(mmsi)
                if rid is not None:
                    rt = self._radar[rid]
                    r = rt.state
                    fresh = now_s is None or now_s - r.stamp_s <= c.radar_timeout_s
                    if fresh and t.kf is None and r.stamp_s > st.stamp_s:
                        # the newer kinematics win; identity and hull size come from AIS
                        st = replace(st, east_m=r.east_m, north_m=r.north_m, speed_mps=r.speed_mps,
                                     course_rad=r.course_rad, stamp_s=r.stamp_s)
                    if fresh:
                        st = replace(st, source="fused")
                        turned = max(turned, rt.course_change_rad)    # either sensor seeing the turn counts
                out.append(self._with_berth(st, turned))
            for rid, t in self._radar.items():
                if rid in self._radar_to_mmsi:
                    continue
                if now_s is not None and now_s - t.state.stamp_s > c.radar_timeout_s:
                    continue
                if keep is not None and not keep(t):
                    continue
                out.append(self._with_berth(_estimate(t), t.course_change_rad))
        out.sort(key=lambda s: s.track_id)
        return tuple(out)

    def relevant_targets(self, own: OwnShipState, now_s: float, area=None,
                         own_max_speed_mps: float = 0.0) -> tuple[TargetState, ...]:
        """The targets that can matter to the own ship within the planning horizon
        (:class:`~.tracks.RelevanceConfig`), sorted by id; every live one with relevance off.
        ``area``: the planning area (an object with east_min_m, east_max_m, north_min_m,
        north_max_m: the chart's bounds), which a relevant target must also be able to reach.
        ``own_max_speed_mps``: the own ship's worst case is at least this fast (a boat at rest
        now may be under way at full speed within the horizon).
        Search-and-rescue devices are always in.  Remembers the selection for :meth:`matters`
        and :attr:`relevance_stats`."""
        rc = self.config.relevance
        box = None if area is None else (float(area.east_min_m), float(area.east_max_m), float(area.north_min_m),
                                          float(area.north_max_m))
        ve_own, vn_own = own.velocity_mps
        own_speed = max(math.hypot(ve_own, vn_own), float(own_max_speed_mps))
        sar_ids = []

        def gate(t: _Track) -> bool:
            if t.sar is not None:
                sar_ids.append(t.key)
                return True
            if not rc.enabled:
                return True
            st = t.state
            dt = now_s - st.stamp_s
            se, ce = math.sin(st.course_rad), math.cos(st.course_rad)
            te, tn = st.east_m + st.speed_mps * se * dt, st.north_m + st.speed_mps * ce * dt
            re = te - (own.east_m + ve_own * (now_s - own.stamp_s))
            rn = tn - (own.north_m + vn_own * (now_s - own.stamp_s))
            if worst_case_gap_m(re, rn, st.speed_mps, own_speed, rc.horizon_s) > rc.reach_m:
                return False
            return box is None or distance_to_box_m(te, tn, *box) - st.speed_mps * rc.horizon_s <= rc.reach_m

        held = len(self)
        ts = self.targets(now_s, keep=gate)
        over = 0
        if rc.enabled and len(ts) > rc.max_targets:
            oe = own.east_m + ve_own * (now_s - own.stamp_s)
            on = own.north_m + vn_own * (now_s - own.stamp_s)
            sar = set(sar_ids)

            def rank(t: TargetState):
                e, n = t.position_at(now_s)
                ve, vn = t.velocity_mps
                re, rn = float(e) - oe, float(n) - on
                return (t.track_id not in sar, closest_within_s(re, rn, ve - ve_own, vn - vn_own, rc.horizon_s),
                        math.hypot(re, rn), t.track_id)
            ranked = sorted(ts, key=rank)
            keep_n = max(rc.max_targets, sum(1 for t in ts if t.track_id in sar))
            over = len(ranked) - keep_n
            ts = tuple(sorted(ranked[:keep_n], key=lambda t: t.track_id))
        with self._lock:
            self._reference = (own, now_s, box, own_speed)
            self._relevant_ids = frozenset(t.track_id for t in ts)
            self.relevance_stats = {"relevant": len(ts), "held": held, "over_cap": over, "sar": sorted(sar_ids)[:50]}
        return ts

    def matters(self, track_id: str) -> bool:
        """Whether an update of this track can change what the planner sees: it was relevant at
        the last selection, or it could be now (judged against the own ship of that selection).
        True before any selection."""
        rc = self.config.relevance
        with self._lock:
            if self._reference is None or not rc.enabled or track_id in self._relevant_ids:
                return True
            own, then_s, box, own_speed = self._reference
            kind, _, ident = track_id.partition(":")
            t = self._ais.get(int(ident)) if kind == "ais" and ident.isdigit() else self._radar.get(ident)
            if t is None:
                return False
            if t.sar is not None:
                return True
            st = t.state
            ve, vn = own.velocity_mps
            re = st.east_m - (own.east_m + ve * (st.stamp_s - own.stamp_s))
            rn = st.north_m - (own.north_m + vn * (st.stamp_s - own.stamp_s))
            if worst_case_gap_m(re, rn, st.speed_mps, own_speed, rc.horizon_s) > rc.reach_m:
                return False
            return box is None or distance_to_box_m(st.east_m, st.north_m, *box) - st.speed_mps * rc.horizon_s <= rc.reach_m

    def encounters(self, own: OwnShipState, now_s: float, area=None, own_max_speed_mps: float = 0.0) -> list[Encounter]:
        """Range, TCPA and DCPA to every relevant target at ``now_s`` (every live one with
        relevance off), nearest DCPA first."""
        ts = self.relevant_targets(own, now_s, area, own_max_speed_mps)
        if not ts:
            return []
        oe = own.east_m + own.velocity_mps[0] * (now_s - own.stamp_s)
        on = own.north_m + own.velocity_mps[1] * (now_s - own.stamp_s)
        res = []
        for t in ts:
            e, n = t.position_at(now_s)
            ve, vn = t.velocity_mps
            tcpa, dcpa = cpa(float(e) - oe, float(n) - on, ve - own.velocity_mps[0], vn - own.velocity_mps[1])
            res.append(Encounter(t.track_id, math.hypot(float(e) - oe, float(n) - on), float(tcpa), float(dcpa)))
        res.sort(key=lambda x: (x.dcpa_m, x.tcpa_s))
        return res

    def counts(self) -> dict[str, int]:
        with self._lock:
            return {"ais": len(self._ais), "radar": len(self._radar), "fused": len(self._radar_to_mmsi)}

    def association(self) -> dict[str, int]:
        with self._lock:
            return dict(self._radar_to_mmsi)

    def __len__(self) -> int:
        with self._lock:
            return len(self._ais) + len(self._radar) - len(self._radar_to_mmsi)

    # ------------------------------------------------------------------ internals (lock held)
    def _filter(self, tr: _Track, report: TargetState, sensor: str) -> None:
        if not self.config.filter:
            return
        noise = self._noise[sensor]
        last = tr.filtered_s.get(sensor)
        if tr.kf is not None and last is not None and 0.0 <= report.stamp_s - last < FILTER_MIN_INTERVAL_S:
            return
        tr.filtered_s[sensor] = report.stamp_s
        if tr.kf is None:
            tr.kf = CvFilter.from_report(report.east_m, report.north_m, report.speed_mps, report.course_rad,
                                         report.stamp_s, noise, self.config.target_accel_sigma_mps2)
        else:
            tr.kf.update(report.east_m, report.north_m, report.speed_mps, report.course_rad, report.stamp_s, noise)

    def _with_berth(self, st: TargetState, course_change_rad: float) -> TargetState:
        c = self.config
        if c.manoeuvre_berth_m > 0 and course_change_rad > math.radians(c.manoeuvre_course_change_deg):
            return replace(st, berth_extra_m=c.manoeuvre_berth_m)
        return st

    def manoeuvring(self, now_s: float | None = None) -> list[str]:
        """Ids of the targets that currently get the manoeuvre berth."""
        return [t.track_id for t in self.targets(now_s) if t.berth_extra_m > 0]

    def _full(self) -> bool:
        return len(self._ais) + len(self._radar) >= self.config.max_tracks

    def _evict(self) -> bool:
        """Drop the least recently heard track that is not a search-and-rescue device to make
        room; False if every held track is one.  O(tracks), and only at the cap."""
        victim, oldest = None, math.inf
        for t in (*self._ais.values(), *self._radar.values()):
            if t.sar is None and t.heard_s < oldest:
                victim, oldest = t, t.heard_s
        if victim is None:
            return False
        self._remove(victim.key)
        self.evicted += 1
        self.structure_version += 1
        return True

    def _remove(self, key: str) -> None:
        kind, _, ident = key.partition(":")
        if kind == "ais":
            mmsi = int(ident)
            del self._ais[mmsi]
            self._static.pop(mmsi, None)
            rid = self._mmsi_to_radar.pop(mmsi, None)
            if rid is not None:
                self._radar_to_mmsi.pop(rid, None)
        else:
            del self._radar[ident]
            mmsi = self._radar_to_mmsi.pop(ident, None)
            if mmsi is not None:
                self._mmsi_to_radar.pop(mmsi, None)

    def _merge_static(self, mmsi, length_m, beam_m, name):
        ln, bm, nm = self._static.get(mmsi, (None, None, None))
        self._static[mmsi] = (length_m if length_m else ln, beam_m if beam_m else bm, name or nm)

    def _gate(self, a: TargetState, b: TargetState, factor: float = 1.0) -> float | None:
        """Distance at the newer stamp if both gates pass, else None.  Plain float math:
        this runs for every radar update against every AIS target (hot path)."""
        c = self.config
        sa, ca = math.sin(a.course_rad), math.cos(a.course_rad)
        sb, cb = math.sin(b.course_rad), math.cos(b.course_rad)
        ave, avn = a.speed_mps * sa, a.speed_mps * ca
        bve, bvn = b.speed_mps * sb, b.speed_mps * cb
        dve, dvn = ave - bve, avn - bvn
        gv = c.gate_speed_mps * factor
        if dve * dve + dvn * dvn > gv * gv:
            return None
        t = a.stamp_s if a.stamp_s > b.stamp_s else b.stamp_s
        de = (a.east_m + ave * (t - a.stamp_s)) - (b.east_m + bve * (t - b.stamp_s))
        dn = (a.north_m + avn * (t - a.stamp_s)) - (b.north_m + bvn * (t - b.stamp_s))
        d2 = de * de + dn * dn
        g = c.gate_m * factor
        return math.sqrt(d2) if d2 <= g * g else None

    def _associate_radar(self, rid: str) -> None:
        r = self._radar[rid].state
        mmsi = self._radar_to_mmsi.get(rid)
        if mmsi is not None:
            if self._gate(r, self._ais[mmsi].state, self.config.release_factor) is not None:
                return
            del self._radar_to_mmsi[rid]
            del self._mmsi_to_radar[mmsi]
        best, best_d = None, math.inf
        for m, t in self._ais.items():
            if m in self._mmsi_to_radar:
                continue
            d = self._gate(r, t.state)
            if d is not None and d < best_d:
                best, best_d = m, d
        if best is not None:
            self._radar_to_mmsi[rid] = best
            self._mmsi_to_radar[best] = rid

    def _associate_ais(self, mmsi: int) -> None:
        a = self._ais[mmsi].state
        best, best_d = None, math.inf
        for rid, t in self._radar.items():
            if rid in self._radar_to_mmsi:
                continue
            d = self._gate(t.state, a)
            if d is not None and d < best_d:
                best, best_d = rid, d
        if best is not None:
            self._radar_to_mmsi[best] = mmsi
            self._mmsi_to_radar[mmsi] = best


def _estimate(tr: _Track) -> TargetState:
    """The track's state with the filter's kinematics (its newest report without a filter)."""
    kf = tr.kf
    if kf is None:
        return tr.state
    return replace(tr.state, east_m=float(kf.x[0]), north_m=float(kf.x[1]), speed_mps=kf.speed_mps, course_rad=kf.course_rad,
                   stamp_s=kf.t_s)
