"""Raw AIS NMEA 0183 (``!AIVDM``) -> track-store updates, with pyais.

Multi-part sentences (type 5 static data is two fragments) may come in one Zenoh
sample or spread over several; :class:`NmeaAssembler` buffers fragments by
(channel, sequence id, fragment count) and drops incomplete groups after a
timeout, so a lost fragment cannot grow memory.  The caller passes the time
(no clock read here).

``!AIVDO`` (own-vessel reports from our own transponder) are ignored: the own
ship state comes from the autopilot telemetry, and the own MMSI must not appear
as a target.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import pyais
from pyais.exceptions import AISBaseException

from .wire import WireError

log = logging.getLogger(__name__)

KNOT_MPS = 1852.0 / 3600.0
POSITION_TYPES = {1, 2, 3, 18, 19}
MAX_LINE_CHARS = 100          # NMEA 0183 allows 82; a little slack for tag blocks


@dataclass(frozen=True)
class AisPosition:
    mmsi: int
    lat_deg: float
    lon_deg: float
    speed_mps: float
    course_deg: float           # falls back to heading, then 0 when not available
    heading_deg: float | None
    nav_status: int | None


@dataclass(frozen=True)
class AisStatic:
    mmsi: int
    length_m: float | None
    beam_m: float | None
    name: str | None


def _dims(m: dict) -> tuple[float | None, float | None]:
    ln = (m.get("to_bow") or 0) + (m.get("to_stern") or 0)
    bm = (m.get("to_port") or 0) + (m.get("to_starboard") or 0)
    return (float(ln) if ln > 0 else None, float(bm) if bm > 0 else None)


def interpret(msg) -> AisPosition | AisStatic | None:
    """A decoded pyais message -> our update, or None for types we do not use.
    Raises WireError('out_of_range') for 'not available' positions."""
    m = msg.asdict()
    t = m.get("msg_type")
    mmsi = int(m.get("mmsi", 0))
    if t in POSITION_TYPES:
        lat, lon = m.get("lat"), m.get("lon")
        # 91/181 are the 'not available' sentinels of ITU-R M.1371
        if lat is None or lon is None or not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise WireError("out_of_range", f"AIS {mmsi}: position not available")
        sog = m.get("speed")
        if sog is None or not math.isfinite(sog) or sog >= 102.3:
            raise WireError("out_of_range", f"AIS {mmsi}: speed not available")
        hdg = m.get("heading")
        hdg = float(hdg) if hdg is not None and 0 <= hdg < 360 else None
        cog = m.get("course")
        if cog is None or not (0 <= cog < 360):
            cog = hdg if hdg is not None else 0.0
        status = m.get("status")
        return AisPosition(mmsi, float(lat), float(lon), float(sog) * KNOT_MPS, float(cog), hdg,
                           int(status) if status is not None else None)
    if t == 5 or (t == 24 and m.get("partno") == 1) or t == 19:
        ln, bm = _dims(m)
        name = (m.get("shipname") or "").strip() or None
        if t == 19:
            return None if ln is None and bm is None and name is None else AisStatic(mmsi, ln, bm, name)
        return AisStatic(mmsi, ln, bm, name)
    if t == 24 and m.get("partno") == 0:
        name = (m.get("shipname") or "").strip() or None
        return AisStatic(mmsi, None, None, name)
    return None


class NmeaAssembler:
    """Feed text lines; get complete decoded messages back."""

    def __init__(self, fragment_timeout_s: float = 5.0, max_pending: int = 256):
        self.fragment_timeout_s = fragment_timeout_s
        self.max_pending = max_pending
        self._pending: dict[tuple, tuple[float, dict[int, bytes]]] = {}
        self.ignored_vdo = 0

    def feed_text(self, text: str, now_s: float) -> tuple[list, list[WireError]]:
        """Every line of ``text``.  Returns (decoded pyais messages, errors)."""
        out, errors = [], []
        for line in text.splitlines():
            line = line.strip()
            if not line:
                continue
            try:
                msg = self.feed_line(line, now_s)
            except WireError as exc:
                errors.append(exc)
                continue
            if msg is not None:
                out.append(msg)
        return out, errors

    def feed_line(self, line: str, now_s: float):
        if len(line) > MAX_LINE_CHARS:
            raise WireError("bad_nmea", f"line of {len(line)} characters")
        self._expire(now_s)
        try:
            nmea = pyais.NMEAMessage(line.encode("ascii"))
        except (AISBaseException, UnicodeError, ValueError, IndexError) as exc:
            raise WireError("bad_nmea", f"{type(exc).__name__}: {str(exc)[:80]}") from None
        if not nmea.is_valid:
            raise WireError("bad_nmea", "checksum mismatch")
        if nmea.type == "VDO":
            self.ignored_vdo += 1
            return None
        if nmea.type != "VDM":
            raise WireError("bad_nmea", f"sentence type {nmea.type!r}")
        if nmea.frag_cnt <= 1:
            return self._decode(line.encode("ascii"))
        if not (1 <= nmea.frag_num <= nmea.frag_cnt <= 9):
            raise WireError("bad_nmea", "bad fragment numbering")
        key = (nmea.channel, nmea.seq_id, nmea.frag_cnt)
        first, parts = self._pending.get(key, (now_s, {}))
        parts[nmea.frag_num] = line.encode("ascii")
        if len(parts) < nmea.frag_cnt:
            if key not in self._pending and len(self._pending) >= self.max_pending:
                oldest = min(self._pending, key=lambda k: self._pending[k][0])
                del self._pending[oldest]
            self._pending[key] = (first, parts)
            return None
        self._pending.pop(key, None)
        return self._decode(*(parts[i] for i in range(1, nmea.frag_cnt + 1)))

    @staticmethod
    def _decode(*raw: bytes):
        try:
            return pyais.decode(*raw, error_if_checksum_invalid=True)
        except (AISBaseException, ValueError, IndexError, KeyError, TypeError) as exc:
            raise WireError("bad_nmea", f"{type(exc).__name__}: {str(exc)[:80]}") from None

    def _expire(self, now_s: float) -> None:
        if not self._pending:
            return
        for k in [k for k, (t0, _) in self._pending.items() if now_s - t0 > self.fragment_timeout_s]:
            del self._pending[k]

    @property
    def pending(self) -> int:
        return len(self._pending)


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
