"""Each sender's clock, judged against the node's: stamps in one time base, implausible ones out.

A simulator, a radar without GPS time or an autopilot whose clock runs at a speed-up stamps its
messages on a clock of its own.  Judging every stamp against the node's clock rejects a whole
source whose clock is a few seconds off (ArduPilot SITL's radar, 6.5 s ahead: the node saw 18 of
168 reports).  So each source (``ownship``, ``ais``, ``radar``...) gets a :class:`SourceClock`
that learns how its stamps sit against the node's clock at receipt, ``offset = stamp - receipt``
(the source's clock error minus the transport latency): first from ``settle_n`` consecutive
messages that agree with each other (meanwhile the node's own clock is the reference, so one
glitched first stamp does not become the source's clock), then as a high percentile of the
recent accepted messages - robust to a few late or forged ones.  Then:

* **rejected** are only stamps implausible against the source's own clock: more than
  ``jitter_s`` ahead of where its stamps have been (``stamp_future``: a forged or replayed
  state pinned ahead, a glitch), or more than ``max_age_s`` behind (``stamp_past``);
* **corrected** are stamps of a source whose clock is *ahead* of the node's (a positive offset,
  which no latency explains): ``stamp - offset``.  A source *behind* is left alone - that could
  be real latency, and making data look fresher than its stamp says is the unsafe direction;
  its offset is shown in the status and logged, and ``ingest.stamp_on_receipt`` replaces the
  stamps of a source whose clock is known to be untrustworthy by the receipt time;
* a **clock step** (a sender restarted on another epoch) is learned after ``step_after``
  consecutive rejected stamps that agree with each other.

Pure: the caller passes the receipt time on the node's clock (UTC seconds); no clock is read.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

# The percentile of recent offsets taken as the source's offset: the latest-arriving (smallest
# offset) messages below it are latency, a few forged or glitched ones above it are ignored.
OFFSET_PERCENTILE = 80.0
# A refused stamp at most this far ahead of its source's clock still counts toward that clock
# (the end of a latency spike); further ahead only a run of agreeing stamps (a clock step) does.
RECOVER_S = 30.0
# An offset of a source behind the node's clock worth a log line (seconds).
NOTABLE_OFFSET_S = 1.0


@dataclass(frozen=True)
class Verdict:
    accepted: bool
    stamp_utc_s: float           # the stamp to use (corrected where the source's clock is ahead)
    reason: str | None = None    # "stamp_future" / "stamp_past" when rejected
    detail: str = ""
    stepped: bool = False        # this message completed a learned clock step


class SourceClock:
    """One source's clock against the node's (see the module docstring)."""

    def __init__(self, name: str, *, jitter_s: float = 2.0, max_age_s: float = 120.0, window: int = 32,
                 step_after: int = 10, settle_n: int = 5):
        if not (jitter_s > 0 and max_age_s > 0 and window >= 3 and step_after >= 2 and 2 <= settle_n <= window):
            raise ValueError("SourceClock: jitter_s and max_age_s must be > 0, window >= 3, step_after >= 2, "
                             "2 <= settle_n <= window")
        self.settle_n = int(settle_n)
        self.settled = False
        self.name = name
        self.jitter_s = float(jitter_s)
        self.max_age_s = float(max_age_s)
        self.step_after = int(step_after)
        self._offsets: deque[float] = deque(maxlen=int(window))
        self._run: list[float] = []            # consecutive offsets agreeing with each other: settling, or a step
        self.accepted = 0
        self.rejected = 0
        self.steps = 0

    @property
    def offset_s(self) -> float | None:
        """The source's stamps minus the node's clock at receipt (None until learned)."""
        if not self._offsets:
            return None
        return float(np.percentile(np.fromiter(self._offsets, float), OFFSET_PERCENTILE))

    @property
    def correction_s(self) -> float:
        """What is taken off this source's stamps: its offset where its clock is ahead, else 0."""
        off = self.offset_s
        return max(0.0, off) if off is not None else 0.0

    def judge(self, stamp_utc_s: float, receipt_utc_s: float | None) -> Verdict:
        """Accept or reject a message stamped ``stamp_utc_s`` received at ``receipt_utc_s`` (the
        node's clock; None while the node has no UTC yet: accepted as stamped)."""
        if receipt_utc_s is None or not math.isfinite(receipt_utc_s):
            return Verdict(True, stamp_utc_s)
        off = stamp_utc_s - receipt_utc_s
        # before the source's clock is learned, the node's own clock is the reference
        ref = self.offset_s if self.settled else 0.0
        dev = off - ref
        plausible = -self.max_age_s <= dev <= self.jitter_s
        if self.settled and plausible:
            self._run.clear()
            self._accept(off)
            return Verdict(True, stamp_utc_s - self.correction_s)
        if self.settled and 0.0 < dev <= RECOVER_S:
            # counted toward the source's clock though refused: when a latency spike ends, the
            # stamps arriving fresh again move the percentile within a few messages (a forger must
            # be more than a fifth of the stream to move it)
            self._offsets.append(off)
        run = self._run
        if run and abs(off - run[-1]) > self.jitter_s:
            run.clear()
        run.append(off)
        need = self.step_after if self.settled else self.settle_n
        if len(run) >= need:
            # the sender's clock is these stamps' (learned, or stepped since)
            self._offsets.clear()
            for o in run:
                self._offsets.append(o)
            run.clear()
            self.accepted += 1
            stepped = self.settled
            self.steps += int(stepped)
            self.settled = True
            return Verdict(True, stamp_utc_s - self.correction_s, stepped=stepped,
                           detail=f"{self.name} clock stepped by {dev:+.1f} s" if stepped else "")
        if plausible:       # (still settling) plausible on the node's clock: accepted as stamped
            self.accepted += 1
            return Verdict(True, stamp_utc_s)
        self.rejected += 1
        if dev > 0:
            return Verdict(False, stamp_utc_s, "stamp_future",
                           f"{self.name} stamp {dev:.1f} s ahead of where its clock has been")
        return Verdict(False, stamp_utc_s, "stamp_past", f"{self.name} stamp {-dev:.1f} s behind its clock")

    def _accept(self, off: float) -> None:
        """(settled) One more offset of an accepted message."""
        self._offsets.append(off)
        self.accepted += 1

    def status(self) -> dict:
        off = self.offset_s
        spread = None
        if len(self._offsets) >= 3:
            a = np.fromiter(self._offsets, float)
            spread = float(np.percentile(a, OFFSET_PERCENTILE) - np.percentile(a, 100.0 - OFFSET_PERCENTILE))
        return {"settled": self.settled, "offset_s": None if off is None else round(off, 3),
                "corrected_s": round(self.correction_s, 3),
                "spread_s": None if spread is None else round(spread, 3), "accepted": self.accepted,
                "rejected": self.rejected, "steps": self.steps}


