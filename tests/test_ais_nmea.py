"""Raw AIS NMEA ingest: position reports, static data, multi-part assembly, junk."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_autonomy.node import ais
from asv_autonomy.node.wire import WireError


def decode_all(text, asm=None, now=0.0):
    asm = asm or ais.NmeaAssembler()
    msgs, errs = asm.feed_text(text, now)
    return [ais.interpret(m) for m in msgs], errs


def test_position_report_class_a():
    lines = ais.encode_position_nmea(257000001, 59.9, 10.7, 5.0, 90.0, heading_deg=91)
    assert lines[0].startswith("!AIVDM")
    (p,), errs = decode_all("\n".join(lines))
    assert not errs
    assert isinstance(p, ais.AisPosition) and p.mmsi == 257000001
    assert p.lat_deg == pytest.approx(59.9, abs=1e-4) and p.lon_deg == pytest.approx(10.7, abs=1e-4)
    assert p.speed_mps == pytest.approx(5.0, abs=0.06)        # 0.1 kn resolution
    assert p.course_deg == pytest.approx(90.0) and p.heading_deg == 91


def test_class_b_position():
    (p,), _ = decode_all("\n".join(ais.encode_position_nmea(2, 1.0, 2.0, 1.0, 45.0, msg_type=18)))
    assert p.mmsi == 2 and p.course_deg == pytest.approx(45.0)


def test_static_two_fragments_in_separate_samples():
    a, b = ais.encode_static_nmea(257000001, "FERRY", 30, 8, seq_id=3)
    asm = ais.NmeaAssembler()
    assert decode_all(a, asm) == ([], [])
    assert asm.pending == 1
    (s,), errs = decode_all(b, asm)
    assert not errs and asm.pending == 0
    assert s == ais.AisStatic(257000001, 30.0, 8.0, "FERRY")


def test_interleaved_multipart_groups_by_sequence_id():
    a1, a2 = ais.encode_static_nmea(1, "ONE", 10, 4, seq_id=1)
    b1, b2 = ais.encode_static_nmea(2, "TWO", 20, 6, seq_id=2)
    res, errs = decode_all("\n".join([a1, b1, b2, a2]))
    assert not errs
    assert sorted(r.name for r in res) == ["ONE", "TWO"]


def test_lost_fragment_expires():
    a, _ = ais.encode_static_nmea(1, "ONE", 10, 4, seq_id=1)
    asm = ais.NmeaAssembler(fragment_timeout_s=5)
    asm.feed_text(a, 0.0)
    asm.feed_text("\n".join(ais.encode_position_nmea(5, 1, 1, 1, 1)), 10.0)
    assert asm.pending == 0


def test_vdo_is_ignored_not_an_error():
    import pyais
    vdo = pyais.encode_dict({"type": 1, "mmsi": 9, "lat": 1, "lon": 1, "speed": 1, "course": 1})
    res, errs = decode_all("\n".join(vdo))
    assert res == [] and errs == []


@pytest.mark.parametrize("line", [
    "garbage", "!AIVDM,1,1,,A,13m62@OP1T0hvi0RAV`3Q2n1P000,0*00",   # bad checksum
    "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47",
    "!AIVDM," + "x" * 200,
])
def test_junk_lines_are_bad_nmea(line):
    res, errs = decode_all(line)
    assert res == [] and [e.reason for e in errs] == ["bad_nmea"]


def test_position_not_available_is_rejected():
    import pyais
    (m,) = [pyais.decode(s) for s in ais.encode_position_nmea(5, 91.0, 181.0, 1, 1)]
    with pytest.raises(WireError) as ei:
        ais.interpret(m)
    assert ei.value.reason == "out_of_range"


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=200))
def test_assembler_never_raises_on_random_text(text):
    asm = ais.NmeaAssembler(max_pending=4)
    msgs, errs = asm.feed_text(text, 0.0)
    assert all(e.reason == "bad_nmea" for e in errs)
    assert asm.pending <= 4


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 999_999_999), st.floats(-89, 89), st.floats(-179, 179), st.floats(0, 25), st.floats(0, 359))
def test_position_round_trip(mmsi, lat, lon, v, c):
    (p,), errs = decode_all("\n".join(ais.encode_position_nmea(mmsi, lat, lon, v, c)))
    assert not errs and p.mmsi == mmsi
    assert p.lat_deg == pytest.approx(lat, abs=2e-6) and p.lon_deg == pytest.approx(lon, abs=2e-6)
    assert p.speed_mps == pytest.approx(v, abs=0.06)
