"""Small statistics helpers for benchmark tables."""

from __future__ import annotations

import numpy as np


def median(xs) -> float:
    return float(np.median(np.asarray(xs, dtype=float))) if len(xs) else float("nan")


def p95(xs) -> float:
    return float(np.percentile(np.asarray(xs, dtype=float), 95)) if len(xs) else float("nan")
