"""The MAVLink mission and command protocols, client side.

Mission upload (https://mavlink.io/en/services/mission.html):
MISSION_COUNT -> (MISSION_REQUEST_INT | MISSION_REQUEST)* -> MISSION_ITEM_INT* -> MISSION_ACK.
We answer the deprecated MISSION_REQUEST too, because ArduPilot sends it even on
MAVLink 2, and always reply with MISSION_ITEM_INT, which ArduPilot accepts.
Timeouts follow the spec's defaults: 1500 ms for the count/ack exchange, 250 ms
per item, 5 retries; each retry re-sends the last message.  Every non-accepted
MISSION_ACK is surfaced by its MAV_MISSION_RESULT name.

ArduPilot uploads are not atomic (items are written as they arrive), so
:meth:`MissionClient.upload_verified` reads the mission back and compares it.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Sequence

from asv_autonomy.mavlink.dialect import command_result_name, mavlink2, mission_result_name
from asv_autonomy.mavlink.link import LinkDown, MavlinkLink
from asv_autonomy.mavlink.mission import MissionItem, missions_match

log = logging.getLogger(__name__)


class MissionError(RuntimeError):
    """A mission transfer failed; ``code`` is a MAV_MISSION_RESULT name or one of
    ``timeout``, ``link_down``, ``readback_mismatch``, ``no_autopilot``, ``aborted``."""

    def __init__(self, code: str, message: str):
        super().__init__(f"{code}: {message}")
        self.code = code


class CommandError(RuntimeError):
    def __init__(self, command: int, result: str, message: str = ""):
        super().__init__(f"command {command} -> {result} {message}".strip())
        self.command = command
        self.result = result


@dataclass
class TransferReport:
    items: int
    duration_s: float
    retries: int = 0
    requests_int: int = 0
    requests_deprecated: int = 0
    attempts: int = 1
    readback_s: float | None = None
    notes: list[str] = field(default_factory=list)


def _to_wire(link: MavlinkLink, it: MissionItem, ts: int, tc: int):
    return link.mav.mission_item_int_encode(ts, tc, it.seq, it.frame, it.command, it.current, it.autocontinue,
                                            float(it.param1), float(it.param2), float(it.param3), float(it.param4),
                                            int(it.x), int(it.y), float(it.z), it.mission_type)


def _from_wire(m) -> MissionItem:
    if m.get_type() == "MISSION_ITEM":    # float lat/lon
        x, y = int(round(m.x * 1e7)), int(round(m.y * 1e7))
    else:
        x, y = int(m.x), int(m.y)
    return MissionItem(seq=int(m.seq), command=int(m.command), frame=int(m.frame), param1=float(m.param1),
                       param2=float(m.param2), param3=float(m.param3), param4=float(m.param4), x=x, y=y,
                       z=float(m.z), current=int(m.current), autocontinue=int(m.autocontinue),
                       mission_type=int(getattr(m, "mission_type", 0)))


class MissionClient:
    def __init__(self, link: MavlinkLink, *, timeout_s: float = 1.5, item_timeout_s: float = 0.25,
                 retries: int = 5, command_timeout_s: float = 1.0, command_retries: int = 3):
        self.link = link
        self.timeout_s = timeout_s
        self.item_timeout_s = item_timeout_s
        self.retries = retries
        self.command_timeout_s = command_timeout_s
        self.command_retries = command_retries

    def _from_target(self, m) -> bool:
        ts, tc = self.link.targets()
        return m.get_srcSystem() == ts and m.get_srcComponent() == tc

    def _for_us(self, m) -> bool:
        tsys = getattr(m, "target_system", 0)
        tcomp = getattr(m, "target_component", 0)
        return tsys in (0, self.link.source_system) and tcomp in (0, self.link.source_component)

    # ------------------------------------------------------------------ upload
    def upload(self, items: Sequence[MissionItem], mission_type: int = 0) -> TransferReport:
        if not items:
            raise ValueError("a mission needs at least item 0 (home)")
        if any(it.seq != i for i, it in enumerate(items)):
            raise ValueError("mission items must be numbered 0..N-1 in order")
        ts, tc = self.link.targets()
        t0 = time.perf_counter()
        rep = TransferReport(items=len(items), duration_s=0.0)
        types = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
        with self.link.inbox(types) as inbox:
            last_sent = self.link.mav.mission_count_encode(ts, tc, len(items), mission_type)
            self.link.send(last_sent)
            timeout = self.timeout_s
            tries = 0
            highest = -1
            while True:
                m = inbox.get(timeout)
                if m is None:
                    tries += 1
                    rep.retries += 1
                    if tries > self.retries:
                        raise MissionError("timeout", f"no reply after {self.retries} retries "
                                           f"(last item requested {highest} of {len(items)})")
                    log.debug("mission upload: timeout, re-sending (%d/%d)", tries, self.retries)
                    self.link.send(last_sent)
                    continue
                if not self._from_target(m) or not self._for_us(m):
                    continue
                if getattr(m, "mission_type", 0) != mission_type:
                    continue
                if m.get_type() == "MISSION_ACK":
                    if m.type == mavlink2.MAV_MISSION_ACCEPTED and highest == len(items) - 1:
                        break
                    if m.type == mavlink2.MAV_MISSION_ACCEPTED:
                        # An ACK before all items were requested is a protocol error on the other side.
                        raise MissionError("MAV_MISSION_ERROR", f"accepted after only {highest + 1}/{len(items)} items")
                    raise MissionError(mission_result_name(m.type), f"autopilot rejected the upload at item {highest + 1}")
                seq = int(m.seq)
                if not 0 <= seq < len(items):
                    raise MissionError("MAV_MISSION_INVALID_SEQUENCE", f"autopilot requested item {seq} of {len(items)}")
                if m.get_type() == "MISSION_REQUEST":
                    rep.requests_deprecated += 1
                else:
                    rep.requests_int += 1
                last_sent = _to_wire(self.link, items[seq], ts, tc)
                self.link.send(last_sent)
                highest = max(highest, seq)
                tries = 0
                timeout = self.item_timeout_s if seq < len(items) - 1 else self.timeout_s
        rep.duration_s = time.perf_counter() - t0
        return rep

    # ------------------------------------------------------------------ download
    def download(self, mission_type: int = 0) -> list[MissionItem]:
        ts, tc = self.link.targets()
        with self.link.inbox(("MISSION_COUNT",)) as inbox:
            req = self.link.mav.mission_request_list_encode(ts, tc, mission_type)
            count = None
            for _ in range(self.retries + 1):
                self.link.send(req)
                end = time.monotonic() + self.timeout_s
                while count is None and time.monotonic() < end:
                    m = inbox.get(end - time.monotonic())
                    if m is not None and self._from_target(m) and self._for_us(m) \
                            and getattr(m, "mission_type", 0) == mission_type:
                        count = int(m.count)
                if count is not None:
                    break
            if count is None:
                raise MissionError("timeout", "no MISSION_COUNT in reply to MISSION_REQUEST_LIST")
        out: list[MissionItem] = []
        with self.link.inbox(("MISSION_ITEM_INT", "MISSION_ITEM")) as inbox:
            for seq in range(count):
                req = self.link.mav.mission_request_int_encode(ts, tc, seq, mission_type)
                got = None
                for _ in range(self.retries + 1):
                    self.link.send(req)
                    end = time.monotonic() + self.item_timeout_s * 2
                    while got is None and time.monotonic() < end:
                        m = inbox.get(end - time.monotonic())
                        if m is not None and self._from_target(m) and int(m.seq) == seq:
                            got = m
                    if got is not None:
                        break
                if got is None:
                    raise MissionError("timeout", f"item {seq} of {count} not received")
                out.append(_from_wire(got))
        self.link.send(self.link.mav.mission_ack_encode(ts, tc, mavlink2.MAV_MISSION_ACCEPTED, mission_type))
        return out

    def upload_verified(self, items: Sequence[MissionItem], *, attempts: int = 3, mission_type: int = 0,
                        link_wait_s: float = 10.0, should_abort=None) -> TransferReport:
        """Upload, read back, compare; retry the whole transfer on a mismatch or a
        transient failure (timeout, link drop) up to ``attempts`` times.  Errors
        the autopilot reports by name (e.g. MAV_MISSION_NO_SPACE) are not retried.
        ``should_abort()`` is polled between attempts and while waiting for the
        link, so a safety command never waits behind a long retry loop."""
        last_exc: Exception | None = None
        t0 = time.perf_counter()
        abort = should_abort or (lambda: False)
        for attempt in range(1, attempts + 1):
            end = time.monotonic() + link_wait_s
            while not self.link.wait_autopilot(0.1) and time.monotonic() < end and not abort():
                pass
            if abort():
                raise MissionError("aborted", "upload abandoned on request")
            if not (self.link.autopilot_alive and self.link.connected):
                last_exc = MissionError("no_autopilot", f"no autopilot heartbeat on {self.link.url}")
                continue
            try:
                rep = self.upload(items, mission_type)
                t1 = time.perf_counter()
                back = self.download(mission_type)
                diff = missions_match(items, back)
                if diff is None:
                    rep.readback_s = time.perf_counter() - t1
                    rep.attempts = attempt
                    rep.duration_s = time.perf_counter() - t0
                    return rep
                last_exc = MissionError("readback_mismatch", diff)
                log.warning("mission read-back differs (%s), re-uploading (attempt %d/%d)", diff, attempt, attempts)
            except LinkDown as exc:
                last_exc = MissionError("link_down", str(exc))
                log.warning("link dropped during mission transfer (attempt %d/%d)", attempt, attempts)
            except MissionError as exc:
                last_exc = exc
                if exc.code not in ("timeout",):
                    raise
                log.warning("mission transfer timed out (attempt %d/%d)", attempt, attempts)
        assert last_exc is not None
        raise last_exc

    def clear(self, mission_type: int = 0) -> str:
        ts, tc = self.link.targets()
        with self.link.inbox(("MISSION_ACK",)) as inbox:
            self.link.send(self.link.mav.mission_clear_all_encode(ts, tc, mission_type))
            end = time.monotonic() + self.timeout_s
            while time.monotonic() < end:
                m = inbox.get(end - time.monotonic())
                if m is not None and self._from_target(m) and self._for_us(m):
                    return mission_result_name(m.type)
        raise MissionError("timeout", "no MISSION_ACK to MISSION_CLEAR_ALL")

    # ------------------------------------------------------------------ commands
    def command(self, command: int, *params: float, timeout_s: float | None = None, retries: int | None = None) -> str:
        """COMMAND_LONG with retries (confirmation counts up); returns the MAV_RESULT name."""
        ts, tc = self.link.targets()
        p = list(params) + [0.0] * (7 - len(params))
        timeout_s = self.command_timeout_s if timeout_s is None else timeout_s
        retries = self.command_retries if retries is None else retries
        with self.link.inbox(("COMMAND_ACK",)) as inbox:
            for confirmation in range(retries + 1):
                self.link.send(self.link.mav.command_long_encode(ts, tc, command, confirmation, *p[:7]))
                end = time.monotonic() + timeout_s
                while time.monotonic() < end:
                    m = inbox.get(end - time.monotonic())
                    if m is None or m.command != command or not self._from_target(m):
                        continue
                    if m.result == mavlink2.MAV_RESULT_IN_PROGRESS:
                        end = time.monotonic() + timeout_s
                        continue
                    return command_result_name(m.result)
        raise CommandError(command, "timeout", f"no COMMAND_ACK after {retries} retries")

    def set_mode(self, custom_mode: int) -> str:
        return self.command(mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, float(custom_mode))

    def arm(self, arm: bool = True) -> str:
        return self.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    def set_current(self, seq: int) -> str:
        """Make ``seq`` the active mission item (MAV_CMD_DO_SET_MISSION_CURRENT)."""
        return self.command(mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT, float(seq))

    def request_message(self, msg_id: int) -> str:
        return self.command(mavlink2.MAV_CMD_REQUEST_MESSAGE, float(msg_id))

    def read_home(self, timeout_s: float = 2.0) -> tuple[float, float] | None:
        """(lat_deg, lon_deg) from HOME_POSITION, requesting it; None if the autopilot has none yet."""
        with self.link.inbox(("HOME_POSITION",)) as inbox:
            try:
                # One short try: this runs on the commander's worker, ahead of safety commands.
                self.command(mavlink2.MAV_CMD_REQUEST_MESSAGE, float(mavlink2.MAVLINK_MSG_ID_HOME_POSITION),
                             timeout_s=min(timeout_s, 1.0), retries=0)
            except CommandError:
                pass
            m = inbox.get(timeout_s)
            while m is not None and not self._from_target(m):
                m = inbox.get(timeout_s)
        if m is None:
            m = self.link.last.get("HOME_POSITION")
        if m is None:
            return None
        return m.latitude * 1e-7, m.longitude * 1e-7
