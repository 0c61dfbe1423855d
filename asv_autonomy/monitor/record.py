"""Record Zenoh samples to a file and play them back (into the monitor or onto Zenoh).

File format (JSON lines, gzip if the name ends in ``.gz``)::

    {"format": "asv-autonomy-recording", "version": 1, "started_utc_s": 1765500000.0}
    {"t": 0.012, "utc": 1765500000.012, "ch": "data", "key": "asv/@v1/asv1/status",
     "kind": "put", "enc": "application/json;asv.status/v1", "text": "{...}"}
    {"t": 0.020, "utc": ..., "ch": "alive", "key": "asv/@v1/asv1/alive/node", "kind": "put"}

``t`` is seconds since the start of the recording (monotonic clock), ``utc`` the
wall time the sample arrived.  Payloads are stored as ``text`` when they are
UTF-8 (all v1 messages are), else as ``b64``.  Samples are queued and written by
a thread, so recording never slows the subscriber; if the queue overflows,
samples are dropped and counted (``Recorder.dropped``).

A recording made by ``asv-autonomy demo --record`` also has in its header the scenario,
``vessel_id``, ``speedup``, ``alpha``, ``seed`` and ``clock_epoch_utc_s`` (the simulated
clock's epoch: a message stamped ``u`` is ``u - epoch`` simulated seconds into the run),
which ``plan RUN --at T`` and ``plot RUN --sim-at T`` use.
"""

from __future__ import annotations

import base64
import gzip
import io
import json
import logging
import queue
import threading
import time
from pathlib import Path
from typing import IO, Iterator

log = logging.getLogger(__name__)

FORMAT = "asv-autonomy-recording"
VERSION = 1


class RecordingError(ValueError):
    """A recording file is unreadable or not a recording."""


def _open(path: Path, mode: str) -> IO[str]:
    if path.suffix == ".gz":
        return io.TextIOWrapper(gzip.open(path, mode + "b"), encoding="utf-8")
    return open(path, mode, encoding="utf-8")


class Recorder:
    """Append samples to a recording.  ``tap`` matches the monitor ingest's tap signature."""

    def __init__(self, path: str | Path, *, max_queue: int = 20000, clock=time.monotonic, wall=time.time,
                 meta: dict | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._clock, self._wall = clock, wall
        self._t0 = clock()
        self._q: queue.Queue = queue.Queue(maxsize=max_queue)
        self.written = 0
        self.dropped = 0
        self._file = _open(self.path, "w")
        # meta (e.g. {"scenario": "harbour"}) goes into the header: a replay or a plot can find
        # the chart without being told
        header = {**(meta or {}), "format": FORMAT, "version": VERSION, "started_utc_s": wall()}
        self._file.write(json.dumps(header) + "\n")
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="monitor-recorder", daemon=True)
        self._thread.start()

    def tap(self, channel: str, key: str, kind: str, payload: bytes | None, encoding: str | None) -> None:
        rec = {"t": round(self._clock() - self._t0, 6), "utc": round(self._wall(), 6), "ch": channel,
               "key": key, "kind": kind}
        if encoding is not None:
            rec["enc"] = encoding
        if payload is not None:
            try:
                rec["text"] = bytes(payload).decode("utf-8")
            except UnicodeDecodeError:
                rec["b64"] = base64.b64encode(bytes(payload)).decode("ascii")
        try:
            self._q.put_nowait(rec)
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        while True:
            rec = self._q.get()
            if rec is None:
                break
            self._file.write(json.dumps(rec, separators=(",", ":")) + "\n")
            self.written += 1
            if self._q.empty():
                self._file.flush()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._q.put(None)
        self._thread.join(timeout=5.0)
        self._file.close()
        if self.dropped:
            log.warning("recorder dropped %d samples (queue full)", self.dropped)


class _NullSink:
    def ingest(self, *a, **k):
        pass

    def liveliness(self, *a, **k):
        pass


class RecorderHandle:
    def __init__(self, recorder: Recorder, ingest, session, own_session: bool):
        self.recorder, self._ingest, self._session, self._own = recorder, ingest, session, own_session

    @property
    def path(self) -> Path:
        return self.recorder.path

    def close(self) -> None:
        self._ingest.close()
        self.recorder.close()
        if self._own:
            self._session.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def start_recorder(zenoh_config=None, path: str | Path = "run.jsonl.gz", vessel_ids: list[str] | None = None,
                   *, session=None, meta: dict | None = None) -> RecorderHandle:
    """Record every v1 sample (and liveliness change) of the chosen vessels to ``path``
    in background threads.  ``close()`` flushes and closes the file."""
    import zenoh

    from asv_autonomy.monitor.bus import ZenohIngest, make_config
    own = session is None
    if own:
        session = zenoh.open(make_config(zenoh_config))
    rec = Recorder(path, meta=meta)
    try:
        ing = ZenohIngest(session, _NullSink(), vessel_ids, tap=rec.tap, token_name="recorder")
    except Exception:
        rec.close()
        if own:
            session.close()
        raise
    return RecorderHandle(rec, ing, session, own)


