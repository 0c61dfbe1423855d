"""`asv-autonomy bridge nmea`: the core's accounting, the sources (UDP, TCP with reconnect, a
serial line on a pty, a capture file) and the Zenoh side, all on 127.0.0.1."""

import json
import os
import socket
import threading
import time

import pytest

from asv_autonomy.feeds import bridge as br
from asv_autonomy.feeds.nmea import with_checksum
from asv_autonomy.interfaces import keys, wire
from asv_autonomy.interfaces.zenoh_util import free_port, loopback_config, open_session
from repo_paths import FIXTURES

FIX = FIXTURES / "ais"


def balanced(st) -> bool:
    return st["lines"] == st["ais_forwarded"] + st["radar_lines"] + sum(st["rejected"].values()) \
        + sum(st["ignored"].values())


def test_core_accounts_for_every_line_and_batches_ais():
    batches, reports = [], []
    b = br.NmeaBridge(batches.append, reports.append, clock=lambda: 1_249_156_147.0, batch_lines=10)
    raw = (FIX / "gpsd_ait250.log").read_bytes().splitlines() + (FIX / "pyais_mixed.txt").read_bytes().splitlines()
    for ln in raw + [b"\xff\xfe", b""]:
        b.handle_line(ln)
    b.flush()
    st = b.snapshot()
    assert st["lines"] == len(raw) + 2 and balanced(st)
    assert st["ais_forwarded"] == sum(x.count(b"\n") + 1 for x in batches)
    assert all(len(x.split(b"\n")) <= 10 for x in batches)
    assert st["rejected"]["not_ascii"] == 1 and st["ignored"]["blank"] >= 1 and st["radar_lines"] >= 30  # $GPRMC
    assert reports == []


def test_radar_lines_become_reports():
    reports = []
    b = br.NmeaBridge(lambda x: None, reports.append, clock=lambda: 1_765_500_000.0, radar_prefix="r1")
    for s in ("$GPGGA,004000.00,5540.5660,N,01234.0980,E,1,08,0.9,5.0,M,40.0,M,,",
              "$RATTM,07,1.50,045.0,T,5.2,135.0,T,0.50,1.20,N,TGT7,T,,004000.00,A",
              "$RATTM,08,1.50,045.0,T,5.2,135.0,T,0.50,1.20,N,TGT8,L,,004000.00,A"):
        b.handle_line(with_checksum(s).encode())
    st = b.snapshot()
    assert [r.track_id for r in reports] == ["r1-07"] and st["radar_reports"] == 1
    assert st["ignored"] == {"radar_lost": 1} and balanced(st)


@pytest.mark.parametrize("url, kind", [
    ("udp://0.0.0.0:10110", "udp"), ("tcp://192.168.1.20:2000", "tcp"),
    ("serial:///dev/ttyUSB0?baud=38400", "serial"), ("file://cap.nmea?rate=500", "file"),
    ("file:///tmp/cap.nmea", "file")])
def test_source_urls(url, kind):
    s = br.parse_source(url)
    assert s.kind == kind
    if kind == "file" and "rate" in url:
        assert s.timing == "rate" and s.rate == 500 and s.path == "cap.nmea"
    if kind == "serial":
        assert s.path == "/dev/ttyUSB0" and s.baud == 38400


@pytest.mark.parametrize("url", ["udp://:10110", "http://x:1", "file://x?timing=rate", "serial://", "tcp://h:notaport",
                                 "file://x?speed=0"])
def test_bad_source_urls_say_why(url):
    with pytest.raises(br.SourceError):
        br.parse_source(url)


def test_line_splitter_across_chunks_and_bounded():
    sp = br.LineSplitter(max_line=20)
    assert sp.feed(b"!AIV") == [] and sp.feed(b"DM,1\r\n$GP") == [b"!AIVDM,1"]
    assert sp.feed(b"RMC\n") == [b"$GPRMC"]
    out = sp.feed(b"x" * 100)
    assert len(out) == 1 and len(out[0]) == 21 and sp.flush() == []


def test_tag_time():
    assert br.tag_time(b"\\s:r1,c:1241544035*4A\\!AIVDM") == 1241544035.0
    assert br.tag_time(b"\\c:1241544035123*00\\!AIVDM") == pytest.approx(1241544035.123)
    assert br.tag_time(b"!AIVDM,1,1") is None and br.tag_time(b"\\c:x*00\\!AI") is None


# --------------------------------------------------------------------------- end to end
AIS = [ln for ln in (FIX / "gpsd_fid55_head.log").read_text().splitlines() if ln.startswith("!")]


