# qdrive: the cycle-time benchmark's driver, frozen into the ports/qemu MPS2_AN386 image and
# called over the raw REPL by boards/micropython/qemu/host.py (README.md there).
#
#     import qdrive; qdrive.main("cycle", "MEKF")        # prints one line: QRESULT {json}
#
# Clock: qclock.ns() = virtual ns of QEMU's `-icount shift=0` clock = guest instructions.
# Uses only the flight application's entry points: adcs.config.Config(values),
# adcs.app.ADCS(board, cfg, log=...) with .step(tick_ns), and adcs.mekf.MEKF(config) with
# predict(gyro, dt) / update(mag, sun, B_eci, s_eci, lit, albedo).  The per-function breakdown
# wraps methods of the live objects from here (the flight files are unchanged); a name that does
# not exist is skipped and so missing from the breakdown.
import gc
import json
import math

import micropython
import qclock
from ulab import numpy as np

_ns = qclock.ns
_mt = micropython.mem_total        # bytes allocated since boot (the port has MICROPY_MEM_STATS)

# scenario per measured mode: (flight-config overrides, synthetic-board keyword arguments)
_SLOW = {"rate_deg_s": (0.2, -0.15, 0.25)}
SCENARIOS = {
    "DETUMBLE": ({"start_mode": "DETUMBLE"}, {"rate_deg_s": (6.0, -5.0, 7.0)}),
    "MAG_CAL": ({"start_mode": "MAG_CAL"}, {"rate_deg_s": (2.0, -1.5, 1.8)}),
    # the same with a magnetometer sample taken every cycle (default: one per 60 s)
    "MAG_CAL_SAMPLE": ({"start_mode": "MAG_CAL", "magcal_sample_s": 1}, {"rate_deg_s": (2.0, -1.5, 1.8)}),
    "DIODE_CAL_24": ({"start_mode": "DIODE_CAL", "diodecal_filter": "diode-cal"}, _SLOW),
    "DIODE_CAL_33": ({"start_mode": "DIODE_CAL", "diodecal_filter": "simultaneous"}, _SLOW),
    "FINE_DETUMBLE": ({"start_mode": "FINE_DETUMBLE"}, _SLOW),
    "MEKF": ({"start_mode": "MEKF"}, _SLOW),
    # MEKF -> POINTING on its first estimate: no minimum time, exit sigmas at their upper bounds,
    # and pointing allowed at any sigma (so the pointing law runs, not the fallback damping)
    "POINTING": ({"start_mode": "MEKF", "mekf_min_s": 0, "mekf_sigma_att_deg": 180.0,
                  "mekf_sigma_bias_deg_s": 100.0, "pointing_max_sigma_deg": 180.0}, _SLOW),
}
TARGET = {"DIODE_CAL_24": "DIODE_CAL", "DIODE_CAL_33": "DIODE_CAL", "MAG_CAL_SAMPLE": "MAG_CAL"}
ESTIMATING = ("DIODE_CAL", "FINE_DETUMBLE", "MEKF", "POINTING")


def mount_romfs():
    # /lib/adcs/igrf14.txt for the frozen adcs.igrf (boards/micropython/qemu/mkromfs.py)
    import vfs
    import qromfs
    try:
        vfs.mount(vfs.VfsRom(qromfs.IMAGE), "/")
    except OSError:
        pass                                    # already mounted (second call in one boot)


class Acc:
    # per label: [instructions, calls, bytes allocated]
    def __init__(self):
        self.d = {}

    def add(self, label, n, b=0):
        e = self.d.get(label)
        if e is None:
            self.d[label] = [n, 1, b]
        else:
            e[0] += n
            e[1] += 1
            e[2] += b


_stack = []


def wrap(obj, name, label, acc):
    # replace the bound method obj.name by a timing wrapper (an instance attribute); False if
    # absent.  Totals are kept per call path ("caller/callee" of wrapped labels), so a function
    # called from two places shows under both.
    if obj is None:
        return False
    f = getattr(obj, name, None)
    if f is None:
        return False

    def w(*a, **k):
        _stack.append(label)
        key = "/".join(_stack)
        b0 = _mt()
        t0 = _ns()
        try:
            return f(*a, **k)
        finally:
            acc.add(key, _ns() - t0, _mt() - b0)
            _stack.pop()
    try:
        setattr(obj, name, w)
    except (AttributeError, TypeError):
        return False
    return True


