"""Parse a MAVLink byte stream, re-synchronising inside a frame that fails to decode.

pymavlink's parser trusts the length byte after a start marker: when the frame then fails
(bad CRC, bad length, an unknown message id -- which is what a stray 0xFD in line noise
almost always yields), it throws away all of the bytes it had counted, up to 280, and the
genuine frames that began inside them with it.  Worse, it resumes in the middle of a frame;
when a frame's slowly changing signing-timestamp bytes hold a 0xFD/0xFE, every following
genuine frame is lost the same way until that byte changes (seconds to minutes).  Over
loopback with garbage between heartbeats this lost half of the valid frames.

:func:`parse_stream` gives back all but the first byte of such a frame, so the parser looks
for the next start marker inside it (what a byte-wise parser that restarts on every marker
would find).  Frames that decode are not re-scanned; every rejected one is, a bad signature
too: a frame cut inside its signature block and followed by a genuine one still passes its CRC
(the CRC comes before the signature) and fails only on the signature.  Each re-scan moves at
least one byte on, so a buffer of n bytes costs at most ~280 n byte looks.  The price: a start
marker inside a rejected frame (a forged signature's random bytes, say) makes the parser wait for
the length it claims, up to 280 bytes, before the frames behind it come out -- late, not lost;
plain pymavlink waits the same on a stray marker in line noise, and then drops them.
"""

from __future__ import annotations


def _misframed(msg) -> bool:
    t = msg.get_type()
    if t.startswith("UNKNOWN_"):
        return True
    if t != "BAD_DATA":
        return False
    # "Bad prefix": bytes before a start marker, already skipped one by one
    return not str(getattr(msg, "reason", "")).startswith("Bad prefix")


def parse_stream(mav, data: bytes) -> list:
    """Like ``mav.parse_buffer(data)``, with re-synchronisation inside misframed frames.

    ``mav`` must have ``robust_parsing`` set (the parser then reports bad frames instead of
    raising).  Returns every message, bad data and unknown frames included, in order."""
    out = []
    m = mav.parse_char(data)
    while m is not None:
        out.append(m)
        if _misframed(m):
            raw = bytes(m.get_msgbuf())
            if len(raw) > 1:
                # give the bytes after the false start marker back to the parser
                mav.buf = bytearray(raw[1:]) + mav.buf[mav.buf_index:]
                mav.buf_index = 0
        m = mav.parse_char(b"")
    return out
