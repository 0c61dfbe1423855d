"""Typed wire messages, their encoders/decoders, and the JSON Schemas in ``interfaces/``.

One field table per message (``SPECS``) drives three things, so they cannot drift
apart: the JSON Schema files (generated: ``python -m asv_autonomy.interfaces.wire
--write-schemas interfaces/schemas``; a test checks the files on disk are equal),
the decoders' validation, and the encoders' self-check.  The typed dataclasses
below carry exactly the same field names (tested too).

Conventions on the wire: JSON (UTF-8), Zenoh encoding ``application/json;<schema>``,
every message carries ``schema``, ``vessel_id``, ``stamp_utc_s`` (UTC seconds
since the Unix epoch) and ``frame``.  Positions are WGS84 degrees; headings and
courses are degrees from true north, clockwise, in [0, 360]; speeds m/s.

Decoders never raise anything but :class:`WireError`, whose ``reason`` is a
short machine-readable token that the node counts in its status message.
This module is pure apart from JSON (no zenoh import), so simulators and
monitors can use it cheaply.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field, fields
from typing import Any

from asv_autonomy.planning.types import FALLBACKS

SCHEMA_ID_BASE = "https://asv-autonomy.invalid/interfaces/schemas/"
JSON_ENCODING = "application/json"

# Reasons a decoder rejects a message (the keys of the status 'rejected' counters).
REASONS = (
    "oversized", "malformed_json", "not_an_object", "wrong_schema", "unknown_field",
    "missing_field", "wrong_type", "non_finite", "out_of_range", "too_long", "bad_id",
    "speed_limit", "stamp_future", "stamp_past", "out_of_order", "vessel_mismatch", "bad_nmea",
    # operator requests (asv.signed_request/v1, node/command_auth.py): refused before they act
    "unsigned", "unknown_key", "bad_mac", "not_yet_valid", "expired", "validity_too_long",
    "issued_before_start", "replayed", "wrong_request", "rate_limited",
)


class WireError(ValueError):
    """A message was rejected.  ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, detail: str, stamp_utc_s: float | None = None):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail
        self.stamp_utc_s = stamp_utc_s     # the offending stamp, for stamp_future / stamp_past


@dataclass(frozen=True)
class DecodeLimits:
    """Sanity limits beyond the schema (configurable in the node's ``[ingest]``)."""

    max_payload_bytes: int = 65536
    max_speed_mps: float = 30.0        # ~58 kn: faster than any craft we share water with
    max_future_s: float = 5.0          # clock skew tolerated for stamps ahead of ours
    max_age_s: float = 120.0           # older than this is history, not a track


DEFAULT_LIMITS = DecodeLimits()


# --------------------------------------------------------------------------- field specs
@dataclass(frozen=True)
class F:
    """One field.  kind: number, integer, string, boolean, object, array, map, any."""

    name: str
    kind: str
    desc: str
    required: bool = True
    lo: float | None = None
    hi: float | None = None
    enum: tuple | None = None
    const: Any = None
    max_len: int | None = None           # strings: characters; arrays/maps: items
    pattern: str | None = None
    nullable: bool = False
    items: Any = None                    # arrays: an F (name ignored); objects: tuple[F, ...]
    min_items: int = 0


_ID_PATTERN = r"^[A-Za-z0-9_.:-]{1,64}$"
_TEXT_PATTERN = r"^[^\u0000-\u001f\u007f]*$"      # printable: no line breaks to forge a log line with
_LAT = dict(lo=-90.0, hi=90.0)
_LON = dict(lo=-180.0, hi=180.0)
_DEG = dict(lo=0.0, hi=360.0)
_STAMP = dict(lo=0.0, hi=1e11)
_NUM_ARRAY_MAX = 100_000


def _envelope(schema: str, frame: tuple[str, ...], what: str) -> tuple[F, ...]:
    return (
        F("schema", "string", f"Message type and version; always {schema!r}.", const=schema),
        F("vessel_id", "string", "The own vessel this message is about (same as in the key).", pattern=_ID_PATTERN),
        F("stamp_utc_s", "number", f"UTC time, seconds since the Unix epoch, of {what}.", **_STAMP),
        F("frame", "string", "Coordinate frame of positions in this message.", enum=frame),
    )


WAYPOINT = (
    F("lat_deg", "number", "WGS84 latitude, degrees.", **_LAT),
    F("lon_deg", "number", "WGS84 longitude, degrees.", **_LON),
)

_NUMS = F("", "array", "", items=F("", "number", ""), max_len=_NUM_ARRAY_MAX)


def _num_array(name: str, desc: str, **kw) -> F:
    return F(name, "array", desc, items=F("", "number", "", **kw), max_len=_NUM_ARRAY_MAX)


TRAJECTORY = (
    _num_array("t_utc_s", "Sample times, UTC seconds.", **_STAMP),
    _num_array("lat_deg", "Sample latitudes, WGS84 degrees.", **_LAT),
    _num_array("lon_deg", "Sample longitudes, WGS84 degrees.", **_LON),
    _num_array("heading_deg", "Path heading at each sample, degrees from north clockwise.", **_DEG),
    _num_array("speed_mps", "Commanded speed at each sample, m/s.", lo=0.0, hi=100.0),
    _num_array("curvature_1pm", "Signed curvature, 1/m (positive = turning to starboard)."),
    _num_array("arc_length_m", "Distance along the path from the start, m.", lo=0.0),
)