class _GcProxy:
    # stands in for the gc module inside adcs.app, to time the cycle's gc.collect()
    def __init__(self, acc):
        self.acc = acc

    def collect(self):
        t0 = _ns()
        gc.collect()
        self.acc.add("/".join(_stack + ["gc.collect"]), _ns() - t0, 0)

    def __getattr__(self, name):
        return getattr(gc, name)


def _instrument(a, acc):
    # The application's components (adcs/app.py: sense, env, est, beacon) and, inside the MEKF,
    # the plain functions of adcs.mekf_models / adcs.mekf_update (wrapped once per module).
    wrap(a, "_sense", "sensing", acc)
    wrap(a.env, "update", "models", acc)
    wrap(a.env.igrf, "field_eci", "models: IGRF", acc)
    wrap(a.env, "albedo_at", "albedo", acc)
    wrap(a, "_mode_step", "mode logic", acc)
    wrap(a.est, "step", "mode: estimator", acc)
    wrap(a.est, "_export", "estimator: export", acc)
    wrap(a.beacon, "update", "telemetry", acc)
    flt = a.est.filter
    wrap(flt, "predict", "estimator: predict", acc)
    wrap(flt, "update", "estimator: update", acc)
    wrap(flt, "sigma_groups", "export: sigma_groups", acc)
    _restore_modules()
    for mod, name, label in _module_funcs():
        _orig_funcs[(mod, name)] = getattr(mod, name)
        wrap(mod, name, label, acc)
    kf = getattr(flt, "_kf", None)
    wrap(kf, "predict", "predict: SqrtKF QR", acc)
    wrap(kf, "update", "update: SqrtKF QRs", acc)
    import adcs.app as app_mod
    if not isinstance(getattr(app_mod, "gc", None), _GcProxy):
        app_mod.gc = _GcProxy(acc)


_orig_funcs = {}


def _module_funcs():
    import adcs.mekf_models as mm
    import adcs.mekf_update as mu
    return ((mm, "_predict_factor", "predict: factor"), (mm, "mag_rows", "update: magnetometer rows"),
            (mm, "sun_rows", "update: diode rows"), (mu, "_batch", "update: batch"),
            (mu, "_block_chi2", "update: chi-square gate"), (mu, "_apply", "update: apply"))


def _restore_modules():
    for (mod, name), f in _orig_funcs.items():
        setattr(mod, name, f)
    _orig_funcs.clear()


def _uninstrument():
    import adcs.app as app_mod
    app_mod.gc = gc
    _restore_modules()


class _Log:
    def __init__(self):
        self.n = 0
        self.last = []

    def __call__(self, msg):
        self.n += 1
        self.last.append(str(msg))
        if len(self.last) > 6:
            self.last.pop(0)


def _board(kw):
    import qboard
    return qboard.Board(**kw)


def cycle(name, n=5, n_wrapped=3, max_warm=30):
    # Instructions of one ADCS.step per measured cycle in scenario ``name``, minus the synthetic
    # board's truth model (wait_until), after warm-up into the target mode with the estimator
    # initialised; then n_wrapped more cycles with the breakdown wrappers in place.
    from adcs import config
    from adcs.app import ADCS
    overrides, bkw = SCENARIOS[name]
    values = {"cal_path": "", "status_every": 0}
    values.update(overrides)
    cfg = config.Config(values)
    if cfg.errors:
        raise ValueError("config rejected: %r" % (cfg.errors,))
    board = _board(bkw)
    bacc = Acc()
    wrap(board, "wait_until", "board", bacc)
    log = _Log()
    gc.collect()
    free0 = gc.mem_free()
    t0 = _ns()
    a = ADCS(board, cfg, log=log)
    init_instr = _ns() - t0 - _take(bacc)
    target = TARGET.get(name, name)
    period = int(cfg.cycle_ms) * 1000000
    tick = board.time_ns()
    warm = 0

    def ready():
        if a.mode_name != target:
            return False
        if target in ESTIMATING:
            est = a.est.filter
            return est is not None and est.initialized and a.cycle >= 2
        return a.cycle >= 2

    alloc = []

    def one():
        nonlocal tick
        board.wait_until(tick)
        _take(bacc)
        b0 = _mt()
        c0 = _ns()
        a.step(tick)
        c = _ns() - c0
        b = _mt() - b0
        ci, cb = _take2(bacc)              # the board's truth model, not the flight code's
        alloc.append(b - cb)
        tick += period
        return c - ci

    while not ready():
        if warm >= max_warm:
            raise RuntimeError("%s: not in %s after %d cycles (mode %s, events %r)"
                               % (name, target, warm, a.mode_name, log.last))
        one()
        warm += 1
    gc.collect()
    free_run = gc.mem_free()
    cycles = []
    modes = []
    for _ in range(n):
        cycles.append(one())
        modes.append(a.mode_name)
    acc = Acc()
    _instrument(a, acc)
    wcycles = []
    for _ in range(n_wrapped):
        wcycles.append(one())
        modes.append(a.mode_name)
    _uninstrument()
    est = a.est.filter
    na = len(alloc)
    return {"scenario": name, "mode": target, "modes": modes, "cycles": cycles,
            "alloc_bytes": alloc[na - n - n_wrapped:na - n_wrapped],
            "wrapped_cycles": wcycles, "n_wrapped": n_wrapped, "parts": acc.d, "warm": warm,
            "init_instr": init_instr, "mem_free_before": free0, "mem_free_run": free_run,
            "n_states": getattr(est, "n", 0) if est is not None else 0,
            "est_mode": getattr(est, "mode", None) if est is not None else None,
            "rejected": _rejected(est), "faults": a.faults, "mem_errors": a.mem_errors,
            "events": log.last}


