# ``adcs_board.Board`` over the processor-in-the-loop link (boards/link/README.md): the board
# interface (boards/README.md) answered by a host that runs the truth simulator (ground/pil_host.py,
# `adcs pil`), through compact framed messages on a byte stream (boards/link/link_protocol.py).
#
# Lock-step, the host is the clock: every wait_until(t) sends one REQ frame (the actuator state the
# flight set since the last one: coils off, or energised with a dipole; the target t; the cycle's
# sequence number) and takes one SENS frame back (time_ns and every sensor with its ok bit, sampled
# by the host after stepping the simulation to t).  read_* and time_ns answer from that frame; the
# ADCS's on_cycle hook sends one TLM frame (its flight outputs) so the host records them next to
# truth.  A link error (timeout, truncated frame, bad CRC, wrong version, length, type or sequence)
# is counted in ``errors`` and makes the next reads return False, as a bus error does; the ADCS
# carries on.  An END frame raises LinkEnd (a BaseException, like the twin's MissionComplete, so
# the flight's fault isolation lets it through).
#
# The stream: anything with write(buf) and readinto(mv) that returns 0/None on its timeout:
# ``usb_cdc.data`` on a real PyCubed (Board() picks it, with ``timeout`` set), a pipe to the host on
# the desktop (boards/link/pil_main.py).  CircuitPython-compatible: struct and ulab only; the frame
# buffers are preallocated and payloads packed/unpacked in place.
import struct

from ulab import numpy as np

try:
    import link_protocol as P           # on the drive / frozen
except ImportError:
    from boards.link import link_protocol as P   # desktop package layout (tests on the shim)


class LinkEnd(BaseException):
    # the host ended the mission
    pass


def default_stream(timeout_s=2.0):
    # the PyCubed's USB data port (enabled by firmware/boot.py)
    import usb_cdc
    s = usb_cdc.data
    if s is None:
        raise RuntimeError("usb_cdc.data is not enabled (firmware/boot.py)")
    s.timeout = timeout_s
    return s


class Board:
    name = "link"
    tc_port = None          # the data port carries the link: no telecommands on it (adcs/telecommand.py)

    def __init__(self, stream=None, timeout_s=2.0, hello_tries=5):
        self.link = P.Link(stream if stream is not None else default_stream(timeout_s))
        self.seq = 0
        self.coils_on = False
        self._act = 0                   # F_SET / F_OFF / F_OFF_LAST since the last request
        self._dip = [0.0, 0.0, 0.0]
        self._t_ns = 0
        self._ok = 0                    # ok bits of the last good SENS frame (0: none / link error)
        self._fresh = False             # a sample was asked for since time last moved
        self.cycles = 0
        self.ended = False
        # the SENS frame's float32 blocks, as views made once (ulab's frombuffer wants the exact
        # buffer: it refuses a buffer whose size is not a multiple of 4 even with count/offset)
        mv = memoryview(self.link.rx)
        h = P.HEADER_SIZE
        self._views = {P.OK_GYRO: mv[h + P.SENS_GYRO:h + P.SENS_GYRO + 12],
                       P.OK_MAG: mv[h + P.SENS_MAG:h + P.SENS_MAG + 12],
                       P.OK_SUN: mv[h + P.SENS_SUN:h + P.SENS_SUN + 24],
                       P.OK_POS: mv[h + P.SENS_POS:h + P.SENS_POS + 12]}
        for _ in range(hello_tries):    # the host's time (flags clear), so that time_ns is right from the start
            if self._exchange(0, 0):
                break

    @property
    def errors(self):
        return self.link.errors

    @property
    def link_errors(self):
        return self.link.n_errors

    # -- the exchange -------------------------------------------------------------------------
    def _exchange(self, flags, target_ns):
        # one REQ out, one SENS (or END) in; -> True when a good sensor frame came back
        L = self.link
        self.seq = (self.seq + 1) & 0xFFFF
        tx = L.tx
        n = P.pack_header(tx, P.REQ, self.seq)
        d = self._dip
        struct.pack_into(P.FMT[P.REQ], tx, P.HEADER_SIZE, flags, d[0], d[1], d[2], target_ns)
        L.send(P.seal(tx, n))
        self._act = 0
        t = L.recv(P.SENS, self.seq)
        if t is None:
            self._ok = 0
            return False
        if t == P.END:
            self.ended = True
            raise LinkEnd("host ended the mission at request %d" % self.seq)
        rx = L.rx
        self._t_ns = struct.unpack_from("<q", rx, P.HEADER_SIZE)[0]
        self._ok = rx[P.HEADER_SIZE + 8]
        return True

    def _copy(self, bit, out, n):
        # the frame's float32 values into out, bit for bit (no 30-bit Python float between).  The
        # first read after time moved asks the host for a sample (one exchange; the other reads of
        # the cycle use the same frame), so the sensors are sampled when the flight reads them
        if not self._fresh:
            self._fresh = True
            self._exchange(P.F_SAMPLE | self._act, 0)
        if not self._ok & bit:
            return False
        out[0:n] = np.frombuffer(self._views[bit], dtype=np.float)
        return True

    # -- the interface ------------------------------------------------------------------------
    def time_ns(self):
        return self._t_ns

    def read_gyro(self, out):
        return self._copy(P.OK_GYRO, out, 3)

    def read_mag(self, out):
        return self._copy(P.OK_MAG, out, 3)

    def read_sun(self, out):
        return self._copy(P.OK_SUN, out, 6)

    def read_position(self, out):
        return self._copy(P.OK_POS, out, 3)

    def set_dipole(self, m):
        d = self._dip
        on = False
        for i in range(3):
            v = float(m[i])
            d[i] = v
            if v != 0.0:
                on = True
        self.coils_on = on
        self._act = (self._act | P.F_SET) & ~P.F_OFF_LAST
        return True

    def coils_off(self):
        self.coils_on = False
        self._act |= P.F_OFF | P.F_OFF_LAST
        return True

    def wait_until(self, t_ns):
        t_ns = int(t_ns)
        self._fresh = False
        ok = self._exchange(P.F_WAIT | self._act, t_ns)
        if not ok and t_ns > self._t_ns:
            self._t_ns = t_ns           # the link is down: the time the flight asked for has come
        return True

    def on_cycle(self, adcs):
        # the cycle's flight outputs to the host (TLM frame, same sequence number as the last REQ)
        self.cycles += 1
        L = self.link
        tx = L.tx
        n = P.pack_header(tx, P.TLM, self.seq)
        q = adcs.q_est
        b = adcs.bias_est
        m = adcs.dipole
        est = adcs.est
        re = adcs.read_errors
        struct.pack_into(P.FMT[P.TLM], tx, P.HEADER_SIZE, adcs.cycle & 0xFFFFFFFF, adcs.mode,
                         1 if est.ready else 0, min(adcs.mem_errors, 65535), min(adcs.faults, 65535),
                         min(re, 65535), min(L.n_errors, 65535), max(0, int(adcs.mem_free)),
                         q[0], q[1], q[2], q[3], b[0], b[1], b[2], m[0], m[1], m[2], adcs.sigma_att_deg)
        L.send(P.seal(tx, n))