SPECS: dict[str, tuple[F, ...]] = {
    "asv.ownship_state/v1": _envelope("asv.ownship_state/v1", ("wgs84",), "the measurement") + (
        F("lat_deg", "number", "WGS84 latitude, degrees.", **_LAT),
        F("lon_deg", "number", "WGS84 longitude, degrees.", **_LON),
        F("heading_deg", "number", "Heading (bow direction), degrees from true north, clockwise.", **_DEG),
        F("speed_mps", "number", "Speed over ground, m/s.", lo=0.0, hi=100.0),
        F("course_deg", "number", "Course over ground, degrees from true north, clockwise; absent = heading.",
          required=False, **_DEG),
        F("source", "string", "Producer, e.g. 'autopilot', 'gnss', 'sim'.", required=False, max_len=64),
    ),
    "asv.ais_track/v1": _envelope("asv.ais_track/v1", ("wgs84",), "the position report") + (
        F("mmsi", "integer", "Maritime Mobile Service Identity of the target.", lo=0, hi=999_999_999),
        F("lat_deg", "number", "WGS84 latitude, degrees.", **_LAT),
        F("lon_deg", "number", "WGS84 longitude, degrees.", **_LON),
        F("course_deg", "number", "Course over ground, degrees from true north, clockwise.", **_DEG),
        F("speed_mps", "number", "Speed over ground, m/s.", lo=0.0, hi=100.0),
        F("heading_deg", "number", "True heading, degrees; absent if not available.", required=False, **_DEG),
        F("length_m", "number", "Overall length, m.", required=False, lo=0.0, hi=600.0),
        F("beam_m", "number", "Beam, m.", required=False, lo=0.0, hi=100.0),
        F("name", "string", "Vessel name from static data.", required=False, max_len=64),
        F("nav_status", "integer", "AIS navigational status 0-15.", required=False, lo=0, hi=15),
    ),
    "asv.radar_track/v1": _envelope("asv.radar_track/v1", ("wgs84",), "the track update") + (
        F("track_id", "string", "Tracker-assigned id, stable while the track lives.", pattern=_ID_PATTERN),
        F("lat_deg", "number", "WGS84 latitude, degrees.", **_LAT),
        F("lon_deg", "number", "WGS84 longitude, degrees.", **_LON),
        F("course_deg", "number", "Course over ground, degrees from true north, clockwise.", **_DEG),
        F("speed_mps", "number", "Speed over ground, m/s.", lo=0.0, hi=100.0),
        F("length_m", "number", "Estimated extent, m.", required=False, lo=0.0, hi=600.0),
        F("beam_m", "number", "Estimated beam, m.", required=False, lo=0.0, hi=100.0),
    ),
    "asv.goal_request/v1": _envelope("asv.goal_request/v1", ("wgs84",), "the request") + (
        F("goal_id", "string", "Requester-chosen id, echoed in the reply and in plans.", pattern=_ID_PATTERN),
        F("action", "string", "'set' replaces the goal/route; 'clear' removes it (the node holds).",
          enum=("set", "clear")),
        F("waypoints", "array", "The goal (one waypoint) or route (several, visited in order). Empty for 'clear'.",
          items=F("", "object", "", items=WAYPOINT), max_len=1000),
        F("radius_m", "number", "Acceptance radius around each waypoint, m.", required=False, lo=0.5, hi=1000.0),
    ),
    "asv.hold_request/v1": _envelope("asv.hold_request/v1", ("none",), "the request") + (
        F("request_id", "string", "Requester-chosen id, echoed in the reply.", pattern=_ID_PATTERN),
        F("action", "string", "'hold': the node commands the vehicle to hold and serves no plan until "
          "'resume'; 'resume': plan for the current goal again.", enum=("hold", "resume")),
        F("reason", "string", "Why (shown in the node's status and log).", required=False, max_len=200,
          pattern=_TEXT_PATTERN),
    ),
    "asv.signed_request/v1": (
        F("schema", "string", "Message type and version; always 'asv.signed_request/v1'.",
          const="asv.signed_request/v1"),
        F("vessel_id", "string", "The vessel the request is for (same as in the key).", pattern=_ID_PATTERN),
        F("key_id", "string", "Which operator key made the MAC (an entry of the node's operator keyring).",
          pattern=_ID_PATTERN),
        F("nonce", "string", "128 random bits, 32 lowercase hex digits; never reused with a key.",
          pattern=r"^[0-9a-f]{32}$"),
        F("issued_ms", "integer", "When the request was signed, UTC milliseconds since the Unix epoch.",
          lo=0, hi=10**14),
        F("expires_ms", "integer", "Not valid after this, UTC milliseconds since the Unix epoch; at most "
          "the node's command.max_validity_s after issued_ms.", lo=0, hi=10**14),
        F("body_schema", "string", "The schema of the request inside.",
          enum=("asv.goal_request/v1", "asv.hold_request/v1")),
        F("body", "string", "The request inside: its JSON bytes in standard base64 (with padding).",
          max_len=60_000, pattern=r"^[A-Za-z0-9+/]*={0,2}$"),
        F("mac", "string", "HMAC-SHA256 with the operator key over the canonical bytes (interfaces/commands.md), "
          "64 lowercase hex digits.", pattern=r"^[0-9a-f]{64}$"),
    ),
    "asv.goal_reply/v1": _envelope("asv.goal_reply/v1", ("none",), "the decision") + (
        F("goal_id", "string", "The id of the request (or 'unknown' if it could not be read).", max_len=64),
        F("accepted", "boolean", "Whether the goal is now the node's goal."),
        F("reason", "string", "Why not (or 'ok').", max_len=512),
    ),
    "asv.plan/v1": _envelope("asv.plan/v1", ("wgs84",), "plan creation") + (
        F("plan_id", "string", "Unique id of this plan.", max_len=64),
        F("goal_id", "string", "Goal/route this plan heads for.", max_len=64),
        F("trigger", "string", "Why this replan happened: period, new_target, target_changed, risk, goal, "
          "deviation, no_plan, invalid.", max_len=32),
        F("snapshot_utc_s", "number", "UTC time of the world snapshot the plan was computed from.", **_STAMP),
        F("alpha", "number", "Length/risk weight alpha (1 = shortest, 0 = minimum risk).", lo=0.0, hi=1.0),
        F("beta", "number", "Risk scale beta.", lo=0.0),
        F("waypoints", "array", "Raw RA-RRT* waypoints, start to goal.",
          items=F("", "object", "", items=WAYPOINT), max_len=10_000),
        F("trajectory", "object", "Time-parameterised smoothed path, columnar (all arrays the same length).",
          items=TRAJECTORY),
        _num_array("hazard_along", "Hazard h = sum of event probabilities at each trajectory sample.", lo=0.0),
        F("length_m", "number", "D: length of the smoothed path, m.", lo=0.0),
        F("risk_integral", "number", "B: integral of hazard over arc length, m.", lo=0.0),
        F("cost", "number", "J = alpha*D + (1-alpha)*beta*B.", lo=0.0),
        F("hazard_mean", "number", "Mean hazard along the path.", lo=0.0),
        F("hazard_max", "number", "Max hazard along the path.", lo=0.0),
        F("p_collision_max", "number", "Max P(collision) along the path.", lo=0.0, hi=1.0),
        F("p_grounding_max", "number", "Max P(grounding) along the path.", lo=0.0, hi=1.0),
        F("min_clearance_land_m", "number", "Smallest distance to non-navigable water, m.", nullable=True),
        F("min_distance_target_m", "number", "Closest predicted approach to any target, m (null: no targets).",
          nullable=True),
        F("planning_time_s", "number", "Wall time the planner took, s.", lo=0.0),
        F("iterations", "integer", "RA-RRT* iterations run.", lo=0),
        F("smoothing", "string", "bspline, bspline-relaxed or polyline.", max_len=32),
        F("passing", "array", "The side the plan passes each nearby target on, and why that side.",
          required=False, max_len=50, items=F("", "object", "", items=(
              F("track_id", "string", "Target id as in the snapshot planned from.", max_len=80),
              F("hand", "string", "The target passes on our port or starboard hand (relative to the target).",
                enum=("port", "starboard")),
              F("basis", "string", "free: the planner's choice; kept: the followed plan's side; rule: "
                "the rules of the road (a crosser from starboard, passed astern); released: the kept "
                "or rule side could not be kept.", enum=("free", "kept", "rule", "released"))))),
        F("speed_fraction", "number", "Fraction of the cruise speed the plan was timed at: below 1 it was "
          "slowed for traffic (the speed ladder).", required=False, lo=0.0, hi=1.0),
        F("fallbacks", "array", "The rules the planner had to relax to find this plan (none: empty or "
          "absent): side_released (a kept or rule passing side), start_cone_released, "
          "turning_circle_released (the turn limits near the start), escape (no path to the goal: the escape "
          "manoeuvre, a turn away that ends short of the goal at rest, planner.escape_manoeuvre).",
          required=False, max_len=len(FALLBACKS), items=F("", "string", "", enum=FALLBACKS)),
        F("berth_released", "array", "Always empty: the planner no longer releases a manoeuvring target's "
          "berth (docs/decisions/202-manoeuvre-berth-release.md); kept for older readers.", required=False, max_len=50,
          items=F("", "string", "", max_len=80)),
    ),
    "asv.risk_map/v1": _envelope("asv.risk_map/v1", ("local_grid",), "publication") + (
        F("snapshot_utc_s", "number", "UTC time of the snapshot the map was computed from.", **_STAMP),
        F("datum", "object", "Origin of the local ENU frame (tangent plane, metres).", items=WAYPOINT),
        F("east_min_m", "number", "East of the centre of cell [0][0] in the local frame, m."),
        F("north_min_m", "number", "North of the centre of cell [0][0] in the local frame, m."),
        F("resolution_m", "number", "Cell size, m (square cells, rows go north, columns east).", lo=0.0),
        F("nx", "integer", "Columns (east).", lo=1, hi=2000),
        F("ny", "integer", "Rows (north).", lo=1, hi=2000),
        F("bbox", "object", "WGS84 box of the cell centres.", items=(
            F("lat_min_deg", "number", "", **_LAT), F("lat_max_deg", "number", "", **_LAT),
            F("lon_min_deg", "number", "", **_LON), F("lon_max_deg", "number", "", **_LON))),
        F("p_collision", "array", "P(collision), ny rows of nx values, row 0 southmost.",
          items=_num_array("", "", lo=0.0, hi=1.0), max_len=2000),
        F("p_grounding", "array", "P(grounding), ny rows of nx values, row 0 southmost.",
          items=_num_array("", "", lo=0.0, hi=1.0), max_len=2000),
    ),
    "asv.status/v1": _envelope("asv.status/v1", ("none",), "the status") + (
        F("state", "string", "Node state.", enum=("starting", "waiting", "planning", "tracking", "holding",
                                                  "alarm", "goal_reached", "stopping")),
        F("alarm", "boolean", "True when no validated plan can be served (the vehicle is asked to hold)."),
        F("reason", "string", "Human-readable reason for the state.", max_len=512),
        F("uptime_s", "number", "Seconds since the node started.", lo=0.0),
        F("plan_id", "string", "Id of the plan served, null if none.", nullable=True, max_len=64),
        F("plan_age_s", "number", "Age of the plan served, s (null if none).", nullable=True, lo=0.0),
        F("goal_id", "string", "Current goal id, null if none.", nullable=True, max_len=64),
        F("received", "map", "Messages accepted, per input (ownship, ais, radar, nmea, goal).",
          items=F("", "integer", "", lo=0)),
        F("rejected", "map", "Messages rejected, per reason.", items=F("", "integer", "", lo=0)),
        F("replans", "map", "Replans started, per trigger.", items=F("", "integer", "", lo=0)),
        F("planner", "object", "Planner timing and outcome counters.", items=(
            F("runs", "integer", "", lo=0), F("failures", "integer", "", lo=0),
            F("discarded", "integer", "Results dropped: stale (snapshot too old), invalid against a newer "
              "snapshot, goal changed, or superseded by newer input while planning.", lo=0),
            F("last_time_s", "number", "", nullable=True, lo=0.0),
            F("mean_time_s", "number", "", nullable=True, lo=0.0),
            F("max_time_s", "number", "", nullable=True, lo=0.0),
            F("last_error", "string", "", nullable=True, max_len=512),
            F("holds", "integer", "HOLD commands sent (no validated plan, stale own ship, goal reached).",
              required=False, lo=0),
            F("slow_plans", "integer", "Plans adopted below cruise speed: slowed for traffic (speed ladder).",
              required=False, lo=0),
            F("late_plans", "integer", "Plans adopted although older than replan.max_result_age_s: the boat "
              "was still on them and they passed the check against the newest snapshot.", required=False, lo=0),
            F("invalid_while_planning", "integer", "Times the followed plan failed its check while a new plan "
              "was being searched for: a routine search stopped for the urgent one, or (the urgent search "
              "still running after replan.max_result_age_s) a HOLD.", required=False, lo=0),
            F("check_disagreements", "map", "Plans the independent safety check (asv_autonomy/safety) and the "
              "planner's own exact check judged differently, by verdict: safety_valid_planner_not, "
              "planner_valid_safety_not.  The node follows the safety check.", required=False, max_len=4,
              items=F("", "integer", "", lo=0)),
            F("not_following_alarms", "integer", "Alarms (and HOLDs) because the vehicle made no headway while "
              "its plans asked for way (node/progress.py).", required=False, lo=0),
            F("fallback_plans", "map", "Plans adopted that were found only by relaxing a rule, per rule "
              f"(the plan message's fallbacks: {', '.join(FALLBACKS)}).", required=False, max_len=len(FALLBACKS),
              items=F("", "integer", "", lo=0)),
            F("last_discard", "string", "Why the newest result that was not adopted was dropped (stale, "
              "invalid against a newer snapshot, goal changed), null if none yet.", nullable=True,
              required=False, max_len=512))),
        F("tracks", "object", "Live tracks in the store.", items=(
            F("ais", "integer", "", lo=0), F("radar", "integer", "", lo=0), F("fused", "integer", "", lo=0))),
        F("vehicle", "any", "Vehicle link state as reported by the commander (free-form object)."),
        F("encounters", "array", "Up to 10 live targets, smallest DCPA first: constant-velocity CPA of own "
          "ship and target.", required=False, max_len=50, items=F("", "object", "", items=(
              F("track_id", "string", "Fused target id: 'ais:<mmsi>' or 'radar:<track_id>'.", max_len=80),
              F("range_m", "number", "Distance now, m.", lo=0.0),
              F("tcpa_s", "number", "Time to the closest point of approach, s (0 when opening).", lo=0.0),
              F("dcpa_m", "number", "Distance at the closest point of approach, m.", lo=0.0)))),
        F("progress", "object", "The boat against the followed plan's schedule (node/progress.py); absent "
          "without a plan or while holding.", required=False, items=(
              F("state", "string", "on_plan, behind (re-planned from where the boat is) or stalled (not "
                "following: alarm and HOLD).", enum=("on_plan", "behind", "stalled")),
              F("lag_s", "number", "Seconds later than the plan has the boat now (negative: early)."),
              F("xtrack_m", "number", "Distance from the plan's path, m.", lo=0.0),
              F("commanded_mps", "number", "The plan's speed now, m/s.", lo=0.0),
              F("stalled_s", "number", "How long the boat has made no headway while asked for way, s.", lo=0.0))),
        F("clocks", "map", "Each source's clock against the node's (interfaces/README.md, 'Time base'): "
          "offset_s = stamp - node clock at receipt (a high percentile of recent messages), corrected_s taken "
          "off its stamps (its clock ahead of ours), spread_s, accepted, rejected, steps; or "
          "stamped_on_receipt.", required=False, max_len=16, items=F("", "any", "")),
        F("nmea", "object", "Raw NMEA lines on the ais/nmea key, every one accounted for: lines = accepted + "
          "rejected + ignored + pending.", required=False, items=(
              F("lines", "integer", "Lines received (a blank sample counts as one blank line).", lo=0),
              F("accepted", "integer", "Lines that made a track update (all fragments of a message).", lo=0),
              F("rejected", "map", "Lines rejected, per reason: not_ascii, too_long, malformed, bad_checksum, "
                "bad_tag_block, bad_ais, bad_fragment, incomplete (fragments that never completed), bad_mmsi, "
                "speed_limit, oversized.", items=F("", "integer", "", lo=0)),
              F("ignored", "map", "Well-formed lines not used, per reason: blank, comment, own_vessel (!AIVDO), "
                "unused_type, unused_sentence, no_position, stale.", items=F("", "integer", "", lo=0)),
              F("pending", "integer", "Fragments waiting for the rest of their message.", lo=0),
              F("tag_time_used", "integer", "Reports stamped with their tag block's c: time.", lo=0),
              F("receipt_time_used", "integer", "Reports stamped with the receipt time (no c:, or not plausible).",
                lo=0))),
        F("traffic", "object", "Which of the tracks held the planner and the risk map get (relevance).",
          required=False, items=(
              F("held", "integer", "Live tracks in the store.", lo=0),
              F("relevant", "integer", "Targets passed to the planner at the last snapshot.", lo=0),
              F("over_cap", "integer", "Relevant targets left out at the last snapshot (beyond max_targets).", lo=0),
              F("evicted", "integer", "Tracks dropped (least recently heard first) to stay within max_tracks.",
                lo=0),
              F("sar", "array", "Search-and-rescue devices held (AIS-SART, MOB, EPIRB): always passed on.",
                max_len=50, items=F("", "string", "", max_len=80)),
              F("horizon_s", "number", "Relevance horizon, s.", lo=0.0),
              F("reach_m", "number", "A target that could come this close within the horizon is relevant, m.",
                lo=0.0),
              F("max_targets", "integer", "At most this many targets are passed on.", lo=0))),
    ),
    "asv.feed_status/v1": _envelope("asv.feed_status/v1", ("none",), "the status") + (
        F("feed", "string", "The bridge's name (the key's {feed} chunk).", pattern=_ID_PATTERN),
        F("uptime_s", "number", "Seconds since the bridge started.", lo=0.0),
        F("lines", "integer", "NMEA lines read from all sources: = ais_forwarded + radar_lines + rejected "
          "+ ignored.", lo=0),
        F("bytes", "integer", "Bytes read from all sources.", lo=0),
        F("ais_forwarded", "integer", "!AIVDM/!AIVDO lines forwarded to the node's ais/nmea key (the node "
          "judges them: its status 'nmea').", lo=0),
        F("radar_lines", "integer", "Radar and own-ship reference lines used (TTM, TLL, OSD, RMC, GGA, GNS, "
          "HDT, VTG).", lo=0),
        F("radar_reports", "integer", "asv.radar_track/v1 messages published.", lo=0),
        F("rejected", "map", "Lines rejected, per reason.", items=F("", "integer", "", lo=0)),
        F("ignored", "map", "Lines not used, per reason.", items=F("", "integer", "", lo=0)),
        F("sources", "array", "Each source and its link.", max_len=32, items=F("", "object", "", items=(
            F("url", "string", "The source as configured (udp://, tcp://, serial://, file://).", max_len=256),
            F("connected", "boolean", "Open and reading now."),
            F("lines", "integer", "", lo=0),
            F("bytes", "integer", "", lo=0),
            F("reconnects", "integer", "Times the source was opened again after it failed or ended.", lo=0),
            F("last_error", "string", "The newest error of this source, null if none.", nullable=True,
              max_len=512),
            F("last_error_age_s", "number", "Seconds since last_error, null if none.", nullable=True,
              lo=0.0)))),
    ),
}

