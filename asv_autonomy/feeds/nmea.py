"""NMEA 0183 lines as receivers really send them: framing, checksum, NMEA 4.0 tag blocks.

Pure functions over text.  One line is judged alone: :func:`frame` returns a
:class:`Framed` sentence or raises :class:`NmeaError` with a short ``reason`` (the key the
status counts it under), so a bad line never takes the good ones next to it.

What a line may look like::

    !AIVDM,1,1,,A,13u?etPv2;0n:dDPwUM1U1Cb069D,0*24
    \\s:2573535,c:1241544035*4A\\!AIVDM,1,1,,B,15N4cJ`005Jrek0H@9n`DW5608EP,0*13
    !AIVDM,1,1,,A,15B4FT5000JRP>PE6E68Nbkl0PS5,0*70,b003669794,1272412827     (receiver trailer)
    $RATTM,01,1.50,045.0,T,5.2,135.0,T,0.50,1.20,N,TGT01,T,,083000.00,A*3C

The tag block (between backslashes) is parsed with pyais's ``TagBlock`` and its checksum
checked; ``s:`` (source), ``c:`` (receiver time, UNIX seconds; milliseconds are recognised)
and ``g:`` (sentence group) are kept.  Fields a receiver appends after the checksum are
ignored.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import reduce

# A sentence longer than this is not NMEA 0183 (82 characters; AIS single-sentence messages from
# some receivers run to about 130): a bound on memory and work, not a format rule.
MAX_SENTENCE_CHARS = 256
MAX_LINE_CHARS = 1024          # with a tag block and a receiver's trailer
# c: values above this are milliseconds (1e11 s is the year 5138)
_MS_THRESHOLD = 1e11

REJECT_REASONS = ("not_ascii", "too_long", "malformed", "bad_checksum", "bad_tag_block", "bad_ais",
                  "bad_fragment", "incomplete", "bad_mmsi", "speed_limit", "bad_radar")
IGNORE_REASONS = ("blank", "comment", "own_vessel", "unused_type", "unused_sentence", "no_position",
                  "radar_acquiring", "radar_lost", "no_reference")


class NmeaError(ValueError):
    """A line cannot be used.  ``reason`` is one of :data:`REJECT_REASONS`."""

    def __init__(self, reason: str, detail: str = "", lines: int = 1):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail
        self.lines = lines          # lines it spoils: all fragments of a multi-part message


@dataclass(frozen=True)
class TagBlock:
    source: str | None = None                 # s: the receiving station
    time_utc_s: float | None = None           # c: receiver time, UNIX seconds
    group: tuple[int, int, int] | None = None  # g: (sentence number, sentences in group, group id)


@dataclass(frozen=True)
class Framed:
    """One checked sentence.  ``sentence`` is the bare ``!AIVDM,...*hh`` / ``$RATTM,...*hh``."""

    sentence: str
    talker: str                 # "AI", "RA", "GP" ... ("P" + maker for proprietary sentences)
    kind: str                   # "VDM", "VDO", "TTM", "TLL", "OSD", "RMC", ...
    fields: tuple[str, ...]     # the data fields between the address and the checksum
    tag: TagBlock | None = None


def checksum(body: str) -> int:
    """XOR of the characters between the start delimiter and '*'."""
    return reduce(lambda a, c: a ^ ord(c), body, 0)


def with_checksum(body: str) -> str:
    """``!AIVDM,...`` / ``$RATTM,...`` without a checksum -> the sentence with its ``*hh``."""
    return f"{body}*{checksum(body[1:]):02X}"


def parse_tag_block(raw: str) -> TagBlock:
    """The text between the backslashes, e.g. ``s:2573535,c:1241544035*4A``."""
    from pyais.messages import TagBlock as PyaisTagBlock

    tb = PyaisTagBlock(raw.encode("ascii"))
    tb.init()
    if not tb.is_valid:
        raise NmeaError("bad_tag_block", f"checksum or structure of {raw[:40]!r}")
    t = tb.receiver_timestamp
    time_s = None
    if t:
        try:
            time_s = float(t)
        except ValueError:
            raise NmeaError("bad_tag_block", f"c:{t[:20]!r} is not a number") from None
        if time_s > _MS_THRESHOLD:
            time_s /= 1000.0
        if not 0.0 < time_s < _MS_THRESHOLD:
            raise NmeaError("bad_tag_block", f"c:{t[:20]!r} out of range")
    g = tb.group
    group = (g.sentence_num, g.sentence_tot, g.group_id) if g is not None else None
    return TagBlock(tb.source_station or None, time_s, group)


def frame(line: str) -> Framed:
    """Check one line (no line terminator).  Raises NmeaError."""
    if len(line) > MAX_LINE_CHARS:
        raise NmeaError("too_long", f"{len(line)} characters")
    tag = None
    rest = line
    if line.startswith("\\"):
        end = line.find("\\", 1)
        if end < 0:
            raise NmeaError("bad_tag_block", "no closing backslash")
        tag = parse_tag_block(line[1:end])
        rest = line[end + 1:]
    if not rest or rest[0] not in "!$":
        raise NmeaError("malformed", f"does not start with ! or $: {rest[:30]!r}")
    star = rest.find("*")
    if star < 0 or len(rest) < star + 3:
        raise NmeaError("malformed", "no *hh checksum")
    hexpart = rest[star + 1:star + 3]
    trailer = rest[star + 3:]
    if trailer and trailer[0] not in ", \t":
        raise NmeaError("malformed", f"text after the checksum: {trailer[:20]!r}")
    if star + 3 > MAX_SENTENCE_CHARS:
        raise NmeaError("too_long", f"sentence of {star + 3} characters")
    try:
        want = int(hexpart, 16)
    except ValueError:
        raise NmeaError("malformed", f"checksum {hexpart!r} is not hex") from None
    body = rest[1:star]
    if checksum(body) != want:
        raise NmeaError("bad_checksum", f"{checksum(body):02X} != {hexpart}")
    parts = body.split(",")
    address = parts[0]
    if not (address.isalnum() and 3 <= len(address) <= 6):
        raise NmeaError("malformed", f"address field {address[:10]!r}")
    if address[0] == "P":
        talker, kind = "P", address[1:]
    else:
        talker, kind = address[:2], address[2:]
    return Framed(rest[:star + 3], talker, kind.upper(), tuple(parts[1:]), tag)


def split_lines(data: str) -> list[str]:
    """A sample's lines: CR/LF/CRLF separated, surrounding whitespace stripped.  A sample of
    nothing but whitespace is one blank line (so it is counted)."""
    lines = [ln.strip() for ln in data.splitlines()]
    return lines if lines else [""]


def decode_ascii_lines(raw: bytes) -> list[tuple[str | None, bytes]]:
    """Bytes -> [(line or None when not ASCII, raw line)]: a non-ASCII byte spoils only its line."""
    out = []
    parts = raw.splitlines() or [b""]
    for b in parts:
        try:
            out.append((b.decode("ascii").strip(), b))
        except UnicodeDecodeError:
            out.append((None, b))
    return out
