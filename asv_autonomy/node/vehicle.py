"""How the node commands the vehicle: an injected :class:`VehicleCommander`.

The node only ever calls ``send_plan`` with plans it has validated, and calls
``hold`` when it has none it can stand behind.  The MAVLink implementation lives
in ``asv_autonomy.node.mavlink_commander`` (``create(config_dict, datum)``); without
a ``[mavlink]`` config section the node uses :class:`NullVehicle`.
"""

from __future__ import annotations

import importlib
import logging
import threading
from typing import Protocol, runtime_checkable

from asv_autonomy.geo import Datum
from asv_autonomy.planning.types import Plan

log = logging.getLogger(__name__)


@runtime_checkable
class VehicleCommander(Protocol):
    def send_plan(self, plan: Plan, datum: Datum) -> None:
        """Hand a validated plan to the vehicle.  Must not block (queue and return)."""

    def hold(self, reason: str) -> None:
        """Safe behaviour (loiter/stop) because no validated plan exists."""

    def resume(self) -> None:
        """Leave hold; a ``send_plan`` follows."""

    def status(self) -> dict:
        """Link state for the status message (JSON-serialisable dict)."""

    # Optional: ``engaged() -> bool`` - the vehicle is being driven on the node's plans (armed, in
    # the autonomous mode, no one else in control).  The node judges the boat's progress on its
    # plan only then (node/progress.py); a commander without it is judged whenever a plan is served.

    def close(self) -> None:
        ...


class NullVehicle:
    """Records and logs calls; used when no vehicle link is configured (and in tests)."""

    def __init__(self):
        self._lock = threading.Lock()
        self.calls: list[tuple[str, object]] = []
        self.holding = False
        self.last_plan_id: str | None = None

    def send_plan(self, plan: Plan, datum: Datum) -> None:
        with self._lock:
            self.calls.append(("send_plan", plan.plan_id))
            self.last_plan_id = plan.plan_id
        log.info("vehicle: plan %s (%d samples)", plan.plan_id, len(plan.trajectory))

    def hold(self, reason: str) -> None:
        with self._lock:
            self.calls.append(("hold", reason))
            self.holding = True
        log.warning("vehicle: HOLD (%s)", reason)

    def resume(self) -> None:
        with self._lock:
            self.calls.append(("resume", None))
            self.holding = False
        log.info("vehicle: resume")

    def status(self) -> dict:
        with self._lock:
            return {"link": "none", "holding": self.holding, "last_plan_id": self.last_plan_id,
                    "commands": len(self.calls)}

    def close(self) -> None:
        with self._lock:
            self.calls.append(("close", None))


def create_vehicle(mavlink_config: dict | None, datum: Datum, **kwargs) -> VehicleCommander:
    """NullVehicle without a ``[mavlink]`` section; else the MAVLink factory (imported lazily).
    ``kwargs`` go to the factory (e.g. ``segment_ok``, the static mission-segment check)."""
    if mavlink_config is None:
        return NullVehicle()
    mod = importlib.import_module("asv_autonomy.node.mavlink_commander")
    return mod.create(dict(mavlink_config), datum, **kwargs)