def magcal_solve(samples=186, max_cycles=400):
    # MAG_CAL with one sample per cycle until the batch solve (adcs.magcal) runs: the solve's
    # cycle is the largest; returns every cycle's instructions and the cycle index of the solve
    from adcs import config
    from adcs.app import ADCS
    cfg = config.Config({"cal_path": "", "status_every": 0, "start_mode": "MAG_CAL",
                         "magcal_sample_s": 1, "magcal_samples": samples})
    # a body rate plus a turn about an inertial axis: the samples cover the sphere in 186 s
    board = _board({"rate_deg_s": (2.0, -1.5, 1.8), "rate_N_deg_s": (0.0, 1.5, 1.0)})
    bacc = Acc()
    wrap(board, "wait_until", "board", bacc)
    log = _Log()
    a = ADCS(board, cfg, log=log)
    period = int(cfg.cycle_ms) * 1000000
    tick = board.time_ns()
    cycles = []
    k_solve = None
    while len(cycles) < max_cycles:
        tries = a.cal.magcal_tries
        board.wait_until(tick)
        _take(bacc)
        c0 = _ns()
        a.step(tick)
        cycles.append(_ns() - c0 - _take(bacc))
        tick += period
        # the solve ran: a try was counted, or MAG_CAL ended
        if a.cal.magcal_tries != tries or a.mode_name != "MAG_CAL":
            k_solve = len(cycles) - 1
            break
    return {"samples": samples, "cycles": cycles, "solve_cycle": k_solve, "mode_after": a.mode_name,
            "magcal_done": a.cal.magcal_done, "faults": a.faults, "mem_errors": a.mem_errors,
            "events": log.last, "mem_free": gc.mem_free()}


def _take2(acc):
    # (instructions, bytes) of the board's wait_until since the last call (then cleared)
    v = 0
    b = 0
    for k in acc.d:
        if k == "board" or k.endswith("/board"):
            v += acc.d[k][0]
            b += acc.d[k][2]
    acc.d.clear()
    return v, b


def _take(acc):
    return _take2(acc)[0]


def _rejected(est):
    if est is None:
        return None
    f = getattr(est, "rejected_total", None)
    return f() if f is not None else None


def filt(kind, n=5, warm=10, n_wrapped=2):
    # adcs.mekf.MEKF alone: instructions of predict and of update per step, median of n, on the
    # synthetic board's readings (tumbling at ~3 deg/s, sunlit), after warm steps
    from adcs.mekf import MEKF
    board = _board({"rate_deg_s": (2.0, -1.5, 1.8)})
    gc.collect()
    f = MEKF({"mode": kind})
    g = np.zeros(3)
    m = np.zeros(3)
    s = np.zeros(6)
    t = board.time_ns()
    pred = []
    upd = []
    codes = []
    alloc = []
    acc = Acc()
    for k in range(warm + n + n_wrapped):
        if k == warm + n:
            kf = getattr(f, "_kf", None)
            wrap(kf, "predict", "predict: SqrtKF QR", acc)
            wrap(kf, "update", "update: SqrtKF QRs", acc)
            wrap(f, "_mag_rows", "update: magnetometer rows", acc)
            wrap(f, "_sun_rows", "update: diode rows", acc)
        t += 1000000000
        board.wait_until(t)
        board.read_gyro(g)
        board.read_mag(m)
        board.read_sun(s)
        lit = 1.0 if board.lit else 0.0
        b0 = _mt()
        c0 = _ns()
        if k > 0 and f.initialized:
            f.predict(g, 1.0)
        c1 = _ns()
        b1 = _mt()
        r = f.update(m, s, board.B_N, board.s_N, lit, None)
        c2 = _ns()
        b2 = _mt()
        if warm <= k < warm + n:
            pred.append(c1 - c0)
            upd.append(c2 - c1)
            codes.append(r)
            alloc.append((b1 - b0, b2 - b1))
    return {"kind": kind, "n_states": f.n, "predict": pred, "update": upd, "codes": codes, "alloc_bytes": alloc,
            "parts": acc.d, "n_wrapped": n_wrapped, "rejected": _rejected(f), "mem_free": gc.mem_free()}


