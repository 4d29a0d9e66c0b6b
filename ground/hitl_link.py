"""Host client of the testbed firmware (boards/testbed/): one serial link to
the light box's Arduino, spoken in the framed protocol of ``hitl_protocol``.

    link = TestbedLink("/dev/ttyACM0")        # or the pty of testbed_sim
    info = link.hello(link_timeout_ms=500)    # refuses another protocol major
    link.set_leds([65535, 0, 0, 0, 0, 0])
    link.set_coils([100, 0, -100])
    rep = link.read_mags()                    # MagReport, raw counts
    link.start_heartbeat(0.1)                 # keep the link alive
    link.close()                              # STOP: LEDs and coils off

A reader thread decodes every frame: replies are matched to their request by
sequence number, magnetometer reports go to a queue (``next_mag_report``),
unsolicited errors (LINK_LOST, framing errors whose header could not be read)
to ``events``.  Errors come back as exceptions naming the firmware's code.
"""
from __future__ import annotations

import collections
import queue
import struct
import threading
import time

import serial

from ground import hitl_protocol as P


class LinkError(RuntimeError):
    """The firmware did not answer, or the serial port failed."""


class ProtocolVersionError(LinkError):
    """The firmware speaks another protocol major version."""


class FirmwareError(LinkError):
    """The firmware answered with an ERROR frame."""

    def __init__(self, err: P.ErrorReply, what: str):
        self.error = err
        super().__init__(f"{what}: firmware error {err.name} (detail {err.detail})")


_REPLY_TYPES = {P.MSG_ACK, P.MSG_HELLO_REPLY, P.MSG_HEARTBEAT_REPLY, P.MSG_LUT_REPLY, P.MSG_ERROR}


