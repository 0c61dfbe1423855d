"""Raw AIS NMEA: framing, tag blocks, trailers, multi-part assembly, line accounting, junk,
and real captures against an independent decode (gpsd's and libais's; tests/fixtures/ais/)."""

import json
from pathlib import Path

import pyais
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_autonomy.feeds.nmea import NmeaError, frame, with_checksum
from asv_autonomy.feeds import ais
from repo_paths import FIXTURES

FIX = FIXTURES / "ais"


def decode_all(text, dec=None, now=0.0):
    dec = dec or ais.AisDecoder()
    return [d.update for d in dec.feed_and_use(text, now)], dec


def balanced(dec) -> bool:
    st = dec.status()
    return st["lines"] == st["accepted"] + sum(st["rejected"].values()) + sum(st["ignored"].values()) + st["pending"]


def test_position_report_class_a():
    lines = ais.encode_position_nmea(257000001, 59.9, 10.7, 5.0, 90.0, heading_deg=91)
    (p,), dec = decode_all("\n".join(lines))
    assert isinstance(p, ais.AisPosition) and p.mmsi == 257000001 and p.sar is None
    assert p.lat_deg == pytest.approx(59.9, abs=1e-4) and p.lon_deg == pytest.approx(10.7, abs=1e-4)
    assert p.speed_mps == pytest.approx(5.0, abs=0.06)        # 0.1 kn resolution
    assert p.course_deg == pytest.approx(90.0) and p.heading_deg == 91
    assert dec.ledger.accepted == 1 and balanced(dec)


def test_class_b_position():
    (p,), _ = decode_all("\n".join(ais.encode_position_nmea(244000002, 1.0, 2.0, 1.0, 45.0, msg_type=18)))
    assert p.mmsi == 244000002 and p.course_deg == pytest.approx(45.0) and p.msg_type == 18


def test_static_two_fragments_in_separate_samples():
    a, b = ais.encode_static_nmea(257000001, "FERRY", 30, 8, seq_id=3)
    dec = ais.AisDecoder()
    assert decode_all(a, dec)[0] == []
    assert dec.pending == 1 and dec.status()["pending"] == 1 and balanced(dec)
    (s,), _ = decode_all(b, dec)
    assert dec.pending == 0 and dec.ledger.accepted == 2 and balanced(dec)
    assert s == ais.AisStatic(257000001, 30.0, 8.0, "FERRY")


def test_interleaved_multipart_groups_by_sequence_id():
    a1, a2 = ais.encode_static_nmea(244000001, "ONE", 10, 4, seq_id=1)
    b1, b2 = ais.encode_static_nmea(244000002, "TWO", 20, 6, seq_id=2)
    res, dec = decode_all("\n".join([a1, b1, b2, a2]))
    assert sorted(r.name for r in res) == ["ONE", "TWO"] and not dec.ledger.rejected


def test_fragments_that_never_complete_are_counted():
    a, _ = ais.encode_static_nmea(244000001, "ONE", 10, 4, seq_id=1)
    dec = ais.AisDecoder(fragment_timeout_s=5)
    dec.feed_and_use(a, 0.0)
    assert dec.status()["pending"] == 1
    dec.feed_and_use("\n".join(ais.encode_position_nmea(244000005, 1, 1, 1, 1)), 10.0)
    assert dec.pending == 0 and dec.ledger.rejected["incomplete"] == 1 and balanced(dec)


def test_vdo_blank_and_comment_lines_are_ignored_with_a_reason():
    vdo = pyais.encode_dict({"type": 1, "mmsi": 257000009, "lat": 1, "lon": 1, "speed": 1, "course": 1},
                            sentence_type="VDO")
    res, dec = decode_all("\n".join(vdo) + "\n\n# a comment\n$GPRMC,194907.00,A,5241.99815,N,00517.56525,E,"
                          "0.005,,010809,,,A*7B")
    assert res == []
    assert dict(dec.ledger.ignored) == {"own_vessel": 1, "blank": 1, "comment": 1, "unused_sentence": 1}
    _, dec2 = decode_all(b"   ")
    assert dec2.ledger.lines == 1 and dec2.ledger.ignored["blank"] == 1       # a blank sample counts


