"""The single simulated clock.

Simulated time is ``sim_t = (wall - epoch) * K``, with the wall clock read once, when the
clock is made, and the monotonic clock from then on: any process that knows the epoch (a
Unix time) and the speed-up K computes the same simulated time without a clock channel, so
the simulator, the node and a monitor share one time base across processes - and a step of
the machine's wall clock later (NTP, a virtual machine's clock sync) moves none of them.
Read straight off the wall clock, safety campaign 29's +6.1 s step became 12 s of simulated
time in an instant at K = 2: the targets leapt, the node saw no own-ship state for 12 simulated
seconds, and the run ended in hull contact.  On the wire the simulated UTC time is
``epoch + sim_t``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable


@dataclass(frozen=True)
class SimClock:
    epoch_utc_s: float
    speedup: float = 1.0
    wall_fn: Callable[[], float] = field(default=time.time, repr=False, compare=False)
    monotonic_fn: Callable[[], float] = field(default=time.monotonic, repr=False, compare=False)
    _monotonic_at_epoch: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.speedup > 0:
            raise ValueError(f"speedup must be > 0, got {self.speedup!r}")
        # where the epoch lies on this process's monotonic clock: the wall clock is read once
        object.__setattr__(self, "_monotonic_at_epoch", self.monotonic_fn() - (self.wall_fn() - self.epoch_utc_s))

    @classmethod
    def start_now(cls, speedup: float = 1.0) -> "SimClock":
        return cls(time.time(), float(speedup))

    def now_s(self) -> float:
        """Simulated seconds since the epoch."""
        return (self.monotonic_fn() - self._monotonic_at_epoch) * self.speedup

    def wall_step_s(self) -> float:
        """How far the wall clock has stepped since this clock read it (0 while it keeps time
        with the monotonic clock): what simulated time no longer follows."""
        return self.wall_fn() - self.monotonic_fn() - (self.epoch_utc_s - self._monotonic_at_epoch)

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