NAMES = {
    "ownship_state": "asv.ownship_state/v1", "ais_track": "asv.ais_track/v1",
    "radar_track": "asv.radar_track/v1", "goal_request": "asv.goal_request/v1",
    "goal_reply": "asv.goal_reply/v1", "plan": "asv.plan/v1", "risk_map": "asv.risk_map/v1",
    "status": "asv.status/v1", "feed_status": "asv.feed_status/v1", "hold_request": "asv.hold_request/v1", "signed_request": "asv.signed_request/v1",
}


def zenoh_encoding(schema: str) -> str:
    """The Zenoh encoding string for a message type, e.g. ``application/json;asv.plan/v1``."""
    return f"{JSON_ENCODING};{schema}"


# --------------------------------------------------------------------------- JSON Schema generation
def _schema_of(f: F) -> dict:
    if f.kind == "number":
        s: dict = {"type": ["number", "null"] if f.nullable else "number"}
    elif f.kind == "integer":
        s = {"type": ["integer", "null"] if f.nullable else "integer"}
    elif f.kind == "string":
        s = {"type": ["string", "null"] if f.nullable else "string"}
        if f.max_len is not None:
            s["maxLength"] = f.max_len
        if f.pattern:
            s["pattern"] = f.pattern
    elif f.kind == "boolean":
        s = {"type": "boolean"}
    elif f.kind == "object":
        s = _object_schema(f.items)
    elif f.kind == "array":
        s = {"type": "array", "items": _schema_of(f.items)}
        if f.max_len is not None:
            s["maxItems"] = f.max_len
    elif f.kind == "map":
        s = {"type": "object", "additionalProperties": _schema_of(f.items)}
    elif f.kind == "any":
        s = {"type": "object"}
    else:  # pragma: no cover - spec typo
        raise AssertionError(f.kind)
    if f.lo is not None:
        s["minimum"] = f.lo
    if f.hi is not None:
        s["maximum"] = f.hi
    if f.enum is not None:
        s["enum"] = list(f.enum)
    if f.const is not None:
        s["const"] = f.const
    if f.desc:
        s["description"] = f.desc
    return s


