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

Written out in scalars, not numpy: every report of every target passes here on the ingest
thread, and a 4x4 update costs ~20 numpy calls of ~1-2 us each (49 us a report, against 13 us
for the rest of the store's work).  The algebra is the textbook one, with H = I:
S = P + R (Cholesky S = L L^T), NIS = |L^-1 y|^2, x += P S^-1 y, P -= (L^-1 P)^T (L^-1 P),
which is P - P S^-1 P, symmetric by construction; tests check it against the matrix form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# chi-square, 4 degrees of freedom, 99.9 %: a consistent report exceeds it once in 1000
RESET_NIS = 18.47
# reports older than the filter by more than this are left out (not reordered)
MAX_LAG_S = 3.0

# A symmetric 4x4 matrix is kept as its upper triangle, row by row:
# (00, 01, 02, 03, 11, 12, 13, 22, 23, 33).  _IDX[i][j] is the place of (i, j).
_IDX = ((0, 1, 2, 3), (1, 4, 5, 6), (2, 5, 7, 8), (3, 6, 8, 9))


def _full(sym) -> list[list[float]]:
    return [[float(sym[_IDX[i][j]]) for j in range(4)] for i in range(4)]


@dataclass(frozen=True)
class SensorNoise:
    """1-sigma noise of one sensor's reports."""

    position_m: float
    speed_mps: float
    course_rad: float

    def _sym(self, speed_mps: float, course_rad: float) -> tuple:
        p2 = self.position_m * self.position_m
        s_al = self.speed_mps
        s_cr = max(self.speed_mps, abs(speed_mps) * self.course_rad)
        ue, un = math.sin(course_rad), math.cos(course_rad)      # along the course; across: (un, -ue)
        a2, c2 = s_al * s_al, s_cr * s_cr
        vee = a2 * ue * ue + c2 * un * un
        vnn = a2 * un * un + c2 * ue * ue
        ven = (a2 - c2) * ue * un
        return (p2, 0.0, 0.0, 0.0, p2, 0.0, 0.0, vee, ven, vnn)

    def covariance(self, speed_mps: float, course_rad: float) -> list[list[float]]:
        """4x4 measurement covariance of a report with this speed and course."""
        return _full(self._sym(speed_mps, course_rad))


class CvFilter:
    """One track's estimate; feed it reports in (roughly) time order with :meth:`update`."""

    __slots__ = ("x", "_p", "t_s", "accel_sigma_mps2", "resets", "updates")

    def __init__(self, z, R, t_s: float, accel_sigma_mps2: float):
        """``z``: the state [east, north, v_east, v_north]; ``R``: its 4x4 covariance."""
        self.x = [float(v) for v in z]
        self._p = tuple(float(R[i][j]) for i in range(4) for j in range(i, 4))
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
    def P(self) -> list[list[float]]:
        """The state's 4x4 covariance (a copy)."""
        return _full(self._p)

    @property
    def speed_mps(self) -> float:
        return math.hypot(self.x[2], self.x[3])

    @property
    def course_rad(self) -> float:
        return math.atan2(self.x[2], self.x[3]) % (2.0 * math.pi)

    @property
    def position_sigma_m(self) -> float:
        """RMS of the position's two standard deviations (m)."""
        return math.sqrt(max(0.0, 0.5 * (self._p[0] + self._p[4])))

    # ------------------------------------------------------------------ steps
    def _predict(self, dt: float) -> None:
        e, n, ve, vn = self.x
        self.x = [e + dt * ve, n + dt * vn, ve, vn]
        p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = self._p
        q = self.accel_sigma_mps2 * self.accel_sigma_mps2
        # piecewise-constant acceleration over dt: G = [dt^2/2, dt] per axis
        qpp, qpv, qvv = q * dt ** 4 / 4.0, q * dt ** 3 / 2.0, q * dt * dt
        dt2 = dt * dt
        # F P F^T with F = [[I, dt I], [0, I]], plus Q
        self._p = (p00 + 2.0 * dt * p02 + dt2 * p22 + qpp, p01 + dt * (p03 + p12) + dt2 * p23,
                   p02 + dt * p22 + qpv, p03 + dt * p23,
                   p11 + 2.0 * dt * p13 + dt2 * p33 + qpp, p12 + dt * p23, p13 + dt * p33 + qpv,
                   p22 + qvv, p23, p33 + qvv)

    def update(self, east_m, north_m, speed_mps, course_rad, t_s, noise: SensorNoise) -> str:
        """Take one report: "update", "reset" (restarted from it) or "late" (left out)."""
        z = _state(east_m, north_m, speed_mps, course_rad)
        r = noise._sym(speed_mps, course_rad)
        dt = float(t_s) - self.t_s
        if dt < 0.0:
            lag = -dt
            if lag > MAX_LAG_S:
                return "late"
            # move the report along its own velocity to the filter's time: z' = G z with
            # G = [[I, lag I], [0, I]]; R has no position-velocity terms, so G R G^T is
            # [[p2 I + lag^2 V, lag V], [lag V, V]]
            z = [z[0] + lag * z[2], z[1] + lag * z[3], z[2], z[3]]
            p2, vee, ven, vnn, l2 = r[0], r[7], r[8], r[9], lag * lag
            r = (p2 + l2 * vee, l2 * ven, lag * vee, lag * ven, p2 + l2 * vnn, lag * ven, lag * vnn, vee, ven, vnn)
        elif dt > 0.0:
            self._predict(dt)
            self.t_s = float(t_s)
        self.updates += 1
        p = self._p
        x = self.x
        y = [z[0] - x[0], z[1] - x[1], z[2] - x[2], z[3] - x[3]]
        L = _cholesky([a + b for a, b in zip(p, r)])
        if L is None:
            return self._reset(z, r)
        u = _forward(L, y)
        if not (u[0] * u[0] + u[1] * u[1] + u[2] * u[2] + u[3] * u[3]) <= RESET_NIS:
            return self._reset(z, r)
        w0, w1, w2, w3 = _backward(L, u)                        # S^-1 y
        p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = p
        self.x = [x[0] + p00 * w0 + p01 * w1 + p02 * w2 + p03 * w3, x[1] + p01 * w0 + p11 * w1 + p12 * w2 + p13 * w3,
                  x[2] + p02 * w0 + p12 * w1 + p22 * w2 + p23 * w3, x[3] + p03 * w0 + p13 * w1 + p23 * w2 + p33 * w3]
        # M = L^-1 P, column by column; P' = P - M^T M
        a0, a1, a2, a3 = _forward(L, (p00, p01, p02, p03))
        b0, b1, b2, b3 = _forward(L, (p01, p11, p12, p13))
        c0, c1, c2, c3 = _forward(L, (p02, p12, p22, p23))
        d0, d1, d2, d3 = _forward(L, (p03, p13, p23, p33))
        self._p = (p00 - (a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3), p01 - (a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3),
                   p02 - (a0 * c0 + a1 * c1 + a2 * c2 + a3 * c3), p03 - (a0 * d0 + a1 * d1 + a2 * d2 + a3 * d3),
                   p11 - (b0 * b0 + b1 * b1 + b2 * b2 + b3 * b3), p12 - (b0 * c0 + b1 * c1 + b2 * c2 + b3 * c3),
                   p13 - (b0 * d0 + b1 * d1 + b2 * d2 + b3 * d3), p22 - (c0 * c0 + c1 * c1 + c2 * c2 + c3 * c3),
                   p23 - (c0 * d0 + c1 * d1 + c2 * d2 + c3 * d3), p33 - (d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3))
        return "update"

    def _reset(self, z, r) -> str:
        self.x, self._p = z, r
        self.resets += 1
        return "reset"


def _cholesky(s):
    """Lower factor of a symmetric 4x4 (upper-triangle tuple) as rows, or None if not positive-definite."""
    s00, s01, s02, s03, s11, s12, s13, s22, s23, s33 = s
    if not s00 > 0.0:
        return None
    l00 = math.sqrt(s00)
    l10, l20, l30 = s01 / l00, s02 / l00, s03 / l00
    d = s11 - l10 * l10
    if not d > 0.0:
        return None
    l11 = math.sqrt(d)
    l21 = (s12 - l20 * l10) / l11
    l31 = (s13 - l30 * l10) / l11
    d = s22 - l20 * l20 - l21 * l21
    if not d > 0.0:
        return None
    l22 = math.sqrt(d)
    l32 = (s23 - l30 * l20 - l31 * l21) / l22
    d = s33 - l30 * l30 - l31 * l31 - l32 * l32
    if not d > 0.0:
        return None
    return (l00, l10, l11, l20, l21, l22, l30, l31, l32, math.sqrt(d))


def _forward(L, b):
    """Solve L u = b."""
    l00, l10, l11, l20, l21, l22, l30, l31, l32, l33 = L
    u0 = b[0] / l00
    u1 = (b[1] - l10 * u0) / l11
    u2 = (b[2] - l20 * u0 - l21 * u1) / l22
    return [u0, u1, u2, (b[3] - l30 * u0 - l31 * u1 - l32 * u2) / l33]


def _backward(L, u):
    """Solve L^T w = u."""
    l00, l10, l11, l20, l21, l22, l30, l31, l32, l33 = L
    w3 = u[3] / l33
    w2 = (u[2] - l32 * w3) / l22
    w1 = (u[1] - l21 * w2 - l31 * w3) / l11
    return [(u[0] - l10 * w1 - l20 * w2 - l30 * w3) / l00, w1, w2, w3]


def _state(east_m, north_m, speed_mps, course_rad):
    return [float(east_m), float(north_m), float(speed_mps) * math.sin(course_rad),
            float(speed_mps) * math.cos(course_rad)]
