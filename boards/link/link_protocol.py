# Processor-in-the-loop link: the message dictionary and the frame codec, shared by the flight
# side (boards/link/adcs_board.py, on the PyCubed or the device interpreter) and the ground side
# (ground/pil_host.py, CPython).  Plain data + struct only (no ulab, no CircuitPython modules), so
# both import this one file; the frame layout is tabulated in boards/link/README.md.
#
# Frame (little-endian, no padding):
#   sync b"\xA5\x5A" | version u8 | type u8 | seq u16 | length u16 | payload (length bytes) | crc u16
# The CRC is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor; check value
# of b"123456789" is 0x29B1) over version .. the end of the payload (the sync is not covered).
#
# A link error is counted (Link.errors, by class) and the receive returns None; it never raises.
# Classes: timeout (nothing arrived), truncated (a frame started but did not complete in time),
# version (another dictionary version), length (a length this dictionary does not give the type),
# crc, type (an unexpected message type), seq (another sequence number than the request's).
import struct

VERSION = 1
SYNC0 = 0xA5
SYNC1 = 0x5A
HEADER_FMT = "<BBBBHH"          # sync0, sync1, version, type, seq, length
HEADER_SIZE = 8
CRC_SIZE = 2

# Message types: (id, name, payload struct, direction, what)
REQ = 0x01
SENS = 0x02
TLM = 0x03
END = 0x04
# REQ flags
F_WAIT = 0x01                   # step the simulation to `target_ns` (wait_until)
F_SAMPLE = 0x10                 # sample the sensors (after the wait, if any); else SENS carries t_ns only
F_SET = 0x02                    # set_dipole was called since the last request; `dipole` is its last command
F_OFF = 0x04                    # coils_off was called since the last request
F_OFF_LAST = 0x08               # both were called and coils_off came last
# (the host repeats the flight's calls, in order, on the simulated coils: the same calls as the
# twin board sees in `adcs mission`, so the same seed flies the same mission)
# SENS ok bits
OK_GYRO = 0x01
OK_MAG = 0x02
OK_SUN = 0x04
OK_POS = 0x08

MESSAGES = (
    (REQ, "REQ", "<B3fq", "flight->host",
     "request/actuator: flags (F_WAIT, F_SET, F_OFF, F_OFF_LAST, F_SAMPLE), dipole m_B A m^2 x3 f32, wait_until target t_ns i64"),
    (SENS, "SENS", "<qB3f3f6f3f", "host->flight",
     "answer to a REQ: t_ns i64, ok bits (OK_*; 0 without F_SAMPLE), gyro rad/s x3, mag uT x3, "
     "diodes x6, position km x3 (f32)"),
    (TLM, "TLM", "<IBBHHHHI4f3f3ff", "flight->host",
     "flight outputs of one cycle: cycle u32, mode u8, est_ready u8, mem_errors u16, faults u16, "
     "read_errors u16, link_errors u16, mem_free u32, q_est x4, bias_est rad/s x3, dipole x3, "
     "sigma_att_deg (f32)"),
    (END, "END", "<B", "host->flight", "end of mission (answers a REQ): reason u8 (0 duration)"),
)
FMT = {m[0]: m[2] for m in MESSAGES}
NAME = {m[0]: m[1] for m in MESSAGES}
SIZE = {m[0]: struct.calcsize(m[2]) for m in MESSAGES}
MAX_PAYLOAD = max(SIZE.values())
MAX_FRAME = HEADER_SIZE + MAX_PAYLOAD + CRC_SIZE
ERRORS = ("timeout", "truncated", "version", "length", "crc", "type", "seq")
# SENS payload offsets of the float32 blocks (for bit-exact copies into ulab arrays)
SENS_GYRO = 9
SENS_MAG = 21
SENS_SUN = 33
SENS_POS = 57

# CRC-16/CCITT-FALSE, nibble table (16 entries: small enough for the board)
_T = (0x0000, 0x1021, 0x2042, 0x3063, 0x4084, 0x50A5, 0x60C6, 0x70E7,
      0x8108, 0x9129, 0xA14A, 0xB16B, 0xC18C, 0xD1AD, 0xE1CE, 0xF1EF)


def crc16(buf, start=0, end=None, crc=0xFFFF):
    # CRC-16/CCITT-FALSE of buf[start:end], four bits per step (table _T), no allocation
    if end is None:
        end = len(buf)
    t = _T
    for i in range(start, end):
        b = buf[i]
        crc = ((crc << 4) & 0xFFFF) ^ t[(crc >> 12) ^ (b >> 4)]
        crc = ((crc << 4) & 0xFFFF) ^ t[(crc >> 12) ^ (b & 0x0F)]
    return crc


