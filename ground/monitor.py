"""Reading a board's two USB serial channels: REPL text lines and binary beacon frames.

What travels where (``firmware/boot.py`` enables both):

* **REPL** (``CircuitPython CDC control``): text.  The ADCS prints a status line every
  ``status_every`` cycles, ``[12] MEKF t=340s rate=0.12deg/s |B|=31.2uT sun=1 lit=1 sig_att=0.41deg
  mag=186/186 faults=0 mem=0 free=81234`` (``adcs/beacon.py status_line``), and one line per event,
  ``[12] EVT mode MAG_CAL -> DIODE_CAL (solved)`` (``adcs/events.py``); CircuitPython adds its
  own lines (banner, ``code.py output:``, tracebacks, ``Code done running.``, the ``>>>`` prompt).
* **data** (``CircuitPython CDC2 control``, ``usb_cdc.data``): every telemetry beacon as one
  binary frame, the ``BEACON_SIZE`` bytes of the versioned dictionary (``adcs/telemetry.py``),
  found in the byte stream by its 7-byte header (sync ``AB``, dictionary version, dictionary
  hash) and decoded with the flight's own ``decode_beacon`` (the file is loaded by path).

:class:`LineParser` and :class:`FrameScanner` turn bytes into records (dicts with ``kind``:
status, event, board, text, garbage, truncated / beacon, bad_frame); neither raises on any
input.  :class:`Link` reads one port in a thread and reconnects after a reset or replug.
:class:`Session` keeps the view's state and writes the JSON-lines record that ``adcs plot`` reads.
"""
import importlib.util
import json
import os
import queue
import re
import struct
import threading
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TELEMETRY_PY = os.path.join(REPO, "firmware", "lib", "adcs", "telemetry.py")


def load_telemetry():
    """The flight's telemetry dictionary module, loaded by path (no ulab needed)."""
    spec = importlib.util.spec_from_file_location("adcs_telemetry_ground", TELEMETRY_PY)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# ---------------------------------------------------------------- REPL lines

_NUM = r"-?(?:\d+\.?\d*|nan|inf)"
STATUS_RE = re.compile(
    r"^\[(?P<t_board>\d+)\] (?P<mode>[A-Z_]+) t=(?P<mode_t>\d+)s rate=(?P<rate>%s)deg/s \|B\|=(?P<B>%s)uT "
    r"sun=(?P<sun>\d) lit=(?P<lit>\d) sig_att=(?P<sig_att>%s)deg mag=(?P<mag_n>\d+)/(?P<mag_target>\d+) "
    r"faults=(?P<faults>\d+) mem=(?P<mem_errors>\d+) free=(?P<free>-?\d+)$" % (_NUM, _NUM, _NUM))
STATUS_START_RE = re.compile(r"^\[\d+\] [A-Z_]+ t=")
EVENT_RE = re.compile(r"^\[(?P<t_board>\d+)\] EVT (?P<text>.*)$")
MODE_RE = re.compile(r"^mode (?P<old>[A-Z_?0-9]+) -> (?P<new>[A-Z_?0-9]+) \((?P<why>.*)\)$")
_FLOATS = ("rate", "B", "sig_att")
_INTS = ("t_board", "mode_t", "sun", "lit", "mag_n", "mag_target", "faults", "mem_errors", "free")
BOARD_LINES = (
    (re.compile(r"^Adafruit CircuitPython "), "banner"),
    (re.compile(r"^(Auto-reload is|code\.py output:|Code done running|Press any key to enter the REPL|"
                r"soft reboot|Code stopped by auto-reload)"), "supervisor"),
    (re.compile(r"^(Traceback \(most recent call last\)|  File |KeyboardInterrupt|[A-Za-z]*Error\b)"), "traceback"),
    (re.compile(r"^>>> ?"), "prompt"),
)


def parse_line(text):
    """One REPL line (no line end) -> record dict.  Never raises."""
    m = STATUS_RE.match(text)
    if m:
        d = m.groupdict()
        rec = {"kind": "status", "mode": d["mode"]}
        for k in _FLOATS:
            rec[k] = float(d[k])
        for k in _INTS:
            rec[k] = int(d[k])
        return rec
    m = EVENT_RE.match(text)
    if m:
        rec = {"kind": "event", "t_board": int(m.group("t_board")), "text": m.group("text")}
        mm = MODE_RE.match(rec["text"])
        if mm:
            rec.update({"mode_from": mm.group("old"), "mode_to": mm.group("new"), "why": mm.group("why")})
        return rec
    if STATUS_START_RE.match(text):
        return {"kind": "truncated", "text": text}
    for rx, what in BOARD_LINES:
        if rx.match(text):
            return {"kind": "board", "what": what, "text": text}
    return {"kind": "text", "text": text}


def _is_garbage(raw, text):
    if "\ufffd" in text:
        return True
    bad = sum(1 for ch in text if (ord(ch) < 32 and ch not in "\t\x1b") or ord(ch) == 127)
    return bad > 0