# ---- the naive square-root step on ulab's own qr (ground/benchmarks/bench_sqrkf.py) ------------
def _lcg(seed):
    x = [seed & 0x7FFFFFFF]

    def u():
        x[0] = (1103515245 * x[0] + 12345) & 0x7FFFFFFF
        return x[0] / 1073741824.0 - 1.0
    return u


def naive_problem(n=33, seed=3):
    # bench_sqrkf's shapes: 33 states (attitude 3, bias 3, diodes 18, magnetometer 9), its SIG
    # and SQRT_W; S0 = upper-triangular factor with small off-diagonal terms; A = I except the
    # attitude rows; a magnetometer (3 rows) and a diode (6 rows) batch with random Jacobians
    u = _lcg(seed)
    d2r = math.pi / 180.0
    sig = [8 * d2r] * 3 + [1e-5] * 3 + [0.15] * 6 + [4 * d2r] * 12 + [0.2] * 3 + [4 * d2r] * 3 + [1.0] * 3
    sw = [5e-4] * 3 + [5e-7] * 3 + [1e-5] * 6 + [0.01 * d2r] * 12 + [1e-5] * 9
    S = np.zeros((n, n))
    for i in range(n):
        S[i, i] = sig[i]
        for j in range(i + 1, n):
            S[i, j] = 0.1 * sig[j] * u()
    A = np.eye(n)
    w = (0.05 * u(), 0.05 * u(), 0.05 * u())
    A[0, 1], A[0, 2], A[1, 2] = w[2], -w[1], w[0]
    A[1, 0], A[2, 0], A[2, 1] = -w[2], w[1], -w[0]
    for i in range(3):
        A[i, 3 + i] = -1.0
    GQ = np.zeros((n, n))
    for i in range(n):
        GQ[i, i] = sw[i]
    meas = []
    for m, sv, cols in ((3, 0.5, ((0, 3, 30.0), (24, 33, 10.0))), (6, 0.01, ((0, 3, 0.7), (6, 24, 0.7)))):
        H = np.zeros((m, n))
        for r in range(m):
            for c0, c1, sc in cols:
                for c in range(c0, c1):
                    H[r, c] = sc * u()
        GR = np.zeros((m, m))
        for r in range(m):
            GR[r, r] = sv
        z = np.array([2 * sv * u() for _ in range(m)])
        meas.append((H, GR, z))
    return S, A, GQ, meas


def naive_step(S, A, GQ, meas):
    # bench_sqrkf.naive_step, line for line (ulab qr, cholesky, inv; sequential batches)
    n = S.shape[0]
    _, S = np.linalg.qr(np.concatenate((np.dot(S, A.T), GQ), axis=0))
    dx = None
    for H, GR, z in meas:
        SH = np.dot(S, H.T)
        W = np.dot(SH.T, SH) + np.dot(GR.T, GR)
        Li = np.linalg.inv(np.linalg.cholesky(W))
        K = np.dot(np.dot(S.T, SH), np.dot(Li.T, Li))
        dx = np.dot(K, z)
        IKH = np.eye(n) - np.dot(K, H)
        _, S = np.linalg.qr(np.concatenate((np.dot(S, IKH.T), np.dot(GR, K.T)), axis=0))
    return S, dx


