"""Node configuration (TOML), validated at start; every error names the field.

The shipped default (``asv_autonomy/configs/node.toml``) runs on loopback with
Zenoh multicast scouting and gossip off.  Sections: ``[node] [zenoh] [ingest]
[goal] [replan] [publish] [planner] [mavlink]``.  ``[planner]`` is handed to
``PlannerSettings.from_dict``; ``[mavlink]`` is passed through untouched to the
MAVLink commander factory.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from asv_autonomy.world.track_store import TrackStoreConfig
from asv_autonomy.world.tracks import RelevanceConfig
from asv_autonomy.interfaces.keys import check_id
from asv_autonomy.interfaces.wire import DecodeLimits

DEFAULT_CONFIG_NAME = "node.toml"


class ConfigError(ValueError):
    """Invalid node configuration; the message starts with the field path."""


@dataclass(frozen=True)
class ZenohConfig:
    mode: str = "peer"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    lease_ms: int = 2000               # a dead node's liveliness token goes within ~this
    multicast_scouting: bool = False
    gossip: bool = False
    extra: dict = field(default_factory=dict)   # raw "path" = value inserts for a real boat
    max_message_bytes: int = 131072    # Zenoh drops larger messages before reassembling them


# Settings of features measured as no better and removed: a config that still sets one is told why.
REMOVED_SETTINGS = {
    "replan.check_as_sailed": "docs/decisions/006-removed-node-experiments.md",
    "replan.max_give_way_s": "docs/decisions/006-removed-node-experiments.md",
}

# Inputs whose stamps the node judges per source (node/source_clock.py)
STAMPED_SOURCES = ("ownship", "ais", "radar")


@dataclass(frozen=True)
class IngestConfig:
    max_payload_bytes: int = 65536
    max_speed_mps: float = 30.0
    # Stamps are judged against each source's own clock (node/source_clock.py): rejected when more
    # than stamp_jitter_s ahead of where that source's stamps have been, or max_age_s behind.
    stamp_jitter_s: float = 2.0
    max_age_s: float = 120.0
    # Sources whose clocks are not to be trusted (e.g. a radar without GPS time): their messages are
    # stamped with the receipt time.  Names: ownship, ais, radar.
    stamp_on_receipt: tuple[str, ...] = ()
    ais_timeout_s: float = 60.0
    radar_timeout_s: float = 10.0
    gate_m: float = 30.0
    gate_speed_mps: float = 2.0
    ownship_timeout_s: float = 5.0     # older own-ship state: no snapshot, no plan, alarm
    log_window_s: float = 10.0         # one log line per rejection reason per window
    # extra berth (m) kept from a target that turned recently (TrackStoreConfig; 0 = off)
    manoeuvre_berth_m: float = 3.0
    # Kalman filtering of each target's AIS and radar reports, with the sensors' 1-sigma noise
    # (TrackStoreConfig's defaults); false: the newest report of either sensor wins
    track_filter: bool = TrackStoreConfig.filter
    ais_position_sigma_m: float = TrackStoreConfig.ais_position_sigma_m
    ais_speed_sigma_mps: float = TrackStoreConfig.ais_speed_sigma_mps
    ais_course_sigma_deg: float = TrackStoreConfig.ais_course_sigma_deg
    radar_position_sigma_m: float = TrackStoreConfig.radar_position_sigma_m
    radar_speed_sigma_mps: float = TrackStoreConfig.radar_speed_sigma_mps
    radar_course_sigma_deg: float = TrackStoreConfig.radar_course_sigma_deg
    target_accel_sigma_mps2: float = TrackStoreConfig.target_accel_sigma_mps2
    # The store keeps every vessel it hears, up to max_tracks (then the least recently heard
    # goes); the planner and the risk map get only those that could come within
    # relevance_reach_m within relevance_horizon_s, at most relevance_max_targets of them
    # (search-and-rescue devices always).  relevance = false passes every live track.
    max_tracks: int = TrackStoreConfig.max_tracks
    relevance: bool = RelevanceConfig.enabled
    relevance_horizon_s: float = RelevanceConfig.horizon_s
    relevance_reach_m: float = RelevanceConfig.reach_m
    relevance_max_targets: int = RelevanceConfig.max_targets
    # raw NMEA on the ais/nmea key: a sample may carry many lines (a bridge batches them)
    max_nmea_payload_bytes: int = 1_048_576
    ais_max_speed_kn: float = 50.0          # faster AIS reports are bad fixes (rejected speed_limit)
    nmea_fragment_timeout_s: float = 5.0    # a multi-part message not complete by then is dropped

    def decode_limits(self) -> DecodeLimits:
        return DecodeLimits(self.max_payload_bytes, self.max_speed_mps, self.stamp_jitter_s, self.max_age_s)

    def relevance_config(self) -> RelevanceConfig:
        return RelevanceConfig(self.relevance, self.relevance_horizon_s, self.relevance_reach_m,
                               self.relevance_max_targets)

    def track_store(self) -> TrackStoreConfig:
        # the fields both have, by name (the filter switch is track_filter here)
        shared = ({f.name for f in fields(TrackStoreConfig)} & {f.name for f in fields(self)}) - {"relevance"}
        return TrackStoreConfig(filter=self.track_filter, relevance=self.relevance_config(),
                                **{name: getattr(self, name) for name in shared})


@dataclass(frozen=True)
class DatumConfig:
    """Origin of the node's local frame.  ``source = "scenario"``: the scenario's datum;
    ``"config"``: ``lat_deg``/``lon_deg`` here; ``"ownship"``: the first own-ship fix (the node
    waits for it at start).  With "config" or "ownship" the scenario (chart, start, goal) is
    re-expressed on the new datum through WGS84."""

    source: str = "scenario"
    lat_deg: float | None = None
    lon_deg: float | None = None
    wait_s: float = 60.0        # "ownship": how long to wait for the first fix before giving up


@dataclass(frozen=True)
class GoalConfig:
    """Initial goal.  ``source = "scenario"`` uses the scenario's goal; ``"config"`` uses
    ``waypoints_enu_m`` or ``waypoints_wgs84``; ``"none"`` waits for one over Zenoh."""

    source: str = "scenario"
    goal_id: str = "initial"
    waypoints_enu_m: tuple[tuple[float, float], ...] = ()
    waypoints_wgs84: tuple[tuple[float, float], ...] = ()   # (lat_deg, lon_deg)
    radius_m: float | None = None


@dataclass(frozen=True)
class ReplanConfig:
    period_s: float = 1.0              # replan at least this often
    risk_threshold: float = 0.3        # replan when hazard along the rest of the path exceeds this
    deviation_m: float = 10.0          # replan when the own ship is this far off the trajectory
    behind_s: float = 3.0              # ...or this late on its schedule (node/progress.py)
    not_following_s: float = 8.0       # no headway this long while plans ask for way: alarm + HOLD
    not_following_retry_s: float = 20.0   # ... and plan and command again after this
    target_change_m: float = 10.0      # ...or a target's prediction moved this far since plan time
    max_result_age_s: float = 1.5      # a result planned from an older snapshot is discarded...
    # ...unless it is late by at most late_factor * max_result_age_s and its trajectory still has
    # the boat (at the time of adoption) within late_offset_m of where it is: then it is adopted
    # after the same check against the newest snapshot.  A loaded computer that plans a little
    # slower than the limit then steers late rather than stops in the traffic's way (HOLD).
    late_factor: float = 3.0
    late_offset_m: float = 3.0
    min_interval_s: float = 0.01       # debounce bursts of pokes (a 5 kHz track burst -> <= 100 evaluations/s)
    check_period_s: float = 0.25       # re-validate the served plan this often
    # A plan is invalid when its trajectory enters a target's domain within this many seconds
    # (or goes too near land anywhere).  A conflict predicted further ahead triggers a replan
    # while the plan is still followed: a minute-ahead constant-velocity prediction moves by
    # metres with every track update, and stopping (HOLD) in the channel for it puts the boat
    # in the traffic's way.  The conflict invalidates the plan once it comes within the horizon.
    check_horizon_s: float = 20.0
    seed: int = 0
    executor: str = "thread"           # "process": plan in a child process (no GIL contention with ingest)
    # [planner] overrides for replans that react to traffic or an invalid plan (triggers in
    # URGENT_TRIGGERS): a quick safe answer now; the periodic replan refines it within period_s.
    urgent_planner: dict = field(default_factory=dict)


@dataclass(frozen=True)
class PublishConfig:
    status_period_s: float = 1.0
    risk_map_period_s: float = 2.0
    risk_map_resolution_m: float = 5.0
    risk_map: bool = True
    plan_max_samples: int = 2000       # longer trajectories are decimated on the wire
    # The publish loop comes round at least every status_period_s.  Later than this and every
    # thread's Python stack is written out (faulthandler: it needs no GIL, so it shows what holds
    # it) - stderr, or the demo's node log's .stacks.txt - and a warning logged when the loop
    # resumes.  A node that stops for seconds stops routing Zenoh too when it is the hub (the
    # demo's loopback set-up).  0 turns it off.
    stall_report_s: float = 3.0


@dataclass(frozen=True)
class CommandConfig:
    """Operator requests (goal, route, clear, hold, resume) are accepted only signed with a key of
    this keyring (node/command_auth.py, interfaces/commands.md).  Without one, every request is
    refused: a goal then comes only from ``[goal]``."""

    keys_file: str = ""                # KEY_ID HEX lines, 0600
    max_validity_s: float = 30.0       # a request may be valid for at most this long
    max_skew_s: float = 5.0            # clock difference tolerated between operator and node
    max_nonces: int = 4096             # nonces remembered within their validity (requests beyond: refused)


@dataclass(frozen=True)
class NodeConfig:
    vessel_id: str = "asv1"
    scenario: str = "harbour"
    time_source: str = "wall"
    time_rate: float = 1.0
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    ingest: IngestConfig = field(default_factory=IngestConfig)
    goal: GoalConfig = field(default_factory=GoalConfig)
    replan: ReplanConfig = field(default_factory=ReplanConfig)
    publish: PublishConfig = field(default_factory=PublishConfig)
    planner: dict = field(default_factory=dict)
    mavlink: dict | None = None
    source: str = "<defaults>"
    # [chart]: plan on chart files (world.charts.ChartSpec) instead of the scenario's own chart,
    # rasterised around the scenario's start and goal; None: the scenario's chart.
    chart: Any = None
    datum: DatumConfig = field(default_factory=DatumConfig)
    command: CommandConfig = field(default_factory=CommandConfig)

    def zenoh_json5(self) -> dict[str, Any]:
        """path -> value pairs for ``zenoh.Config.insert_json5``."""
        z = self.zenoh
        d: dict[str, Any] = {
            "mode": z.mode,
            "listen/endpoints": list(z.listen),
            "connect/endpoints": list(z.connect),
            "scouting/multicast/enabled": z.multicast_scouting,
            "scouting/gossip/enabled": z.gossip,
            "transport/link/tx/lease": z.lease_ms,
            # bounded reassembly and no shared memory: a 50 MB put is dropped at the link (docs/decisions/001)
            "transport/link/rx/max_message_size": z.max_message_bytes,
            "transport/shared_memory/enabled": False,
        }
        d.update(z.extra)
        return d


# --------------------------------------------------------------------------- parsing
def _fail(path: str, msg: str):
    raise ConfigError(f"{path}: {msg}")


def _value(path: str, v: Any, default: Any):
    """Coerce/check one value against the type of its default."""
    if isinstance(default, bool):
        if not isinstance(v, bool):
            _fail(path, f"expected true/false, got {v!r}")
        return v
    if isinstance(default, int) and not isinstance(default, bool):
        if isinstance(v, bool) or not isinstance(v, int):
            _fail(path, f"expected an integer, got {v!r}")
        return v
    if isinstance(default, float) or default is None:     # None defaults are optional numbers
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            _fail(path, f"expected a finite number, got {v!r}")
        return float(v)
    if isinstance(default, str):
        if not isinstance(v, str) or not v:
            _fail(path, f"expected a non-empty string, got {v!r}")
        return v
    if isinstance(default, tuple):
        if not isinstance(v, list):
            _fail(path, f"expected an array, got {v!r}")
        return tuple(tuple(x) if isinstance(x, list) else x for x in v)
    if isinstance(default, dict):
        if not isinstance(v, dict):
            _fail(path, f"expected a table, got {v!r}")
        return dict(v)
    return v


def _section(cls, data: Any, path: str):
    if data is None:
        return cls()
    if not isinstance(data, dict):
        _fail(path, "expected a table")
    defaults = cls()
    names = {f.name for f in fields(cls)}
    for k in data:
        if k not in names:
            _fail(f"{path}.{k}", f"unknown field (allowed: {', '.join(sorted(names))})")
    kw = {k: _value(f"{path}.{k}", v, getattr(defaults, k)) for k, v in data.items()}
    return cls(**{**{f.name: getattr(defaults, f.name) for f in fields(cls)}, **kw})


def _positive(path: str, v: float, allow_zero: bool = False):
    if not (v > 0 or (allow_zero and v == 0)):
        _fail(path, f"expected a number {'>=' if allow_zero else '>'} 0, got {v!r}")


def _points(path: str, pts, lo0, hi0, lo1, hi1):
    for i, p in enumerate(pts):
        if (not isinstance(p, tuple) or len(p) != 2
                or any(isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c) for c in p)):
            _fail(f"{path}[{i}]", f"expected a pair of finite numbers, got {p!r}")
        if not (lo0 <= p[0] <= hi0 and lo1 <= p[1] <= hi1):
            _fail(f"{path}[{i}]", f"{p!r} out of range")


def parse_config(data: dict, label: str = "<config>", base_dir: Path | None = None) -> NodeConfig:
    """``base_dir``: where relative chart paths in ``[chart]`` start (the config file's directory)."""
    try:
        return _parse(data, label, base_dir)
    except ConfigError as exc:
        raise ConfigError(f"{label}: {exc}") from None


def _chart_section(tbl, base_dir: Path | None):
    """``[chart] sources = [...]`` (+ resolution_m, margin_m, tide_m, ...; docs/charts.md)."""
    if tbl is None:
        return None
    if not isinstance(tbl, dict):
        _fail("chart", "expected a table")
    from asv_autonomy.world.charts.spec import ChartError, parse_chart_spec   # light: no GDAL until the chart is built

    try:
        return parse_chart_spec(tbl, "chart", base_dir)
    except ChartError as exc:
        raise ConfigError(str(exc)) from None


def _parse(data: dict, label: str, base_dir: Path | None = None) -> NodeConfig:
    allowed = {"node", "zenoh", "ingest", "goal", "replan", "publish", "planner", "mavlink", "chart", "datum", "command"}
    for k in data:
        if k not in allowed:
            _fail(k, f"unknown section (allowed: {', '.join(sorted(allowed))})")
    node = data.get("node", {})
    if not isinstance(node, dict):
        _fail("node", "expected a table")
    node_allowed = {"vessel_id", "scenario", "time_source", "time_rate"}
    for k in node:
        if k not in node_allowed:
            _fail(f"node.{k}", f"unknown field (allowed: {', '.join(sorted(node_allowed))})")
    d = NodeConfig()
    vessel_id = _value("node.vessel_id", node.get("vessel_id", d.vessel_id), d.vessel_id)
    try:
        check_id(vessel_id, "vessel_id")
    except ValueError as exc:
        _fail("node.vessel_id", str(exc))
    scenario = _value("node.scenario", node.get("scenario", d.scenario), d.scenario)
    time_source = _value("node.time_source", node.get("time_source", d.time_source), d.time_source)
    if time_source not in ("wall", "messages"):
        _fail("node.time_source", f"expected 'wall' or 'messages', got {time_source!r}")
    time_rate = _value("node.time_rate", node.get("time_rate", d.time_rate), d.time_rate)
    _positive("node.time_rate", time_rate)

    z = _section(ZenohConfig, data.get("zenoh"), "zenoh")
    if z.mode not in ("peer", "client", "router"):
        _fail("zenoh.mode", f"expected peer, client or router, got {z.mode!r}")
    for name in ("listen", "connect"):
        for i, ep in enumerate(getattr(z, name)):
            if not isinstance(ep, str) or "/" not in ep:
                _fail(f"zenoh.{name}[{i}]", f"expected an endpoint like 'tcp/127.0.0.1:7447', got {ep!r}")
    if z.mode == "client" and not z.connect:
        _fail("zenoh.connect", "client mode needs at least one endpoint to connect to")
    if not 1024 <= z.max_message_bytes <= 1 << 24:
        _fail("zenoh.max_message_bytes", f"expected 1024 .. 16 MiB, got {z.max_message_bytes}")
    if z.lease_ms < 100:
        _fail("zenoh.lease_ms", f"expected >= 100, got {z.lease_ms}")

    for path, record in REMOVED_SETTINGS.items():
        section, _, key = path.partition(".")
        tbl = data.get(section)
        if isinstance(tbl, dict) and key in tbl:
            _fail(path, f"removed: measured as no better ({record})")
    ingest = data.get("ingest")
    if isinstance(ingest, dict) and "max_future_s" in ingest:
        _fail("ingest.max_future_s", "replaced by ingest.stamp_jitter_s: stamps are judged against each source's "
              "own clock, not the node's (interfaces/README.md, 'Time base')")
    ing = _section(IngestConfig, ingest, "ingest")
    if ing.max_payload_bytes < 256:
        _fail("ingest.max_payload_bytes", f"expected >= 256, got {ing.max_payload_bytes}")
    if ing.max_nmea_payload_bytes < 256:
        _fail("ingest.max_nmea_payload_bytes", f"expected >= 256, got {ing.max_nmea_payload_bytes}")
    for i, src in enumerate(ing.stamp_on_receipt):
        if src not in STAMPED_SOURCES:
            _fail(f"ingest.stamp_on_receipt[{i}]", f"expected one of {', '.join(STAMPED_SOURCES)}, got {src!r}")
    for f in fields(IngestConfig):
        if f.name not in ("max_payload_bytes", "track_filter", "stamp_on_receipt", "relevance"):
            _positive(f"ingest.{f.name}", getattr(ing, f.name), allow_zero=f.name == "manoeuvre_berth_m")

    dt = _section(DatumConfig, data.get("datum"), "datum")
    if dt.source not in ("scenario", "config", "ownship"):
        _fail("datum.source", f"expected scenario, config or ownship, got {dt.source!r}")
    if dt.source == "config":
        if dt.lat_deg is None or dt.lon_deg is None:
            _fail("datum.lat_deg", "source = 'config' needs lat_deg and lon_deg")
        if not (-89.0 <= dt.lat_deg <= 89.0):
            _fail("datum.lat_deg", f"expected a latitude in [-89, 89], got {dt.lat_deg!r}")
        if not (-180.0 <= dt.lon_deg <= 180.0):
            _fail("datum.lon_deg", f"expected a longitude in [-180, 180], got {dt.lon_deg!r}")
    elif dt.lat_deg is not None or dt.lon_deg is not None:
        _fail("datum.lat_deg", f"lat_deg/lon_deg are used only with source = 'config' (source is {dt.source!r})")
    _positive("datum.wait_s", dt.wait_s)

    goal = _section(GoalConfig, data.get("goal"), "goal")
    if goal.source not in ("scenario", "config", "none"):
        _fail("goal.source", f"expected scenario, config or none, got {goal.source!r}")
    try:
        check_id(goal.goal_id, "goal_id")
    except ValueError as exc:
        _fail("goal.goal_id", str(exc))
    _points("goal.waypoints_enu_m", goal.waypoints_enu_m, -1e5, 1e5, -1e5, 1e5)
    _points("goal.waypoints_wgs84", goal.waypoints_wgs84, -90, 90, -180, 180)
    if goal.source == "config" and not (goal.waypoints_enu_m or goal.waypoints_wgs84):
        _fail("goal.waypoints_enu_m", "source = 'config' needs waypoints_enu_m or waypoints_wgs84")
    if goal.waypoints_enu_m and goal.waypoints_wgs84:
        _fail("goal.waypoints_wgs84", "give waypoints_enu_m or waypoints_wgs84, not both")
    if goal.radius_m is not None:
        _positive("goal.radius_m", goal.radius_m)

    rp = _section(ReplanConfig, data.get("replan"), "replan")
    for f in fields(ReplanConfig):
        # every number must be > 0 (a switch is a bool, not a number)
        if f.name not in ("seed", "executor", "urgent_planner") and not isinstance(getattr(rp, f.name), bool):
            _positive(f"replan.{f.name}", getattr(rp, f.name))
    if rp.late_factor < 1.0:
        _fail("replan.late_factor", f"expected >= 1 (1 = never adopt a late plan), got {rp.late_factor!r}")
    if rp.executor not in ("thread", "process"):
        _fail("replan.executor", f"expected 'thread' or 'process', got {rp.executor!r}")
    pb = _section(PublishConfig, data.get("publish"), "publish")
    for name in ("status_period_s", "risk_map_period_s", "risk_map_resolution_m"):
        _positive(f"publish.{name}", getattr(pb, name))
    if pb.stall_report_s < 0 or (0 < pb.stall_report_s <= pb.status_period_s):
        _fail("publish.stall_report_s", f"expected 0 (off) or more than publish.status_period_s "
              f"({pb.status_period_s:g} s), got {pb.stall_report_s!r}")
    if pb.plan_max_samples < 2:
        _fail("publish.plan_max_samples", f"expected >= 2, got {pb.plan_max_samples}")

    planner = data.get("planner", {})
    if not isinstance(planner, dict):
        _fail("planner", "expected a table")
    mavlink = data.get("mavlink")
    if mavlink is not None and not isinstance(mavlink, dict):
        _fail("mavlink", "expected a table")
    cmd = _section(CommandConfig, data.get("command"), "command")
    for name in ("max_validity_s", "max_skew_s", "max_nonces"):
        _positive(f"command.{name}", getattr(cmd, name))
    if cmd.max_validity_s > 300:
        _fail("command.max_validity_s", f"expected at most 300 s (a captured request stays usable that long), "
              f"got {cmd.max_validity_s!r}")
    return NodeConfig(vessel_id, scenario, time_source, float(time_rate), z, ing, goal, rp, pb, dict(planner),
                      None if mavlink is None else dict(mavlink), label, _chart_section(data.get("chart"), base_dir), dt, cmd)


def validate_planner_section(cfg: NodeConfig):
    """Build PlannerSettings from ``[planner]`` (imported lazily: planning pulls numba)."""
    return planner_settings(cfg)[0]


def planner_settings(cfg: NodeConfig):
    """(normal, urgent) PlannerSettings; urgent = ``[planner]`` + ``[replan.urgent_planner]``."""
    from asv_autonomy.planning.settings import PlannerSettings
    # the followed path keeps its planning margins as far ahead as the node's check looks
    planner = {"keep_target_horizon_s": float(cfg.replan.check_horizon_s), **cfg.planner}
    try:
        normal = PlannerSettings.from_dict(planner)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{cfg.source}: {exc}") from None
    try:
        urgent = PlannerSettings.from_dict({**planner, **cfg.replan.urgent_planner})
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{cfg.source}: replan.urgent_planner: {exc}") from None
    return normal, urgent


def load_config(path: str | Path | None = None) -> NodeConfig:
    """Load a TOML file, or the shipped default with ``path=None``."""
    if path is None:
        text = resources.files("asv_autonomy.configs").joinpath(DEFAULT_CONFIG_NAME).read_text()
        label = DEFAULT_CONFIG_NAME
    else:
        p = Path(path)
        try:
            text = p.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{p}: cannot read: {exc}") from None
        label = p.name
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{label}: not valid TOML: {exc}") from None
    return parse_config(data, label, None if path is None else Path(path).resolve().parent)


TLS_FILE_KEYS = ("root_ca_certificate", "listen_certificate", "listen_private_key",
                 "connect_certificate", "connect_private_key")


def tls_file_problems(cfg: NodeConfig) -> list[str]:
    """TLS files the Zenoh section names that are missing or unreadable, and TLS
    endpoints without a CA; empty without TLS.  Checked at start (not at parse time,
    so a boat's config can be validated on a laptop without its keys)."""
    import os
    items = cfg.zenoh_json5()
    tls = {k.rsplit("/", 1)[-1]: v for k, v in items.items() if k.startswith("transport/link/tls/")}
    endpoints = list(items.get("listen/endpoints", [])) + list(items.get("connect/endpoints", []))
    problems = []
    for key in TLS_FILE_KEYS:
        path = tls.get(key)
        if path is None:
            continue
        if not Path(str(path)).is_file():
            problems.append(f"zenoh.extra transport/link/tls/{key}: {path} does not exist")
        elif not os.access(str(path), os.R_OK):
            problems.append(f"zenoh.extra transport/link/tls/{key}: {path} is not readable")
    if any(str(e).startswith("tls/") for e in endpoints) and "root_ca_certificate" not in tls:
        problems.append("zenoh: tls/ endpoint without transport/link/tls/root_ca_certificate")
    return problems