@pytest.mark.parametrize("line, reason", [
    ("garbage", "malformed"),
    ("!AIVDM,1,1,,A,13m62@OP1T0hvi0RAV`3Q2n1P000,0*00", "bad_checksum"),
    ("!AIVDM,1,1,,A,13m62@OP1T0hvi0RAV`3Q2n1P000,0", "malformed"),
    ("!AIVDM," + "x" * 2000, "too_long"),
    ("\\s:r1,c:1241544035*00\\!AIVDM,1,1,,B,15N4cJ`005Jrek0H@9n`DW5608EP,0*13", "bad_tag_block"),
    ("\\s:r1,c:124154!AIVDM,1,1,,B,15N4cJ`005Jrek0H@9n`DW5608EP,0*13", "bad_tag_block"),
    (with_checksum("!AIVDM,3,5,,A,13m62@OP1T0hvi0RAV`3Q2n1P000,0"), "bad_fragment"),
    (with_checksum("!AIVDM,1,1,,B,,0"), "bad_ais"),
])
def test_junk_lines_are_rejected_by_reason(line, reason):
    res, dec = decode_all(line)
    assert res == [] and dict(dec.ledger.rejected) == {reason: 1} and balanced(dec)


def test_one_bad_line_never_takes_the_good_ones_with_it():
    good = ais.encode_position_nmea(244000003, 52.0, 4.0, 3.0, 10.0)[0]
    sample = "\n".join(["garbage", good, "!AIVDM,1,1,,A,broken,0*00", good]).encode() + b"\n\xff\xfe bytes\n" \
        + good.encode()
    dec = ais.AisDecoder()
    out = dec.feed_and_use(sample, 0.0)
    assert len(out) == 3 and dec.ledger.accepted == 3
    assert dict(dec.ledger.rejected) == {"malformed": 1, "bad_checksum": 1, "not_ascii": 1} and balanced(dec)


def test_tag_blocks_and_receiver_trailers():
    line = "!AIVDM,1,1,,A,15B4FT5000JRP>PE6E68Nbkl0PS5,0*70"
    (p0,), _ = decode_all(line)
    (p1,), _ = decode_all(line + ",b003669794,1272412827")                   # USCG NAIS trailer
    tagged = "\\s:2573535,c:1241544035*09\\!AIVDM,1,1,,B,15N4cJ`005Jrek0H@9n`DW5608EP,0*13"
    dec = ais.AisDecoder()
    (d,) = dec.feed_and_use(tagged, 0.0)
    assert p0 == p1
    assert d.tag.source == "2573535" and d.tag.time_utc_s == 1241544035.0 and d.update.mmsi == 367078250
    f = frame("\\g:1-2-1604,s:rORBCOMM008,c:1418169601000*61\\" + with_checksum("!AIVDM,2,1,6,A,53@o0E00,0"))
    assert f.tag.group == (1, 2, 1604) and f.tag.time_utc_s == 1418169601.0      # milliseconds recognised


def test_long_single_sentence_lines_are_accepted():
    """A one-sentence type 5 is 100+ characters; real receivers send them (libais test data)."""
    line = ("!AIVDM,1,1,1,B,53eaFL02?;fwTPm7V219E@R1@PE8E<622222221@9hG1A7?@NCPSlm3kc5DhH8888888880,2*7F,"
            "d-108,S0097,t050102.00,T02.59044034,r003669946,1325394065,1325394006")
    (s,), dec = decode_all(line)
    assert len(line) > 100 and isinstance(s, ais.AisStatic) and dec.ledger.accepted == 1


@pytest.mark.parametrize("mmsi, kind", [
    (257000001, "ship"), (201000000, "ship"), (775999999, "ship"), (982570001, "craft"), (825700001, "handheld"),
    (970123456, "ais_sart"), (972123456, "mob"), (974123456, "epirb"),
    (0, None), (999999999, None), (123456789, None), (2570001, None), (111257001, None), (992576001, None),
    (776000000, None), (100000000, None)])
def test_mmsi_ranges(mmsi, kind):
    assert ais.mmsi_kind(mmsi) == kind


def test_invalid_mmsi_is_rejected_and_sar_devices_are_flagged():
    lines = ais.encode_position_nmea(0, 52.0, 4.0, 3.0, 10.0) + ais.encode_position_nmea(999999999, 52.0, 4.0, 3.0, 10.0)
    res, dec = decode_all("\n".join(lines))
    assert res == [] and dec.ledger.rejected["bad_mmsi"] == 2
    (p,), _ = decode_all("\n".join(ais.encode_position_nmea(970012345, 52.0, 4.0, 0.0, 10.0)))
    assert p.sar == "ais_sart"


