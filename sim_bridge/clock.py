"""The single simulated clock.

Simulated time is a pure function of the wall clock: ``sim_t = (wall - epoch) * K``.
Any process that knows the epoch (a Unix time) and the speed-up K computes the
same simulated time without a clock channel, so the simulator, the node and a
monitor can share one time base across processes.  On the wire the simulated UTC
time is ``epoch + sim_t``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass


@dataclass(frozen=True)
class SimClock:
    epoch_utc_s: float
    speedup: float = 1.0

    def __post_init__(self) -> None:
        if not self.speedup > 0:
            raise ValueError(f"speedup must be > 0, got {self.speedup!r}")

    @classmethod
    def start_now(cls, speedup: float = 1.0) -> "SimClock":
        return cls(time.time(), float(speedup))

    def now_s(self) -> float:
        """Simulated seconds since the epoch."""
        return (time.time() - self.epoch_utc_s) * self.speedup

    def utc_s(self) -> float:
        """Simulated UTC (what goes on the wire)."""
        return self.epoch_utc_s + self.now_s()

    def monotonic(self) -> float:
        """A clock callable for code that wants ``time.monotonic``-like seconds."""
        return self.now_s()

    def wall_delay_s(self, sim_dt_s: float) -> float:
        """Wall seconds that pass while ``sim_dt_s`` simulated seconds pass."""
        return max(0.0, sim_dt_s) / self.speedup

    def sleep(self, sim_dt_s: float) -> None:
        time.sleep(self.wall_delay_s(sim_dt_s))

    def to_args(self) -> list[str]:
        return ["--clock-epoch", repr(self.epoch_utc_s), "--speedup", repr(self.speedup)]
