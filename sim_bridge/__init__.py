"""SITL-style vessel autopilot (MAVLink 2, ArduPilot Rover boat behaviour for the
subset the project uses), vessel model, traffic simulator and telemetry bridge.

Everything runs on one simulated clock (:class:`sim_bridge.clock.SimClock`) so
``--speedup K`` speeds the whole simulation up; all sockets bind 127.0.0.1.
"""
