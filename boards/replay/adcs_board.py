# ``adcs_board.Board`` that plays back a recorded board tape (boards/README.md interface).
#
# A twin mission recorded by boards/twin/recorder.py (every board call the flight made, in
# order, with what the board returned) is replayed through firmware/code.py's main() on the
# device interpreter (boards/micropython/): each call takes the next tape record, checks that
# the flight made the same call (same kind; the same wait_until target), and hands back the
# recorded result.  read_* results are copied into the flight's arrays as float32 bytes, never
# through a Python float (which is 30-bit on the device), so the flight sees exactly what it saw
# on the twin.  When the flight makes another call than the twin did, the board raises
# ReplayDivergence (a BaseException, like the twin's MissionComplete, so the flight's fault
# isolation lets it through); at the end of the tape it raises ReplayEnd.
#
# Pure CircuitPython-compatible Python (struct, json, ulab); runs on the device interpreter and
# on the twin's shim alike.
#
# Tape: TAPE_MAGIC, one line of JSON (the flight config as a dict, the recorded board's name,
# what was flown), then records, each a one-byte tag:
#   b't' time_ns()          '<q' the returned ns
#   b'g' read_gyro(out)     '<B' ok, then 3 float32 when ok
#   b'm' read_mag(out)      '<B' ok, then 3 float32 when ok
#   b's' read_sun(out)      '<B' ok, then 6 float32 when ok
#   b'p' read_position(out) '<B' ok, then 3 float32 when ok
#   b'c' coils_off()
#   b'd' set_dipole(m)      3 float32, what the flight commanded
#   b'w' wait_until(t)      '<q' the target the flight asked for
#   b'E' end of mission (after the last wait_until)
import gc
import json
import struct

from ulab import numpy as np

TAPE_MAGIC = b"ADCSTAPE1\n"
NAMES = {"t": "time_ns", "g": "read_gyro", "m": "read_mag", "s": "read_sun", "p": "read_position",
         "c": "coils_off", "d": "set_dipole", "w": "wait_until", "E": "end of tape"}


class ReplayEnd(BaseException):
    # the tape is over (the twin's mission ended here)
    pass


class ReplayDivergence(BaseException):
    # the flight made another board call than the twin did at this point of the tape
    pass


def read_header(f):
    # -> the tape's header dict; f positioned at the first record
    m = f.read(len(TAPE_MAGIC))
    if m != TAPE_MAGIC:
        raise ValueError("not a board tape (magic %r)" % (m,))
    line = f.readline()
    return json.loads(line)


class Board:
    name = "replay"

    def __init__(self, f, out=None, probe_every=0):
        # f: the tape, opened 'rb'; out: a flight_out.FlightOut (its hook becomes on_cycle);
        # probe_every > 0: after every that many cycles' garbage collection, print the heap
        # (micropython.mem_info(): free, largest allocated and largest free block) and keep the
        # smallest gc.mem_free() seen after a collection (mem_free_min); a measurement aid
        self.f = f
        self.header = read_header(f)
        self.name = self.header.get("board_name", "replay")
        self.out = out
        self.n_calls = 0
        self.cycles = 0
        self._tag = bytearray(1)
        self._b8 = bytearray(8)
        self._b12 = bytearray(12)
        self._b24 = bytearray(24)
        self._pending = None
        self.probe_every = probe_every
        self._probe = False
        self.mem_free_min = None
        if out is not None:
            self.on_cycle = self._hook

    def _hook(self, adcs):
        self.cycles += 1
        self.out.hook(adcs)
        if self.probe_every and self.cycles % self.probe_every == 0:
            self._probe = True       # at the next time_ns(): after this cycle's gc.collect()

    def _heap_probe(self):
        self._probe = False
        f = gc.mem_free()
        if self.mem_free_min is None or f < self.mem_free_min:
            self.mem_free_min = f
        try:
            import micropython
            print("HEAP cycle", self.cycles, "mem_free", f)
            micropython.mem_info()
        except (ImportError, AttributeError):
            pass

    # -- tape ------------------------------------------------------------------------------
    def _next(self):
        if self._pending is not None:
            t = self._pending
            self._pending = None
            return t
        if self.f.readinto(self._tag) != 1:
            raise ReplayDivergence("tape ends without an end record after call %d" % self.n_calls)
        return chr(self._tag[0])

    def _expect(self, tag):
        t = self._next()
        self.n_calls += 1
        if t != tag:
            if t == "E":
                raise ReplayEnd("tape over at call %d (the flight called %s)" % (self.n_calls, NAMES[tag]))
            raise ReplayDivergence("call %d (cycle %d): the flight called %s, the twin called %s"
                                   % (self.n_calls, self.cycles, NAMES[tag], NAMES.get(t, repr(t))))

    def _read(self, buf):
        if self.f.readinto(buf) != len(buf):
            raise ReplayDivergence("tape truncated at call %d" % self.n_calls)
        return buf

    def _int(self):
        return struct.unpack_from("<q", self._read(self._b8), 0)[0]

    def _fill(self, out, buf):
        # the recorded float32 values into out, bit for bit (no Python float in between)
        out[0:len(buf) // 4] = np.frombuffer(self._read(buf), dtype=np.float)

    def _reading(self, tag, out, buf):
        self._expect(tag)
        if self.f.readinto(self._tag) != 1:
            raise ReplayDivergence("tape truncated at call %d" % self.n_calls)
        ok = self._tag[0] != 0
        if ok:
            self._fill(out, buf)
        return ok

    # -- the interface ------------------------------------------------------------------------
    def time_ns(self):
        if self._probe:
            self._heap_probe()
        self._expect("t")
        return self._int()

    def read_gyro(self, out):
        return self._reading("g", out, self._b12)

    def read_mag(self, out):
        return self._reading("m", out, self._b12)

    def read_sun(self, out):
        return self._reading("s", out, self._b24)

    def read_position(self, out):
        return self._reading("p", out, self._b12)

    def set_dipole(self, m):
        # the command itself is compared cycle by cycle (flight_out: adcs.dipole); here only
        # that the flight actuated where the twin did
        self._expect("d")
        self._read(self._b12)
        return True

    def coils_off(self):
        self._expect("c")
        return True

    def wait_until(self, t_ns):
        self._expect("w")
        want = self._int()
        if int(t_ns) != want:
            raise ReplayDivergence("call %d (cycle %d): wait_until(%d), the twin waited until %d"
                                   % (self.n_calls, self.cycles, int(t_ns), want))
        t = self._next()
        if t == "E":
            raise ReplayEnd("end of tape after %d calls, %d cycles" % (self.n_calls, self.cycles))
        self._pending = t
        return True
