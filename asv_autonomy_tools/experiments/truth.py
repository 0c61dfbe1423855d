"""The node's picture against the truth, through a recorded simulated run.

`asv-autonomy plan RUN --truth [FROM:TO[:STEP]]`.  When a failing seed of ``bench safety`` passes a
target inside its safety domain, two different things can be wrong: the boat was not where its
plan had it (following: latency, the autopilot, the join), or the target was not where the node
thought it was (the estimate: sensor noise, a turn, stale reports).  The plan check only ever
sees the second kind through the node's eyes; this compares both with the truth, step by step.

In the simulator the truth is in the recording itself:

* the own-ship state it publishes is exact (no noise);
* its AIS reports (``asv.ais_track/v1``) are the targets' exact positions, speeds and courses at
  their stamps.  Between two reports a target sails on its course, or - the simulator's targets
  turn on the spot at a route point - turns once where the two reports' lines meet (flagged
  ``turning``: exact only as far as that assumption holds).

Each row: where the boat was, how far from its followed plan's schedule and curve, and per target
the node's estimate error and the domain distance (centre distance minus hull radius, what the
campaign scores) by the truth and by the estimate.  One pass over the recording
(:class:`replay_plan.Replayer`): the node's ingest is the node's own.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

# An AIS report further than this from where the one before put the target (sailing on) marks a turn.
TURN_TOLERANCE_M = 0.05
# Beyond the last report the truth is extrapolated at most this long.
EXTRAPOLATE_S = 10.0


@dataclass(frozen=True)
class TargetTruth:
    mmsi: int
    track_id: str | None            # the node's target for it; None: the node held none
    true_domain_m: float
    est_domain_m: float | None
    est_error_m: float | None       # node's estimate of the centre, from the true centre
    turning: bool                   # the truth here is interpolated through a turn


@dataclass(frozen=True)
class TruthRow:
    t_s: float
    boat_east_m: float
    boat_north_m: float
    plan_id: str | None             # the plan the node had published last
    off_schedule_m: float | None    # boat from where that plan's schedule had it at t
    off_curve_m: float | None       # boat from the nearest point of that plan's curve
    targets: tuple[TargetTruth, ...]


class _Line:
    """A target's exact reports: (t_s, east_m, north_m, v_east, v_north), sorted by time."""

    def __init__(self, mmsi: int, radius_m: float, reps):
        self.mmsi, self.radius_m = mmsi, radius_m
        self.reps = sorted(reps)
        self.ts = [r[0] for r in self.reps]

    def at(self, t: float) -> tuple[float, float, bool] | None:
        """(east, north, turning) at ``t``, or None outside the reports."""
        k = bisect.bisect_right(self.ts, t) - 1
        if k < 0:
            return None
        t0, e0, n0, ve0, vn0 = self.reps[k]
        if k + 1 >= len(self.reps):
            if t - t0 > EXTRAPOLATE_S:
                return None
            return e0 + ve0 * (t - t0), n0 + vn0 * (t - t0), False
        t1, e1, n1, ve1, vn1 = self.reps[k + 1]
        if math.hypot(e0 + ve0 * (t1 - t0) - e1, n0 + vn0 * (t1 - t0) - n1) <= TURN_TOLERANCE_M:
            return e0 + ve0 * (t - t0), n0 + vn0 * (t - t0), False
        # one turn between the reports: where the line sailed from report k meets the one into k+1
        det = ve1 * vn0 - ve0 * vn1                           # solve p0 + v0 a = p1 + v1 b for (a, b)
        if abs(det) > 1e-9:
            de, dn = e1 - e0, n1 - n0
            a = (de * (-vn1) + ve1 * dn) / det
            if 0.0 <= a <= t1 - t0:
                if t <= t0 + a:
                    return e0 + ve0 * (t - t0), n0 + vn0 * (t - t0), True
                return e1 + ve1 * (t - t1), n1 + vn1 * (t - t1), True
        w = (t - t0) / (t1 - t0) if t1 > t0 else 0.0         # no single turn fits: straight between them
        return e0 + w * (e1 - e0), n0 + w * (n1 - n0), True


