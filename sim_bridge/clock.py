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

import math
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


class AutopilotClock:
    """Scenario time on an external autopilot's own clock (ArduPilot SITL): one time base for the
    traffic, the telemetry stamps and therefore the node, whatever speed SITL really runs at.

    Fed with the autopilot's messages (:meth:`observe`, e.g. as a MAVLink link subscriber):
    SYSTEM_TIME pairs its boot clock with UTC; any message with ``time_boot_ms`` says where its
    clock is.  The scenario starts ``lead_s`` simulated seconds before the autopilot is ready to
    sail (its EKF has an absolute position: EKF_STATUS_REPORT; with ``ekf_report=False``, for an
    autopilot that does not send it, the first fix), as in our simulator, where the EKF is ready ``--ekf-delay-s`` into the
    run.  Before that :meth:`now_s` is None.  Between messages the clock runs on at ``rate``
    (the nominal speed-up).  It never goes backwards.

    The interface the simulator uses of :class:`SimClock`: ``now_s``, ``utc_s``, ``epoch_utc_s``,
    ``wall_delay_s``, ``wall_step_s``.
    """

    def __init__(self, rate: float = 1.0, lead_s: float = 0.0, ekf_report: bool = True,
                 monotonic_fn: Callable[[], float] = time.monotonic):
        if not rate > 0:
            raise ValueError(f"rate must be > 0, got {rate!r}")
        self.rate = float(rate)
        self.speedup = self.rate
        self.lead_s = float(lead_s)
        self._mono = monotonic_fn
        self._boot_to_utc: float | None = None
        self._boot_s: float | None = None          # newest autopilot boot time seen
        self._boot_mono = 0.0
        self._ready_boot_s: float | None = None
        self._floor = -math.inf
        self.ekf_report = ekf_report               # readiness from EKF_STATUS_REPORT (ArduPilot)
        self.epoch_utc_s = math.nan                # UTC (autopilot time) of scenario t = 0, once ready

    def observe(self, msg) -> None:
        t = msg.get_type()
        tb = getattr(msg, "time_boot_ms", None)
        if t == "SYSTEM_TIME" and msg.time_unix_usec > 0:
            self._boot_to_utc = msg.time_unix_usec * 1e-6 - msg.time_boot_ms * 1e-3
        if tb is not None and (self._boot_s is None or tb * 1e-3 >= self._boot_s):
            self._boot_s, self._boot_mono = tb * 1e-3, self._mono()
        if self._ready_boot_s is None and self._boot_s is not None and self._boot_to_utc is not None:
            ready = (t == "EKF_STATUS_REPORT" and bool(msg.flags & 16) and not (msg.flags & 128)) or \
                (t == "GLOBAL_POSITION_INT" and (msg.lat != 0 or msg.lon != 0) and not self.ekf_report)
            if ready:
                self._ready_boot_s = self._boot_s
                self.epoch_utc_s = self._boot_s + self._boot_to_utc - self.lead_s

    @property
    def ready(self) -> bool:
        return self._ready_boot_s is not None

    def _boot_now_s(self) -> float:
        return self._boot_s + (self._mono() - self._boot_mono) * self.rate

    def now_s(self) -> float | None:
        """Scenario seconds (None until the autopilot is ready)."""
        if self._ready_boot_s is None:
            return None
        self._floor = max(self._floor, self._boot_now_s() - self._ready_boot_s + self.lead_s)
        return self._floor

    def utc_s(self) -> float | None:
        t = self.now_s()
        return None if t is None else self.epoch_utc_s + t

    def wall_delay_s(self, sim_dt_s: float) -> float:
        return max(0.0, sim_dt_s) / self.rate

    def wall_step_s(self) -> float:
        return 0.0       # the autopilot's clock, not this machine's wall clock, is the time base