def _type1(**kw):
    d = {"type": 1, "mmsi": 244000007, "lat": 52.0, "lon": 4.0, "speed": 5.0, "course": 90.0, "heading": 91}
    d.update(kw)
    return "\n".join(pyais.encode_dict(d, sentence_type="VDM"))


def test_not_available_values_are_missing_data():
    res, dec = decode_all(_type1(lat=91.0, lon=181.0))
    assert res == [] and dec.ledger.ignored["no_position"] == 1
    for lat, lon in ((-90.0, -180.0), (0.0, 0.0)):
        assert decode_all(_type1(lat=lat, lon=lon))[0] == []
    (p,), _ = decode_all(_type1(speed=102.3, course=360.0, heading=511))
    assert p.speed_mps is None and p.course_deg is None and p.heading_deg is None and not p.velocity_known
    (p,), _ = decode_all(_type1(course=360.0))
    assert p.course_deg is None and p.course_or_heading_deg == 91.0 and p.velocity_known


def test_implausible_speed_is_rejected():
    res, dec = decode_all(_type1(speed=58.0))
    assert res == [] and dec.ledger.rejected["speed_limit"] == 1
    assert decode_all(_type1(speed=58.0), ais.AisDecoder(max_speed_kn=60.0))[0]


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(max_size=300), st.binary(max_size=300)))
def test_decoder_never_raises_and_accounts_every_line(data):
    dec = ais.AisDecoder(max_pending=4)
    dec.feed_and_use(data, 0.0)
    assert dec.pending <= 4 and balanced(dec) and dec.ledger.accepted == 0


@settings(max_examples=100, deadline=None)
@given(st.integers(201_000_000, 775_999_999), st.floats(-89, 89), st.floats(-179, 179), st.floats(0, 25),
       st.floats(0, 359))
def test_position_round_trip(mmsi, lat, lon, v, c):
    res, dec = decode_all("\n".join(ais.encode_position_nmea(mmsi, lat, lon, v, c)))
    if round(lat * 600000) == 0 and round(lon * 600000) == 0:     # (0, 0): a receiver's default
        assert res == []
        return
    (p,) = res
    assert p.mmsi == mmsi
    assert p.lat_deg == pytest.approx(lat, abs=2e-6) and p.lon_deg == pytest.approx(lon, abs=2e-6)
    assert p.speed_mps == pytest.approx(v, abs=0.06)


def test_frame_rejects_with_nmea_errors():
    with pytest.raises(NmeaError) as ei:
        frame("!AIVDM,1,1,,A,x,0*00")
    assert ei.value.reason == "bad_checksum"


# --------------------------------------------------------------------------- real captures
def _by_line(path: Path):
    """Feed a capture line by line: (decoder, [(line, update)]) for every message completed."""
    dec = ais.AisDecoder(fragment_timeout_s=1e9)
    out = []
    for raw in path.read_bytes().splitlines():
        for d in dec.feed_and_use(raw, 0.0):
            out.append((raw.decode("ascii", "replace").strip(), d.update))
    return dec, out


def _gpsd_expected(path: Path):
    return [json.loads(x) for x in path.read_text().splitlines()]


def _gpsd_position_usable(o) -> bool:
    lat, lon = o["lat"] / 600000.0, o["lon"] / 600000.0
    return ais.mmsi_kind(o["mmsi"]) is not None and abs(lat) < 90 and abs(lon) < 180 and (lat, lon) != (0, 0)


@pytest.mark.parametrize("name", ["gpsd_fid55_head", "gpsd_ait250"])
def test_capture_positions_equal_gpsd_decode(name):
    """gpsd decoded these sentences itself (its .chk regression files): every position report
    we accept is one gpsd decoded, with the same position, speed, course and heading, and we
    accept every one gpsd decoded with a vessel's MMSI and a position."""
    dec, got = _by_line(FIX / f"{name}.log")
    exp = _gpsd_expected(FIX / f"{name}.expected.jsonl")
    exp_pos = [o for o in exp if o["type"] in (1, 2, 3, 18, 19) and "VDO" not in o["sentence"][:6]]
    usable = [o for o in exp_pos if _gpsd_position_usable(o)]
    ours = [(line, u) for line, u in got if isinstance(u, ais.AisPosition)]
    assert len(ours) == len(usable) > 20
    for (line, u), o in zip(ours, usable):
        assert line.endswith(o["sentence"]) and u.mmsi == o["mmsi"]
        assert u.lat_deg == pytest.approx(o["lat"] / 600000.0, abs=1e-6)
        assert u.lon_deg == pytest.approx(o["lon"] / 600000.0, abs=1e-6)
        if o["speed"] >= 1023:
            assert u.speed_mps is None
        else:
            assert u.speed_mps == pytest.approx(o["speed"] / 10.0 * ais.KNOT_MPS, abs=1e-9)
        assert u.course_deg == (None if o["course"] >= 3600 else pytest.approx(o["course"] / 10.0, abs=1e-9))
        assert u.heading_deg == (None if o["heading"] >= 360 else o["heading"])
    assert balanced(dec)