def _object_schema(specs: tuple[F, ...]) -> dict:
    return {
        "type": "object",
        "properties": {f.name: _schema_of(f) for f in specs},
        "required": [f.name for f in specs if f.required],
        "additionalProperties": False,
    }


def json_schema(schema: str) -> dict:
    """The JSON Schema (draft 2020-12) of one message type."""
    s = {"$schema": "https://json-schema.org/draft/2020-12/schema",
         "$id": SCHEMA_ID_BASE + schema.replace("/", "_") + ".schema.json",
         "title": schema}
    s.update(_object_schema(SPECS[schema]))
    return s


def schema_filename(schema: str) -> str:
    return schema.replace("/", "_") + ".schema.json"


# --------------------------------------------------------------------------- validation (decode side)
def _reject_constant(name: str):
    raise WireError("non_finite", f"{name} is not a finite JSON number")


def _check(f: F, v: Any, path: str) -> None:
    if v is None:
        if f.nullable:
            return
        raise WireError("wrong_type", f"{path}: null not allowed")
    k = f.kind
    if k == "number":
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise WireError("wrong_type", f"{path}: expected a number, got {type(v).__name__}")
        if not math.isfinite(v):
            raise WireError("non_finite", f"{path}: not finite")
    elif k == "integer":
        if isinstance(v, bool) or not isinstance(v, int):
            raise WireError("wrong_type", f"{path}: expected an integer, got {type(v).__name__}")
    elif k == "string":
        if not isinstance(v, str):
            raise WireError("wrong_type", f"{path}: expected a string, got {type(v).__name__}")
        if f.max_len is not None and len(v) > f.max_len:
            raise WireError("too_long", f"{path}: longer than {f.max_len}")
        if f.pattern is not None and not _pattern(f.pattern).fullmatch(v):   # as JSON Schema: no trailing "\n"
            raise WireError("bad_id", f"{path}: {v[:70]!r} does not match {f.pattern}")
        if f.const is not None and v != f.const:
            raise WireError("wrong_schema", f"{path}: expected {f.const!r}, got {v[:70]!r}")
        if f.enum is not None and v not in f.enum:
            raise WireError("out_of_range", f"{path}: {v[:70]!r} not one of {', '.join(f.enum)}")
        return
    elif k == "boolean":
        if not isinstance(v, bool):
            raise WireError("wrong_type", f"{path}: expected true/false, got {type(v).__name__}")
        return
    elif k == "object":
        if not isinstance(v, dict):
            raise WireError("wrong_type", f"{path}: expected an object, got {type(v).__name__}")
        _check_object(f.items, v, path)
        return
    elif k == "array":
        if not isinstance(v, list):
            raise WireError("wrong_type", f"{path}: expected an array, got {type(v).__name__}")
        if f.max_len is not None and len(v) > f.max_len:
            raise WireError("too_long", f"{path}: more than {f.max_len} items")
        item = f.items
        for i, x in enumerate(v):
            _check(item, x, f"{path}[{i}]")
        return
    elif k == "map":
        if not isinstance(v, dict):
            raise WireError("wrong_type", f"{path}: expected an object, got {type(v).__name__}")
        for key, x in v.items():
            _check(f.items, x, f"{path}.{key}")
        return
    elif k == "any":
        if not isinstance(v, dict):
            raise WireError("wrong_type", f"{path}: expected an object, got {type(v).__name__}")
        return
    if (f.lo is not None and v < f.lo) or (f.hi is not None and v > f.hi):
        raise WireError("out_of_range", f"{path}: {v!r} outside [{f.lo}, {f.hi}]")


