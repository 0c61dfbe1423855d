"""Alarms for the person on watch, from what the monitor receives.

Priorities as in bridge alert management (IMO MSC.302(87), IEC 62923): ``alarm`` (immediate
attention and action), ``warning`` (not immediately dangerous, may become so), ``caution``
(worth knowing).  Each alarm has a stable id, so a page can keep its acknowledgement while the
text (a CPA, an age) changes; :class:`AlarmBook` adds the time (on the data's clock) each one
was raised and forgets those that cleared.  Pure functions: the caller passes every fact in.

Target limits (ECDIS / OpenCPN style, configurable with :class:`AlarmLimits`): a target whose
closest point of approach is nearer than the limit within ``tcpa_s`` (default 6 minutes) is
*dangerous* (``alarm``); nearer than ``warn_factor`` times the limit, *close* (``warning``).
The default limit is each target's safety domain, the centre distance the planner must keep
(the target's hull radius + the own ship's safety radius + any manoeuvre berth), so the
alarm means "at this course and speed the boat would break the rule it plans by".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

LEVELS = ("alarm", "warning", "caution")
DEFAULT_SAFETY_RADIUS_M = 10.0
RANK = {lvl: i for i, lvl in enumerate(LEVELS)}

# the node's reasons for refusing an operator request (interfaces/commands.md), and a
# well-formed goal it cannot accept
OPERATOR_REFUSALS = ("unsigned", "unknown_key", "bad_mac", "not_yet_valid", "expired", "validity_too_long",
                     "issued_before_start", "replayed", "wrong_request", "rate_limited", "goal_rejected")


@dataclass(frozen=True)
class AlarmLimits:
    cpa_m: float | None = None        # None: each target's safety domain
    warn_factor: float = 2.0          # close (warning) below warn_factor * the CPA limit
    tcpa_s: float = 360.0             # only approaches within this time count
    cpa_horizon_s: float = 600.0      # CPA shown for approaches within this time
    safety_radius_m: float | None = None   # the own ship's; None: the scene's, else DEFAULT_SAFETY_RADIUS_M
    own_stale_s: float = 3.0          # own-ship position older than this on the data's clock: lost
    status_stale_s: float = 5.0       # the node publishes its status every second by default
    refused_window_s: float = 60.0    # refused operator requests are a warning this long

    def __post_init__(self):
        for name in ("warn_factor", "tcpa_s", "cpa_horizon_s", "safety_radius_m", "own_stale_s",
                     "status_stale_s", "refused_window_s"):
            x = getattr(self, name)
            if x is None and name == "safety_radius_m":
                continue
            if not (isinstance(x, (int, float)) and math.isfinite(x) and x > 0):
                raise ValueError(f"alarm limit {name} must be a positive number, got {x!r}")
        if self.cpa_m is not None and not (math.isfinite(self.cpa_m) and self.cpa_m > 0):
            raise ValueError(f"alarm limit cpa_m must be a positive number (or unset), got {self.cpa_m!r}")
        if self.warn_factor < 1:
            raise ValueError(f"alarm limit warn_factor must be at least 1, got {self.warn_factor!r}")

    def view(self) -> dict:
        return {"cpa_m": self.cpa_m, "warn_factor": self.warn_factor, "tcpa_s": self.tcpa_s,
                "safety_radius_m": self.safety_radius_m, "own_stale_s": self.own_stale_s,
                "status_stale_s": self.status_stale_s}


def target_danger(range_m: float, tcpa_s: float | None, dcpa_m: float, domain_m: float,
                  limits: AlarmLimits) -> str | None:
    """``alarm`` (dangerous), ``warning`` (close) or None for one target."""
    limit = limits.cpa_m if limits.cpa_m is not None else domain_m
    if range_m < limit:
        return "alarm"                      # inside the limit now, closing or not
    if tcpa_s is None or not 0.0 < tcpa_s <= limits.tcpa_s:
        return None
    if dcpa_m < limit:
        return "alarm"
    if dcpa_m < limits.warn_factor * limit:
        return "warning"
    return None


def _mmss(s: float) -> str:
    s = max(0, int(round(s)))
    return f"{s // 60}:{s % 60:02d}"


def target_name(t: dict) -> str:
    """What a watch officer calls a target: its AIS name, else its MMSI, else its radar track."""
    if t.get("name"):
        return str(t["name"])
    if t.get("mmsi") is not None:
        return f"MMSI {t['mmsi']}"
    return f"radar {t.get('radar_id') or t.get('id')}"


def vessel_alarms(*, online: bool, node_seen: bool, status, status_age_s: float | None,
                  own_age_s: float | None, targets: list[dict], plan_check: dict | None,
                  refused_recent: dict, limits: AlarmLimits) -> list[dict]:
    """The active alarms of one vessel, most urgent first: [{id, level, text, target?}]."""
    out: list[dict] = []

    def add(aid, level, text, **kw):
        out.append({"id": aid, "level": level, "text": text, **kw})

    if node_seen and not online:
        add("node_offline", "alarm", "NODE OFFLINE: its liveliness token is gone")
    if status is not None and status_age_s is not None and status_age_s > limits.status_stale_s:
        add("status_stale", "alarm", f"NODE STATUS LOST: last one {status_age_s:.0f} s ago")
    if own_age_s is not None and own_age_s > limits.own_stale_s:
        add("own_stale", "alarm", f"OWN-SHIP POSITION LOST: last fix {own_age_s:.0f} s ago")
    for t in targets:
        if t.get("danger") is None:
            continue
        c = t.get("cpa")
        limit = limits.cpa_m if limits.cpa_m is not None else t.get("domain_m")
        if c is not None:
            what = f"CPA {c['dcpa_m']:.0f} m in {_mmss(c['tcpa_s'])}"
        else:
            what = f"inside {limit:.0f} m now ({t['range_m']:.0f} m)"
        head = "DANGEROUS" if t["danger"] == "alarm" else "CLOSE"
        add(f"cpa:{t['key']}", t["danger"], f"{head} {target_name(t)}: {what} (limit {limit:.0f} m)",
            target=t["key"])
    if plan_check is not None and not plan_check.get("valid", True):
        what = {"target_domain": "enters a target's domain", "land_clearance": "too close to land"}.get(
            plan_check.get("reason"), plan_check.get("reason"))
        add("plan_check", "alarm", f"PLAN UNSAFE (monitor's own check): {what}: {plan_check.get('detail') or ''}"
            .rstrip(": "))
    st = status
    if st is not None:
        if st.alarm or st.state == "alarm":
            add("no_plan", "alarm", f"NO VALIDATED PLAN, vessel asked to hold: {st.reason}")
        elif st.state == "holding":
            add("holding", "warning", f"HOLDING: {st.reason}")
        elif st.state in ("starting", "waiting", "planning"):
            add("node_state", "caution", f"node {st.state}: {st.reason}")
        pr = st.progress or {}
        if pr.get("state") == "stalled":
            add("not_following", "alarm", f"NOT FOLLOWING THE PLAN: no headway for {pr.get('stalled_s', 0):.0f} s "
                                          f"while the plan asks {pr.get('commanded_mps', 0):.1f} m/s")
        elif pr.get("state") == "behind":
            add("not_following", "warning", f"BEHIND THE PLAN by {pr.get('lag_s', 0):.0f} s "
                                            f"({pr.get('xtrack_m', 0):.0f} m off its path)")
        vh = st.vehicle if isinstance(st.vehicle, dict) else {}
        link = vh.get("link")
        if link in ("down", "connected"):
            add("autopilot_link", "alarm", f"AUTOPILOT LINK LOST (link {link}"
                                           + (f", mode {vh['mode']}" if vh.get("mode") else "") + ")")
        if vh.get("alarm"):
            add("autopilot_alarm", "alarm", f"AUTOPILOT: {vh['alarm']}")
        if vh.get("warning"):
            add("autopilot_warning", "caution", f"autopilot: {vh['warning']}")
    n_refused = sum(refused_recent.values())
    if n_refused:
        why = ", ".join(f"{k} {v}" for k, v in sorted(refused_recent.items()))
        add("refused", "warning", f"NODE REFUSED {n_refused} OPERATOR REQUEST{'S' if n_refused > 1 else ''} "
                                  f"in the last {limits.refused_window_s:.0f} s ({why})")
    out.sort(key=lambda a: RANK[a["level"]])        # stable: within a level, in the order above
    return out


class AlarmBook:
    """When each active alarm was raised (data clock); an alarm that clears and comes back is new."""

    def __init__(self):
        self._since: dict[str, tuple[float, str]] = {}

    def stamp(self, alarms: list[dict], now_s: float) -> list[dict]:
        seen = {}
        out = []
        for a in alarms:
            since, level = self._since.get(a["id"], (now_s, a["level"]))
            if RANK[a["level"]] < RANK[level]:
                since = now_s                  # escalated (close -> dangerous): raised again
            seen[a["id"]] = (since, a["level"])
            out.append({**a, "since_utc_s": round(since, 3)})
        self._since = seen
        return out
