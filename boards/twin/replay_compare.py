"""Compare two flight-output files (boards/replay/flight_out.py) cycle by cycle: the twin's
recording against its replay on the device interpreter.

    python -m boards.twin.replay_compare TWIN_OUT DEVICE_OUT     (exit 0 equal, 1 not, 2 bad input)

    from boards.twin import replay_compare as rc
    a, b = rc.read(twin_out), rc.read(device_out)
    diff = rc.compare(a, b)          # None when equal within tolerance, else a Difference
    print(diff)                      # names the first cycle and field that differ

Tolerances (:data:`TOL`) are float32 ones: the twin's arrays are float32 like the device's and
its ulab kernels are ulab's, but its Python scalars are float64 where the device's are 30-bit
(22-bit significand, 2.4e-7 relative), and that rounding difference is carried by the filters
from cycle to cycle.  Integers (cycle, mode, mem_errors, faults, the timeline and event times)
must be equal.  Desktop (CPython, numpy) side.
"""
import json
import math
import re
import struct
import sys

import numpy as np

from boards.replay.flight_out import CYCLE_SIZE, MAGIC

_HEAD = struct.Struct("<IBHH")
MODE_NAMES = ("BOOT", "DETUMBLE", "MAG_CAL", "DIODE_CAL", "FINE_DETUMBLE", "MEKF", "POINTING", "SAFE")

# field: (absolute, relative) tolerance; a value passes when |a - b| <= abs + rel * |a|
TOL = {
    "q_est": 0.01,              # rotation angle between the two estimates, deg (see q_angle_deg)
    "bias_est": (1e-6, 2e-3),   # rad/s (0.2 deg/h absolute; the filter's own sigma is >= 1e-4 rad/s)
    "dipole": (2e-5, 2e-3),     # A m^2 (saturation 0.1-0.2 A m^2)
    "sigma_att_deg": (1e-5, 2e-3),
    "mag_params": (1e-4, 1e-3),
    "C_est": (1e-4, 1e-3),
    "alpha_est": (1e-4, 1e-3),  # rad
    "eps_est": (1e-4, 1e-3),
}


class Record:
    """One flight-output file: per-cycle arrays, the final record, and why it stopped early."""

    def __init__(self):
        self.cycle, self.mode, self.mem_errors, self.faults = [], [], [], []
        self.q_est, self.bias_est, self.dipole, self.sigma_att_deg = [], [], [], []
        self.mag_params = None
        self.C_est = self.alpha_est = self.eps_est = None
        self.timeline, self.events = None, None
        self.stops = []
        self.final = False

    def __len__(self):
        return len(self.cycle)


def read(path):
    """Parse a flight-output file -> :class:`Record` (arrays as numpy)."""
    with open(path, "rb") as f:
        data = f.read()
    if not data.startswith(MAGIC):
        raise ValueError("%s is not a flight-output file (boards/replay/flight_out.py)" % path)
    r = Record()
    i = len(MAGIC)
    n = len(data)
    while i < n:
        tag = data[i:i + 1]
        if tag == b"C":
            if i + CYCLE_SIZE > n:
                r.stops.append("truncated cycle record")
                break
            c, m, me, fa = _HEAD.unpack_from(data, i + 1)
            v = np.frombuffer(data, dtype="<f4", count=11, offset=i + 1 + _HEAD.size).astype(float)
            r.cycle.append(c)
            r.mode.append(m)
            r.mem_errors.append(me)
            r.faults.append(fa)
            r.q_est.append(v[0:4])
            r.bias_est.append(v[4:7])
            r.dipole.append(v[7:10])
            r.sigma_att_deg.append(v[10])
            i += CYCLE_SIZE
        elif tag == b"F":
            i += 1
            has_p = data[i] != 0
            p = np.frombuffer(data, dtype="<f4", count=9, offset=i + 1).astype(float)
            i += 1 + 36
            has_c = data[i] != 0
            d = np.frombuffer(data, dtype="<f4", count=18, offset=i + 1).astype(float)
            i += 1 + 72
            r.mag_params = p if has_p else None
            if has_c:
                r.C_est, r.alpha_est, r.eps_est = d[0:6], d[6:12], d[12:18]
            if data[i:i + 1] != b"F":
                r.stops.append("truncated final record")
                break
            (ln,) = struct.unpack_from("<I", data, i + 1)
            js = json.loads(data[i + 5:i + 5 + ln].decode())
            r.timeline = [tuple(x) for x in js["timeline"]]
            r.events = [tuple(x) for x in js["events"]]
            r.final = True
            i += 5 + ln
        elif tag == b"X":
            (ln,) = struct.unpack_from("<H", data, i + 1)
            r.stops.append(data[i + 3:i + 3 + ln].decode(errors="replace"))
            i += 3 + ln
        else:
            raise ValueError("%s: unknown record tag %r at byte %d" % (path, tag, i))
    for k in ("cycle", "mode", "mem_errors", "faults"):
        setattr(r, k, np.array(getattr(r, k), dtype=np.int64))
    for k, w in (("q_est", 4), ("bias_est", 3), ("dipole", 3)):
        setattr(r, k, np.array(getattr(r, k), dtype=float).reshape(-1, w))
    r.sigma_att_deg = np.array(r.sigma_att_deg, dtype=float)
    return r