def naive():
    S, A, GQ, meas = naive_problem()
    gc.collect()
    out = {}
    for label, ms in (("mag 3 + diodes 6", meas), ("diodes 6 (as quoted)", meas[1:])):
        c = []
        for _ in range(2):
            gc.collect()
            c0 = _ns()
            S2, dx = naive_step(S, A, GQ, ms)
            c.append(_ns() - c0)
        out[label] = c
    # the ulab primitives the step is made of
    X = S + 0.0
    B66 = np.concatenate((X, GQ), axis=0)
    prim = {}
    for label, fn in (("dot 33x33 . 33x33", lambda: np.dot(X, X)),
                      ("qr 66x33", lambda: np.linalg.qr(B66)),
                      ("cholesky 6x6", lambda: np.linalg.cholesky(np.eye(6))),
                      ("a[i] = x, 1-D float array", lambda: _elem_write(100)),
                      ("x = a[i], 1-D float array", lambda: _elem_read(100)),
                      ("M[i, j] = x, 2-D float array", lambda: _elem2_write(100)),
                      ("x = M[i, j], 2-D float array", lambda: _elem2_read(100)),
                      ("l[i] = x, Python list", lambda: _list_write(100)),
                      ("x * y, Python floats", lambda: _float_mul(100)),
                      ("np.dot(3x3, 3)", lambda: _small_dot(100)),
                      ("v * 2.0, 3-vector", lambda: _small_mul(100))):
        gc.collect()
        c0 = _ns()
        k = fn()
        prim[label] = (_ns() - c0) // (k if isinstance(k, int) else 1)
    gc.collect()
    return {"naive": out, "primitives": prim, "mem_free": gc.mem_free()}


# per-operation costs of small-array work (loops of k; per operation, the loop's own ~170
# instructions per iteration included)
def _elem_write(k):
    v = np.zeros(6)
    for _ in range(k):
        v[2] = 0.5
    return k


def _elem_read(k):
    v = np.zeros(6)
    for _ in range(k):
        x = v[2]
    return k


def _elem2_write(k):
    M = np.zeros((3, 3))
    for _ in range(k):
        M[1, 2] = 0.5
    return k


def _elem2_read(k):
    M = np.zeros((3, 3))
    for _ in range(k):
        x = M[1, 2]
    return k


def _list_write(k):
    v = [0.0] * 6
    for _ in range(k):
        v[2] = 0.5
    return k


def _float_mul(k):
    x = 1.5
    y = 0.5
    for _ in range(k):
        x * y
    return k


def _small_dot(k):
    M = np.eye(3)
    v = np.ones(3)
    for _ in range(k):
        np.dot(M, v)
    return k


def _small_mul(k):
    v = np.ones(3)
    for _ in range(k):
        v * 2.0
    return k


def loop_n(n):
    # instructions of an empty `for _ in range(n)` loop
    c0 = _ns()
    for _ in range(n):
        pass
    return _ns() - c0


def while_n(n):
    c0 = _ns()
    i = 0
    while i < n:
        i += 1
    return _ns() - c0


def validate():
    # qclock.spin(n): exactly 2 instructions per iteration; a Python loop: constant per iteration
    spin = []
    for n in (10000, 100000, 1000000, 10000000):
        c0 = _ns()
        qclock.spin(n)
        spin.append((n, _ns() - c0))
    # loop bounds computed at run time: an int above 8191 stored in a frozen constant (a tuple
    # here) is frozen as a long-int object by mpy-tool, and every comparison with it is then a
    # long-int operation (~+125 instructions); "loop_frozen_bound" shows that effect
    ns3 = [10 ** k for k in (3, 4, 5)]
    loop = [(n, loop_n(n)) for n in ns3]
    wloop = [(n, while_n(n)) for n in ns3]
    lfz = [(n, loop_n(n)) for n in (1000, 10000, 100000)]
    empty = []
    for _ in range(5):
        c0 = _ns()
        c1 = _ns()
        empty.append(c1 - c0)
    acc = Acc()

    class _T:
        def f(self):
            return None
    t = _T()
    c0 = _ns()
    for _ in range(100):
        t.f()
    plain = _ns() - c0
    wrap(t, "f", "f", acc)
    c0 = _ns()
    for _ in range(100):
        t.f()
    wrapped = _ns() - c0
    return {"spin": spin, "loop": loop, "while": wloop, "loop_frozen_bound": lfz, "clock_read": empty, "tick_ns": qclock.TICK_NS,
            "wrap_overhead_per_call": (wrapped - plain) // 100}


def main(what, arg=None, **kw):
    mount_romfs()
    gc.collect()
    if what == "cycle":
        r = cycle(arg, **kw)
    elif what == "filter":
        r = filt(arg, **kw)
    elif what == "magcal":
        r = magcal_solve(**kw)
    elif what == "naive":
        r = naive()
    elif what == "validate":
        r = validate()
    else:
        raise ValueError("qdrive.main: unknown %r (cycle, filter, magcal, naive, validate)" % (what,))
    print("QRESULT " + json.dumps(r))
