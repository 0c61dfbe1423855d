"""asv-autonomy: risk-aware obstacle avoidance for autonomous surface vessels - what runs on the boat.

The core (``world``, ``risk``, ``planning``) is pure: functions over an immutable
:class:`~asv_autonomy.world.snapshot.WorldSnapshot`, no I/O, no clocks.  The wire contract is
``interfaces``; Zenoh, MAVLink and sensor feeds live in adapters (``node``, ``mavlink``,
``feeds``, ``monitor``).  The tools that compose all of it - demo, simulator, benchmarks - are
``asv_autonomy_tools`` and ``sim_bridge``; nothing here imports them.
"""

__version__ = "0.1.0"