def q_angle_deg(a, b):
    """Rotation angle (deg) between quaternion rows, sign-invariant."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    na = np.linalg.norm(a, axis=-1)
    nb = np.linalg.norm(b, axis=-1)
    d = np.abs(np.sum(a * b, axis=-1)) / np.maximum(na * nb, 1e-300)
    # 2 atan2(|a x b|, a.b) would be better conditioned; at these angles the chord suffices
    return np.degrees(2.0 * np.arcsin(np.clip(np.sqrt(np.maximum(0.0, 1.0 - d * d)), 0.0, 1.0)))


class Difference:
    """The first disagreement: ``cycle`` (index in the record, None for the final record),
    ``field``, ``twin`` and ``device`` values, ``text``."""

    def __init__(self, cycle, field, twin, device, text):
        self.cycle, self.field, self.twin, self.device, self.text = cycle, field, twin, device, text

    def __str__(self):
        return self.text

    __repr__ = __str__


def _close(field, a, b, tol=TOL):
    at, rt = tol[field]
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    both_nan = np.isnan(a) & np.isnan(b)
    bad = ~both_nan & ~(np.abs(a - b) <= at + rt * np.abs(a))
    return bad


_NUM = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def _text_close(a, b, rel=2e-3, ab=2e-3):
    """Event texts equal but for the last digits of the numbers they print."""
    if _NUM.sub("#", a) != _NUM.sub("#", b):
        return False
    for x, y in zip(_NUM.findall(a), _NUM.findall(b)):
        fx, fy = float(x), float(y)
        if not (abs(fx - fy) <= ab + rel * abs(fx)):
            return False
    return True


def compare(twin, dev, tol=None):
    """None when ``dev`` equals ``twin`` within tolerance, cycle by cycle and at the end, else
    the first :class:`Difference` (the earliest cycle; within it the first field in the order
    mode, counters, q_est, bias_est, dipole, sigma_att_deg)."""
    tol = dict(TOL, **(tol or {}))          # overrides for this comparison only
    n = min(len(twin), len(dev))
    for k in range(n):
        for f in ("cycle", "mode", "mem_errors", "faults"):
            a, b = int(getattr(twin, f)[k]), int(getattr(dev, f)[k])
            if a != b:
                if f == "mode":
                    a, b = "%s (%d)" % (MODE_NAMES[a], a), "%s (%d)" % (MODE_NAMES[b], b)
                return Difference(k, f, a, b, "cycle %d: %s differs: twin %s, device %s%s"
                                  % (k, f, a, b, _where(twin, k)))
        ang = float(q_angle_deg(twin.q_est[k], dev.q_est[k]))
        if not ang <= tol["q_est"]:
            return Difference(k, "q_est", twin.q_est[k], dev.q_est[k],
                              "cycle %d: q_est differs by %.3g deg (> %.3g): twin %s, device %s%s"
                              % (k, ang, tol["q_est"], _fmt(twin.q_est[k]), _fmt(dev.q_est[k]), _where(twin, k)))
        for f in ("bias_est", "dipole", "sigma_att_deg"):
            a, b = getattr(twin, f)[k], getattr(dev, f)[k]
            bad = _close(f, a, b, tol)
            if np.any(bad):
                j = int(np.nonzero(np.atleast_1d(bad))[0][0])
                return Difference(k, f, a, b, "cycle %d: %s%s differs: twin %s, device %s (tolerance %g + %g |twin|)%s"
                                  % (k, f, "" if np.ndim(a) == 0 else "[%d]" % j, _fmt(a), _fmt(b),
                                     tol[f][0], tol[f][1], _where(twin, k)))
    if len(twin) != len(dev):
        why = "; ".join(dev.stops) or "no reason recorded"
        return Difference(n, "length", len(twin), len(dev), "the twin ran %d cycles, the device %d (device: %s)"
                          % (len(twin), len(dev), why))
    if dev.stops:
        return Difference(None, "stop", None, dev.stops, "the device run stopped early: %s" % "; ".join(dev.stops))
    if not (twin.final and dev.final):
        return Difference(None, "final", twin.final, dev.final, "final record missing (twin %s, device %s)"
                          % (twin.final, dev.final))
    if (twin.mag_params is None) != (dev.mag_params is None):
        return Difference(None, "mag_params", twin.mag_params, dev.mag_params, "mag_params: twin %s, device %s"
                          % (_fmt(twin.mag_params), _fmt(dev.mag_params)))
    if twin.mag_params is not None and np.any(_close("mag_params", twin.mag_params, dev.mag_params, tol)):
        return Difference(None, "mag_params", twin.mag_params, dev.mag_params, "mag_params differ: twin %s, device %s"
                          % (_fmt(twin.mag_params), _fmt(dev.mag_params)))
    for f in ("C_est", "alpha_est", "eps_est"):
        a, b = getattr(twin, f), getattr(dev, f)
        if (a is None) != (b is None) or (a is not None and np.any(_close(f, a, b, tol))):
            return Difference(None, f, a, b, "%s differs at the end: twin %s, device %s" % (f, _fmt(a), _fmt(b)))
    if twin.timeline != dev.timeline:
        return Difference(None, "timeline", twin.timeline, dev.timeline, "mode timeline differs: twin %s, device %s"
                          % (_timeline(twin.timeline), _timeline(dev.timeline)))
    if len(twin.events) != len(dev.events):
        return Difference(None, "events", len(twin.events), len(dev.events), "%d events on the twin, %d on the device"
                          % (len(twin.events), len(dev.events)))
    for ea, eb in zip(twin.events, dev.events):
        if ea[0] != eb[0] or ea[1] != eb[1] or not _text_close(ea[2], eb[2]):
            return Difference(None, "events", ea, eb, "event differs: twin %r, device %r" % (ea, eb))
    return None


def _fmt(v):
    if v is None:
        return "None"
    v = np.atleast_1d(np.asarray(v, float))
    return "[" + ", ".join("%.9g" % x for x in v) + "]" if v.size > 1 else "%.9g" % v[0]


def _where(r, k):
    return " (mode %s, flight cycle %d)" % (MODE_NAMES[int(r.mode[k])], int(r.cycle[k]))


def _timeline(tl):
    return ", ".join("%s@%d" % (MODE_NAMES[m], t) for t, m in tl)


def summary(twin, dev):
    """Largest differences over the whole run (for reports): dict of field -> max."""
    n = min(len(twin), len(dev))
    if n == 0:
        return {}
    out = {"cycles": n, "q_est_deg": float(np.max(q_angle_deg(twin.q_est[:n], dev.q_est[:n])))}
    for f in ("bias_est", "dipole", "sigma_att_deg"):
        a, b = getattr(twin, f)[:n], getattr(dev, f)[:n]
        d = np.abs(a - b)
        out[f] = float(np.nanmax(d)) if np.any(np.isfinite(d)) else 0.0
    out["modes"] = sorted({MODE_NAMES[int(m)] for m in twin.mode[:n]}, key=MODE_NAMES.index)
    return out


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: python -m boards.twin.replay_compare TWIN_OUT DEVICE_OUT", file=sys.stderr)
        return 2
    try:
        a, b = read(argv[0]), read(argv[1])
    except (OSError, ValueError) as e:
        print("replay_compare: %s" % e, file=sys.stderr)
        return 2
    d = compare(a, b)
    s = summary(a, b)
    print("%d cycles compared; largest differences: q_est %.3g deg, bias %.3g rad/s, dipole %.3g A m^2, "
          "sigma_att %.3g deg; modes %s" % (s.get("cycles", 0), s.get("q_est_deg", math.nan), s.get("bias_est", math.nan),
                                            s.get("dipole", math.nan), s.get("sigma_att_deg", math.nan),
                                            ", ".join(s.get("modes", []))))
    if d is None:
        print("equal within tolerance")
        return 0
    print("DIFFER: %s" % d)
    return 1


if __name__ == "__main__":
    sys.exit(main())
