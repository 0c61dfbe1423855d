"""The data's clock as the monitor sees it: the vessel's time base, learnt from message stamps.

Every message is stamped on the vessel's time base (GNSS time on a boat, the simulator's clock
in a demo, which may run K times faster than real time).  Ages that mean something to a watch
officer are ages on that clock: ``data now - stamp``.  :class:`DataClock` learns the mapping
from the monitor's clock to the data's from (arrival, stamp) pairs of one stream (the own-ship
state, the densest one):

* ``rate``: data seconds per monitor second, the least-squares slope over the recent pairs,
  snapped to 1 within 3 % (a real boat), else kept to two decimals (a demo at ``--speedup``);
  trusted only from a steady stream (at least 8 pairs over 3 s that lie within half a second of
  the line): a burst of old and new messages is no speed-up;
* ``offset``: the smallest-latency pair sets it (the upper envelope of ``stamp - rate *
  arrival``): a sample that waited in a queue must not make the data look older than it is;
* a stamp more than ``step_s`` off the prediction (a restarted simulator, a GNSS time jump)
  starts the fit again.

Without pairs the data's clock is the monitor's own (rate 1, offset 0).  Pure: the caller
passes every time in.
"""

from __future__ import annotations

import math
from collections import deque

RATE_SNAP = 0.03        # |rate - 1| below this: rate 1 (jitter, not a simulation speed-up)
MIN_SPAN_S = 3.0        # arrivals must span this long before the slope is trusted
MIN_PAIRS = 8
MAX_RESIDUAL_S = 0.5    # ... and lie this close to the fitted line


class DataClock:
    def __init__(self, window: int = 64, step_s: float = 5.0):
        self._pairs: deque = deque(maxlen=int(window))
        self.step_s = float(step_s)
        self.rate = 1.0
        self._offset: float | None = None
        self.resets = 0

    @property
    def known(self) -> bool:
        return self._offset is not None

    def observe(self, arrival_s: float, stamp_s: float) -> None:
        if not (math.isfinite(arrival_s) and math.isfinite(stamp_s)):
            return
        if self._offset is not None and abs(stamp_s - self.now(arrival_s)) > self.step_s * max(self.rate, 1.0):
            self._pairs.clear()
            self.rate = 1.0
            self._offset = None
            self.resets += 1
        if self._pairs and arrival_s <= self._pairs[-1][0]:
            # the same arrival instant (a batch): keep the pair with the newest stamp
            if stamp_s > self._pairs[-1][1]:
                self._pairs[-1] = (self._pairs[-1][0], stamp_s)
        else:
            self._pairs.append((arrival_s, stamp_s))
        self._fit()

    def _fit(self) -> None:
        pts = self._pairs
        a0 = pts[0][0]
        span = pts[-1][0] - a0
        if len(pts) >= MIN_PAIRS and span >= MIN_SPAN_S:
            n = len(pts)
            ma = sum(p[0] - a0 for p in pts) / n
            ms = sum(p[1] for p in pts) / n
            saa = sum((p[0] - a0 - ma) ** 2 for p in pts)
            sas = sum((p[0] - a0 - ma) * (p[1] - ms) for p in pts)
            slope = sas / saa if saa > 0 else 1.0
            steady = all(abs(p[1] - ms - slope * (p[0] - a0 - ma)) <= MAX_RESIDUAL_S * max(slope, 1.0) for p in pts)
            if slope > 0 and math.isfinite(slope) and steady:
                self.rate = 1.0 if abs(slope - 1.0) < RATE_SNAP else round(slope, 2)
        self._offset = max(s - self.rate * a for a, s in pts)

    def now(self, monitor_now_s: float) -> float:
        """The data's time at the monitor's ``monitor_now_s``."""
        if self._offset is None:
            return monitor_now_s
        return self._offset + self.rate * monitor_now_s

    def view(self, monitor_now_s: float) -> dict:
        data = self.now(monitor_now_s)
        return {"data_utc_s": round(data, 3), "rate": self.rate, "known": self.known,
                "offset_s": round(data - monitor_now_s, 3)}
