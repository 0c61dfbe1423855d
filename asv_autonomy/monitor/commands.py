"""Signed operator commands from the monitor page: goal, route, clear, hold, resume.

Only a monitor started with an operator key (``asv-autonomy monitor --operator-key FILE``) has
a :class:`Commander`; without one the monitor is read-only.  The HTTP side (server.py) decides
whether a request may come from the page at all (Host, Origin, the session's CSRF token); this
checks what it asks for, signs it with the operator key (interfaces/commands.md) and asks the
node, which verifies it like any other operator request.
"""

from __future__ import annotations

import logging
import math
import time

from asv_autonomy.interfaces.command_auth import load_operator_key, sign_message
from asv_autonomy.node.command_cli import ask_node, make_request
from asv_autonomy.interfaces.keys import check_id

log = logging.getLogger(__name__)

ACTIONS = ("goal", "route", "clear", "hold", "resume")
_FIELDS = {"action", "vessel_id", "east_m", "north_m", "datum", "lat_deg", "lon_deg", "reason", "points", "radius_m"}
MAX_ROUTE_POINTS = 50


class CommandError(ValueError):
    """A request the monitor will not sign: the message says why (HTTP 400)."""


def _number(body: dict, name: str) -> float:
    x = body.get(name)
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise CommandError(f"{name}: expected a finite number, got {x!r}")
    return float(x)


class Commander:
    """Signs the page's requests with one operator key and sends them to the node as queries."""

    def __init__(self, session, key_path, key_id: str | None = None, *, vessel_ids=None, state=None,
                 timeout_s: float = 3.0, validity_s: float = 10.0):
        self.key_id, self._key = load_operator_key(key_path, key_id)     # KeyFileError: reported by the caller
        self._session = session
        self._vessels = set(vessel_ids) if vessel_ids else None
        self._state = state
        self.timeout_s = float(timeout_s)
        self.validity_s = float(validity_s)

    def _route_points(self, body: dict) -> tuple[tuple[float, float], ...]:
        pts = body.get("points")
        if not isinstance(pts, list) or not 1 <= len(pts) <= MAX_ROUTE_POINTS:
            raise CommandError(f"points: expected a list of 1 to {MAX_ROUTE_POINTS} waypoints")
        out = []
        for i, p in enumerate(pts):
            if not isinstance(p, dict) or set(p) - {"east_m", "north_m", "lat_deg", "lon_deg"}:
                raise CommandError(f"points[{i}]: expected {{east_m, north_m}} or {{lat_deg, lon_deg}}")
            try:
                out.append(self._goal_point({**p, "datum": body.get("datum")}))
            except CommandError as exc:
                raise CommandError(f"points[{i}]: {exc}") from None
        return tuple(out)

    def _goal_point(self, body: dict) -> tuple[float, float]:
        if "lat_deg" in body or "lon_deg" in body:
            lat, lon = _number(body, "lat_deg"), _number(body, "lon_deg")
        else:
            # a click on the map: metres in the frame the page drew, whose datum it names
            e, n = _number(body, "east_m"), _number(body, "north_m")
            datum = self._state.datum if self._state is not None else None
            page = body.get("datum")
            if datum is None:
                raise CommandError("the monitor has no map datum yet: give lat_deg and lon_deg")
            if not isinstance(page, dict):
                raise CommandError("datum: expected {lat_deg, lon_deg} of the map the point was picked on")
            if abs(_number(page, "lat_deg") - datum.lat_deg) > 1e-9 or abs(_number(page, "lon_deg") - datum.lon_deg) > 1e-9:
                raise CommandError("the map's datum changed since the page drew it: pick the point again")
            lat, lon = datum.to_wgs84(e, n)
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise CommandError(f"goal ({lat}, {lon}) is not a WGS84 position")
        return float(lat), float(lon)

    def handle(self, body) -> tuple[int, dict]:
        """The page's JSON request -> (HTTP status, JSON reply)."""
        try:
            if not isinstance(body, dict):
                raise CommandError("expected a JSON object")
            extra = set(body) - _FIELDS
            if extra:
                raise CommandError(f"unknown fields: {', '.join(sorted(extra))}")
            action = body.get("action")
            if action not in ACTIONS:
                raise CommandError(f"action: expected one of {', '.join(ACTIONS)}, got {action!r}")
            vid = body.get("vessel_id")
            try:
                check_id(vid, "vessel_id")
            except ValueError as exc:
                raise CommandError(str(exc)) from None
            if self._vessels is not None and vid not in self._vessels:
                raise CommandError(f"vessel {vid!r} is not one this monitor watches")
            points = ((self._goal_point(body),) if action == "goal" else
                      self._route_points(body) if action == "route" else ())
            radius = body.get("radius_m")
            if radius is not None:
                radius = _number(body, "radius_m")
            reason = body.get("reason")
            if reason is not None and (not isinstance(reason, str) or len(reason) > 200):
                raise CommandError("reason: expected text of at most 200 characters")
            if action == "hold" and not reason:
                reason = "operator hold from the monitor"
            now = time.time()
            rid = f"monitor-{action}-{int(now * 1000)}"
            key, msg = make_request(action, vid, now, points, reason=reason, request_id=rid, radius_m=radius)
            payload = sign_message(msg, self.key_id, self._key, validity_s=self.validity_s, now_utc_s=now)
        except (CommandError, ValueError) as exc:
            return 400, {"error": str(exc)}
        try:
            rep = ask_node(self._session, key, payload, self.timeout_s)
        except Exception as exc:       # zenoh.ZError: the session is closing
            log.warning("monitor: %s request not sent: %s", action, exc)
            return 502, {"error": f"not sent: {exc}"}
        if rep is None:
            return 504, {"error": f"no reply from {vid}'s node within {self.timeout_s:g} s"}
        log.info("monitor: %s %s for %s: %s", action, "accepted" if rep.accepted else "refused", vid, rep.reason)
        return 200, {"accepted": rep.accepted, "reason": rep.reason, "request_id": rid}
