"""AIS as receivers deliver it (NMEA 0183 ``!AIVDM``, NMEA 4.0 tag blocks) -> track updates.

:class:`AisDecoder` takes samples of text (one or many lines), judges each line alone
(:mod:`asv_autonomy.feeds.nmea` frames it; pyais decodes the six-bit payload), assembles
multi-part messages (keyed by source station, channel, sequence id or tag-block group) and
accounts for every line in a :class:`LineLedger`::

    lines = accepted + rejected (by reason) + ignored (by reason) + pending fragments

No clock is read here: the caller passes the time.  The values ITU-R M.1371 uses for "not
available" (latitude 91, longitude 181, SOG 102.3 kn, COG 360, heading 511) are missing data,
not numbers; a report without a position is ignored (``no_position``), one without speed or
course keeps its position.  MMSIs are checked against ITU-R M.585 (ships: MID 201-775;
craft of a parent ship 98MID; handheld 8MID; AIS-SART 970, man overboard 972, EPIRB-AIS 974):
anything else (0, 999999999, 123456789 ...) is rejected ``bad_mmsi``.  Search-and-rescue
devices are flagged (``AisPosition.sar``): the track store never evicts them and the planner
always sees them.

``!AIVDO`` (own-vessel reports from our own transponder) are ignored (``own_vessel``): the own
ship state comes from the autopilot telemetry, and our MMSI must not become a target.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass

import pyais
from pyais.exceptions import AISBaseException

from asv_autonomy.feeds.nmea import Framed, NmeaError, TagBlock, decode_ascii_lines, frame, split_lines

log = logging.getLogger(__name__)

KNOT_MPS = 1852.0 / 3600.0
POSITION_TYPES = frozenset({1, 2, 3, 18, 19})
STATIC_TYPES = frozenset({5, 19, 24})
SAR_PREFIXES = {"970": "ais_sart", "972": "mob", "974": "epirb"}
DEFAULT_MAX_SPEED_KN = 50.0     # faster than any craft we share a harbour with: a bad fix, not a ship


@dataclass(frozen=True)
class AisPosition:
    mmsi: int
    lat_deg: float
    lon_deg: float
    speed_mps: float | None     # None: not available
    course_deg: float | None    # over ground; None: not available
    heading_deg: float | None
    nav_status: int | None
    msg_type: int = 1
    sar: str | None = None      # "ais_sart", "mob", "epirb" for search-and-rescue devices

    @property
    def velocity_known(self) -> bool:
        return self.speed_mps is not None and (self.speed_mps == 0.0 or self.course_or_heading_deg is not None)

    @property
    def course_or_heading_deg(self) -> float | None:
        return self.course_deg if self.course_deg is not None else self.heading_deg


@dataclass(frozen=True)
class AisStatic:
    mmsi: int
    length_m: float | None
    beam_m: float | None
    name: str | None


@dataclass(frozen=True)
class Decoded:
    """One complete AIS message and what it came with."""

    update: AisPosition | AisStatic
    tag: TagBlock | None        # of its first fragment (c: time, s: source)
    lines: int                  # lines it was assembled from


def mmsi_kind(mmsi: int) -> str | None:
    """What a nine-digit MMSI belongs to (ITU-R M.585), or None if it cannot be a vessel."""
    if not 100_000_000 <= mmsi <= 999_999_998:
        return None
    s = str(mmsi)
    if s[:3] in SAR_PREFIXES:
        return SAR_PREFIXES[s[:3]]
    if 201 <= int(s[:3]) <= 775:
        return "ship"
    if s[:2] == "98" and 201 <= int(s[2:5]) <= 775:
        return "craft"
    if s[0] == "8" and 201 <= int(s[1:4]) <= 775:
        return "handheld"
    return None


def _dims(m) -> tuple[float | None, float | None]:
    ln = (getattr(m, "to_bow", 0) or 0) + (getattr(m, "to_stern", 0) or 0)
    bm = (getattr(m, "to_port", 0) or 0) + (getattr(m, "to_starboard", 0) or 0)
    return (float(ln) if ln > 0 else None, float(bm) if bm > 0 else None)


def _name(m) -> str | None:
    n = (getattr(m, "shipname", None) or "").replace("@", " ").strip()
    return n or None


def interpret(msg, max_speed_kn: float = DEFAULT_MAX_SPEED_KN) -> AisPosition | AisStatic | None:
    """A decoded pyais message -> our update; None for types we do not use.
    Raises NmeaError (bad_mmsi, speed_limit) and NoPosition (a report without a position)."""
    t = int(msg.msg_type)
    if t not in POSITION_TYPES and t not in STATIC_TYPES:
        return None
    mmsi = int(msg.mmsi)
    kind = mmsi_kind(mmsi)
    if kind is None:
        raise NmeaError("bad_mmsi", f"MMSI {mmsi:09d} is not a vessel's (ITU-R M.585)")
    if t in POSITION_TYPES:
        lat, lon = msg.lat, msg.lon
        # 91/181 are ITU-R M.1371's 'not available'; +-90/+-180 and (0, 0) are receivers' defaults
        if (lat is None or lon is None or not (-90.0 < lat < 90.0 and -180.0 < lon < 180.0)
                or (lat == 0.0 and lon == 0.0)):
            raise NoPosition(f"MMSI {mmsi}: position not available ({lat}, {lon})")
        sog = msg.speed
        speed = None if sog is None or not math.isfinite(sog) or sog >= 102.25 else float(sog)
        if sog is not None and math.isfinite(sog) and 102.15 <= sog < 102.25:
            speed = float(sog)        # 102.2: "102.2 kn or more": over any limit below
        if speed is not None and speed > max_speed_kn:
            raise NmeaError("speed_limit", f"MMSI {mmsi}: {speed:.1f} kn > {max_speed_kn:g} kn")
        hdg = msg.heading
        hdg = float(hdg) if hdg is not None and 0 <= hdg < 360 else None
        cog = msg.course
        cog = float(cog) if cog is not None and 0.0 <= cog < 360.0 else None
        status = getattr(msg, "status", None)
        return AisPosition(mmsi, float(lat), float(lon), None if speed is None else speed * KNOT_MPS, cog, hdg,
                           int(status) if status is not None else None, t,
                           kind if kind in SAR_PREFIXES.values() else None)
    if t == 24 and int(msg.partno) == 0:
        return AisStatic(mmsi, None, None, _name(msg))
    ln, bm = _dims(msg)
    return AisStatic(mmsi, ln, bm, _name(msg))


class NoPosition(NmeaError):
    """A valid report without a position: ignored, not rejected."""

    def __init__(self, detail: str, lines: int = 1):
        super().__init__("no_position", detail, lines)


class LineLedger:
    """Where every line went.  Not thread-safe: the owner holds its lock."""

    def __init__(self) -> None:
        self.lines = 0
        self.accepted = 0
        self.rejected: Counter = Counter()
        self.ignored: Counter = Counter()

    def as_dict(self, pending: int) -> dict:
        return {"lines": self.lines, "accepted": self.accepted, "rejected": dict(self.rejected),
                "ignored": dict(self.ignored), "pending": pending}


@dataclass
class _Partial:
    first_s: float
    count: int
    parts: dict            # fragment number -> bare sentence bytes
    tag: TagBlock | None


class AisDecoder:
    """Feed samples; get :class:`Decoded` messages back.  Every line lands in :attr:`ledger`
    once the caller has reported what it did with each Decoded (:meth:`done`)."""

    def __init__(self, fragment_timeout_s: float = 5.0, max_pending: int = 256,
                 max_speed_kn: float = DEFAULT_MAX_SPEED_KN):
        self.fragment_timeout_s = fragment_timeout_s
        self.max_pending = max_pending
        self.max_speed_kn = max_speed_kn
        self.ledger = LineLedger()
        self._pending: dict[tuple, _Partial] = {}
        self._in_flight = 0          # lines handed out in Decoded and not yet reported done
        self.last_reject: tuple[str, str] | None = None

    # ------------------------------------------------------------------ input
    def feed(self, data: bytes | str, now_s: float) -> list[Decoded]:
        self._expire(now_s)
        if isinstance(data, str):
            lines = [(ln, None) for ln in split_lines(data)]
        else:
            lines = decode_ascii_lines(data)
        out: list[Decoded] = []
        for text, _raw in lines:
            self.ledger.lines += 1
            if text is None:
                self._reject(NmeaError("not_ascii", "a byte outside ASCII"))
                continue
            if not text:
                self.ledger.ignored["blank"] += 1
                continue
            if text[0] == "#":
                self.ledger.ignored["comment"] += 1
                continue
            try:
                d = self._line(text, now_s)
            except NoPosition as exc:
                self.ledger.ignored["no_position"] += exc.lines
                continue
            except NmeaError as exc:
                self._reject(exc)
                continue
            if d is not None:
                out.append(d)
        return out

    def done(self, d: Decoded, ignored: str | None = None) -> None:
        """The caller used ``d`` (accepted) or not (ignored, with the reason)."""
        self._in_flight -= d.lines
        if ignored is None:
            self.ledger.accepted += d.lines
        else:
            self.ledger.ignored[ignored] += d.lines

    def feed_and_use(self, data: bytes | str, now_s: float) -> list[Decoded]:
        """feed() for callers that use everything they get (tests, tools)."""
        out = self.feed(data, now_s)
        for d in out:
            self.done(d)
        return out

    # ------------------------------------------------------------------ accounting
    @property
    def pending_lines(self) -> int:
        return sum(len(p.parts) for p in self._pending.values())

    @property
    def pending(self) -> int:
        return len(self._pending)

    def status(self) -> dict:
        return self.ledger.as_dict(self.pending_lines + self._in_flight)

    def _reject(self, exc: NmeaError) -> None:
        self.ledger.rejected[exc.reason] += exc.lines
        self.last_reject = (exc.reason, exc.detail)

    # ------------------------------------------------------------------ one line
    def _line(self, text: str, now_s: float) -> Decoded | None:
        f = frame(text)
        if f.kind == "VDO":
            self.ledger.ignored["own_vessel"] += 1
            return None
        if f.kind != "VDM":
            self.ledger.ignored["unused_sentence"] += 1
            return None
        return self._vdm(f, now_s)

    def _vdm(self, f: Framed, now_s: float) -> Decoded | None:
        flds = f.fields
        if len(flds) < 6:
            raise NmeaError("malformed", f"{len(flds)} fields in a VDM sentence")
        try:
            count, num = int(flds[0]), int(flds[1])
        except ValueError:
            raise NmeaError("bad_fragment", f"fragment fields {flds[0][:3]!r},{flds[1][:3]!r}") from None
        if not (1 <= num <= count <= 9):
            raise NmeaError("bad_fragment", f"fragment {num} of {count}")
        raw = f.sentence.encode("ascii")
        if count == 1:
            return self._decode((raw,), f.tag, 1)
        group = f.tag.group if f.tag is not None else None
        source = f.tag.source if f.tag is not None else None
        key = (source, f.talker, flds[3], group[2] if group else flds[2], count)
        p = self._pending.get(key)
        if p is not None and (num in p.parts or (num == 1 and p.parts)):
            # a repeated fragment number: the older group never completed
            self._drop(key, "incomplete")
            p = None
        if p is None:
            if len(self._pending) >= self.max_pending:
                oldest = min(self._pending, key=lambda k: self._pending[k].first_s)
                self._drop(oldest, "incomplete")
            p = self._pending[key] = _Partial(now_s, count, {}, None)
        p.parts[num] = raw
        if f.tag is not None and (p.tag is None or (p.tag.time_utc_s is None and f.tag.time_utc_s is not None)):
            p.tag = f.tag
        if len(p.parts) < count:
            return None
        del self._pending[key]
        return self._decode(tuple(p.parts[i] for i in range(1, count + 1)), p.tag, count)

    def _decode(self, parts: tuple[bytes, ...], tag: TagBlock | None, lines: int) -> Decoded | None:
        try:
            msg = pyais.decode(*parts)
            upd = interpret(msg, self.max_speed_kn)
        except NmeaError as exc:
            exc.lines = lines
            raise
        except (AISBaseException, AttributeError, ValueError, IndexError, KeyError, TypeError) as exc:
            # pyais could not decode the payload, or left a field we need unset
            raise NmeaError("bad_ais", f"{type(exc).__name__}: {str(exc)[:80]}", lines) from None
        if upd is None:
            self.ledger.ignored["unused_type"] += lines
            return None
        self._in_flight += lines
        return Decoded(upd, tag, lines)

    def _drop(self, key, reason: str) -> None:
        p = self._pending.pop(key)
        self.ledger.rejected[reason] += len(p.parts)

    def _expire(self, now_s: float) -> None:
        if not self._pending:
            return
        for k in [k for k, p in self._pending.items() if now_s - p.first_s > self.fragment_timeout_s]:
            self._drop(k, "incomplete")


def encode_position_nmea(mmsi: int, lat_deg: float, lon_deg: float, speed_mps: float, course_deg: float,
                         heading_deg: float | None = None, msg_type: int = 1) -> list[str]:
    """Helper for simulators/tests: one AIS position report as !AIVDM sentences."""
    d = {"type": msg_type, "mmsi": mmsi, "lat": lat_deg, "lon": lon_deg,
         "speed": round(speed_mps / KNOT_MPS, 1), "course": round(course_deg % 360.0, 1) % 360.0,
         "heading": int(round(heading_deg)) % 360 if heading_deg is not None else 511}
    return pyais.encode_dict(d, talker_id="AI", sentence_type="VDM")


def encode_static_nmea(mmsi: int, name: str, length_m: float, beam_m: float, seq_id: int = 0) -> list[str]:
    """Helper for simulators/tests: AIS type 5 static data (two fragments)."""
    half_l, half_b = int(round(length_m / 2)), int(round(beam_m / 2))
    d = {"type": 5, "mmsi": mmsi, "shipname": name[:20], "to_bow": half_l, "to_stern": int(round(length_m)) - half_l,
         "to_port": half_b, "to_starboard": int(round(beam_m)) - half_b}
    return pyais.encode_dict(d, talker_id="AI", sentence_type="VDM", seq_id=seq_id)
