"""Risk model: the navigation-risk BBN (compiled lookup table) and the risk layers built on it.

Importing this package is cheap; the BBN names below are resolved on first use
(PEP 562) and pgmpy itself is imported only when a network has to be compiled.
"""

from __future__ import annotations

import importlib
from typing import Any

_BBN_NAMES = (
    "BBNError",
    "CompiledBBN",
    "DEFAULT_NETWORK",
    "EVENT_NODES",
    "EVIDENCE_NODES",
    "compile_network",
    "load_compiled_bbn",
)

__all__ = list(_BBN_NAMES)


def __getattr__(name: str) -> Any:
    if name in _BBN_NAMES:
        return getattr(importlib.import_module(".bbn", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