_PATTERNS: dict[str, Any] = {}


def _pattern(p: str):
    import re
    if p not in _PATTERNS:
        _PATTERNS[p] = re.compile(p)
    return _PATTERNS[p]


def _check_object(specs: tuple[F, ...], obj: dict, path: str) -> None:
    by_name = _index(specs)
    for key in obj:
        if key not in by_name:
            raise WireError("unknown_field", f"{path}.{str(key)[:40]!r}" if path else repr(str(key)[:40]))
    for f in specs:
        if f.name in obj:
            _check(f, obj[f.name], f"{path}.{f.name}" if path else f.name)
        elif f.required:
            raise WireError("missing_field", f"{path}.{f.name}" if path else f.name)


_INDEX: dict[int, dict[str, F]] = {}


def _index(specs: tuple[F, ...]) -> dict[str, F]:
    d = _INDEX.get(id(specs))
    if d is None:
        d = _INDEX[id(specs)] = {f.name: f for f in specs}
    return d


def parse_json(payload: bytes | bytearray | memoryview | str, limits: DecodeLimits = DEFAULT_LIMITS) -> Any:
    """Bytes -> JSON value with the size limit and NaN/Infinity rejected."""
    if isinstance(payload, str):
        raw = payload.encode("utf-8", "surrogatepass")
    else:
        raw = bytes(payload)
    if len(raw) > limits.max_payload_bytes:
        raise WireError("oversized", f"{len(raw)} bytes > {limits.max_payload_bytes}")
    try:
        return json.loads(raw, parse_constant=_reject_constant)
    except WireError:
        raise
    except RecursionError:
        raise WireError("malformed_json", "nested too deeply") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise WireError("malformed_json", str(exc)[:120]) from None


