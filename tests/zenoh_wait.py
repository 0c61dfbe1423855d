"""Wait until a Zenoh subscriber is actually reachable, instead of sleeping and hoping.

A put made before the remote subscription has propagated is dropped (that is Zenoh's
semantics), so tests that publish once must first know the subscriber is there.
"""

import time


def wait_subscribed(session, key: str, timeout_s: float = 15.0) -> None:
    pub = session.declare_publisher(key)
    try:
        end = time.monotonic() + timeout_s
        while not pub.matching_status.matching:
            if time.monotonic() > end:
                raise AssertionError(f"no subscriber for {key!r} after {timeout_s:.0f} s")
            time.sleep(0.02)
    finally:
        pub.undeclare()