def pack_header(buf, mtype, seq, version=VERSION):
    # header of a frame of type mtype into buf[0:8]; -> the payload length
    n = SIZE[mtype]
    struct.pack_into(HEADER_FMT, buf, 0, SYNC0, SYNC1, version, mtype, seq & 0xFFFF, n)
    return n


def seal(buf, n):
    # the CRC over version .. payload end (payload length n) into buf; -> the frame length
    c = crc16(buf, 2, HEADER_SIZE + n)
    struct.pack_into("<H", buf, HEADER_SIZE + n, c)
    return HEADER_SIZE + n + CRC_SIZE


def encode(buf, mtype, seq, *values):
    # a whole frame into buf (bytearray of at least MAX_FRAME); -> its length.  Ground/test helper:
    # the flight side packs its payload in place (pack_header, struct.pack_into, seal).
    n = pack_header(buf, mtype, seq)
    struct.pack_into(FMT[mtype], buf, HEADER_SIZE, *values)
    return seal(buf, n)


class Link:
    # Framed messages over a byte stream with ``write(buf)`` and ``readinto(mv)`` (-> bytes read,
    # 0 or None when nothing came within the stream's own timeout).  One receive buffer, one
    # transmit buffer, preallocated; ``rx_type``/``rx_seq``/``rx_len`` describe the last good frame,
    # its payload at rx[HEADER_SIZE:].

    def __init__(self, stream, max_scan=4 * MAX_FRAME):
        self.stream = stream
        self.tx = bytearray(MAX_FRAME)
        self.rx = bytearray(MAX_FRAME)
        self._rxmv = memoryview(self.rx)
        self._b1 = bytearray(1)
        self.max_scan = max_scan
        self.errors = {}
        for k in ERRORS:
            self.errors[k] = 0
        self.n_errors = 0
        self.rx_type = self.rx_seq = self.rx_len = 0
        self.n_tx = self.n_rx = 0

    def error(self, kind):
        self.errors[kind] += 1
        self.n_errors += 1
        return None

    def send(self, n):
        # self.tx[0:n] (a sealed frame) to the stream
        self.stream.write(self._txmv(n))
        self.n_tx += 1

    def _txmv(self, n):
        return memoryview(self.tx)[0:n]

    def _fill(self, start, end):
        # read rx[start:end] in full; -> False when the stream ran dry first
        mv = self._rxmv
        while start < end:
            k = self.stream.readinto(mv[start:end])
            if not k:
                return False
            start += k
        return True

    def recv(self, want_type=None, want_seq=None):
        # one frame; -> its type, or None on a link error (counted)
        s = self.stream
        b1 = self._b1
        scanned = 0
        state = 0
        while state < 2:                      # look for the sync pair, byte by byte
            k = s.readinto(b1)
            if not k:
                return self.error("timeout" if scanned == 0 else "truncated")
            scanned += 1
            if state == 0:
                state = 1 if b1[0] == SYNC0 else 0
            else:
                state = 2 if b1[0] == SYNC1 else (1 if b1[0] == SYNC0 else 0)
            if state < 2 and scanned > self.max_scan:
                return self.error("truncated")
        rx = self.rx
        rx[0] = SYNC0
        rx[1] = SYNC1
        if not self._fill(2, HEADER_SIZE):
            return self.error("truncated")
        version = rx[2]
        mtype = rx[3]
        seq = rx[4] | (rx[5] << 8)
        n = rx[6] | (rx[7] << 8)
        if version != VERSION:
            return self.error("version")
        if n != SIZE.get(mtype, -1):
            return self.error("length")
        if not self._fill(HEADER_SIZE, HEADER_SIZE + n + CRC_SIZE):
            return self.error("truncated")
        c = rx[HEADER_SIZE + n] | (rx[HEADER_SIZE + n + 1] << 8)
        if crc16(rx, 2, HEADER_SIZE + n) != c:
            return self.error("crc")
        if want_type is not None and mtype != want_type and mtype != END:
            return self.error("type")
        if want_seq is not None and seq != (want_seq & 0xFFFF):
            return self.error("seq")
        self.rx_type, self.rx_seq, self.rx_len = mtype, seq, n
        self.n_rx += 1
        return mtype

    def payload(self):
        # the last good frame's values (allocates a tuple: ground side and tests)
        return struct.unpack_from(FMT[self.rx_type], self.rx, HEADER_SIZE)