_READ_ERRORS = (OSError, EOFError, UnicodeDecodeError, gzip.BadGzipFile)


def _parse_header(p: Path, line: str) -> dict:
    try:
        header = json.loads(line)
    except ValueError:
        header = None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise RecordingError(f"{p}: line 1: not an {FORMAT} file")
    if header.get("version") != VERSION:
        raise RecordingError(f"{p}: version {header.get('version')!r} not supported (want {VERSION})")
    return header


def read_header(path: str | Path) -> dict:
    """The header of a recording (its first line only); raises RecordingError."""
    p = Path(path)
    try:
        with _open(p, "r") as f:
            line = f.readline()
    except _READ_ERRORS as exc:
        raise RecordingError(f"{p}: cannot read: {exc}") from None
    if not line:
        raise RecordingError(f"{p}: empty file")
    return _parse_header(p, line)


def read_recording(path: str | Path) -> tuple[dict, list[dict]]:
    """(header, records) of a recording; raises RecordingError with the line number."""
    p = Path(path)
    try:
        with _open(p, "r") as f:
            lines = f.read().splitlines()
    except _READ_ERRORS as exc:
        raise RecordingError(f"{p}: cannot read: {exc}") from None
    if not lines:
        raise RecordingError(f"{p}: empty file")
    header = _parse_header(p, lines[0])
    records = []
    for i, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        try:
            r = json.loads(line)
            float(r["t"]), str(r["key"]), r["ch"], r["kind"]
        except (ValueError, KeyError, TypeError):
            if i == len(lines):      # a recording cut off mid-line (killed process): keep the rest
                log.warning("%s: line %d truncated, ignored", p, i)
                break
            raise RecordingError(f"{p}: line {i}: not a sample record") from None
        records.append(r)
    return header, records


def payload_of(rec: dict) -> bytes | None:
    if "text" in rec:
        return rec["text"].encode("utf-8")
    if "b64" in rec:
        return base64.b64decode(rec["b64"])
    return None


def feed(sink, rec: dict) -> None:
    """Deliver one record to a sink with ``ingest`` / ``liveliness`` (MonitorState, ZenohSink)."""
    if rec["ch"] == "alive":
        sink.liveliness(rec["key"], rec["kind"] == "put")
    else:
        sink.ingest(rec["key"], payload_of(rec), rec.get("enc"), rec["kind"])


def iter_until(records: list[dict], t_s: float) -> Iterator[dict]:
    for r in records:
        if r["t"] > t_s:
            break
        yield r


class Replayer:
    """Plays a recording into a sink at ``speed`` x real time in a thread.
    ``clock()`` is the recorded UTC time of the replay position (for the monitor's ages)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.header, self.records = read_recording(path)
        self._utc0 = float(self.header.get("started_utc_s", 0.0))
        self._pos_s = 0.0
        self._stop = threading.Event()
        self.done = threading.Event()
        self._thread: threading.Thread | None = None
        self.delivered = 0

    @property
    def duration_s(self) -> float:
        return float(self.records[-1]["t"]) if self.records else 0.0

    def clock(self) -> float:
        return self._utc0 + self._pos_s

    def start(self, sink, speed: float = 1.0, loop: bool = False) -> "Replayer":
        if not speed > 0:
            raise ValueError("replay speed must be > 0")
        self._thread = threading.Thread(target=self._run, args=(sink, float(speed), loop),
                                        name="monitor-replay", daemon=True)
        self._thread.start()
        return self

    def _run(self, sink, speed: float, loop: bool) -> None:
        while not self._stop.is_set():
            t_start = time.monotonic()
            for rec in self.records:
                due = float(rec["t"]) / speed
                while not self._stop.is_set():
                    elapsed = time.monotonic() - t_start
                    self._pos_s = min(elapsed * speed, float(rec["t"]))
                    if elapsed >= due:
                        break
                    self._stop.wait(min(due - elapsed, 0.1))
                if self._stop.is_set():
                    return
                self._pos_s = float(rec["t"])
                try:
                    feed(sink, rec)
                    self.delivered += 1
                except Exception:
                    log.exception("replay: record for %s failed", rec.get("key"))
            if not loop:
                break
        self.done.set()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


class ZenohSink:
    """Replays onto a Zenoh session: puts/deletes samples, declares/undeclares tokens."""

    def __init__(self, session):
        self._session = session
        self._tokens: dict[str, object] = {}

    def ingest(self, key: str, payload: bytes | None, encoding: str | None = None, kind: str = "put") -> None:
        if kind == "delete":
            self._session.delete(key)
        elif encoding:
            self._session.put(key, payload or b"", encoding=encoding)
        else:
            self._session.put(key, payload or b"")

    def liveliness(self, key: str, alive: bool) -> None:
        if alive and key not in self._tokens:
            self._tokens[key] = self._session.liveliness().declare_token(key)
        elif not alive and key in self._tokens:
            self._tokens.pop(key).undeclare()

    def close(self) -> None:
        for tok in self._tokens.values():
            tok.undeclare()
        self._tokens.clear()
