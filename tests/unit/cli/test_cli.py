"""The command line's signal handling: SIGTERM and SIGINT stop a command like Ctrl-C."""

from __future__ import annotations

import os
import signal

import pytest

from asv_autonomy import cli as product_cli
from asv_autonomy_tools import cli


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_a_command_like_ctrl_c_and_the_handlers_are_restored(sig):
    before = signal.getsignal(sig)
    # a shell starts a background job with SIGINT ignored; kill -INT must still stop it
    signal.signal(sig, signal.SIG_IGN)
    try:
        restore = product_cli._stop_like_ctrl_c()
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), sig)
            for _ in range(1000):          # the handler runs between bytecodes of the main thread
                pass
        restore()
        assert signal.getsignal(sig) is signal.SIG_IGN
    finally:
        signal.signal(sig, before)


def test_main_returns_130_when_interrupted(monkeypatch):
    import asv_autonomy_tools.demo as demo

    def main(args):
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(1000):
            pass
        raise AssertionError("SIGTERM did not interrupt the command")

    monkeypatch.setattr(demo, "main", main)
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    assert cli.main(["demo"]) == 130
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before