class SourceClocks:
    """The node's :class:`SourceClock` per source, made on first use; sources listed in
    ``on_receipt`` are stamped with the receipt time instead (their clocks are not trusted)."""

    def __init__(self, *, jitter_s: float = 2.0, max_age_s: float = 120.0, on_receipt: tuple[str, ...] = (),
                 window: int = 32, step_after: int = 10):
        self._kw = dict(jitter_s=jitter_s, max_age_s=max_age_s, window=window, step_after=step_after)
        self.on_receipt = frozenset(on_receipt)
        self._clocks: dict[str, SourceClock] = {}
        self._noted: set[str] = set()
        self._lock = threading.Lock()       # sources are judged from several subscriber threads

    def judge(self, source: str, stamp_utc_s: float, receipt_utc_s: float | None) -> Verdict:
        if source in self.on_receipt and receipt_utc_s is not None:
            return Verdict(True, receipt_utc_s)
        with self._lock:
            clk = self._clocks.get(source)
            if clk is None:
                clk = self._clocks[source] = SourceClock(source, **self._kw)
            return clk.judge(stamp_utc_s, receipt_utc_s)

    def notable(self, source: str) -> str | None:
        """Once per source: a line worth logging when its clock sits notably off the node's."""
        clk = self._clocks.get(source)
        if clk is None or source in self._noted or not clk.settled:
            return None
        off = clk.offset_s
        if off is None or abs(off) < NOTABLE_OFFSET_S:
            return None
        self._noted.add(source)
        if off > 0:
            return (f"{source} stamps run {off:.1f} s ahead of the node's clock: its clock is ahead; "
                    "its stamps are corrected by that much")
        return (f"{source} stamps arrive {-off:.1f} s behind the node's clock: latency, or its clock is behind "
                f"(not corrected: set ingest.stamp_on_receipt = [\"{source}\"] if its clock is not GPS time)")

    def status(self) -> dict:
        with self._lock:
            clocks = {name: clk.status() for name, clk in sorted(self._clocks.items())}
        return clocks | \
            {name: {"stamped_on_receipt": True} for name in sorted(self.on_receipt)}
