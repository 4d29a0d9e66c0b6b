"""The testbed serial protocol, host side: constants, CRC, frame encoder/decoder,
and the payload layouts of every message type.

The firmware's statement of the same numbers is ``boards/testbed/firmware/protocol.h``
(``tests/testbed/test_protocol.py`` checks that the two agree); the tables are in
``boards/testbed/README.md``.  Frame, all multi-byte fields little-endian::

    0xA5 0x5A LEN TYPE SEQ PAYLOAD[LEN] CRC_L CRC_H

CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over LEN, TYPE, SEQ and PAYLOAD.
"""
from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass

PROTO_MAJOR = 1
PROTO_MINOR = 0

FRAME_SYNC0 = 0xA5
FRAME_SYNC1 = 0x5A
FRAME_MAX_PAYLOAD = 48
FRAME_OVERHEAD = 7
INTERBYTE_TIMEOUT_MS = 10
LINK_TIMEOUT_DEFAULT_MS = 500
LINK_TIMEOUT_MIN_MS = 100
LINK_TIMEOUT_MAX_MS = 10000
MAG_PERIOD_MIN_MS = 20
MAG_PERIOD_MAX_MS = 1000

MSG_HELLO = 0x01
MSG_SET_LEDS = 0x02
MSG_SET_COILS = 0x03
MSG_READ_MAGS = 0x04
MSG_HEARTBEAT = 0x05
MSG_SET_LUT = 0x06
MSG_GET_LUT = 0x07
MSG_STOP = 0x08

MSG_ACK = 0x80
MSG_HELLO_REPLY = 0x81
MSG_MAG_REPORT = 0x84
MSG_HEARTBEAT_REPLY = 0x85
MSG_LUT_REPLY = 0x87
MSG_ERROR = 0x8F

ERR_BAD_CRC = 1
ERR_BAD_LENGTH = 2
ERR_TRUNCATED = 3
ERR_BAD_TYPE = 4
ERR_BAD_PAYLOAD = 5
ERR_VERSION = 6
ERR_NO_SESSION = 7
ERR_BAD_VALUE = 8
ERR_DEVICE = 9
ERR_LINK_LOST = 10
ERR_RX_OVERFLOW = 11

ERROR_NAMES = {
    ERR_BAD_CRC: "BAD_CRC", ERR_BAD_LENGTH: "BAD_LENGTH", ERR_TRUNCATED: "TRUNCATED",
    ERR_BAD_TYPE: "BAD_TYPE", ERR_BAD_PAYLOAD: "BAD_PAYLOAD", ERR_VERSION: "VERSION",
    ERR_NO_SESSION: "NO_SESSION", ERR_BAD_VALUE: "BAD_VALUE", ERR_DEVICE: "DEVICE",
    ERR_LINK_LOST: "LINK_LOST", ERR_RX_OVERFLOW: "RX_OVERFLOW",
}

ST_SESSION = 0x01
ST_COILS_ON = 0x02
ST_STREAMING = 0x04
ST_LINK_LOST = 0x08
ST_LUT_EEPROM = 0x10

N_LEDS = 6
N_MAGS = 6
N_AXES = 3
LUT_POINTS = 17
DAC_MIDSCALE = 2048
COIL_CODE_MIN = -2048
COIL_CODE_MAX = 2047

PAYLOAD_HELLO_REPLY = 16
PAYLOAD_MAG_REPORT = 44
PAYLOAD_HEARTBEAT_REPLY = 18