class _Tcp:
    """A receiver's TCP port that serves a few lines, hangs up, then serves more."""

    def __init__(self, chunks):
        self.srv = socket.create_server(("127.0.0.1", 0))
        self.port = self.srv.getsockname()[1]
        self.chunks = chunks
        self.t = threading.Thread(target=self._serve, daemon=True)
        self.t.start()

    def _serve(self):
        self.srv.settimeout(10)
        for chunk in self.chunks:
            try:
                c, _ = self.srv.accept()
            except OSError:
                return
            with c:
                for i in range(0, len(chunk), 7):          # dribble: lines split over reads
                    c.sendall(chunk[i:i + 7])
                time.sleep(0.2)

    def close(self):
        self.srv.close()


@pytest.mark.integration
def test_bridge_end_to_end_udp_tcp_serial_file(tmp_path):
    zport = free_port()
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    uport = udp.getsockname()[1]
    udp.close()
    tcp = _Tcp([("\r\n".join(AIS[:20]) + "\r\n").encode(), ("\n".join(AIS[20:40]) + "\n").encode()])
    master, slave = os.openpty()
    cap = tmp_path / "cap.nmea"
    cap.write_text("\n".join(AIS[40:100]) + "\n")
    got = {"ais": [], "radar": [], "status": []}
    lock = threading.Lock()

    def on(kind):
        def cb(s):
            with lock:
                got[kind].append(s.payload.to_bytes())
        return cb

    stop = threading.Event()
    cfg = br.BridgeConfig("testboat", "t1", (f"udp://127.0.0.1:{uport}", f"tcp://127.0.0.1:{tcp.port}",
                                              f"serial://{os.ttyname(slave)}?baud=38400", f"file://{cap}?rate=2000"),
                          None, (f"tcp/127.0.0.1:{zport}",))
    with open_session(loopback_config("router", listen=[f"tcp/127.0.0.1:{zport}"])) as router:
        subs = [router.declare_subscriber(keys.ais_nmea("testboat"), on("ais")),
                router.declare_subscriber(keys.radar_tracks_all("testboat"), on("radar")),
                router.declare_subscriber(keys.feed_status("testboat", "t1"), on("status"))]
        final = {}
        th = threading.Thread(target=lambda: final.update(br.run(cfg, stop)), daemon=True)
        th.start()
        try:
            deadline = time.time() + 20
            sent_udp = False
            while time.time() < deadline:
                with lock:
                    st = json.loads(got["status"][-1]) if got["status"] else None
                if st and not sent_udp and all(s["connected"] or s["url"].startswith(("file", "tcp")) for s in st["sources"]):
                    u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    u.sendto(("\n".join(AIS[100:110])).encode(), ("127.0.0.1", uport))
                    u.sendto(b"\n".join(with_checksum(s).encode() for s in (
                        "$GPGGA,004000.00,5540.5660,N,01234.0980,E,1,08,0.9,5.0,M,40.0,M,,",
                        "$RATTM,07,1.50,045.0,T,5.2,135.0,T,0.50,1.20,N,TGT7,T,,,A")), ("127.0.0.1", uport))
                    u.sendto(b"garbage\n\xff\n", ("127.0.0.1", uport))
                    u.close()
                    os.write(master, ("\r\n".join(AIS[110:120]) + "\r\n").encode())
                    sent_udp = True
                if st and st["ais_forwarded"] >= 120 and st["radar_reports"] >= 1 and \
                        st["sources"][1]["reconnects"] >= 1:
                    break
                time.sleep(0.1)
        finally:
            stop.set()
            th.join(10)
            tcp.close()
            os.close(master)
            os.close(slave)
            for s in subs:
                s.undeclare()
    assert not th.is_alive()
    with lock:
        lines = [ln for b in got["ais"] for ln in b.decode().split("\n")]
        radar = [wire.decode_radar_track(b) for b in got["radar"]]
        last = wire.decode_feed_status(got["status"][-1])
    assert sorted(lines) == sorted(AIS[:120])                   # every AIS line once, from all four sources
    assert radar and radar[0].track_id == "t1-07" and radar[0].vessel_id == "testboat"
    tcp_src = last.sources[1]
    assert tcp_src["reconnects"] >= 1 and "closed by the server" in (tcp_src["last_error"] or "")
    assert last.rejected.get("malformed") == 1 and last.rejected.get("not_ascii") == 1
    st = final
    assert st["lines"] == st["ais_forwarded"] + st["radar_lines"] + sum(st["rejected"].values()) \
        + sum(st["ignored"].values())