class TestbedLink:
    __test__ = False  # not a pytest class

    def __init__(self, port, baudrate: int = 115200, reply_timeout: float = 2.0):
        if isinstance(port, str):
            try:
                self.ser = serial.serial_for_url(port, baudrate=baudrate, timeout=0.02)
            except (serial.SerialException, OSError) as e:
                raise LinkError(f"cannot open serial port {port}: {e}") from e
        else:
            self.ser = port
        self.reply_timeout = reply_timeout
        self.decoder = P.FrameDecoder()
        self._seq = 0
        self._tx_lock = threading.Lock()
        self._cv = threading.Condition()
        self._replies: dict[int, P.Frame] = {}
        self.mag_reports: queue.Queue = queue.Queue()
        self.events: collections.deque = collections.deque(maxlen=1000)
        self.frames_in = 0
        self.tx_log: collections.deque = collections.deque(maxlen=4096)   # (monotonic s, type, seq)
        self.hello_info: P.HelloReply | None = None
        self.on_frame = None            # optional callback(frame, t_wall) for logging
        self._stop = threading.Event()
        self._failed: Exception | None = None
        self._hb_thread = None
        self._hb_stop = threading.Event()
        self._reader = threading.Thread(target=self._read_loop, name="testbed-link-rx", daemon=True)
        self._reader.start()

    # ------------------------------------------------------------ transport
    def _read_loop(self):
        while not self._stop.is_set():
            try:
                data = self.ser.read(256)
            except (serial.SerialException, OSError, TypeError) as e:
                if not self._stop.is_set():
                    self._failed = e
                    with self._cv:
                        self._cv.notify_all()
                return
            if not data:
                continue
            now = time.monotonic()
            for fr in self.decoder.feed(data):
                self.frames_in += 1
                if self.on_frame:
                    self.on_frame(fr, now)
                self._route(fr)

    def _route(self, fr: P.Frame):
        if fr.type == P.MSG_MAG_REPORT and len(fr.payload) == P.PAYLOAD_MAG_REPORT:
            self.mag_reports.put(P.unpack_mag_report(fr.payload))
            return
        if fr.type == P.MSG_ERROR and len(fr.payload) == 4:
            err = P.unpack_error(fr.payload)
            if err.ref_type == 0:
                self.events.append(err)
                return
            key = err.ref_seq
        elif fr.type == P.MSG_ACK and len(fr.payload) == 2:
            key = fr.payload[1]
        elif fr.type in _REPLY_TYPES and fr.payload:
            key = fr.payload[0]
        else:
            self.events.append(fr)
            return
        with self._cv:
            self._replies[key] = fr
            self._cv.notify_all()

    def send_raw(self, data: bytes):
        """Write bytes as they are (tests use this for malformed frames)."""
        with self._tx_lock:
            self.ser.write(data)
            self.ser.flush()

    def next_seq(self) -> int:
        with self._tx_lock:
            s = self._seq
            self._seq = (self._seq + 1) & 0xFF
            return s

    def send(self, msg_type: int, payload: bytes = b"") -> int:
        with self._tx_lock:
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFF
            with self._cv:
                self._replies.pop(seq, None)
            try:
                self.ser.write(P.encode_frame(msg_type, seq, payload))
                self.ser.flush()
                self.tx_log.append((time.monotonic(), msg_type, seq))
            except (serial.SerialException, OSError) as e:
                raise LinkError(f"serial write failed: {e}") from e
        return seq

    def wait_reply(self, seq: int, what: str, timeout: float | None = None) -> P.Frame:
        deadline = time.monotonic() + (self.reply_timeout if timeout is None else timeout)
        with self._cv:
            while seq not in self._replies:
                if self._failed:
                    raise LinkError(f"{what}: serial port failed: {self._failed}")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise LinkError(f"{what}: no reply from the testbed firmware within "
                                    f"{self.reply_timeout if timeout is None else timeout:.1f} s")
                self._cv.wait(left)
            fr = self._replies.pop(seq)
        if fr.type == P.MSG_ERROR:
            raise FirmwareError(P.unpack_error(fr.payload), what)
        return fr

    def request(self, msg_type: int, payload: bytes, what: str, expect: int, timeout=None) -> P.Frame:
        seq = self.send(msg_type, payload)
        fr = self.wait_reply(seq, what, timeout)
        if fr.type != expect:
            raise LinkError(f"{what}: expected reply type 0x{expect:02X}, got 0x{fr.type:02X}")
        return fr

    # ------------------------------------------------------------- commands
    def hello(self, link_timeout_ms: int = 0, major: int | None = None) -> P.HelloReply:
        major = P.PROTO_MAJOR if major is None else major
        try:
            fr = self.request(P.MSG_HELLO, P.pack_hello(major, P.PROTO_MINOR, link_timeout_ms),
                              "HELLO", P.MSG_HELLO_REPLY)
        except FirmwareError as e:
            if e.error.code == P.ERR_VERSION:
                raise ProtocolVersionError(
                    f"the testbed firmware speaks protocol {e.error.detail}.x, this host {major}."
                    f"{P.PROTO_MINOR}: flash the matching firmware (make testbed-fw)") from e
            raise
        info = P.unpack_hello_reply(fr.payload)
        if info.proto_major != major:
            raise ProtocolVersionError(f"the testbed firmware speaks protocol {info.proto_major}."
                                       f"{info.proto_minor}, this host {major}.{P.PROTO_MINOR}")
        self.hello_info = info
        return info

    def set_leds(self, levels):
        self.request(P.MSG_SET_LEDS, P.pack_leds(levels), "SET_LEDS", P.MSG_ACK)

    def set_coils(self, codes):
        self.request(P.MSG_SET_COILS, P.pack_coils(codes), "SET_COILS", P.MSG_ACK)

    def set_lut(self, led: int, table):
        # The firmware writes the table to EEPROM (up to ~0.12 s on the bench).
        self.request(P.MSG_SET_LUT, P.pack_lut(led, table), "SET_LUT", P.MSG_ACK,
                     timeout=max(self.reply_timeout, 3.0))

    def get_lut(self, led: int) -> list[int]:
        fr = self.request(P.MSG_GET_LUT, bytes((led,)), "GET_LUT", P.MSG_LUT_REPLY)
        return list(struct.unpack_from("<17H", fr.payload, 2))

    def heartbeat(self) -> P.HeartbeatReply:
        fr = self.request(P.MSG_HEARTBEAT, b"", "HEARTBEAT", P.MSG_HEARTBEAT_REPLY)
        return P.unpack_heartbeat_reply(fr.payload)

    def read_mags(self, timeout: float | None = None) -> P.MagReport:
        """One sweep of the six magnetometers, now."""
        self.drain_mag_reports()
        self.request(P.MSG_READ_MAGS, b"\x00\x00", "READ_MAGS", P.MSG_ACK)
        return self.next_mag_report(timeout)

    def stream_mags(self, period_ms: int):
        """Periodic MAG_REPORTs every period_ms (20..1000); 0 stops the stream."""
        self.request(P.MSG_READ_MAGS, struct.pack("<H", period_ms), "READ_MAGS", P.MSG_ACK)
        if period_ms == 0:
            self.next_mag_report()      # period 0 answers with one report

    def next_mag_report(self, timeout: float | None = None) -> P.MagReport:
        try:
            return self.mag_reports.get(timeout=self.reply_timeout if timeout is None else timeout)
        except queue.Empty:
            raise LinkError("no magnetometer report from the testbed firmware") from None

    def drain_mag_reports(self) -> int:
        n = 0
        while True:
            try:
                self.mag_reports.get_nowait()
                n += 1
            except queue.Empty:
                return n

    def stop(self):
        self.request(P.MSG_STOP, b"", "STOP", P.MSG_ACK)

    # ------------------------------------------------------------ heartbeat
    def start_heartbeat(self, period_s: float = 0.1, late_s: float = 1.0):
        """Send HEARTBEAT every period_s (wall clock) from a background thread,
        without waiting for each reply, so a slow reply never delays the next
        heartbeat.  Replies update ``last_heartbeat``; one not back within
        late_s is counted in ``heartbeats_missed``."""
        self.stop_heartbeat()
        self._hb_stop.clear()
        self.heartbeats_missed = 0
        self.last_heartbeat = None

        def loop():
            outstanding = collections.deque()
            while not self._hb_stop.wait(period_s):
                try:
                    outstanding.append((self.send(P.MSG_HEARTBEAT), time.monotonic()))
                except LinkError as e:
                    self.events.append(e)
                now = time.monotonic()
                with self._cv:
                    while outstanding:
                        seq, t = outstanding[0]
                        fr = self._replies.pop(seq, None)
                        if fr is not None:
                            if fr.type == P.MSG_HEARTBEAT_REPLY:
                                self.last_heartbeat = P.unpack_heartbeat_reply(fr.payload)
                            else:
                                self.events.append(P.unpack_error(fr.payload) if fr.type == P.MSG_ERROR else fr)
                        elif now - t < late_s:
                            break
                        else:
                            self.heartbeats_missed += 1
                        outstanding.popleft()

        self._hb_thread = threading.Thread(target=loop, name="testbed-link-hb", daemon=True)
        self._hb_thread.start()

    def stop_heartbeat(self):
        if self._hb_thread:
            self._hb_stop.set()
            self._hb_thread.join()
            self._hb_thread = None

    def close(self, stop: bool = True):
        self.stop_heartbeat()
        if stop:
            try:
                self.stop()
            except LinkError:
                pass
        self._stop.set()
        self._reader.join(timeout=1.0)
        try:
            self.ser.close()
        except (serial.SerialException, OSError):
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
