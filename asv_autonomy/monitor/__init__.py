"""Live web monitor: Zenoh subscriber -> keep-latest state -> HTTP + server-sent events.

Use :func:`start_monitor` to run it in background threads of your process (the
demo does), or ``asv-autonomy monitor`` as its own process.  Built only on the
wire contract in ``interfaces/`` (decoded with ``asv_autonomy.interfaces.wire``).
"""

from __future__ import annotations

from asv_autonomy.monitor.service import MonitorHandle, start_monitor

__all__ = ["MonitorHandle", "start_monitor"]
