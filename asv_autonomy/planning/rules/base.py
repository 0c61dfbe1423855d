"""What every rule declares about itself (no behaviour here)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Rule:
    name: str
    # the PlannerSettings fields it owns
    settings: tuple[str, ...] = ()
    # the Cfg fields it contributes: (name, kind "float" | "bool" | "array", default) - the
    # defaults leave the rule out (exact checks, standstill, switched off)
    cfg_fields: tuple[tuple[str, str, object], ...] = ()
    # the name a plan found only without it carries in Plan.fallbacks (None: never relaxed)
    fallback: str | None = None
    relaxable: bool = False
    # its decision record (docs/decisions/NNN-*.md)
    record: str = ""
