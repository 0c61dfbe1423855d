"""The online node: Zenoh wire contract, ingest, asynchronous replanning, publishing.

Modules here are adapters around the pure core; importing this package is cheap
(no zenoh, no pgmpy) so that encoders can be used by simulators and monitors.
"""
