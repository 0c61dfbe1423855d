"""Run `asv-autonomy sim` as a child process: start it, wait for its ready file, stop it.

Shared by the demo and the benchmarks so every caller starts and ends the simulator the
same way (and never leaves one running).
"""

from __future__ import annotations

import logging
import signal
import subprocess
import sys
import time
from pathlib import Path

log = logging.getLogger(__name__)


def start_sim_process(sim_args: list[str], ready_file: Path, log_file: Path | None = None,
                      timeout_s: float = 60.0) -> subprocess.Popen:
    """``python -m asv_autonomy sim <sim_args> --ready-file READY``; returns once READY exists.
    On failure the process is stopped and RuntimeError carries the tail of its log."""
    cmd = [sys.executable, "-m", "asv_autonomy_tools", "sim", *sim_args, "--ready-file", str(ready_file)]
    err = open(log_file, "w") if log_file is not None else subprocess.DEVNULL
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
    finally:
        if log_file is not None:
            err.close()          # the child holds its own copy of the descriptor
    end = time.monotonic() + timeout_s
    while not Path(ready_file).exists():
        if proc.poll() is not None or time.monotonic() > end:
            stop_process(proc)
            tail = Path(log_file).read_text()[-1500:] if log_file is not None and Path(log_file).exists() else ""
            where = f"; see {log_file}" if log_file is not None else ""
            raise RuntimeError(f"simulator did not start{where}" + (f":\n{tail}" if tail else ""))
        time.sleep(0.05)
    return proc


def stop_process(proc: subprocess.Popen, timeout_s: float = 15.0) -> None:
    """SIGTERM, wait, then SIGKILL: the child always ends.  A child that does not end on SIGTERM
    is first sent SIGUSR1: the simulator then writes every thread's stack to its log (what it hung
    on), and the kill is logged - a killed simulator writes no ground-truth report."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            log.warning("process %d did not end %g s after SIGTERM: asking for its stacks, then killing it",
                        proc.pid, timeout_s)
            try:
                proc.send_signal(signal.SIGUSR1)
                proc.wait(1.0)
            except (subprocess.TimeoutExpired, OSError):
                pass
            if proc.poll() is None:
                proc.kill()
                proc.wait(5)
