"""Node clocks: a monotonic plan clock inside, UTC seconds on the wire.

The plan clock starts near 0 when the node starts (small numbers keep float
precision in trajectories); ``to_utc`` / ``from_utc`` convert at the boundary.

* :class:`WallClock` - plan time from ``time.monotonic``, UTC anchored once at start
  (so NTP steps do not bend the plan clock).
* :class:`MessageClock` - for simulations run K times faster than real time: the
  clock follows the newest own-ship stamp and extrapolates between stamps at
  ``rate`` simulated seconds per monotonic second.  It never goes backwards.  A bogus
  first stamp (a simulator restarted with another epoch, a GNSS glitch) would otherwise
  make every later genuine stamp look out of range forever: after ``REANCHOR_AFTER``
  consecutive rejected own-ship stamps that agree with each other, it re-anchors on them.
"""

from __future__ import annotations

import threading
import time
import logging
from typing import Callable, Protocol

log = logging.getLogger(__name__)


class NodeClock(Protocol):
    def now_s(self) -> float: ...
    def to_utc(self, plan_s: float) -> float: ...
    def from_utc(self, utc_s: float) -> float: ...
    def now_utc_s(self) -> float | None: ...
    def observe_ownship_utc(self, utc_s: float) -> None: ...
    def observe_rejected_ownship_utc(self, utc_s: float) -> None: ...


class WallClock:
    def __init__(self, monotonic: Callable[[], float] = time.monotonic, wall: Callable[[], float] = time.time):
        self._mono = monotonic
        self._m0 = monotonic()
        self._utc0 = wall()

    def now_s(self) -> float:
        return self._mono() - self._m0

    def to_utc(self, plan_s: float) -> float:
        return self._utc0 + plan_s

    def from_utc(self, utc_s: float) -> float:
        return utc_s - self._utc0

    def now_utc_s(self) -> float | None:
        return self.to_utc(self.now_s())

    def observe_ownship_utc(self, utc_s: float) -> None:
        pass

    def observe_rejected_ownship_utc(self, utc_s: float) -> None:
        pass   # the wall clock is the authority: a stamp far from it is the sender's fault


class MessageClock:
    """UTC origin = the first own-ship stamp seen; before that, now_utc_s() is None
    (stamps cannot be range-checked yet) and now_s() is 0."""

    def __init__(self, rate: float = 1.0, monotonic: Callable[[], float] = time.monotonic):
        if not rate > 0:
            raise ValueError(f"rate must be > 0, got {rate!r}")
        self.rate = rate
        self._mono = monotonic
        self._lock = threading.Lock()
        self._utc0: float | None = None
        self._last_plan_s = 0.0       # plan time of the newest stamp
        self._last_mono = monotonic()
        self._floor = 0.0             # never go backwards
        self._rejected: list[tuple[float, float]] = []   # (stamp, monotonic) of the current run
        self.reanchors = 0

    # Consecutive rejected own-ship stamps, consistent with each other, before the clock
    # trusts them over its anchor.  At 5-10 Hz own-ship rates: 2-4 s of a healthy stream.
    REANCHOR_AFTER = 20

    def observe_ownship_utc(self, utc_s: float) -> None:
        with self._lock:
            self._rejected.clear()
            if self._utc0 is None:
                self._utc0 = utc_s
            p = utc_s - self._utc0
            if p >= self._last_plan_s:
                self._last_plan_s = p
                self._last_mono = self._mono()

    def observe_rejected_ownship_utc(self, utc_s: float) -> None:
        """An own-ship stamp was rejected as out of range against this clock."""
        with self._lock:
            m = self._mono()
            run = self._rejected
            if run:
                # the run must look like one healthy stream: stamps in order, advancing at about
                # ``rate`` simulated seconds per monotonic second (x/÷ 4, plus 2 s of jitter)
                ds, dm = utc_s - run[-1][0], m - run[0][1]
                span = utc_s - run[0][0]
                if ds < 0 or span > 4.0 * self.rate * dm + 2.0 or span < 0.25 * self.rate * dm - 2.0:
                    run.clear()
            run.append((utc_s, m))
            if len(run) < self.REANCHOR_AFTER or self._utc0 is None:
                return
            now_plan = max(self._floor, self._last_plan_s + (m - self._last_mono) * self.rate)
            old = self._utc0
            # the newest stamp becomes "now": the plan clock carries on from where it was
            self._utc0 = utc_s - now_plan
            self._last_plan_s, self._last_mono, self._floor = now_plan, m, now_plan
            run.clear()
            self.reanchors += 1
        log.warning("message clock re-anchored: %d consecutive own-ship stamps were %.1f s off the clock "
                    "(the first stamp was bogus, or the sender's clock jumped)", self.REANCHOR_AFTER,
                    (utc_s - now_plan) - old)

    def now_s(self) -> float:
        with self._lock:
            if self._utc0 is None:
                return 0.0
            t = self._last_plan_s + (self._mono() - self._last_mono) * self.rate
            self._floor = max(self._floor, t)
            return self._floor

    def to_utc(self, plan_s: float) -> float:
        return (self._utc0 or 0.0) + plan_s

    def from_utc(self, utc_s: float) -> float:
        return utc_s - (self._utc0 if self._utc0 is not None else utc_s)

    def now_utc_s(self) -> float | None:
        return None if self._utc0 is None else self.to_utc(self.now_s())


class ScaledClock:
    """Simulated time ``sim = (wall - epoch) * speedup``, the wall clock read once and the
    monotonic clock from then on (the convention of ``sim_bridge.clock.SimClock``: a later
    step of the wall clock moves neither).  For in-process demos that share the simulator's
    epoch and speed-up instead of following message stamps."""

    def __init__(self, epoch_utc_s: float, speedup: float = 1.0, wall: Callable[[], float] = time.time,
                 monotonic: Callable[[], float] = time.monotonic):
        if not speedup > 0:
            raise ValueError(f"speedup must be > 0, got {speedup!r}")
        self.epoch_utc_s = float(epoch_utc_s)
        self.speedup = float(speedup)
        self._mono = monotonic
        self._mono_at_epoch = monotonic() - (wall() - self.epoch_utc_s)
        self._floor = 0.0

    def now_s(self) -> float:
        self._floor = max(self._floor, (self._mono() - self._mono_at_epoch) * self.speedup)
        return self._floor

    def to_utc(self, plan_s: float) -> float:
        return self.epoch_utc_s + plan_s

    def from_utc(self, utc_s: float) -> float:
        return utc_s - self.epoch_utc_s

    def now_utc_s(self) -> float | None:
        return self.to_utc(self.now_s())

    def observe_ownship_utc(self, utc_s: float) -> None:
        pass

    def observe_rejected_ownship_utc(self, utc_s: float) -> None:
        pass


def make_clock(time_source: str, rate: float = 1.0) -> NodeClock:
    if time_source == "wall":
        return WallClock()
    if time_source == "messages":
        return MessageClock(rate)
    raise ValueError(f"node.time_source: expected 'wall' or 'messages', got {time_source!r}")
