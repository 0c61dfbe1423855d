"""ARPA radar sentences (IEC 61162-1 TTM, TLL, OSD and the own-ship references) -> radar reports.

The sentences are built field by field as the standard lays them out (no public capture of
an ARPA radar was found to keep as a fixture); positions are checked against pyproj's geodesic."""

import math

import pytest
from pyproj import Geod

from asv_autonomy.feeds.arpa import ArpaTracker, parse_latlon, utc_of_day
from asv_autonomy.feeds.nmea import NmeaError, frame, with_checksum

GEOD = Geod(ellps="WGS84")
T0 = 1_765_500_000.0          # 2025-12-12T00:40:00Z
OWN = (55.6761, 12.5683)       # Copenhagen


def ddmm(lat, lon):
    la, lo = abs(lat), abs(lon)
    return (f"{int(la):02d}{(la - int(la)) * 60:07.4f}", "N" if lat >= 0 else "S",
            f"{int(lo):03d}{(lo - int(lo)) * 60:07.4f}", "E" if lon >= 0 else "W")


def gga(lat=OWN[0], lon=OWN[1]):
    a, ns, o, ew = ddmm(lat, lon)
    return frame(with_checksum(f"$GPGGA,004000.00,{a},{ns},{o},{ew},1,08,0.9,5.0,M,40.0,M,,"))


def ttm(num, dist, brg, brg_ref="T", spd=5.2, crs=135.0, crs_ref="T", units="N", status="T", hhmmss="004000.00"):
    return frame(with_checksum(f"$RATTM,{num:02d},{dist},{brg},{brg_ref},{spd},{crs},{crs_ref},0.50,1.20,{units},"
                               f"TGT{num},{status},,{hhmmss},A"))


def tll(num, lat, lon, status="T", hhmmss="004000.00"):
    a, ns, o, ew = ddmm(lat, lon)
    return frame(with_checksum(f"$RATLL,{num:02d},{a},{ns},{o},{ew},TGT{num},{hhmmss},{status},"))


def test_ttm_true_bearing_is_placed_along_the_geodesic():
    a = ArpaTracker("radar1")
    assert a.feed(gga(), T0) is None
    r = a.feed(ttm(7, 1.5, 45.0), T0)
    az, _, d = GEOD.inv(OWN[1], OWN[0], r.lon_deg, r.lat_deg)
    assert d == pytest.approx(1.5 * 1852, abs=0.5) and az == pytest.approx(45.0, abs=0.01)
    assert r.track_id == "radar1-07" and r.name == "TGT7"
    assert r.speed_mps == pytest.approx(5.2 * 1852 / 3600) and r.course_deg == pytest.approx(135.0)
    assert r.stamp_utc_s == T0                                             # its hhmmss is the receipt second


def test_units_relative_bearing_and_relative_motion():
    a = ArpaTracker()
    a.feed(gga(), T0)
    a.feed(frame(with_checksum("$GPHDT,090.0,T")), T0)
    r = a.feed(ttm(1, 2.0, 10.0, brg_ref="R", units="K", spd=36.0), T0)     # 2 km, 10 deg off the bow
    az, _, d = GEOD.inv(OWN[1], OWN[0], r.lon_deg, r.lat_deg)
    assert d == pytest.approx(2000.0, abs=0.5) and az == pytest.approx(100.0, abs=0.01)
    assert r.speed_mps == pytest.approx(10.0)
    # relative motion: OSD gives the own heading 0, course 0, 5 m/s (units K: 18 km/h)
    a.feed(frame(with_checksum("$RAOSD,000.0,A,000.0,B,18.0,B,,,K")), T0)
    r = a.feed(ttm(2, 1.0, 0.0, spd=18.0, crs=180.0, crs_ref="R", units="K"), T0)
    assert r.speed_mps == pytest.approx(0.0, abs=1e-9)                    # closing at our own speed: stopped
    r = a.feed(ttm(3, 1.0, 0.0, spd=18.0, crs=90.0, crs_ref="R", units="K"), T0)
    assert r.speed_mps == pytest.approx(math.hypot(5, 5)) and r.course_deg == pytest.approx(45.0)


def test_without_a_reference_a_ttm_is_not_guessed():
    a = ArpaTracker()
    with pytest.raises(NmeaError) as ei:
        a.feed(ttm(1, 1.0, 10.0), T0)                                      # no own position yet
    assert ei.value.reason == "no_reference"
    a.feed(gga(), T0)
    with pytest.raises(NmeaError) as ei:
        a.feed(ttm(1, 1.0, 10.0, hhmmss="004030.00"), T0 + 30.0)         # the fix is 30 s old
    assert ei.value.reason == "no_reference"
    with pytest.raises(NmeaError) as ei:
        a.feed(ttm(1, 1.0, 10.0, brg_ref="R"), T0)                         # relative bearing, no heading
    assert ei.value.reason == "no_reference"


@pytest.mark.parametrize("status, reason", [("L", "radar_lost"), ("Q", "radar_acquiring"), ("X", "bad_radar")])
def test_target_status(status, reason):
    a = ArpaTracker()
    a.feed(gga(), T0)
    with pytest.raises(NmeaError) as ei:
        a.feed(ttm(1, 1.0, 10.0, status=status), T0)
    assert ei.value.reason == reason


def test_tll_with_ttm_makes_one_report_per_scan():
    lat, lon = 55.69, 12.60
    a2 = ArpaTracker()
    a2.feed(gga(), T0)
    with pytest.raises(NmeaError):
        a2.feed(tll(4, lat, lon), T0)
    assert a2.feed(ttm(4, 1.0, 30.0, spd=10.0, crs=200.0), T0 + 1) is None   # its TLL reports it
    r = a2.feed(tll(4, lat, lon, hhmmss="004001.00"), T0 + 1)
    assert (r.lat_deg, r.lon_deg) == pytest.approx((lat, lon), abs=1e-6)
    assert r.course_deg == 200.0 and r.speed_mps == pytest.approx(10 * 1852 / 3600)


def test_tll_alone_gets_its_velocity_from_the_last_fix():
    a = ArpaTracker()
    lon1, lat1, _ = GEOD.fwd(OWN[1], OWN[0], 60.0, 50.0)                # 50 m in 10 s at 060
    with pytest.raises(NmeaError):
        a.feed(tll(9, *OWN, hhmmss="004000.00"), T0)
    r = a.feed(tll(9, lat1, lon1, hhmmss="004010.00"), T0 + 10)
    assert r.speed_mps == pytest.approx(5.0, abs=0.01) and r.course_deg == pytest.approx(60.0, abs=0.1)


def test_helpers():
    assert parse_latlon("5540.566", "N", "01234.098", "E") == pytest.approx((55.67610, 12.56830), abs=1e-5)
    assert parse_latlon("3352.128", "S", "15112.000", "W") == pytest.approx((-33.8688, -151.2), abs=1e-4)
    with pytest.raises(NmeaError):
        parse_latlon("9960.0", "N", "01234.0", "E")
    assert utc_of_day("235959.00", T0 - 2400 + 5) == pytest.approx(T0 - 2400 - 1)        # just before midnight
    assert utc_of_day("004000.00", T0) == T0 and utc_of_day("ab", T0) is None