class LineParser:
    """Bytes from the REPL -> records, one per line.  Undecodable or control-character lines are
    'garbage'; a line longer than ``max_line`` is cut and recorded 'truncated'; ``flush()`` ends a
    line cut off by a disconnect ('truncated' if it was a status line or had no end)."""

    def __init__(self, max_line=1024):
        self.buf = bytearray()
        self.max_line = max_line

    def feed(self, data):
        out = []
        self.buf += data
        while True:
            i = self.buf.find(b"\n")
            if i < 0:
                break
            raw = bytes(self.buf[:i])
            del self.buf[:i + 1]
            out.append(self._one(raw.rstrip(b"\r")))
        while len(self.buf) > self.max_line:
            raw = bytes(self.buf[:self.max_line])
            del self.buf[:self.max_line]
            out.append({"kind": "truncated", "text": raw.decode("utf-8", "replace"), "why": "line too long"})
        return [r for r in out if r is not None]

    def flush(self, why="cut off"):
        if not self.buf:
            return []
        raw = bytes(self.buf)
        self.buf.clear()
        rec = self._one(raw)
        if rec is None:
            return []
        if rec["kind"] != "garbage" and rec.get("what") != "prompt":
            rec = {"kind": "truncated", "text": rec.get("text", raw.decode("utf-8", "replace")), "why": why}
        return [rec]

    @staticmethod
    def _one(raw):
        text = raw.decode("utf-8", "replace")
        # the REPL's own echo/erase sequences are not garbage: drop a trailing ESC[K
        text = text.replace("\x1b[K", "")
        if not text:
            return None
        if _is_garbage(raw, text):
            return {"kind": "garbage", "raw": raw.hex(), "text": text.encode("ascii", "backslashreplace").decode()}
        return parse_line(text)


# ---------------------------------------------------------------- beacon frames

class FrameScanner:
    """Bytes from the data port -> beacon records.  A frame starts with the 7-byte header
    sync + version + hash of the ground's dictionary; bytes before a header are 'bad_frame'
    (skipped), a frame that another header interrupts is 'bad_frame' (truncated), a header of
    another dictionary version is reported once per occurrence."""

    def __init__(self, tlm=None):
        self.tlm = tlm or load_telemetry()
        self.head = struct.pack("<2sBI", self.tlm.SYNC, self.tlm.DICT_VERSION, self.tlm.DICT_HASH)
        self.size = self.tlm.BEACON_SIZE
        self.buf = bytearray()

    def feed(self, data):
        out = []
        self.buf += data
        while True:
            i = self.buf.find(self.head)
            if i < 0:
                keep = len(self.head) - 1          # a header may straddle two reads
                if len(self.buf) > keep:
                    out.append(self._skipped(self.buf[:len(self.buf) - keep]))
                    del self.buf[:len(self.buf) - keep]
                break
            if i > 0:
                out.append(self._skipped(self.buf[:i]))
                del self.buf[:i]
            nxt = self.buf.find(self.head, 1)
            if 0 < nxt < self.size:
                out.append({"kind": "bad_frame", "why": "truncated frame (%d of %d bytes)" % (nxt, self.size),
                            "raw": bytes(self.buf[:nxt]).hex()})
                del self.buf[:nxt]
                continue
            if len(self.buf) < self.size:
                break
            frame = bytes(self.buf[:self.size])
            del self.buf[:self.size]
            try:
                rec = self.tlm.decode_beacon(frame)
            except (ValueError, struct.error) as e:
                out.append({"kind": "bad_frame", "why": str(e), "raw": frame.hex()})
                continue
            rec = {k: (list(v) if isinstance(v, tuple) else v) for k, v in rec.items()}
            out.append({"kind": "beacon", "beacon": rec, "raw": frame.hex()})
        return out

    def flush(self):
        if not self.buf:
            return []
        rec = {"kind": "bad_frame", "why": "cut off (%d of %d bytes)" % (len(self.buf), self.size)
               if self.buf.startswith(self.head[:2]) else "%d stray bytes" % len(self.buf), "raw": bytes(self.buf).hex()}
        self.buf.clear()
        return [rec]

    def _skipped(self, b):
        b = bytes(b)
        sync, ver = self.tlm.SYNC, None
        j = b.find(sync)
        if j >= 0 and j + 2 < len(b):
            ver = b[j + 2]
        why = "%d bytes outside any frame" % len(b)
        if ver is not None and ver != self.tlm.DICT_VERSION:
            why += " (a header of dictionary v%d? ground has v%d)" % (ver, self.tlm.DICT_VERSION)
        return {"kind": "bad_frame", "why": why, "raw": b.hex()}


# ---------------------------------------------------------------- ports