def validate(schema: str, obj: Any) -> None:
    """Check a decoded JSON value against the message spec (same rules as the JSON Schema)."""
    if not isinstance(obj, dict):
        raise WireError("not_an_object", f"expected a JSON object, got {type(obj).__name__}")
    got = obj.get("schema")
    if got != schema:
        raise WireError("wrong_schema", f"expected schema {schema!r}, got {str(got)[:70]!r}")
    _check_object(SPECS[schema], obj, "")


def _check_stamp(stamp: float, now_utc_s: float | None, limits: DecodeLimits, path: str = "stamp_utc_s"):
    if now_utc_s is None:
        return
    if stamp > now_utc_s + limits.max_future_s:
        raise WireError("stamp_future", f"{path} {stamp - now_utc_s:.1f} s ahead of the node clock", stamp)
    if stamp < now_utc_s - limits.max_age_s:
        raise WireError("stamp_past", f"{path} {now_utc_s - stamp:.1f} s behind the node clock", stamp)


def _check_common(obj: dict, vessel_id: str | None, now_utc_s: float | None, limits: DecodeLimits):
    if vessel_id is not None and obj["vessel_id"] != vessel_id:
        raise WireError("vessel_mismatch", f"message for {obj['vessel_id']!r}, this node is {vessel_id!r}")
    _check_stamp(obj["stamp_utc_s"], now_utc_s, limits)


def _check_speed(obj: dict, limits: DecodeLimits):
    if obj["speed_mps"] > limits.max_speed_mps:
        raise WireError("speed_limit", f"speed_mps {obj['speed_mps']:g} > {limits.max_speed_mps:g}")


# --------------------------------------------------------------------------- typed messages
@dataclass(frozen=True)
class Waypoint:
    lat_deg: float
    lon_deg: float


@dataclass(frozen=True)
class OwnShipStateMsg:
    vessel_id: str
    stamp_utc_s: float
    lat_deg: float
    lon_deg: float
    heading_deg: float
    speed_mps: float
    course_deg: float | None = None
    source: str | None = None
    frame: str = "wgs84"
    schema: str = "asv.ownship_state/v1"


@dataclass(frozen=True)
class AisTrackMsg:
    vessel_id: str
    stamp_utc_s: float
    mmsi: int
    lat_deg: float
    lon_deg: float
    course_deg: float
    speed_mps: float
    heading_deg: float | None = None
    length_m: float | None = None
    beam_m: float | None = None
    name: str | None = None
    nav_status: int | None = None
    frame: str = "wgs84"
    schema: str = "asv.ais_track/v1"


@dataclass(frozen=True)
class RadarTrackMsg:
    vessel_id: str
    stamp_utc_s: float
    track_id: str
    lat_deg: float
    lon_deg: float
    course_deg: float
    speed_mps: float
    length_m: float | None = None
    beam_m: float | None = None
    frame: str = "wgs84"
    schema: str = "asv.radar_track/v1"


