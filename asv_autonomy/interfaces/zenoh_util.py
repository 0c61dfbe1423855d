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


MAX_MESSAGE_BYTES = 131072      # 128 KiB: the largest message a session reassembles


def loopback_config(mode: str = "peer", listen: list[str] | None = None, connect: list[str] | None = None,
                    lease_ms: int | None = None, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    d: dict[str, Any] = {
        "mode": mode,
        "listen/endpoints": list(listen or []),
        "connect/endpoints": list(connect or []),
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
        # bounded reassembly: a 50 MB put is dropped at the link, not buffered (docs/decisions/001)
        "transport/link/rx/max_message_size": MAX_MESSAGE_BYTES,
        "transport/shared_memory/enabled": False,
    }
    if lease_ms is not None:
        d["transport/link/tx/lease"] = int(lease_ms)
    d.update(extra or {})
    return d


def endpoint_host(endpoint: str) -> str:
    """The host of ``proto/HOST:PORT#params`` (IPv6 without its brackets)."""
    addr = str(endpoint).partition("#")[0].partition("/")[2]
    return addr.rpartition(":")[0].strip("[]")


def is_wildcard_host(host: str) -> bool:
    """Whether binding ``host`` listens on every interface: 0.0.0.0 and :: in any spelling,
    including the short forms the C library accepts ("0", "0x0", "0.0")."""
    import ipaddress
    if host in ("", "*"):
        return True
    try:
        return ipaddress.ip_address(host).is_unspecified
    except ValueError:
        pass
    try:
        return socket.inet_aton(host) == b"\0\0\0\0"
    except OSError:
        return False


def make_config(items: dict[str, Any]):
    """path -> value dict -> zenoh.Config (zenoh imported here, not at module import)."""
    import zenoh
    for path in ("listen/endpoints", "connect/endpoints"):
        for ep in items.get(path, []):
            if is_wildcard_host(endpoint_host(ep)):
                raise ValueError(f"{path}: refusing wildcard address {ep!r}; give an explicit interface")
    conf = zenoh.Config()
    for path, value in items.items():
        conf.insert_json5(path, json.dumps(value))
    return conf


def open_session(items: dict[str, Any]):
    import zenoh
    return zenoh.open(make_config(items))
