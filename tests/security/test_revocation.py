"""Revocation at once: `asv-provision-keys.sh rotate|revoke NAME` + a router reload refuses the old
certificate and cuts its session; the new one is admitted.  And a certificate that was never
pinned (another CA, or none) is refused."""

from __future__ import annotations

import shutil
import time

import pytest
import zenoh

from sec_util import connect_time_s
from pki import client_config, provision

pytestmark = pytest.mark.integration


def test_rotated_certificate_is_refused_and_its_session_cut(router, tmp_path):
    kd = router.keydir
    old = tmp_path / "old"
    old.mkdir()
    for f in ("asv-operator.pem", "asv-operator-key.pem"):       # the lost laptop keeps a copy
        shutil.copy(kd / "tls" / f, old / f)

    def old_conf():
        conf = client_config(kd, "asv-operator", router.guarded)
        conf.insert_json5("transport/link/tls/connect_certificate", f'"{old}/asv-operator.pem"')
        conf.insert_json5("transport/link/tls/connect_private_key", f'"{old}/asv-operator-key.pem"')
        return conf
    stale = zenoh.open(old_conf())         # the laptop, connected before the rotation
    got = []
    try:
        with zenoh.open(client_config(kd, "asv-node", router.direct)) as node:
            node.declare_subscriber("asv/@v1/asv1/goal/set", lambda s: got.append(bytes(s.payload.to_bytes())))
            time.sleep(0.3)
            stale.put("asv/@v1/asv1/goal/set", b"before")
            r = provision(kd, "rotate", "asv-operator")
            assert r.returncode == 0, r.stderr
            router.reload()
        # the old certificate: refused; the rotated one: admitted
        with pytest.raises(zenoh.ZError):
            zenoh.open(old_conf()).close()
        assert connect_time_s(kd, "asv-operator", router.guarded) < 2.0
            # the session opened before the reload is gone (and cannot come back): nothing it sends arrives
        with zenoh.open(client_config(kd, "asv-node", router.direct)) as node:
            node.declare_subscriber("asv/@v1/asv1/goal/set", lambda s: got.append(bytes(s.payload.to_bytes())))
            time.sleep(0.5)
            for _ in range(5):
                stale.put("asv/@v1/asv1/goal/set", b"after")
                time.sleep(0.1)
            time.sleep(0.5)
    finally:
        stale.close()
    assert got == [b"before"], got
    assert (kd / "tls/revoked").glob("asv-operator.*.pem")


def test_certificates_never_pinned_are_refused(router, tmp_path):
    other = tmp_path / "other"
    assert provision(other, "tls", CLIENTS="asv-operator").returncode == 0    # same CN, other keys
    conf = client_config(other, "asv-operator", router.guarded)
    conf.insert_json5("transport/link/tls/root_ca_certificate", f'"{router.keydir}/tls/ca.pem"')
    with pytest.raises(zenoh.ZError):
        zenoh.open(conf).close()
    conf = client_config(router.keydir, "asv-operator", router.guarded)       # no client certificate
    conf.insert_json5("transport/link/tls/enable_mtls", "false")
    with pytest.raises(zenoh.ZError):
        zenoh.open(conf).close()
    assert connect_time_s(router.keydir, "asv-operator", router.guarded) < 2.0


def test_a_reload_with_an_unsafe_config_keeps_the_running_router(router):
    """`systemctl reload` after an edit that would open the router (here: mutual TLS off) is refused;
    the router keeps running with what it had, and says why."""
    text = router.config.read_text()
    router.config.write_text(text.replace("enable_mtls: true", "enable_mtls: false"))
    router.reload(wait=False)
    end = time.monotonic() + 10
    while time.monotonic() < end and "reload refused" not in router.log.read_text():
        time.sleep(0.1)
    assert "reload refused" in router.log.read_text() and "enable_mtls" in router.log.read_text()
    assert router.proc.poll() is None
    assert connect_time_s(router.keydir, "asv-operator", router.guarded) < 2.0
    conf = client_config(router.keydir, "asv-operator", router.guarded)       # still no way in without one
    conf.insert_json5("transport/link/tls/enable_mtls", "false")
    with pytest.raises(zenoh.ZError):
        zenoh.open(conf).close()
