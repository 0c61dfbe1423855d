"""Constant-velocity Kalman filter for one target track (pure).

Why: a radar plot is about a metre off (1 sigma) and an AIS report comes every 2-10 s, so
"the newest report wins" hands the planner a target that jumps by a metre or two between
snapshots - close passes that keep the planning margin by the estimate miss it by the
truth (safety campaign 36's ``multi-20``: the fused target 2.4 m ahead of its true
position when the boat passed it 0.07 m inside its domain).  Filtering every report of a
target, whichever sensor it comes from, with its sensor's noise, gives a smoother and
better estimate of both where it is and where it is going.

State ``[east, north, v_east, v_north]`` (m, m/s) in the local ENU frame, a white-noise
acceleration model (``accel_sigma_mps2``) between reports.  Every report measures the whole
state: position, and velocity from speed and course over ground - its noise along the
course is the speed's, across it ``speed x course sigma`` (at least the speed's: the course
of a ship at rest is noise).  A report the filter cannot explain (normalised innovation
beyond :data:`RESET_NIS`, chi-square with 4 degrees of freedom at 99.9 %: a sharp turn, a
re-associated track) restarts the filter from it: a ship that turned is where its newest
report says, not where the old course would take it.  A report older than the filter
(another sensor's came first) is moved along its own velocity to the filter's time, with
its noise grown for the move; one older than :data:`MAX_LAG_S` is left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# chi-square, 4 degrees of freedom, 99.9 %: a consistent report exceeds it once in 1000
RESET_NIS = 18.47
# reports older than the filter by more than this are left out (not reordered)
MAX_LAG_S = 3.0


@dataclass(frozen=True)
class SensorNoise:
    """1-sigma noise of one sensor's reports."""

    position_m: float
    speed_mps: float
    course_rad: float

    def covariance(self, speed_mps: float, course_rad: float) -> np.ndarray:
        """4x4 measurement covariance of a report with this speed and course."""
        p2 = self.position_m * self.position_m
        s_al = self.speed_mps
        s_cr = max(self.speed_mps, abs(speed_mps) * self.course_rad)
        u = (math.sin(course_rad), math.cos(course_rad))      # along the course
        w = (u[1], -u[0])                                      # across it
        a2, c2 = s_al * s_al, s_cr * s_cr
        vee = a2 * u[0] * u[0] + c2 * w[0] * w[0]
        vnn = a2 * u[1] * u[1] + c2 * w[1] * w[1]
        ven = a2 * u[0] * u[1] + c2 * w[0] * w[1]
        return np.array([[p2, 0.0, 0.0, 0.0], [0.0, p2, 0.0, 0.0], [0.0, 0.0, vee, ven], [0.0, 0.0, ven, vnn]])


_I4 = np.eye(4)


class CvFilter:
    """One track's estimate; feed it reports in (roughly) time order with :meth:`update`."""

    __slots__ = ("x", "P", "t_s", "accel_sigma_mps2", "resets", "updates")

    def __init__(self, z, R, t_s: float, accel_sigma_mps2: float):
        self.x = np.array(z, dtype=float)
        self.P = np.array(R, dtype=float)
        self.t_s = float(t_s)
        self.accel_sigma_mps2 = float(accel_sigma_mps2)
        self.resets = 0
        self.updates = 1

    @classmethod
    def from_report(cls, east_m, north_m, speed_mps, course_rad, t_s, noise: SensorNoise, accel_sigma_mps2):
        return cls(_state(east_m, north_m, speed_mps, course_rad), noise.covariance(speed_mps, course_rad), t_s,
                   accel_sigma_mps2)

    # ------------------------------------------------------------------ estimate
    @property
    def speed_mps(self) -> float:
        return float(math.hypot(self.x[2], self.x[3]))

    @property
    def course_rad(self) -> float:
        return float(math.atan2(self.x[2], self.x[3]) % (2.0 * math.pi))

    @property
    def position_sigma_m(self) -> float:
        """RMS of the position's two standard deviations (m)."""
        return math.sqrt(max(0.0, 0.5 * (self.P[0, 0] + self.P[1, 1])))

    # ------------------------------------------------------------------ steps
    def _predict(self, dt: float) -> None:
        F = np.array([[1.0, 0.0, dt, 0.0], [0.0, 1.0, 0.0, dt], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
        self.x = F @ self.x
        P = F @ self.P @ F.T
        q = self.accel_sigma_mps2 ** 2
        # piecewise-constant acceleration over dt: G = [dt^2/2, dt] per axis
        qpp, qpv, qvv = q * dt ** 4 / 4.0, q * dt ** 3 / 2.0, q * dt * dt
        P[0, 0] += qpp
        P[1, 1] += qpp
        P[0, 2] += qpv
        P[2, 0] += qpv
        P[1, 3] += qpv
        P[3, 1] += qpv
        P[2, 2] += qvv
        P[3, 3] += qvv
        self.P = P

    def update(self, east_m, north_m, speed_mps, course_rad, t_s, noise: SensorNoise) -> str:
        """Take one report: "update", "reset" (restarted from it) or "late" (left out)."""
        z = np.array(_state(east_m, north_m, speed_mps, course_rad))
        R = noise.covariance(speed_mps, course_rad)
        dt = float(t_s) - self.t_s
        if dt < 0.0:
            lag = -dt
            if lag > MAX_LAG_S:
                return "late"
            # move the report along its own velocity to the filter's time: z' = G z with
            # G = [[I, lag I], [0, I]], so its noise is G R G^T
            G = np.array([[1.0, 0.0, lag, 0.0], [0.0, 1.0, 0.0, lag], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
            z = G @ z
            R = G @ R @ G.T
        elif dt > 0.0:
            self._predict(dt)
            self.t_s = float(t_s)
        y = z - self.x
        S = self.P + R
        self.updates += 1
        try:
            Si = np.linalg.inv(S)
            nis = float(y @ Si @ y)
        except np.linalg.LinAlgError:
            nis = math.inf
        if not nis <= RESET_NIS:
            self.x, self.P = z, R
            self.resets += 1
            return "reset"
        K = self.P @ Si
        self.x = self.x + K @ y
        # Joseph form: stays symmetric and positive-definite with float rounding
        IK = _I4 - K
        P = IK @ self.P @ IK.T + K @ R @ K.T
        self.P = 0.5 * (P + P.T)
        return "update"


def _state(east_m, north_m, speed_mps, course_rad):
    return [float(east_m), float(north_m), float(speed_mps) * math.sin(course_rad),
            float(speed_mps) * math.cos(course_rad)]
