"""Run the planner in a child process (``[replan] executor = "process"``).

Why: the compiled RA-RRT* kernels hold the GIL, so in a thread they compete with
the Zenoh ingest callbacks.  In a child process planning and ingest run on
separate cores.  The chart is sent once at start; each request carries only the
snapshot without its chart (a few kB).  An abort event lets the replanner
supersede an in-flight plan, exactly like the in-thread termination hook.

The child exits when the parent closes the pipe or dies (EOF on the pipe), so a
killed node leaves no orphan planner behind.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
from dataclasses import replace
from typing import Callable

from asv_autonomy.planning.types import PlanningError
from asv_autonomy.node.replanner import Superseded, abortable_terminations

log = logging.getLogger(__name__)


def _child_main(conn, planner_dict: dict, urgent_overrides: dict, chart, abort) -> None:
    from asv_autonomy.planning import pipeline
    from asv_autonomy.planning.settings import PlannerSettings
    from asv_autonomy.risk.model import load_risk_model
    settings = PlannerSettings.from_dict(planner_dict)
    urgent_settings = PlannerSettings.from_dict({**planner_dict, **urgent_overrides})
    risk = load_risk_model()
    conn.send(("ready", None))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        snap, plan_id, seed, urgent = msg
        snap = replace(snap, chart=chart)
        st = urgent_settings if urgent else settings
        try:
            out = ("ok", pipeline.plan(snap, st, risk, seed=seed, plan_id=plan_id,
                                       termination_factory=abortable_terminations(abort.is_set)))
        except Superseded:
            out = ("superseded", None)
        except PlanningError as exc:
            out = ("planning_error", (exc.code, exc.message))
        except Exception as exc:       # reported to the parent, which counts it as a failure
            out = ("error", f"{type(exc).__name__}: {exc}")
        try:
            conn.send(out)
        except (BrokenPipeError, OSError):
            return


class ProcessPlanner:
    """Callable ``(snapshot, plan_id, seed, should_abort) -> Plan`` backed by a child process."""

    def __init__(self, planner_dict: dict, chart, start_timeout_s: float = 120.0, poll_s: float = 0.003,
                 urgent_overrides: dict | None = None):
        self._ctx = mp.get_context("spawn")     # never fork a process that runs Zenoh threads
        self._planner_dict = dict(planner_dict)
        self._urgent = dict(urgent_overrides or {})
        self._chart = chart
        self._poll_s = poll_s
        self._start_timeout_s = start_timeout_s
        self._proc = None
        self._start()

    def _start(self) -> None:
        self._abort = self._ctx.Event()
        self._conn, child = self._ctx.Pipe()
        self._proc = self._ctx.Process(target=_child_main, args=(child, self._planner_dict, self._urgent, self._chart, self._abort),
                                       name="asv-planner", daemon=True)
        self._proc.start()
        child.close()
        if not self._conn.poll(self._start_timeout_s):
            raise RuntimeError("planner process did not start")
        kind, _ = self._conn.recv()
        if kind != "ready":
            raise RuntimeError(f"planner process failed to start: {kind}")
        log.info("planner process %d up", self._proc.pid)

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def __call__(self, snapshot, plan_id: str, seed: int, should_abort: Callable[[], bool] = lambda: False,
                 urgent: bool = False):
        if self._proc is None or not self._proc.is_alive():
            log.warning("planner process gone; restarting it")
            self._start()
        self._abort.clear()
        self._conn.send((replace(snapshot, chart=None), plan_id, seed, bool(urgent)))
        while not self._conn.poll(self._poll_s):
            if not self._abort.is_set() and should_abort():
                self._abort.set()
            if not self._proc.is_alive():
                raise PlanningError("no_solution", "planner process died while planning")
        kind, payload = self._conn.recv()
        if kind == "ok":
            return payload
        if kind == "superseded":
            raise Superseded()
        if kind == "planning_error":
            raise PlanningError(*payload)
        raise RuntimeError(f"planner process: {payload}")

    def close(self, timeout_s: float = 5.0) -> None:
        if self._proc is None:
            return
        try:
            self._conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        self._proc.join(timeout_s)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout_s)
        self._conn.close()
        self._proc = None
