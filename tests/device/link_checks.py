# Checks of the PIL frame codec and the link board (boards/link/), written to run unchanged on
# CPython (tests/link/test_link_codec.py imports it) and on the device interpreter (the same test
# runs it there as a script): each check prints "PASS name" or "FAIL name: why"; "DONE n" last.
import struct

try:
    import link_protocol as P                       # on the device drive
except ImportError:
    from boards.link import link_protocol as P      # CPython, repository layout


class Stream:
    # bytes to read (handed out at most `chunk` at a time, as a pipe may), written bytes collected
    def __init__(self, data=b"", chunk=5):
        self.data = bytearray(data)
        self.pos = 0
        self.chunk = chunk
        self.out = bytearray()

    def readinto(self, mv):
        n = min(len(mv), self.chunk, len(self.data) - self.pos)
        if n <= 0:
            return 0
        mv[0:n] = self.data[self.pos:self.pos + n]
        self.pos += n
        return n

    def write(self, b):
        self.out.extend(b)
        return len(b)


RESULTS = []


def check(name, cond, why=""):
    RESULTS.append((name, bool(cond)))
    print(("PASS " + name) if cond else ("FAIL %s: %s" % (name, why)))


def frame(mtype, seq, *values):
    buf = bytearray(P.MAX_FRAME)
    n = P.encode(buf, mtype, seq, *values)
    return bytes(buf[0:n])


SENS_VALUES = (123456789012345678, 0x0F, 0.01, -0.02, 0.03, 20.5, -30.25, 40.125,
               0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 6778.0, -1.5, 2.25)


def checks_codec():
    check("crc_check_value", P.crc16(b"123456789") == 0x29B1, hex(P.crc16(b"123456789")))
    check("crc_empty", P.crc16(b"") == 0xFFFF)
    f = frame(P.SENS, 7, *SENS_VALUES)
    check("frame_length", len(f) == P.HEADER_SIZE + P.SIZE[P.SENS] + P.CRC_SIZE, len(f))
    check("frame_sync", f[0] == 0xA5 and f[1] == 0x5A)
    L = P.Link(Stream(b"\x00\x13" + f))            # leading garbage is skipped
    t = L.recv(P.SENS, 7)
    v = L.payload() if t is not None else None
    same = v is not None and v[0] == SENS_VALUES[0] and v[1] == SENS_VALUES[1]
    if same:
        for i in range(2, len(v)):
            x = struct.unpack("<f", struct.pack("<f", SENS_VALUES[i]))[0]
            if v[i] != x:
                same = False
    check("round_trip_sens", t == P.SENS and same and L.n_errors == 0, (t, v, L.errors))
    req = (P.F_WAIT | P.F_SET, 0.125, -0.25, 0.0625, 9000000000)
    L = P.Link(Stream(frame(P.REQ, 65535, *req)))
    t = L.recv(P.REQ)
    check("round_trip_req", t == P.REQ and L.payload() == req and L.rx_seq == 65535, L.errors)
    tlm = (42, 6, 1, 0, 0, 3, 1, 150000) + (1.0, 0.0, 0.0, 0.0) + (0.0009765625, -0.001953125, 0.00390625) + (0.5, 0.25, 0.125) + (0.75,)
    L = P.Link(Stream(frame(P.TLM, 3, *tlm)))
    check("round_trip_tlm", L.recv(P.TLM, 3) == P.TLM and L.payload() == tlm, L.errors)
    # each corruption class: rejected (None) and counted under its own name, nothing raised
    bad_crc = bytearray(f)
    bad_crc[P.HEADER_SIZE + 3] ^= 0x40
    bad_ver = bytearray(f)
    bad_ver[2] = P.VERSION + 1
    struct.pack_into("<H", bad_ver, len(bad_ver) - 2, P.crc16(bad_ver, 2, len(bad_ver) - 2))
    bad_len = bytearray(f)
    bad_len[6] = (P.SIZE[P.SENS] - 4) & 0xFF
    cases = (("crc", bytes(bad_crc), 7, P.SENS),
             ("version", bytes(bad_ver), 7, P.SENS),
             ("length", bytes(bad_len), 7, P.SENS),
             ("seq", f, 8, P.SENS),
             ("type", f, 7, P.REQ),
             ("truncated", f[:-5], 7, P.SENS),
             ("truncated", f[:5], 7, P.SENS),
             ("timeout", b"", 7, P.SENS))
    for kind, data, seq, want in cases:
        L = P.Link(Stream(data))
        try:
            t = L.recv(want, seq)
            check("reject_%s_%d" % (kind, len(data)), t is None and L.errors[kind] == 1 and L.n_errors == 1,
                  (t, L.errors))
        except Exception as e:  # noqa: BLE001
            check("reject_%s_%d" % (kind, len(data)), False, "raised %r" % (e,))
    # after a bad frame the next good one is found (resynchronisation on the sync pair)
    L = P.Link(Stream(bytes(bad_crc) + f))
    r1 = L.recv(P.SENS, 7)
    r2 = L.recv(P.SENS, 7)
    check("resync_after_crc", r1 is None and r2 == P.SENS and L.errors["crc"] == 1, (r1, r2, L.errors))


