"""Small Zenoh helpers shared by the node, its tests and benchmarks (loopback-safe)."""

from __future__ import annotations

import json
import socket
from typing import Any


def free_port() -> int:
    """A currently free TCP port on 127.0.0.1 (bind to port 0 and read it back)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loopback_config(mode: str = "peer", listen: list[str] | None = None, connect: list[str] | None = None,
                    lease_ms: int | None = None, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    d: dict[str, Any] = {
        "mode": mode,
        "listen/endpoints": list(listen or []),
        "connect/endpoints": list(connect or []),
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
    }
    if lease_ms is not None:
        d["transport/link/tx/lease"] = int(lease_ms)
    d.update(extra or {})
    return d


def make_config(items: dict[str, Any]):
    """path -> value dict -> zenoh.Config (zenoh imported here, not at module import)."""
    import zenoh
    for path in ("listen/endpoints", "connect/endpoints"):
        for ep in items.get(path, []):
            if "0.0.0.0" in ep or "[::]" in ep:
                raise ValueError(f"{path}: refusing wildcard address {ep!r}; give an explicit interface")
    conf = zenoh.Config()
    for path, value in items.items():
        conf.insert_json5(path, json.dumps(value))
    return conf


def open_session(items: dict[str, Any]):
    import zenoh
    return zenoh.open(make_config(items))
