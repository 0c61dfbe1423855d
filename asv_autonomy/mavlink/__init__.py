"""MAVLink output: plan -> mission conversion, the mission protocol client, link
supervision (heartbeats, reconnects, signing) and safety commands.

Only :mod:`asv_autonomy.mavlink.mission` is pure; the rest does socket I/O.
"""
