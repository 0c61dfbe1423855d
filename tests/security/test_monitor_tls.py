"""The web monitor against a node behind the deploy/ router over mutual TLS, through the accept
guard, with deploy/etc/asv-autonomy/zenoh-client-monitor.json5 (the read-only shore monitor):
it shows the vessel, serves its page's event stream compressed, and may not command."""

from __future__ import annotations

import http.client
import json
import time
import zlib

import pytest

from asv_autonomy.interfaces import keys, wire
from node_fakes import DATUM, wait_until
from pki import client_config, station_config

pytestmark = pytest.mark.integration
VID = "asv1"


def test_a_shore_monitor_over_tls_shows_the_vessel_and_streams_its_page(router, tmp_path):
    import zenoh
    from asv_autonomy.monitor import start_monitor
    kd = router.keydir
    station = station_config(kd, tmp_path, router.guard, "zenoh-client-monitor.json5")
    with zenoh.open(client_config(kd, "asv-node", router.direct)) as node, \
            zenoh.open(client_config(kd, "asv-telemetry", router.direct)) as telemetry:
        token = node.liveliness().declare_token(keys.alive(VID, "node"))
        with start_monitor(zenoh.Config.from_file(str(station)), [VID]) as mon:
            def publish():
                now = time.time()
                lat, lon = DATUM.to_wgs84(10.0, 20.0)
                telemetry.put(keys.ownship_state(VID), wire.encode(wire.OwnShipStateMsg(VID, now, lat, lon, 45.0, 1.5)))
                node.put(keys.status(VID), wire.encode(wire.StatusMsg(
                    VID, now, "tracking", False, "plan served", 5.0, None, None, None, {}, {}, {},
                    {"runs": 0, "failures": 0, "discarded": 0, "last_time_s": None, "mean_time_s": None,
                     "max_time_s": None, "last_error": None}, {"ais": 0, "radar": 0, "fused": 0},
                    {"link": "up", "mode": "GUIDED"})))
                v = mon.state.snapshot()["live"]["vessels"].get(VID)
                return v if v and v["online"] and v["status"] and v["ownship"] else None

            wait_until(publish, 10.0, "the vessel through the router")
            v = mon.state.snapshot()["live"]["vessels"][VID]
            assert v["ownship"]["speed_mps"] == 1.5 and v["status"]["state"] == "tracking"
            # the page's stream, as a browser asks for it
            conn = http.client.HTTPConnection("127.0.0.1", mon.port, timeout=10)
            conn.request("GET", "/events?link=radio", headers={"Accept-Encoding": "gzip"})
            resp = conn.getresponse()
            assert resp.getheader("Content-Encoding") == "gzip"
            z, buf, live = zlib.decompressobj(16 + zlib.MAX_WBITS), b"", None
            end = time.monotonic() + 10
            while live is None and time.monotonic() < end:
                buf += z.decompress(resp.fp.read1(65536))
                for ev in buf.split(b"\n\n")[:-1]:
                    if ev.startswith(b"event: live\n"):
                        live = json.loads(ev.split(b"data: ", 1)[1])
            conn.close()
            assert live and live["vessels"][VID]["online"] and live["vessels"][VID]["ownship"]
            # read-only: no command endpoint (and the router lets CN asv-monitor send no request)
            conn = http.client.HTTPConnection("127.0.0.1", mon.port, timeout=10)
            conn.request("GET", "/api/session", headers={"Host": f"127.0.0.1:{mon.port}"})
            assert json.loads(conn.getresponse().read()) == {"commands": False}
            conn.close()
        token.undeclare()
