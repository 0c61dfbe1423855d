"""Assembling the monitor: Zenoh ingest (or a replay) + state + HTTP server."""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Any

from asv_autonomy.monitor.server import MonitorServer
from asv_autonomy.monitor.state import MonitorState

log = logging.getLogger(__name__)


def _scenario(scenario):
    if scenario is None or not isinstance(scenario, (str, Path)):
        return scenario
    from asv_autonomy.scenario import load_scenario
    return load_scenario(scenario)


class MonitorHandle:
    """A running monitor.  ``url`` is the page; ``close()`` stops everything it started
    (server threads, subscribers, its Zenoh session if it opened one, the recorder)."""

    def __init__(self, state: MonitorState, server: MonitorServer, session=None, ingest=None,
                 own_session: bool = False, recorder=None, replayer=None):
        self.state = state
        self.server = server
        self.session = session
        self.ingest = ingest
        self.recorder = recorder
        self.replayer = replayer
        self._own_session = own_session
        self._closed = False
        self._lock = threading.Lock()

    @property
    def url(self) -> str:
        return self.server.url

    @property
    def port(self) -> int:
        return int(self.server.server_address[1])

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        for what, fn in (("replayer", getattr(self.replayer, "close", None)),
                         ("ingest", getattr(self.ingest, "close", None)),
                         ("recorder", getattr(self.recorder, "close", None)),
                         ("server", self.server.close)):
            if fn is None:
                continue
            try:
                fn()
            except Exception:
                log.exception("monitor: closing the %s failed", what)
        if self._own_session and self.session is not None:
            try:
                self.session.close()
            except Exception:
                log.exception("monitor: closing the Zenoh session failed")

    def __enter__(self) -> "MonitorHandle":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def start_monitor(zenoh_config: Any = None, vessel_ids: list[str] | None = None, host: str = "127.0.0.1",
                  port: int = 0, scenario=None, *, session=None, record_path: str | Path | None = None,
                  replay_path: str | Path | None = None, replay_speed: float = 1.0, replay_loop: bool = False,
                  min_interval_s: float = 0.1, record_meta: dict | None = None,
                  operator_key: str | Path | None = None, operator_key_id: str | None = None,
                  link=None, limits=None, sim_epoch_utc_s: float | None = None) -> MonitorHandle:
    """Start the monitor in background threads and return at once.

    zenoh_config: a ``zenoh.Config`` or ``{"path": value}`` inserts as in
        ``NodeConfig.zenoh_json5()`` (e.g. ``{"mode": "client", "connect/endpoints":
        ["tcp/127.0.0.1:7447"]}``); multicast scouting and gossip default to off.
    session: an already open Zenoh session to share instead (not closed by ``close()``).
    vessel_ids: vessels to show; None = every vessel seen on ``asv/@v1/**``.
    host/port: loopback only; port 0 picks a free port (read ``handle.url``).
    scenario: Scenario, shipped scene name or TOML path, for the chart and datum
        (the wire contract has no chart message).
    record_path: also record every sample to this file (JSON lines, ``.gz`` ok).
    replay_path: no Zenoh at all: play a recording into the monitor instead.
    operator_key: an operator key file (``KEY_ID HEX``, 0600): the page may then send signed goal,
        route, hold and resume requests (commands.py); without it the monitor is read-only.
    link: a link profile name (``lan``, ``default``, ``radio``) or ``link.LinkProfile``: what each
        browser is sent how often (a page may ask for another with ``?link=NAME``).
    limits: ``alarms.AlarmLimits`` (CPA / TCPA limits, staleness); default: the scene's safety radius.
    sim_epoch_utc_s: a simulation's clock epoch (the demo's): the page shows simulated time.
    """
    if operator_key is not None:
        if replay_path is not None:
            raise ValueError("an operator key needs a live Zenoh session, not a replay")
        from asv_autonomy.interfaces.command_auth import load_operator_key
        load_operator_key(operator_key, operator_key_id)     # a bad key file: a clear error before anything opens
    sc = _scenario(scenario)
    replayer = None
    if replay_path is not None:
        from asv_autonomy.monitor.record import Replayer
        replayer = Replayer(replay_path)       # reads and checks the file before anything starts
    # in a replay, ages and staleness follow the recorded time
    if replayer is not None and sim_epoch_utc_s is None:
        sim_epoch_utc_s = replayer.header.get("clock_epoch_utc_s")
    state = MonitorState(scenario=sc, vessel_ids=vessel_ids, limits=limits, sim_epoch_utc_s=sim_epoch_utc_s,
                         **({"clock": replayer.clock, "clock_rate": float(replay_speed)} if replayer is not None
                            else {}))
    server = MonitorServer(state, host, port, min_interval_s=min_interval_s, link=link)
    handle = None
    try:
        if replayer is not None:
            server.start()
            replayer.start(state, speed=replay_speed, loop=replay_loop)
            handle = MonitorHandle(state, server, replayer=replayer)
            return handle
        import zenoh

        from asv_autonomy.monitor.bus import ZenohIngest, make_config
        own = session is None
        if own:
            session = zenoh.open(make_config(zenoh_config))
        recorder = None
        try:
            tap = None
            if record_path is not None:
                from asv_autonomy.monitor.record import Recorder
                recorder = Recorder(record_path, meta=record_meta)
                tap = recorder.tap
            ingest = ZenohIngest(session, state, vessel_ids, tap=tap)
            if operator_key is not None:
                from asv_autonomy.monitor.commands import Commander
                server.commander = Commander(session, operator_key, operator_key_id, vessel_ids=vessel_ids,
                                             state=state)
        except Exception:
            if recorder is not None:
                recorder.close()
            if own:
                session.close()
            raise
        server.start()
        handle = MonitorHandle(state, server, session, ingest, own, recorder)
        log.info("monitor serving %s (vessels: %s; %s)", server.url, ", ".join(vessel_ids) if vessel_ids else "all",
                 f"commands signed with key {server.commander.key_id}" if server.commander else "read-only")
        return handle
    finally:
        if handle is None:
            server.close()