@dataclass(frozen=True)
class GoalRequestMsg:
    vessel_id: str
    stamp_utc_s: float
    goal_id: str
    waypoints: tuple[Waypoint, ...]
    action: str = "set"
    radius_m: float | None = None
    frame: str = "wgs84"
    schema: str = "asv.goal_request/v1"


@dataclass(frozen=True)
class HoldRequestMsg:
    vessel_id: str
    stamp_utc_s: float
    request_id: str
    action: str = "hold"
    reason: str | None = None
    frame: str = "none"
    schema: str = "asv.hold_request/v1"


@dataclass(frozen=True)
class SignedRequestMsg:
    vessel_id: str
    key_id: str
    nonce: str
    issued_ms: int
    expires_ms: int
    body_schema: str
    body: str
    mac: str
    schema: str = "asv.signed_request/v1"


@dataclass(frozen=True)
class GoalReplyMsg:
    vessel_id: str
    stamp_utc_s: float
    goal_id: str
    accepted: bool
    reason: str
    frame: str = "none"
    schema: str = "asv.goal_reply/v1"


@dataclass(frozen=True)
class TrajectoryMsg:
    t_utc_s: list[float]
    lat_deg: list[float]
    lon_deg: list[float]
    heading_deg: list[float]
    speed_mps: list[float]
    curvature_1pm: list[float]
    arc_length_m: list[float]


@dataclass(frozen=True)
class PlanMsg:
    vessel_id: str
    stamp_utc_s: float
    plan_id: str
    goal_id: str
    trigger: str
    snapshot_utc_s: float
    alpha: float
    beta: float
    waypoints: tuple[Waypoint, ...]
    trajectory: TrajectoryMsg
    hazard_along: list[float]
    length_m: float
    risk_integral: float
    cost: float
    hazard_mean: float
    hazard_max: float
    p_collision_max: float
    p_grounding_max: float
    min_clearance_land_m: float | None
    min_distance_target_m: float | None
    planning_time_s: float
    iterations: int
    smoothing: str
    passing: list | None = None
    speed_fraction: float | None = None
    fallbacks: list | None = None
    berth_released: list | None = None
    frame: str = "wgs84"
    schema: str = "asv.plan/v1"


@dataclass(frozen=True)
class RiskMapMsg:
    vessel_id: str
    stamp_utc_s: float
    snapshot_utc_s: float
    datum: Waypoint
    east_min_m: float
    north_min_m: float
    resolution_m: float
    nx: int
    ny: int
    bbox: dict
    p_collision: list[list[float]]
    p_grounding: list[list[float]]
    frame: str = "local_grid"
    schema: str = "asv.risk_map/v1"


@dataclass(frozen=True)
class StatusMsg:
    vessel_id: str
    stamp_utc_s: float
    state: str
    alarm: bool
    reason: str
    uptime_s: float
    plan_id: str | None
    plan_age_s: float | None
    goal_id: str | None
    received: dict
    rejected: dict
    replans: dict
    planner: dict
    tracks: dict
    vehicle: dict = field(default_factory=dict)
    encounters: list | None = None
    progress: dict | None = None
    clocks: dict | None = None
    nmea: dict | None = None
    traffic: dict | None = None
    frame: str = "none"
    schema: str = "asv.status/v1"


@dataclass(frozen=True)
class FeedStatusMsg:
    vessel_id: str
    stamp_utc_s: float
    feed: str
    uptime_s: float
    lines: int
    bytes: int
    ais_forwarded: int
    radar_lines: int
    radar_reports: int
    rejected: dict
    ignored: dict
    sources: list
    frame: str = "none"
    schema: str = "asv.feed_status/v1"


TYPES: dict[str, type] = {
    "asv.ownship_state/v1": OwnShipStateMsg, "asv.ais_track/v1": AisTrackMsg,
    "asv.radar_track/v1": RadarTrackMsg, "asv.goal_request/v1": GoalRequestMsg,
    "asv.goal_reply/v1": GoalReplyMsg, "asv.plan/v1": PlanMsg, "asv.risk_map/v1": RiskMapMsg,
    "asv.status/v1": StatusMsg, "asv.feed_status/v1": FeedStatusMsg, "asv.hold_request/v1": HoldRequestMsg, "asv.signed_request/v1": SignedRequestMsg,
}


# --------------------------------------------------------------------------- encode
def to_dict(msg: Any) -> dict:
    """Dataclass message -> JSON-ready dict (optional fields that are None are left out)."""
    out: dict = {}
    specs = _index(SPECS[msg.schema])
    for f in fields(msg):
        v = getattr(msg, f.name)
        spec = specs[f.name]
        if v is None and not spec.required:
            continue
        out[f.name] = _plain(v)
    return out


def _plain(v: Any) -> Any:
    if isinstance(v, (Waypoint, TrajectoryMsg)):
        return {f.name: _plain(getattr(v, f.name)) for f in fields(v)}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):   # numpy scalar
        return v.item()
    return v


def encode(msg: Any, *, check: bool = True) -> bytes:
    """Typed message -> UTF-8 JSON bytes.  ``check`` re-validates against the spec
    so the node can never emit what a monitor would reject."""
    d = to_dict(msg)
    if check:
        try:
            validate(msg.schema, d)
        except WireError as exc:
            raise ValueError(f"refusing to encode invalid {msg.schema}: {exc}") from None
    return json.dumps(d, separators=(",", ":"), allow_nan=False).encode()


def encode_ownship_state(msg: OwnShipStateMsg) -> bytes:
    return encode(msg)


def encode_ais_track(msg: AisTrackMsg) -> bytes:
    return encode(msg)


def encode_radar_track(msg: RadarTrackMsg) -> bytes:
    return encode(msg)


def encode_goal_request(msg: GoalRequestMsg) -> bytes:
    return encode(msg)


def encode_hold_request(msg: HoldRequestMsg) -> bytes:
    return encode(msg)


def encode_signed_request(msg: SignedRequestMsg) -> bytes:
    return encode(msg)


def encode_goal_reply(msg: GoalReplyMsg) -> bytes:
    return encode(msg)