def _truth_lines(replayer) -> tuple[dict[int, _Line], list[tuple[float, float, float]]]:
    """The AIS reports (per MMSI) and the own-ship states (t, east, north) of the recording,
    decoded as the node decodes them."""
    from asv_autonomy.monitor.record import payload_of
    from asv_autonomy.interfaces import wire
    from asv_autonomy.world.tracks import TargetState
    datum, epoch = replayer.scenario.datum, replayer.epoch
    reps: dict[int, list] = {}
    radius: dict[int, float] = {}
    own: list[tuple[float, float, float]] = []
    for rec in replayer.records:
        if rec.get("ch") != "data" or rec.get("kind") != "put":
            continue
        key = rec.get("key", "")
        if key != replayer.ownship_key and not key.startswith(replayer.ais_prefix):
            continue
        try:
            if key == replayer.ownship_key:
                o = wire.decode_ownship_state(payload_of(rec))
            else:
                o = wire.decode_ais_track(payload_of(rec))
        except (wire.WireError, TypeError):      # TypeError: a sample without a payload
            continue
        e, n = (float(x) for x in datum.to_enu(o.lat_deg, o.lon_deg))
        t = o.stamp_utc_s - epoch
        if key == replayer.ownship_key:
            own.append((t, e, n))
            continue
        c = math.radians(o.course_deg)
        reps.setdefault(o.mmsi, []).append((t, e, n, o.speed_mps * math.sin(c), o.speed_mps * math.cos(c)))
        dims = {k: v for k, v in (("length_m", o.length_m), ("beam_m", o.beam_m)) if v is not None}
        radius[o.mmsi] = TargetState("", e, n, o.speed_mps, c, **dims).radius_m    # the hull the node takes
    own.sort()
    return {m: _Line(m, radius[m], r) for m, r in reps.items()}, own


@dataclass(frozen=True)
class Trace:
    rows: tuple[TruthRow, ...]
    safety_radius_m: float          # the run's own safety radius: a domain distance below it is a violation


def trace(path, t_from_s: float | None = None, t_to_s: float | None = None, step_s: float = 0.5,
          *, node_sets=()) -> Trace:
    """Rows every ``step_s`` simulated seconds from ``t_from_s`` to ``t_to_s`` (default: the run's
    own-ship states, first to last).  ``node_sets`` as replay_point's."""
    from asv_autonomy.geo import polyline_distance
    from asv_autonomy_tools.experiments.replay_plan import ReplayError, Replayer, plan_from_msg

    if not (math.isfinite(step_s) and step_s > 0):
        raise ReplayError(f"the step must be > 0 s, got {step_s!r}")
    r = Replayer(path, node_sets=node_sets)
    try:
        lines, own = _truth_lines(r)
        if len(own) < 2:
            raise ReplayError("the recording holds fewer than two own-ship states: nothing to compare")
        if not lines:
            raise ReplayError("the recording holds no AIS reports: no truth for the targets")
        ot = np.array([o[0] for o in own])
        oe, on = np.array([o[1] for o in own]), np.array([o[2] for o in own])
        t0 = ot[0] if t_from_s is None else max(float(t_from_s), ot[0])
        t1 = ot[-1] if t_to_s is None else min(float(t_to_s), ot[-1])
        if not t1 >= t0:
            raise ReplayError(f"no own-ship state between {t_from_s} and {t_to_s} s (the run has "
                              f"{ot[0]:.1f}-{ot[-1]:.1f} s)")
        datum, epoch = r.scenario.datum, r.epoch
        followed = None                     # the Plan of r.followed_msg, its times in simulated seconds
        rows = []
        for t in np.arange(t0, t1 + 1e-9, step_s):
            t = float(t)
            r.feed_until(t)
            be, bn = float(np.interp(t, ot, oe)), float(np.interp(t, ot, on))
            msg = r.followed_msg
            plan_id = off_s = off_c = None
            if msg is not None:
                if followed is None or followed.plan_id != msg.plan_id:
                    followed = plan_from_msg(msg, datum, lambda utc: utc - epoch)
                tr = followed.trajectory
                plan_id = msg.plan_id
                off_s = float(math.hypot(np.interp(t, tr.t_s, tr.east_m) - be, np.interp(t, tr.t_s, tr.north_m) - bn))
                off_c = float(polyline_distance([be, bn], np.column_stack([tr.east_m, tr.north_m]))[0])
            now = r.clock.now_s()
            held = {tg.mmsi: tg for tg in r.node.store.targets(now) if tg.mmsi is not None}
            tts = []
            for mmsi, line in sorted(lines.items()):
                truth = line.at(t)
                if truth is None:
                    continue
                te, tn, turning = truth
                true_dom = math.hypot(te - be, tn - bn) - line.radius_m
                est = held.get(mmsi)
                if est is None:
                    tts.append(TargetTruth(mmsi, None, true_dom, None, None, turning))
                    continue
                ee, en = (float(x) for x in est.position_at(now))
                tts.append(TargetTruth(mmsi, est.track_id, true_dom, math.hypot(ee - be, en - bn) - est.radius_m,
                                       math.hypot(ee - te, en - tn), turning))
            rows.append(TruthRow(t, be, bn, plan_id, off_s, off_c, tuple(tts)))
        return Trace(tuple(rows), float(r.scenario.limits.safety_radius_m))
    finally:
        r.close()