def checks_board():
    from ulab import numpy as np
    try:
        import link_board as B
    except ImportError:
        from boards.link import adcs_board as B
    T0 = SENS_VALUES[0]
    only_t = (0,) + (0.0,) * 15
    hello = frame(P.SENS, 1, T0, *only_t)                   # request 1: the host's time
    sample = frame(P.SENS, 2, *SENS_VALUES)                 # request 2: the first read's sample
    bad = bytearray(frame(P.SENS, 3, T0 + 500000000, *only_t))
    bad[12] ^= 1                                            # request 3 (wait): bad CRC
    late = frame(P.SENS, 3, T0 + 500000000, *only_t)        # request 4 (sample): request 3's answer
    v6 = list(SENS_VALUES)
    v6[0] = T0 + 1000000000
    v6[1] = P.OK_GYRO | P.OK_SUN                            # mag and position not ok
    s = Stream(hello + sample + bytes(bad) + late + frame(P.SENS, 5, T0 + 1000000000, *only_t)
               + frame(P.SENS, 6, *v6) + frame(P.END, 7, 0))
    b = B.Board(s)
    out = np.zeros(3)
    out6 = np.zeros(6)
    check("board_hello", b.time_ns() == T0 and b.read_gyro(out) and b.link_errors == 0, b.errors)
    check("board_gyro_bits", out.tobytes() == struct.pack("<3f", *SENS_VALUES[2:5]), out)
    check("board_one_sample_per_wait", b.read_mag(out) and b.read_sun(out6) and b.read_position(out)
          and b.seq == 2, b.seq)
    b.set_dipole(np.array([0.1, 0.0, -0.2]))
    b.wait_until(T0 + 500000000)                            # request 3: bad CRC
    ok = b.read_gyro(out) or b.read_mag(out) or b.read_sun(out6) or b.read_position(out)   # 4: stale
    check("board_crc_read_false", not ok and b.errors["crc"] == 1 and b.time_ns() == T0 + 500000000, b.errors)
    check("board_seq_read_false", b.errors["seq"] == 1 and b.seq == 4 and b.link_errors == 2, b.errors)
    b.coils_off()
    b.wait_until(T0 + 1000000000)                           # requests 5 and 6: good, two ok bits clear
    check("board_ok_bits", b.read_gyro(out) and b.read_sun(out6) and not b.read_mag(out)
          and not b.read_position(out) and b.time_ns() == v6[0], b.errors)
    try:
        b.wait_until(T0 + 2000000000)                       # request 7: END
        check("board_end", False, "no LinkEnd")
    except B.LinkEnd:
        check("board_end", b.ended)
    # what the board sent: the coil calls with the request that follows them, samples flagged
    L = P.Link(Stream(bytes(s.out)))
    reqs = []
    while L.recv(P.REQ) == P.REQ:
        reqs.append((L.rx_seq, L.payload()))
    want = [0, P.F_SAMPLE, P.F_WAIT | P.F_SET, P.F_SAMPLE, P.F_WAIT | P.F_OFF | P.F_OFF_LAST, P.F_SAMPLE, P.F_WAIT]
    check("board_requests", [r[0] for r in reqs] == [1, 2, 3, 4, 5, 6, 7] and [r[1][0] for r in reqs] == want
          and abs(reqs[2][1][1] - 0.1) < 1e-6 and abs(reqs[2][1][3] + 0.2) < 1e-6
          and reqs[2][1][4] == T0 + 500000000 and reqs[4][1][4] == T0 + 1000000000, reqs)
    b2 = B.Board(Stream(b""), hello_tries=2)      # no host at all: counted timeouts, no crash
    check("board_no_host", b2.errors["timeout"] == 2 and not b2.read_gyro(out) and b2.time_ns() == 0, b2.errors)


def main(board=True):
    checks_codec()
    if board:
        checks_board()
    print("DONE", len(RESULTS))
    return RESULTS


if __name__ == "__main__":
    main()
