"""asv-autonomy: risk-aware obstacle avoidance for autonomous surface vessels.

The core (``world``, ``risk``, ``planning``) is pure: functions over an immutable
:class:`~asv_autonomy.world.snapshot.WorldSnapshot`, no I/O, no clocks.  Zenoh and
MAVLink live in adapters under ``node`` and in ``sim_bridge``.
"""

__version__ = "0.1.0"
