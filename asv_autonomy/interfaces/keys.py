"""Zenoh key expressions of the wire contract (version ``@v1``).

All keys live under ``asv/@v1/{vessel_id}/...``.  ``@v1`` is a Zenoh *verbatim*
chunk: wildcards never match it, so a v1 subscriber (``asv/@v1/*/plan``) can
never receive v2 traffic by accident.  Note that ``asv/**`` does NOT match v1
keys either; subscribe to ``asv/@v1/**``.

The table in ``interfaces/keys.md`` is the language-neutral copy of this file;
``tests/unit/interfaces/test_interfaces_contract.py`` keeps them equal.
"""

from __future__ import annotations

import re

PREFIX = "asv"
VERSION = "@v1"

_ID_RE = re.compile(r"^[A-Za-z0-9_.:-]{1,64}$")


def check_id(value: str, what: str = "id") -> str:
    """Key chunks must not contain '/', wildcards, '$', '#', '?' or start with '@'."""
    if not isinstance(value, str) or not _ID_RE.fullmatch(value):    # fullmatch: "$" alone lets a trailing "\n" in
        raise ValueError(f"{what} {value!r} is not a valid key chunk (1-64 of A-Z a-z 0-9 _ . : -)")
    return value


def base(vessel_id: str) -> str:
    return f"{PREFIX}/{VERSION}/{check_id(vessel_id, 'vessel_id')}"


# ---- inputs to the node (published by sensors / simulators / operators)
def ownship_state(vessel_id: str) -> str:
    return f"{base(vessel_id)}/ownship/state"


def ais_track(vessel_id: str, mmsi: int | str) -> str:
    return f"{base(vessel_id)}/tracks/ais/{check_id(str(mmsi), 'mmsi')}"


def radar_track(vessel_id: str, track_id: str) -> str:
    return f"{base(vessel_id)}/tracks/radar/{check_id(track_id, 'track_id')}"


def ais_tracks_all(vessel_id: str) -> str:
    return f"{base(vessel_id)}/tracks/ais/*"


def radar_tracks_all(vessel_id: str) -> str:
    return f"{base(vessel_id)}/tracks/radar/*"


def ais_nmea(vessel_id: str) -> str:
    return f"{base(vessel_id)}/ais/nmea"


def goal_set(vessel_id: str) -> str:
    """Queryable (request/reply) and subscriber (fire-and-forget) for goals/routes."""
    return f"{base(vessel_id)}/goal/set"


def hold_set(vessel_id: str) -> str:
    """Queryable and subscriber for HOLD / RESUME requests."""
    return f"{base(vessel_id)}/hold/set"


# ---- outputs of the node
def goal_reply(vessel_id: str) -> str:
    """Where replies to fire-and-forget (put) goal requests are published."""
    return f"{base(vessel_id)}/goal/reply"


def plan(vessel_id: str) -> str:
    return f"{base(vessel_id)}/plan"


def plan_current(vessel_id: str) -> str:
    """Queryable returning the plan currently served."""
    return f"{base(vessel_id)}/plan/current"


def risk_map(vessel_id: str) -> str:
    return f"{base(vessel_id)}/risk/map"


def status(vessel_id: str) -> str:
    return f"{base(vessel_id)}/status"


def feed_status(vessel_id: str, feed: str) -> str:
    """Status of one feed bridge (``asv-autonomy bridge nmea --name FEED``)."""
    return f"{base(vessel_id)}/feeds/{check_id(feed, 'feed')}/status"


def alive(vessel_id: str, process: str) -> str:
    """Liveliness token of one process (``node``, ``sim``, ``traffic``, ``bridge``, ...)."""
    return f"{base(vessel_id)}/alive/{check_id(process, 'process')}"


def alive_all(vessel_id: str) -> str:
    return f"{base(vessel_id)}/alive/*"


# name -> (builder, publisher, kind, schema name or encoding note); mirrored in interfaces/keys.md
TABLE: dict[str, tuple[str, str, str, str]] = {
    "ownship/state": ("asv/@v1/{vessel_id}/ownship/state", "telemetry bridge", "put", "asv.ownship_state/v1"),
    "tracks/ais": ("asv/@v1/{vessel_id}/tracks/ais/{mmsi}", "AIS receiver / traffic sim", "put", "asv.ais_track/v1"),
    "tracks/radar": ("asv/@v1/{vessel_id}/tracks/radar/{track_id}", "radar tracker / traffic sim", "put", "asv.radar_track/v1"),
    "ais/nmea": ("asv/@v1/{vessel_id}/ais/nmea", "feed bridge / AIS receiver / traffic sim", "put", "text/plain: NMEA 0183 !AIVDM/!AIVDO lines, NMEA 4.0 tag blocks allowed"),
    "goal/set": ("asv/@v1/{vessel_id}/goal/set", "operator / mission", "query or put",
                 "asv.signed_request/v1 around asv.goal_request/v1"),
    "hold/set": ("asv/@v1/{vessel_id}/hold/set", "operator", "query or put",
                 "asv.signed_request/v1 around asv.hold_request/v1"),
    "goal/reply": ("asv/@v1/{vessel_id}/goal/reply", "node", "put; also the query reply", "asv.goal_reply/v1"),
    "plan": ("asv/@v1/{vessel_id}/plan", "node", "put", "asv.plan/v1"),
    "plan/current": ("asv/@v1/{vessel_id}/plan/current", "node", "queryable", "asv.plan/v1"),
    "risk/map": ("asv/@v1/{vessel_id}/risk/map", "node", "put", "asv.risk_map/v1"),
    "status": ("asv/@v1/{vessel_id}/status", "node", "put", "asv.status/v1"),
    "feeds/status": ("asv/@v1/{vessel_id}/feeds/{feed}/status", "feed bridge", "put", "asv.feed_status/v1"),
    "alive": ("asv/@v1/{vessel_id}/alive/{process}", "every process", "liveliness token", "-"),
}
