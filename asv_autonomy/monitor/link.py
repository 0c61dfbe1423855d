"""How much the monitor sends to each browser: link profiles and a per-client shaper.

A shore link over 4G or a radio modem carries a few kilobytes a second, so what a page is
sent is scheduled per part kind (server.py asks :class:`LinkShaper` what is due):

* each kind has a least period (the own ship and targets twice a second by default, the
  node's status once, a plan at most once a second, the risk map every 4 s);
* with a byte budget (``budget_Bps``) a token bucket holds back the parts that can wait
  (risk map, then plan and status; never the live picture and its alarms), and the risk map
  goes coarser for that client;
* the shaper also watches the link itself: a write that blocks (the socket's buffer is full:
  the path is slower than what is sent) doubles every period, up to 8 times, and coarsens the
  risk map; ten quiet seconds halve it again.

Profiles: ``lan`` (a monitor on the boat's network), ``default``, ``radio`` (a few kbit/s).
A page picks one with ``/?link=radio``; ``asv-autonomy monitor --link NAME`` sets the default.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, replace

KINDS = ("chart", "live", "trail", "status", "plan", "risk")
DEFERRABLE = ("risk", "plan", "status")     # held back first when over budget, in this order
HEARTBEAT_S = 1.0                           # a page hears at least this often (it judges the link by it)


@dataclass(frozen=True)
class LinkProfile:
    name: str
    live_period_s: float = 0.5
    status_period_s: float = 1.0
    plan_period_s: float = 1.0
    risk_period_s: float = 4.0
    risk_max_cells: int = 10_000       # the risk map is coarsened (block maximum) to at most this
    budget_Bps: float | None = None    # token bucket on the bytes written (after compression)
    burst_s: float = 4.0               # the bucket holds this many seconds of budget
    compress: bool = True              # gzip the event stream when the browser accepts it

    def __post_init__(self):
        for k in ("live_period_s", "status_period_s", "plan_period_s", "risk_period_s", "burst_s"):
            x = getattr(self, k)
            if not (math.isfinite(x) and 0 <= x <= 3600):
                raise ValueError(f"link {k} must be in [0, 3600] s, got {x!r}")
        if self.risk_max_cells < 1:
            raise ValueError(f"link risk_max_cells must be >= 1, got {self.risk_max_cells!r}")
        if self.budget_Bps is not None and not (math.isfinite(self.budget_Bps) and self.budget_Bps > 0):
            raise ValueError(f"link budget_Bps must be a positive number of bytes/s, got {self.budget_Bps!r}")

    def period(self, kind: str) -> float:
        return {"live": self.live_period_s, "trail": self.live_period_s, "status": self.status_period_s,
                "plan": self.plan_period_s, "risk": self.risk_period_s}.get(kind, 0.0)

    def view(self) -> dict:
        return {"name": self.name, "live_period_s": self.live_period_s, "status_period_s": self.status_period_s,
                "plan_period_s": self.plan_period_s, "risk_period_s": self.risk_period_s,
                "risk_max_cells": self.risk_max_cells, "budget_Bps": self.budget_Bps}


PROFILES = {
    "lan": LinkProfile("lan", live_period_s=0.2, status_period_s=1.0, plan_period_s=0.25, risk_period_s=2.0,
                       risk_max_cells=160_000),
    "default": LinkProfile("default"),
    "radio": LinkProfile("radio", live_period_s=1.0, status_period_s=5.0, plan_period_s=5.0, risk_period_s=20.0,
                         risk_max_cells=2_500, budget_Bps=2_000.0, burst_s=8.0),
}


def profile(name: str | None, **overrides) -> LinkProfile:
    """A named profile (default ``default``) with fields overridden (None values are ignored)."""
    try:
        p = PROFILES[name or "default"]
    except KeyError:
        raise ValueError(f"unknown link profile {name!r}: one of {', '.join(PROFILES)}") from None
    over = {k: v for k, v in overrides.items() if v is not None}
    return replace(p, **over) if over else p


def risk_level(nx: int, ny: int, max_cells: int) -> int:
    """The least coarsening level (blocks of 2^level cells) that brings nx * ny under max_cells."""
    level = 0
    while level < 4 and math.ceil(nx / (1 << level)) * math.ceil(ny / (1 << level)) > max_cells:
        level += 1
    return level


class LinkShaper:
    """What one client is sent when (pure: the caller passes the time and reports each write)."""

    def __init__(self, prof: LinkProfile, now_s: float):
        self.profile = prof
        self.slow = 1                    # every period times this (1, 2, 4, 8)
        self._last: dict[str, float] = {}
        self._tokens = (prof.budget_Bps or 0.0) * prof.burst_s
        self._t = now_s
        self._quiet_since = now_s
        self.last_write_s = now_s
        self.bytes = 0
        self._window: list[tuple[float, int]] = []

    def _refill(self, now_s: float) -> None:
        b = self.profile.budget_Bps
        if b is not None:
            self._tokens = min(b * self.profile.burst_s, self._tokens + b * max(0.0, now_s - self._t))
        self._t = now_s

    @property
    def over_budget(self) -> bool:
        return self.profile.budget_Bps is not None and self._tokens < 0

    def due(self, kind: str, now_s: float) -> bool:
        """May a changed part of this kind be sent now?"""
        self._refill(now_s)
        last = self._last.get(kind)
        if last is not None and now_s - last < self.profile.period(kind) * self.slow:
            return False
        if self.over_budget and kind in DEFERRABLE:
            return False
        return True

    def wait_s(self, now_s: float) -> float:
        """Until the next period ends (for the server's wait), at least 20 ms."""
        ends = [self._last[k] + self.profile.period(k) * self.slow - now_s for k in self._last
                if self.profile.period(k) > 0]
        return max(0.02, min([e for e in ends if e > 0], default=HEARTBEAT_S))

    def risk_level(self, nx: int, ny: int) -> int:
        extra = int(math.log2(self.slow)) + (1 if self.over_budget else 0)
        return min(4, risk_level(nx, ny, self.profile.risk_max_cells) + extra)

    def sent(self, kinds, nbytes: int, write_s: float, now_s: float) -> None:
        """Report a write: the kinds it carried, its bytes on the wire and how long it blocked."""
        for k in kinds:
            self._last[k] = now_s
        self._refill(now_s)
        self._tokens -= nbytes
        self.bytes += nbytes
        self.last_write_s = now_s
        self._window.append((now_s, nbytes))
        if write_s > 0.25:               # the link could not take it: slow down
            self.slow = min(8, self.slow * 2)
            self._quiet_since = now_s
        elif self.slow > 1 and now_s - self._quiet_since > 10.0:
            self.slow //= 2
            self._quiet_since = now_s

    def rate_Bps(self, now_s: float, window_s: float = 10.0) -> float:
        self._window = [(t, n) for t, n in self._window if now_s - t <= window_s]
        if not self._window:
            return 0.0
        return sum(n for _, n in self._window) / window_s

    def view(self, now_s: float) -> dict:
        return {"profile": self.profile.name, "Bps": round(self.rate_Bps(now_s)), "slow": self.slow,
                "over_budget": self.over_budget}


class GzipStream:
    """A gzip member written in pieces, each flushed so the browser can decode it at once (the
    dictionary is shared across events: the repeated field names of the live part cost nearly
    nothing after the first)."""

    def __init__(self, level: int = 6):
        self._z = zlib.compressobj(level, zlib.DEFLATED, 16 + zlib.MAX_WBITS)

    def chunk(self, data: bytes) -> bytes:
        return self._z.compress(data) + self._z.flush(zlib.Z_SYNC_FLUSH)
