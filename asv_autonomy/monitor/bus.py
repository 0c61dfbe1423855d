"""Zenoh side of the monitor: a subscriber only, with keep-latest buffering.

Zenoh callbacks run on Zenoh's own threads; if they did real work, a slow monitor
could back up the link the node publishes on.  So the callbacks only drop the
raw sample into a dict keyed by key expression (a newer sample replaces an
unprocessed older one) and a worker thread decodes whatever is newest.  The
monitor never publishes and never declares anything but subscribers, a
liveliness subscriber and its own liveliness token; the only request it makes
on its own is one ``plan/current`` query when a node (re)appears, so a plan adopted
before the monitor started is shown straight away.  (Operator commands, with an
operator key only, are sent by commands.py.)
"""

from __future__ import annotations

import json
import logging
import threading
from typing import Any, Callable

from asv_autonomy.interfaces import keys

log = logging.getLogger(__name__)

SAFE_DEFAULTS = {
    "scouting/multicast/enabled": False,
    "scouting/gossip/enabled": False,
}


def make_config(zenoh_config: Any):
    """A ``zenoh.Config`` from a config object or from ``{"path": value}`` inserts
    (the node's ``NodeConfig.zenoh_json5()`` format).  Multicast scouting and
    gossip default to off, and a dict without ``listen/endpoints`` listens nowhere
    (zenoh's own default would listen on every interface)."""
    import zenoh

    if isinstance(zenoh_config, zenoh.Config):
        return zenoh_config
    conf = zenoh.Config()
    inserts = dict(SAFE_DEFAULTS)
    inserts.setdefault("listen/endpoints", [])
    inserts.update(dict(zenoh_config or {}))
    for path, value in inserts.items():
        conf.insert_json5(path, json.dumps(value))
    return conf


class ZenohIngest:
    """Subscribes to the v1 keys of the chosen vessels (or all) and feeds a sink
    with ``ingest(key, payload, encoding, kind)`` / ``liveliness(key, alive)``.
    ``tap`` (optional) sees every raw sample first, e.g. a recorder."""

    def __init__(self, session, sink, vessel_ids: list[str] | None = None,
                 tap: Callable[[str, str, bytes | None, str | None], None] | None = None,
                 query_plan: bool = True, token_name: str | None = "monitor"):
        self._session = session
        self._sink = sink
        self._tap = tap
        self._vessels = list(vessel_ids) if vessel_ids else None
        self._query_plan = query_plan
        self._pending: dict[tuple[str, str], tuple[str, bytes | None, str | None]] = {}
        # liveliness changes are rare and their order matters (a quick restart is delete + put)
        self._alive_events: list[tuple[str, bool]] = []
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._declared: list = []
        self._queries: set[str] = set()
        self.samples_seen = 0
        self.samples_replaced = 0     # dropped because a newer sample on the same key came first
        self._worker = threading.Thread(target=self._run, name="monitor-ingest", daemon=True)
        if self._vessels:
            data_keys = [f"{keys.base(v)}/**" for v in self._vessels]
            alive_keys = [keys.alive_all(v) for v in self._vessels]
        else:
            data_keys = [f"{keys.PREFIX}/{keys.VERSION}/**"]
            alive_keys = [f"{keys.PREFIX}/{keys.VERSION}/*/alive/*"]
        self._worker.start()
        for k in data_keys:
            self._declared.append(session.declare_subscriber(k, self._on_sample))
        for k in alive_keys:
            self._declared.append(session.liveliness().declare_subscriber(k, self._on_alive, history=True))
        if token_name and self._vessels:
            # one token per watched vessel, so tools can see a monitor is attached
            for v in self._vessels:
                self._declared.append(session.liveliness().declare_token(
                    keys.alive(v, f"{token_name}-{str(session.zid())[:8]}")))
        if query_plan:
            for v in self._vessels or ["*"]:
                self._request_plan(v)

    # Zenoh threads: copy and return.
    def _on_sample(self, sample) -> None:
        try:
            key = str(sample.key_expr)
            kind = "delete" if str(sample.kind).upper().endswith("DELETE") else "put"
            payload = sample.payload.to_bytes() if kind == "put" else None
            enc = str(sample.encoding) if kind == "put" else None
            self._push("data", key, kind, payload, enc)
        except Exception:  # never let an exception escape into zenoh
            log.exception("monitor: bad sample")

    def _on_alive(self, sample) -> None:
        try:
            key = str(sample.key_expr)
            kind = "delete" if str(sample.kind).upper().endswith("DELETE") else "put"
            self._push("alive", key, kind, None, None)
        except Exception:
            log.exception("monitor: bad liveliness sample")

    def _push(self, channel: str, key: str, kind: str, payload, enc) -> None:
        if self._tap is not None:
            try:
                self._tap(channel, key, kind, payload, enc)
            except Exception:
                log.exception("monitor tap failed")
        with self._lock:
            self.samples_seen += 1
            if channel == "alive":
                if len(self._alive_events) < 10_000:
                    self._alive_events.append((key, kind == "put"))
                self._wake.set()
                return
            if (channel, key) in self._pending:
                self.samples_replaced += 1
            self._pending[(channel, key)] = (kind, payload, enc)
        self._wake.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(0.5)
            self._wake.clear()
            with self._lock:
                batch, self._pending = self._pending, {}
                alive_events, self._alive_events = self._alive_events, []
            for key, alive in alive_events:
                self._sink.liveliness(key, alive)
                if alive and key.endswith("/alive/node") and self._query_plan:
                    self._request_plan(key.split("/")[2])
            for (channel, key), (kind, payload, enc) in batch.items():
                self._sink.ingest(key, payload, enc, kind)

    def _request_plan(self, vessel: str) -> None:
        key = f"{keys.PREFIX}/{keys.VERSION}/{vessel}/plan/current"

        def on_reply(reply) -> None:
            try:
                ok = reply.ok
                if ok is not None:
                    self._push("data", str(ok.key_expr), "put", ok.payload.to_bytes(), str(ok.encoding))
            except Exception:
                log.debug("plan/current reply ignored", exc_info=True)

        try:
            self._session.get(key, on_reply, timeout=3.0)
        except Exception:
            log.debug("plan/current query failed", exc_info=True)

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        for d in reversed(self._declared):
            try:
                d.undeclare()
            except Exception:
                pass
        self._declared.clear()
        self._worker.join(timeout=2.0)