class Link:
    """One serial port read in a thread; puts (name, kind, payload, wall time) on ``q``:
    ('data', bytes), ('connect', port), ('disconnect', reason).  After a reset or replug it
    keeps trying to open ``port`` again (or the port ``resolve()`` names) every ``retry`` s."""

    def __init__(self, name, port, q, resolve=None, retry=0.3, baud=115200, opener=None):
        self.name = name
        self.port = port
        self.q = q
        self.resolve = resolve
        self.retry = retry
        self.baud = baud
        self.ser = None
        self._opener = opener
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.thread = threading.Thread(target=self._run, name="link-" + name, daemon=True)

    def start(self):
        self.thread.start()
        return self

    def stop(self):
        self._stop.set()
        self.thread.join(2)
        self._close()

    def write(self, data):
        with self._lock:
            if self.ser is None:
                return False
            try:
                self.ser.write(data)
                self.ser.flush()
                return True
            except Exception:  # noqa: BLE001 - the reader notices the disconnect
                return False

    def _open(self):
        import serial
        port = self.port
        if self.resolve is not None:
            port = self.resolve() or port
        if self._opener is not None:
            return self._opener(port)
        return serial.Serial(port, self.baud, timeout=0.1)

    def _close(self):
        with self._lock:
            if self.ser is not None:
                try:
                    self.ser.close()
                except Exception:  # noqa: BLE001
                    pass
            self.ser = None

    def _run(self):
        import serial
        while not self._stop.is_set():
            try:
                ser = self._open()
            except (serial.SerialException, OSError, ValueError):
                self._stop.wait(self.retry)
                continue
            with self._lock:
                self.ser = ser
            self.q.put((self.name, "connect", ser.port or self.port, time.time()))
            why = "closed"
            while not self._stop.is_set():
                try:
                    data = ser.read(ser.in_waiting or 1)
                except (serial.SerialException, OSError, TypeError, AttributeError) as e:
                    why = "%s: %s" % (type(e).__name__, e)
                    break
                if data:
                    self.q.put((self.name, "data", data, time.time()))
            self._close()
            if not self._stop.is_set():
                self.q.put((self.name, "disconnect", why, time.time()))
                self._stop.wait(self.retry)


# ---------------------------------------------------------------- session state + record

MAX_EVENTS = 12


class Session:
    """The view's state and the JSON-lines record (one JSON object a line: ``t`` wall time,
    ``port`` repl|data, ``kind`` and the decoded fields; ``raw`` keeps what was received)."""

    def __init__(self, record_path=None, tlm=None):
        self.tlm = tlm or load_telemetry()
        self.lines = LineParser()
        self.frames = FrameScanner(self.tlm)
        self.status = None
        self.beacon = None
        self.events = []
        self.board_lines = []
        self.counts = {k: 0 for k in ("status", "event", "beacon", "garbage", "truncated", "bad_frame", "gap",
                                      "text", "board")}
        self.connected = {}
        self.gap_open = {}
        self.t0 = time.time()
        self.f = open(record_path, "a", buffering=1) if record_path else None
        self.listeners = []

    def close(self):
        if self.f:
            self.f.close()
            self.f = None

    def _emit(self, port, rec, t):
        rec = dict(rec)
        rec["t"] = round(t, 4)
        rec["port"] = port
        k = rec["kind"]
        if k in self.counts:
            self.counts[k] += 1
        if k == "status":
            self.status = rec
        elif k == "beacon":
            self.beacon = rec
        elif k == "event":
            self.events.append(rec)
            del self.events[:-MAX_EVENTS]
        elif k in ("board", "garbage", "truncated", "bad_frame", "gap", "connect"):
            self.board_lines.append(rec)
            del self.board_lines[:-MAX_EVENTS]
        if self.f:
            self.f.write(json.dumps(rec, separators=(",", ":")) + "\n")
        for fn in self.listeners:
            fn(rec)
        return rec

    def handle(self, port, kind, payload, t):
        """One item from a Link -> the records it made."""
        out = []
        if kind == "data":
            recs = self.lines.feed(payload) if port == "repl" else self.frames.feed(payload)
            for r in recs:
                out.append(self._emit(port, r, t))
        elif kind == "disconnect":
            recs = self.lines.flush("cut off by the disconnect") if port == "repl" else self.frames.flush()
            for r in recs:
                out.append(self._emit(port, r, t))
            self.connected[port] = False
            self.gap_open[port] = t
            out.append(self._emit(port, {"kind": "gap", "what": "start", "why": str(payload)}, t))
        elif kind == "connect":
            self.connected[port] = True
            if port in self.gap_open:
                g = t - self.gap_open.pop(port)
                out.append(self._emit(port, {"kind": "gap", "what": "end", "gap_s": round(g, 3), "device": payload}, t))
            else:
                out.append(self._emit(port, {"kind": "connect", "device": payload}, t))
        return out


def run_links(links, session, until=None, stop=None, poll=0.05, on_tick=None):
    """Pump the links' queue into ``session`` until ``until(session)`` is true, ``stop`` is set, or
    forever; ``on_tick()`` after each batch (redraws the view)."""
    q = links[0].q
    while True:
        try:
            item = q.get(timeout=poll)
            session.handle(*item)
            while True:
                try:
                    session.handle(*q.get_nowait())
                except queue.Empty:
                    break
        except queue.Empty:
            pass
        if on_tick is not None:
            on_tick()
        if (until is not None and until(session)) or (stop is not None and stop.is_set()):
            return


def read_record(path):
    """The records of a JSON-lines file (lines that do not parse are skipped and counted)."""
    recs, bad = [], 0
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            try:
                recs.append(json.loads(line))
            except ValueError:
                bad += 1
    return recs, bad