def test_capture_static_data_equal_gpsd_decode():
    dec, got = _by_line(FIX / "gpsd_fid55_head.log")
    exp = {o["mmsi"]: o for o in _gpsd_expected(FIX / "gpsd_fid55_head.expected.jsonl") if o["type"] == 5}
    ours = {u.mmsi: u for _, u in got if isinstance(u, ais.AisStatic) and u.mmsi in exp}
    assert len(ours) == len(exp) >= 5
    for mmsi, u in ours.items():
        o = exp[mmsi]
        assert u.name == (o["shipname"].strip() or None)
        ln = o["to_bow"] + o["to_stern"]
        assert u.length_m == (ln if ln else None)


def test_capture_counts():
    """Every line of the captures lands in exactly one place; the numbers are pinned so a change
    in the rules shows up here (gpsd_ait250: a class B transponder's own !AIVDO, $GPRMC/$GPGBS,
    comment header; libais: the USCG's receiver trailers; pyais mixed.txt: junk and bad tag blocks)."""
    want = {
        "gpsd_ait250.log": dict(lines=155, accepted=32, rejected={"bad_mmsi": 3},
                                ignored={"comment": 13, "unused_sentence": 67, "own_vessel": 33, "unused_type": 4,
                                         "no_position": 3}),
        "libais_test_head.aivdm": None,
        "pyais_mixed.txt": dict(lines=35, accepted=9, rejected={"bad_mmsi": 1, "malformed": 2, "bad_tag_block": 3,
                                                                 "bad_checksum": 1},
                                ignored={"comment": 5, "blank": 7, "unused_sentence": 5}),
    }
    for name, w in want.items():
        dec = ais.AisDecoder(fragment_timeout_s=1e9)
        dec.feed_and_use((FIX / name).read_bytes(), 0.0)
        st = dec.status()
        assert balanced(dec), name
        if w is not None:
            for k, v in w.items():
                assert st[k] == v, (name, k, st[k])
    dec = ais.AisDecoder()
    dec.feed_and_use((FIX / "libais_test_head.aivdm").read_bytes(), 0.0)
    assert dec.ledger.accepted >= 10 and not dec.ledger.rejected.get("malformed")     # trailers tolerated


def test_capture_tag_blocks_equal_libais_decode():
    """libais's own decode of its tag-block sample (ORBCOMM satellite feed): times from c:, the
    source station from s:, the two fragments of a type 5 grouped by g:."""
    exp = [json.loads(x) for x in (FIX / "libais_tagblock.json").read_text().splitlines()]
    dec = ais.AisDecoder(fragment_timeout_s=1e9)
    out = dec.feed_and_use((FIX / "libais_tagblock.nmea").read_bytes(), 0.0)
    assert len(out) == len(exp) == 4 and dec.ledger.accepted == 5 and balanced(dec)
    import calendar
    import time as _t
    for d, o in zip(sorted(out, key=lambda d: d.tag.time_utc_s), sorted(exp, key=lambda o: o["tagblock_timestamp"])):
        assert d.update.mmsi == o["mmsi"]
        assert d.tag.source == o["tagblock_station"]
        assert d.tag.time_utc_s == calendar.timegm(_t.strptime(o["tagblock_timestamp"], "%Y-%m-%dT%H:%M:%S.000000Z"))
        if o["type"] == 1:
            assert d.update.lat_deg == pytest.approx(o["lat"], abs=3e-5)       # libais writes float32
            assert d.update.lon_deg == pytest.approx(o["lon"], abs=3e-5)
            assert d.update.course_deg == pytest.approx(o["course"], abs=1e-4)
            assert d.update.speed_mps == pytest.approx(o["speed"] * ais.KNOT_MPS, abs=1e-6)
        else:
            assert d.update.name == o["shipname"] and d.update.length_m == o["to_bow"] + o["to_stern"]