def _f(x, fmt="{:.2f}") -> str:
    return "-" if x is None else fmt.format(x)


def describe(tr: Trace) -> list[str]:
    """A table (one line per row and target) and, per target, the true closest approach."""
    rows, safety_radius_m = tr.rows, tr.safety_radius_m
    out = ["    t s  plan          off sched m  off curve m  target        true dom m  est dom m  est err m"]
    for row in rows:
        head = f"{row.t_s:7.1f}  {row.plan_id or '-':12.12s}  {_f(row.off_schedule_m):>11s}  {_f(row.off_curve_m):>11s}"
        for k, tt in enumerate(row.targets):
            lead = head if k == 0 else " " * len(head)
            flag = " (turning)" if tt.turning else ""
            mark = " <" if tt.true_domain_m < safety_radius_m else ""
            out.append(f"{lead}  {tt.track_id or f'mmsi {tt.mmsi}':12.12s}  {tt.true_domain_m:10.2f}  "
                       f"{_f(tt.est_domain_m):>9s}  {_f(tt.est_error_m):>9s}{flag}{mark}")
        if not row.targets:
            out.append(head)
    mmsis = sorted({tt.mmsi for row in rows for tt in row.targets})
    for mmsi in mmsis:
        seen = [(row, tt) for row in rows for tt in row.targets if tt.mmsi == mmsi]
        row, tt = min(seen, key=lambda p: p[1].true_domain_m)
        errs = [x.est_error_m for _, x in seen if x.est_error_m is not None]
        near = [(rw, x) for rw, x in seen if x.true_domain_m < safety_radius_m + 5.0]
        near_err = [x.est_error_m for _, x in near if x.est_error_m is not None]
        near_off = [rw.off_schedule_m for rw, _ in near if rw.off_schedule_m is not None]
        verdict = "inside the safety domain" if tt.true_domain_m < safety_radius_m else "outside the safety domain"
        out.append(f"mmsi {mmsi} ({tt.track_id or 'not held'}): true closest {tt.true_domain_m:.2f} m at t={row.t_s:.1f} s "
                   f"({verdict}, {safety_radius_m:g} m); the node's estimate then {_f(tt.est_domain_m)} m, "
                   f"{_f(tt.est_error_m)} m off; boat {_f(row.off_schedule_m)} m off its plan's schedule, "
                   f"{_f(row.off_curve_m)} m off its curve")
        if errs:
            out.append(f"  estimate error over the run: median {np.median(errs):.2f} m, max {max(errs):.2f} m"
                       + (f"; within {safety_radius_m + 5:g} m of domain: max {max(near_err):.2f} m, boat off schedule "
                          f"max {max(near_off):.2f} m" if near_err and near_off else ""))
    return out


def run_cli(args) -> int:
    """`asv-autonomy plan RECORDING --truth FROM:TO[:STEP]`; returns the exit code."""
    import sys
    from asv_autonomy.planning.settings import parse_section_overrides
    from asv_autonomy_tools.experiments.replay_plan import NODE_SET_SECTIONS, ReplayError, _section, parse_time_range
    try:
        t_from, t_to, step = parse_time_range(args.truth)
        parse_section_overrides(args.set, ("replan", "ingest"))       # only the node's ingest matters here
        bare = [x for x in args.set if _section(x) not in NODE_SET_SECTIONS]
        if bare:
            raise ReplayError(f"--truth re-plans nothing: --set takes ingest.KEY=VALUE (or replan.) only, got {bare[0]!r}")
        tr = trace(args.scenario, t_from, t_to, step, node_sets=[str(x) for x in args.set])
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for line in describe(tr):
        print(line)
    return 0
