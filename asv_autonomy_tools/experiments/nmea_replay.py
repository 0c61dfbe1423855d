"""Real AIS captures moved around the own ship: the replay file of `bench node --nmea`.

Public captures are of other waters; to replay one around a scene's own ship every position
report is moved: per capture, each vessel's offset from the capture's median position
(azimuthal equidistant at that median: true ranges and bearings) is scaled so that the
capture's median vessel lies ``median_km`` from the own ship (never enlarged), and laid down
around it: bearings and the order of ranges are kept, a harbour's worth of vessels ends up
within a few kilometres.  (Some captures are aggregated feeds from all over the world: their
median vessel is 1,000 km from the median position.)  Speeds, courses,
headings, MMSIs and every other field stay as received; the message is re-encoded with pyais
and its NMEA 4.0 tag block, if any, is kept.  Lines without a position (static data, other
types, junk, other sentences) pass unchanged, so the replay keeps the captures' mix of good and
bad lines.

Rebuild the bench's capture (the public test data of gpsd, libais and pyais; fetch them from
their repositories first):

    python -m asv_autonomy_tools.experiments.nmea_replay OUT.nmea --scenario harbour --median-km 5 \\
        gpsd/test/daemon/ais-nmea-type6-fid55.log gpsd/test/sample.aivdm gpsd/test/daemon/ait250.log \\
        libais/test/data/test.aivdm libais/test/data/tagblock.nmea pyais/tests/nmea_data_sample.txt ...
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import pyais

from asv_autonomy.feeds.nmea import NmeaError, frame
from asv_autonomy.geo import Datum
from asv_autonomy.feeds.ais import POSITION_TYPES, mmsi_kind


def _position_messages(lines: list[bytes]):
    """(index, decoded message, tag text) of every single-sentence position report we can move."""
    out = []
    for i, raw in enumerate(lines):
        try:
            text = raw.decode("ascii").strip()
            f = frame(text)
        except (UnicodeDecodeError, NmeaError):
            continue
        if f.kind != "VDM" or f.fields[0] != "1":
            continue
        try:
            m = pyais.decode(f.sentence.encode())
        except Exception:           # pyais raises many kinds on junk payloads: such a line passes as it is
            continue
        if m.msg_type in POSITION_TYPES and m.lat is not None and abs(m.lat) < 90 and abs(m.lon) < 180 \
                and (m.lat, m.lon) != (0.0, 0.0):
            tag = text[1:text.index("\\", 1)] if text.startswith("\\") else None
            out.append((i, m, tag))
    return out


def move_capture(lines: list[bytes], own_lat: float, own_lon: float, median_km: float) -> tuple[list[bytes], dict]:
    """One capture's lines with its position reports laid around (own_lat, own_lon)."""
    msgs = _position_messages(lines)
    if not msgs:
        return list(lines), {"moved": 0, "vessels": 0}
    lat = np.array([m.lat for _, m, _ in msgs])
    lon = np.array([m.lon for _, m, _ in msgs])
    centre = Datum(float(np.clip(np.median(lat), -89, 89)), float(np.median(lon)))
    de, dn = centre.to_enu(lat, lon)
    r = np.hypot(de, dn)
    p50 = float(np.median(r)) if len(r) > 1 else 0.0
    k = min(1.0, median_km * 1000.0 / p50) if p50 > 0 else 1.0
    own = Datum(own_lat, own_lon)
    new_lat, new_lon = own.to_wgs84(de * k, dn * k)
    out = list(lines)
    for (i, m, tag), la, lo in zip(msgs, np.atleast_1d(new_lat), np.atleast_1d(new_lon)):
        d = m.asdict()
        d["lat"], d["lon"] = round(float(la), 6), round(float(lo), 6)
        d = {k2: (int(v) if hasattr(v, "value") else v) for k2, v in d.items() if v is not None}
        try:
            s = pyais.encode_dict(d, talker_id="AI", sentence_type="VDM")
        except Exception:           # a field pyais cannot write back: keep the line as it was
            continue
        if len(s) != 1:
            continue
        out[i] = ((f"\\{tag}\\" if tag else "") + s[0]).encode("ascii")
    mmsis = {m.mmsi for _, m, _ in msgs if mmsi_kind(int(m.mmsi)) is not None}
    return out, {"moved": len(msgs), "vessels": len(mmsis), "scale": round(k, 6),
                 "median_km_before": round(p50 / 1000.0, 3)}


def build(paths: list[str], own_lat: float, own_lon: float, median_km: float) -> tuple[list[bytes], dict]:
    lines: list[bytes] = []
    info: dict = {"sources": {}}
    vessels: set[int] = set()
    for p in paths:
        raw = Path(p).read_bytes().splitlines()
        moved, st = move_capture(raw, own_lat, own_lon, median_km)
        info["sources"][Path(p).name] = {"lines": len(raw), **st}
        lines += moved
        vessels |= {m.mmsi for _, m, _ in _position_messages(moved) if mmsi_kind(int(m.mmsi)) is not None}
    info["lines"] = len(lines)
    info["vessels"] = len(vessels)
    return lines, info


def vessels_within(lines: list[bytes], own_lat: float, own_lon: float, ranges_m=(500, 1000, 2000, 5000, 10000)) -> dict:
    own = Datum(own_lat, own_lon)
    last = {}
    for _, m, _ in _position_messages(lines):
        last[int(m.mmsi)] = own.to_enu(float(m.lat), float(m.lon))
    r = np.array([math.hypot(e, n) for e, n in last.values()]) if last else np.zeros(0)
    return {f"within_{x}_m": int((r <= x).sum()) for x in ranges_m}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m asv_autonomy_tools.experiments.nmea_replay",
                                 description=__doc__.split("\n\n")[0],
                                 epilog=__doc__.split("\n\n", 3)[-1], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", help="replay file to write")
    ap.add_argument("captures", nargs="+", help="capture files (NMEA lines)")
    ap.add_argument("--scenario", default="harbour", help="scene whose start is the own ship")
    ap.add_argument("--median-km", type=float, default=5.0, help="each capture's median vessel this far from the own ship")
    a = ap.parse_args(argv)
    from asv_autonomy.scenario import load_scenario
    sc = load_scenario(a.scenario)
    lat, lon = sc.datum.to_wgs84(sc.start.east_m, sc.start.north_m)
    lines, info = build(a.captures, lat, lon, a.median_km)
    Path(a.out).write_bytes(b"\n".join(lines) + b"\n")
    info.update(vessels_within(lines, lat, lon))
    sys.stdout.write(f"{a.out}: {info['lines']} lines, {info['vessels']} vessels; {info}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