LED_NAMES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")
LED_PINS = ("D6", "D11", "D10", "D9", "D5", "D3")


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (binascii.crc_hqx with init 0xFFFF)."""
    return binascii.crc_hqx(bytes(data), 0xFFFF)


def encode_frame(msg_type: int, seq: int, payload: bytes = b"") -> bytes:
    payload = bytes(payload)
    if len(payload) > FRAME_MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds the {FRAME_MAX_PAYLOAD}-byte maximum")
    body = bytes((len(payload), msg_type & 0xFF, seq & 0xFF)) + payload
    return bytes((FRAME_SYNC0, FRAME_SYNC1)) + body + struct.pack("<H", crc16(body))


@dataclass(frozen=True)
class Frame:
    type: int
    seq: int
    payload: bytes


class FrameDecoder:
    """Byte-stream → frames.  Bad CRCs and oversize lengths are counted and
    skipped (the decoder resynchronises on the next sync pair)."""

    def __init__(self):
        self.buf = bytearray()
        self.crc_errors = 0
        self.length_errors = 0

    def feed(self, data: bytes) -> list[Frame]:
        self.buf += data
        out = []
        while True:
            i = self.buf.find(bytes((FRAME_SYNC0, FRAME_SYNC1)))
            if i < 0:
                del self.buf[:-1]           # keep a trailing 0xA5
                return out
            del self.buf[:i]
            if len(self.buf) < 5:
                return out
            n = self.buf[2]
            if n > FRAME_MAX_PAYLOAD:
                self.length_errors += 1
                del self.buf[:2]
                continue
            if len(self.buf) < n + FRAME_OVERHEAD:
                return out
            body = bytes(self.buf[2:5 + n])
            (crc,) = struct.unpack_from("<H", self.buf, 5 + n)
            if crc != crc16(body):
                self.crc_errors += 1
                del self.buf[:2]
                continue
            out.append(Frame(body[1], body[2], body[3:]))
            del self.buf[:n + FRAME_OVERHEAD]


# ---------------------------------------------------------------- payloads
def pack_hello(major: int = PROTO_MAJOR, minor: int = PROTO_MINOR, link_timeout_ms: int = 0) -> bytes:
    return struct.pack("<BBH", major, minor, link_timeout_ms)


def pack_leds(levels) -> bytes:
    levels = [int(v) for v in levels]
    if len(levels) != N_LEDS:
        raise ValueError(f"need {N_LEDS} LED levels, got {len(levels)}")
    for k, v in enumerate(levels):
        if not 0 <= v <= 65535:
            raise ValueError(f"LED {LED_NAMES[k]} level {v} outside 0..65535")
    return struct.pack("<6H", *levels)


def pack_coils(codes) -> bytes:
    codes = [int(c) for c in codes]
    if len(codes) != N_AXES:
        raise ValueError(f"need {N_AXES} coil codes, got {len(codes)}")
    for a, c in enumerate(codes):
        if not COIL_CODE_MIN <= c <= COIL_CODE_MAX:
            raise ValueError(f"coil axis {'XYZ'[a]} code {c} outside {COIL_CODE_MIN}..{COIL_CODE_MAX}")
    return struct.pack("<3h", *codes)


def pack_lut(led: int, table) -> bytes:
    table = [int(v) for v in table]
    if len(table) != LUT_POINTS:
        raise ValueError(f"an LED table has {LUT_POINTS} points, got {len(table)}")
    return struct.pack("<B17H", led, *table)


@dataclass(frozen=True)
class HelloReply:
    ref_seq: int
    proto_major: int
    proto_minor: int
    fw_version: tuple
    reset_cause: int
    mag_present: int
    mag_alt_addr: int
    dac_present: int
    link_timeout_ms: int
    mag_lsb_per_gauss: int
    mag_odr_hz: int
    state: int


def unpack_hello_reply(p: bytes) -> HelloReply:
    f = struct.unpack("<BBBBBBBBBBHHBB", p)
    return HelloReply(f[0], f[1], f[2], (f[3], f[4], f[5]), f[6], f[7], f[8], f[9], f[10], f[11], f[12], f[13])


@dataclass(frozen=True)
class MagReport:
    t_ms: int           # firmware uptime at the start of the sweep
    sweep: int
    valid: int          # bit k: sensor k answered
    fresh: int          # bit k: sensor k had a new sample (ZYXDA)
    counts: tuple       # six (x, y, z) raw LIS3MDL counts

    def field_uT(self, k: int, lsb_per_gauss: int) -> tuple:
        return tuple(c * 100.0 / lsb_per_gauss for c in self.counts[k])


def unpack_mag_report(p: bytes) -> MagReport:
    t, sweep, valid, fresh = struct.unpack_from("<IHBB", p)
    c = struct.unpack_from("<18h", p, 8)
    return MagReport(t, sweep, valid, fresh, tuple(tuple(c[3 * k:3 * k + 3]) for k in range(N_MAGS)))


@dataclass(frozen=True)
class HeartbeatReply:
    ref_seq: int
    state: int
    uptime_ms: int
    rx_frames: int
    crc_errors: int
    framing_errors: int
    i2c_errors: int
    seq_gaps: int
    tx_dropped: int


def unpack_heartbeat_reply(p: bytes) -> HeartbeatReply:
    return HeartbeatReply(*struct.unpack("<BBI6H", p))


@dataclass(frozen=True)
class ErrorReply:
    ref_type: int
    ref_seq: int
    code: int
    detail: int

    @property
    def name(self) -> str:
        return ERROR_NAMES.get(self.code, f"code {self.code}")


def unpack_error(p: bytes) -> ErrorReply:
    return ErrorReply(*struct.unpack("<4B", p))


def default_lut() -> list[int]:
    """The firmware's default table: on-time proportional to level."""
    return [(i * 65535 + 8) // 16 for i in range(LUT_POINTS)]


def gamma_lut(gamma: float) -> list[int]:
    """A table whose on-time is level**gamma (an LED whose light goes as duty**(1/gamma))."""
    return [round(65535 * (i / 16) ** gamma) for i in range(LUT_POINTS)]


def led_on_time(level: int, table) -> int:
    """PWM on-time in 1/256 of a period for a level, exactly as the firmware
    computes it (integer interpolation in the 17-point table, then rounding)."""
    pos = level * (LUT_POINTS - 1)
    i, frac = divmod(pos, 65535)
    d = table[i]
    if i < LUT_POINTS - 1:
        d += (table[i + 1] - table[i]) * frac // 65535
    return (d * 256 + 32767) // 65535
