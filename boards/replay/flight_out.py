# Flight outputs of a mission, one record per ADCS cycle, written by the board hook
# ``board.on_cycle(adcs)``; the same file format on the device interpreter (boards/replay/
# adcs_board.py) and on the twin (boards/twin/recorder.py), so that the two runs compare
# cycle by cycle (boards/twin/replay_compare.py).  CircuitPython-compatible: struct, json and
# ulab only; float32 values are written as their bytes (arrays through tobytes(), Python
# floats with struct '<f'), so nothing is lost on the way out.
#
# Uses only the ADCS attributes named in boards/micropython/README.md (mode, q_est, bias_est,
# dipole, sigma_att_deg, cycle, mem_errors, faults, mag_params, C_est, alpha_est, eps_est,
# timeline, events).
#
# File: MAGIC, then records, each a one-byte tag:
#   b'C' cycle record: '<IBHH' (cycle, mode, mem_errors, faults), q_est 4 f32, bias_est 3 f32,
#        dipole 3 f32, sigma_att_deg f32                                       (CYCLE_SIZE bytes)
#   b'F' final: '<B' has mag_params, 9 f32; '<B' has diode parameters, C_est, alpha_est,
#        eps_est 6 f32 each; '<I' n + n bytes of JSON {"timeline": [[t_ns, mode]...],
#        "events": [[t_ns, id, text]...]}
#   b'X' '<H' n + n bytes of UTF-8: why the run stopped early (divergence, exception)
import json
import struct

MAGIC = b"ADCSOUT1\n"
_HEAD = "<IBHH"
CYCLE_SIZE = 1 + struct.calcsize(_HEAD) + 4 * (4 + 3 + 3 + 1)
_NAN4 = struct.pack("<f", float("nan"))


def _clip16(n):
    n = int(n)
    return 65535 if n > 65535 else (0 if n < 0 else n)


class FlightOut:
    # Writer: ``hook(adcs)`` once per cycle (the board's on_cycle), ``final(adcs)`` at the end,
    # ``stop(text)`` when the run ends early.  ``f`` is a file opened 'wb'.

    def __init__(self, f):
        self.f = f
        self._head = bytearray(1 + struct.calcsize(_HEAD))
        self._head[0] = ord("C")
        self._one = bytearray(4)
        self.adcs = None
        self.n = 0
        f.write(MAGIC)

    def _arr(self, a, n):
        # n float32 values of the array a (its bytes), NaN when a is missing
        f = self.f
        if a is None:
            for _ in range(n):
                f.write(_NAN4)
            return
        b = a.tobytes()
        if len(b) != 4 * n:
            raise ValueError("flight_out: expected %d float32 values, got %d bytes" % (n, len(b)))
        f.write(b)

    def _float(self, x):
        struct.pack_into("<f", self._one, 0, x)
        self.f.write(self._one)

    def hook(self, adcs):
        self.adcs = adcs
        h = self._head
        struct.pack_into(_HEAD, h, 1, int(adcs.cycle), int(adcs.mode), _clip16(adcs.mem_errors),
                         _clip16(adcs.faults))
        self.f.write(h)
        self._arr(adcs.q_est, 4)
        self._arr(adcs.bias_est, 3)
        self._arr(adcs.dipole, 3)
        self._float(adcs.sigma_att_deg)
        self.n += 1

    def final(self, adcs=None):
        adcs = adcs if adcs is not None else self.adcs
        f = self.f
        f.write(b"F")
        p = None if adcs is None else adcs.mag_params
        f.write(b"\x01" if p is not None else b"\x00")
        for i in range(9):
            if p is None:
                f.write(_NAN4)
            else:
                self._float(p[i])
        c = None if adcs is None else adcs.C_est
        f.write(b"\x01" if c is not None else b"\x00")
        self._arr(c, 6)
        self._arr(None if c is None else adcs.alpha_est, 6)
        self._arr(None if c is None else adcs.eps_est, 6)
        # The JSON, item by item: the harness shares the flight's heap, and the whole document
        # (a few KB in one block) could find no hole after a run that had flown in it.  Its
        # length goes in front, patched once the pieces are written.
        f.write(b"F")                      # marks the JSON part (a truncated file is seen)
        at = f.tell()
        f.write(struct.pack("<I", 0))
        n = 0
        for head, items, k in ((b'{"timeline": [', () if adcs is None else adcs.timeline, 2),
                               (b'], "events": [', () if adcs is None else adcs.events, 3)):
            f.write(head)
            n += len(head)
            for i, e in enumerate(items):
                b = json.dumps([int(e[0]), int(e[1])] if k == 2 else [int(e[0]), int(e[1]), str(e[2])]).encode()
                if i:
                    f.write(b", ")
                    n += 2
                f.write(b)
                n += len(b)
        f.write(b"]}")
        end = f.tell()
        f.seek(at)
        f.write(struct.pack("<I", n + 2))
        f.seek(end)

    def stop(self, text):
        b = str(text).encode()[:60000]
        self.f.write(b"X")
        self.f.write(struct.pack("<H", len(b)))
        self.f.write(b)
