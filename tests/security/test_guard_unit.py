"""The accept guard's judgement of a forwarded handshake, on byte sequences (no sockets)."""

from asv_autonomy.accept_guard import _HandshakeWatch

CLIENT_HELLO = b"\x16\x03\x01\x00\x08" + b"\x01" + b"\x00" * 7      # a whole (tiny) ClientHello record


def _watch(*steps):
    w = _HandshakeWatch(CLIENT_HELLO[:3] if steps and steps[0][0] == "c" else b"\x16\x03\x01")
    for who, data in steps:
        (w.from_client if who == "c" else w.from_server)(data)
    return w


def test_an_accepted_handshake_is_not_a_failure():
    w = _watch(("c", CLIENT_HELLO[3:]), ("s", b"S" * 1500), ("c", b"C" * 400), ("s", b"T" * 313))
    assert w.succeeded and not w.client_failed


def test_a_refused_certificate_or_garbage_is_the_clients_failure():
    refused = _watch(("c", CLIENT_HELLO[3:]), ("s", b"S" * 1500), ("c", b"C" * 400), ("s", b"A" * 24))
    assert not refused.succeeded and refused.client_failed
    garbage = _HandshakeWatch(b"\x16\x03\x01")
    garbage.from_client(b"\x00\x05hello")
    assert garbage.client_failed
    hello_then_gone = _watch(("c", CLIENT_HELLO[3:]), ("s", b"S" * 1500))       # left after ServerHello
    assert hello_then_gone.client_failed


def test_a_real_client_the_stalled_router_never_answered_is_not_blamed():
    w = _watch(("c", CLIENT_HELLO[3:]))
    assert not w.succeeded and not w.client_failed
