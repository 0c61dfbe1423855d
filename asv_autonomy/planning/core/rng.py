"""The kernels' random numbers: an explicit xorshift64* state, so the same seed grows the same tree."""

from __future__ import annotations

import numpy as np
from numba import njit
import math


@njit(cache=True)
def rand01(state):
    """xorshift64* -> uniform [0, 1).  Explicit state: same seed, same tree."""
    x = state[0]
    x ^= x >> np.uint64(12)
    x ^= x << np.uint64(25)
    x ^= x >> np.uint64(27)
    state[0] = x
    r = x * np.uint64(2685821657736338717)
    return float(r >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def randn(state):
    u1 = rand01(state)
    u2 = rand01(state)
    if u1 < 1e-300:
        u1 = 1e-300
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)
