"""Helpers of the security suite the tests import by name (a module of its own: every conftest.py
is a module named ``conftest``, so importing from one picks whichever was loaded last)."""

from __future__ import annotations

import socket
import time
from pathlib import Path

from pki import client_config

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    raise AssertionError("no VmHWM")


def connect_time_s(keydir: Path, cn: str, endpoint: str) -> float:
    """Seconds to open a session (inf when refused)."""
    import zenoh
    t0 = time.monotonic()
    try:
        with zenoh.open(client_config(keydir, cn, endpoint)):
            return time.monotonic() - t0
    except zenoh.ZError:
        return float("inf")