def encode_plan(msg: PlanMsg) -> bytes:
    return encode(msg)


def encode_risk_map(msg: RiskMapMsg) -> bytes:
    return encode(msg)


def encode_status(msg: StatusMsg) -> bytes:
    return encode(msg)


def encode_feed_status(msg: FeedStatusMsg) -> bytes:
    return encode(msg)


# --------------------------------------------------------------------------- decode
def _load(schema: str, payload, limits: DecodeLimits) -> dict:
    obj = parse_json(payload, limits)
    validate(schema, obj)
    return obj


def _wps(items: list) -> tuple[Waypoint, ...]:
    return tuple(Waypoint(float(w["lat_deg"]), float(w["lon_deg"])) for w in items)


def decode_ownship_state(payload, *, vessel_id: str | None = None, now_utc_s: float | None = None,
                         limits: DecodeLimits = DEFAULT_LIMITS) -> OwnShipStateMsg:
    o = _load("asv.ownship_state/v1", payload, limits)
    _check_common(o, vessel_id, now_utc_s, limits)
    _check_speed(o, limits)
    return OwnShipStateMsg(**o)


def decode_ais_track(payload, *, vessel_id: str | None = None, now_utc_s: float | None = None,
                     limits: DecodeLimits = DEFAULT_LIMITS) -> AisTrackMsg:
    o = _load("asv.ais_track/v1", payload, limits)
    _check_common(o, vessel_id, now_utc_s, limits)
    _check_speed(o, limits)
    return AisTrackMsg(**o)


def decode_radar_track(payload, *, vessel_id: str | None = None, now_utc_s: float | None = None,
                       limits: DecodeLimits = DEFAULT_LIMITS) -> RadarTrackMsg:
    o = _load("asv.radar_track/v1", payload, limits)
    _check_common(o, vessel_id, now_utc_s, limits)
    _check_speed(o, limits)
    return RadarTrackMsg(**o)


def decode_goal_request(payload, *, vessel_id: str | None = None, now_utc_s: float | None = None,
                        limits: DecodeLimits = DEFAULT_LIMITS) -> GoalRequestMsg:
    o = _load("asv.goal_request/v1", payload, limits)
    _check_common(o, vessel_id, now_utc_s, limits)
    if o["action"] == "set" and not o["waypoints"]:
        raise WireError("missing_field", "waypoints: 'set' needs at least one waypoint")
    o["waypoints"] = _wps(o["waypoints"])
    return GoalRequestMsg(**o)


def decode_hold_request(payload, *, vessel_id: str | None = None, now_utc_s: float | None = None,
                        limits: DecodeLimits = DEFAULT_LIMITS) -> HoldRequestMsg:
    o = _load("asv.hold_request/v1", payload, limits)
    _check_common(o, vessel_id, now_utc_s, limits)
    return HoldRequestMsg(**o)


def decode_signed_request(payload, *, vessel_id: str | None = None,
                          limits: DecodeLimits = DEFAULT_LIMITS) -> SignedRequestMsg:
    """The envelope only: its MAC, validity and nonce are checked by node/command_auth.py."""
    o = _load("asv.signed_request/v1", payload, limits)
    if vessel_id is not None and o["vessel_id"] != vessel_id:
        raise WireError("vessel_mismatch", f"request for {o['vessel_id']!r}, this node is {vessel_id!r}")
    return SignedRequestMsg(**o)


def decode_goal_reply(payload, *, limits: DecodeLimits = DEFAULT_LIMITS) -> GoalReplyMsg:
    return GoalReplyMsg(**_load("asv.goal_reply/v1", payload, limits))


_OUT_LIMITS = DecodeLimits(max_payload_bytes=64 * 1024 * 1024)


def decode_plan(payload, *, limits: DecodeLimits = _OUT_LIMITS) -> PlanMsg:
    o = _load("asv.plan/v1", payload, limits)
    o["waypoints"] = _wps(o["waypoints"])
    o["trajectory"] = TrajectoryMsg(**o["trajectory"])
    return PlanMsg(**o)


def decode_risk_map(payload, *, limits: DecodeLimits = _OUT_LIMITS) -> RiskMapMsg:
    o = _load("asv.risk_map/v1", payload, limits)
    o["datum"] = Waypoint(**o["datum"])
    return RiskMapMsg(**o)


def decode_status(payload, *, limits: DecodeLimits = _OUT_LIMITS) -> StatusMsg:
    return StatusMsg(**_load("asv.status/v1", payload, limits))


def decode_feed_status(payload, *, limits: DecodeLimits = _OUT_LIMITS) -> FeedStatusMsg:
    return FeedStatusMsg(**_load("asv.feed_status/v1", payload, limits))


DECODERS = {
    "asv.feed_status/v1": decode_feed_status,
    "asv.ownship_state/v1": decode_ownship_state, "asv.ais_track/v1": decode_ais_track,
    "asv.radar_track/v1": decode_radar_track, "asv.goal_request/v1": decode_goal_request,
    "asv.goal_reply/v1": decode_goal_reply, "asv.plan/v1": decode_plan,
    "asv.risk_map/v1": decode_risk_map, "asv.status/v1": decode_status,
    "asv.hold_request/v1": decode_hold_request, "asv.signed_request/v1": decode_signed_request,
}


# --------------------------------------------------------------------------- schema files
def write_schemas(directory: str) -> list[str]:
    from pathlib import Path
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    written = []
    for name in SPECS:
        p = d / schema_filename(name)
        p.write_text(json.dumps(json_schema(name), indent=2) + "\n")
        written.append(str(p))
    return written


if __name__ == "__main__":  # pragma: no cover - developer tool
    if len(sys.argv) == 3 and sys.argv[1] == "--write-schemas":
        for p in write_schemas(sys.argv[2]):
            sys.stderr.write(p + "\n")
    else:
        sys.stderr.write("usage: python -m asv_autonomy.interfaces.wire --write-schemas interfaces/schemas\n")
        sys.exit(2)
