"""Start and stop ArduPilot Rover SITL (boat frame) for a scene: the real autopilot in the loop.

Where SITL is found (:func:`find_sitl`): an explicit path, then ``$ASV_ARDUPILOT_SITL``, then
``../shared/sitl/start-sitl.sh`` beside the checkout.  The path is either an ``ardurover``
binary (run with ``--model motorboat``, the scene's home and our parameter file, plus
``rover.parm`` / ``motorboat.parm`` when they lie beside it) or a start script that takes
``start-sitl.sh``'s options (``--home --instance --speedup --params --wipe --workdir``).

Ports of instance I (all on 127.0.0.1): SERIAL0 ``5760 + 10 I`` (trusted: ArduPilot accepts
unsigned frames there even with signing set up), SERIAL1 ``+2`` and SERIAL2 ``+3`` (signing
enforced once set up).  One client per port.  SITL's clock starts when a client connects to
SERIAL0, and the EKF uses GPS about 40 simulated seconds later; arming and GUIDED/AUTO are
refused before that.
"""

from __future__ import annotations

import logging
import math
import os
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

log = logging.getLogger(__name__)

BASE_PORT = 5760
MAX_INSTANCE = 40


class SitlError(RuntimeError):
    """SITL could not be found or started."""


def default_sitl_candidates() -> list[Path]:
    """Where SITL is looked for when no path is given (in this order)."""
    out = []
    env = os.environ.get("ASV_ARDUPILOT_SITL")
    if env:
        out.append(Path(env).expanduser())
    repo = Path(__file__).resolve().parents[1]
    out.append(repo.parent / "shared" / "sitl" / "start-sitl.sh")
    out.append(Path.cwd().parent / "shared" / "sitl" / "start-sitl.sh")
    return out


def find_sitl(path: str | os.PathLike | None = None) -> Path | None:
    """The SITL binary or start script to use, or None when there is none (see the module docstring).
    An explicit ``path`` that does not exist is an error, not a fallback."""
    if path:
        p = Path(path).expanduser()
        if not p.exists():
            raise SitlError(f"{p}: no such ArduPilot SITL binary or start script")
        if not os.access(p, os.X_OK):
            raise SitlError(f"{p}: not executable")
        return p.resolve()
    for p in default_sitl_candidates():
        if p.exists() and os.access(p, os.X_OK):
            return p.resolve()
    return None


def sitl_skip_reason() -> str | None:
    """None when SITL is available; else why tests that need it are skipped."""
    try:
        if find_sitl() is not None:
            return None
    except SitlError as exc:
        return str(exc)
    where = ", ".join(str(p) for p in default_sitl_candidates())
    return f"ArduPilot SITL not found (set $ASV_ARDUPILOT_SITL to an ardurover binary or start script; looked at {where})"


def _is_script(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(2) == b"#!"
    except OSError:
        return False


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instance(start: int = 0) -> int:
    """The lowest instance number from ``start`` whose three ports are free."""
    for i in range(start, MAX_INSTANCE):
        if all(_port_free(BASE_PORT + 10 * i + k) for k in (0, 2, 3)):
            return i
    raise SitlError(f"no free SITL instance in {start}..{MAX_INSTANCE - 1} (ports {BASE_PORT}+10*I busy)")


def scene_parameters(scenario, *, wp_radius_m: float | None = None) -> dict[str, float]:
    """ArduPilot parameters a scene needs: WP_SPEED above anything a plan commands (the follower
    may catch up a little above the plan's top speed; GUIDED speeds are capped at WP_SPEED), and
    WP_RADIUS well inside the goal radius (in AUTO the boat may stop on its edge otherwise)."""
    lim = scenario.limits
    top = max(lim.max_speed_mps, 1.25 * lim.cruise_speed_mps)
    radius = wp_radius_m if wp_radius_m is not None else min(3.0, 0.5 * scenario.goal.radius_m)
    return {"WP_SPEED": round(top, 2), "WP_RADIUS": round(max(0.5, radius), 2)}


@dataclass
class SitlProcess:
    """A running SITL instance (stop it with :meth:`stop`, or use it as a context manager)."""

    proc: subprocess.Popen
    instance: int
    workdir: Path
    log_path: Path
    _tmp: tempfile.TemporaryDirectory | None = field(default=None, repr=False)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def port(self, serial: int) -> int:
        return BASE_PORT + 10 * self.instance + {0: 0, 1: 2, 2: 3}[serial]

    def url(self, serial: int) -> str:
        return f"tcp:127.0.0.1:{self.port(serial)}"

    def alive(self) -> bool:
        return self.proc.poll() is None

    def log_tail(self, chars: int = 1500) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-chars:]
        except OSError:
            return ""

    def stop(self, timeout_s: float = 10.0) -> None:
        """SIGTERM, then SIGKILL; the process always ends (by its own PID, nothing else)."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> "SitlProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def start_sitl(sitl: Path, *, home: tuple[float, float, float, float], instance: int | None = None,
               speedup: float = 1.0, parameters: dict[str, float] | None = None, workdir: Path | None = None,
               log_path: Path | None = None, wipe: bool = True, listen_timeout_s: float = 30.0) -> SitlProcess:
    """Start SITL at ``home`` (lat, lon, alt, heading) and return once SERIAL0 listens.  The
    simulated clock starts with the first client on SERIAL0 (:meth:`SitlProcess.url`)."""
    if not speedup > 0:
        raise SitlError(f"SITL speed-up must be > 0, got {speedup!r}")
    if not all(math.isfinite(x) for x in home):
        raise SitlError(f"SITL home must be finite, got {home!r}")
    inst = free_instance() if instance is None else int(instance)
    tmp = None
    if workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="asv-sitl-")
        workdir = Path(tmp.name)
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    params_file = workdir / "asv-scene.parm"
    params_file.write_text("".join(f"{k} {v:g}\n" for k, v in (parameters or {}).items()))
    home_arg = ",".join(f"{x:.7f}" if i < 2 else f"{x:g}" for i, x in enumerate(home))
    if _is_script(sitl):
        cmd = [str(sitl), "--home", home_arg, "--instance", str(inst), "--speedup", f"{speedup:g}",
               "--params", str(params_file), "--workdir", str(workdir)] + (["--wipe"] if wipe else [])
    else:
        defaults = [p for p in (sitl.parent / "rover.parm", sitl.parent / "motorboat.parm") if p.exists()]
        defaults.append(params_file)
        cmd = [str(sitl), "--model", "motorboat", "--home", home_arg, f"-I{inst}", "--speedup", f"{speedup:g}",
               "--defaults", ",".join(str(p) for p in defaults)] + (["--wipe"] if wipe else [])
    log_path = Path(log_path) if log_path is not None else workdir / "sitl.log"
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "w") as out:
        try:
            proc = subprocess.Popen(cmd, cwd=workdir, stdout=out, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True)
        except OSError as exc:
            if tmp is not None:
                tmp.cleanup()
            raise SitlError(f"cannot start {sitl}: {exc}") from None
    sp = SitlProcess(proc, inst, workdir, log_path, tmp)
    end = time.monotonic() + listen_timeout_s
    while _port_free(sp.port(0)):
        if proc.poll() is not None or time.monotonic() > end:
            tail = sp.log_tail()
            sp.stop()
            raise SitlError(f"SITL ({' '.join(cmd[:1])}) did not listen on {sp.url(0)}"
                            + (f"; it said:\n{tail}" if tail else ""))
        time.sleep(0.05)
    log.info("SITL instance %d (pid %d) at %s, speed-up %g, log %s", inst, proc.pid, home_arg, speedup, log_path)
    return sp
