"""Square-root Kalman step (firmware/lib/adcs/sqrkf.py) against a naive step built on ulab's own qr.

Problem: 33 error states (attitude 3, gyro bias 3, six diodes x (scale, azimuth, elevation) 18,
magnetometer 9), one predict, then a 3-row magnetometer and a 6-row diode update per step, with
random but well-conditioned Jacobians (seeded) and gyro-bias sigmas of 1e-5 rad/s beside ~0.1-1.

Printed per step, for both versions, on the strict twin (boards/twin/shim, float32, 30-bit scalars):
* device heap from the twin's accountant: persistent workspace, step transient peak, largest
  single allocation (the accountant counts live arrays only, i.e. as if the GC ran at once: a lower
  bound on the heap the device needs; the quoted 97-104 KiB for the naive step is the smallest heap
  that ran it on MicroPython + ulab 6.5.3, ~75 KB of it live data);
* desktop time per step (CPython + numpy shim; not a device timing);
* accuracy vs a float64 covariance-form reference (max |dP_ij| / sigma_i sigma_j after 10 steps);
* an operation count: multiplies (exact, from the algorithms' loop structure) and ulab calls
  (counted by profiling the shim entry points), and a rough Cortex-M4F instruction estimate from
  per-operation costs (stated below; calibrated on the measured ulab figures in
  ulab-on-circuitpython.md section 6.3).

Run: ``adcs bench --only sqrkf`` or ``PYTHONPATH=/work/main python -m ground.benchmarks.bench_sqrkf``.
"""
import math
import os
import sys
import time

import numpy as onp

TITLE = "square-root Kalman step, 33 states, mag 3 + diodes 6 (ours vs ulab-qr naive)"

N = 33
SIG = onp.concatenate([
    onp.full(3, math.radians(8.0)), onp.full(3, 1e-5),
    onp.full(6, 0.15), onp.full(12, math.radians(4.0)),
    onp.full(3, 0.2), onp.full(3, math.radians(4.0)), onp.full(3, 1.0),
])
SQRT_W = onp.concatenate([onp.full(3, 5e-4), onp.full(3, 5e-7), onp.full(6, 1e-5),
                          onp.full(12, math.radians(0.01)), onp.full(9, 1e-5)])

# instruction-cost model (rough; see the module docstring)
INSTR_PER_DOT_MAC = 28        # measured: ulab dot 33x33x33 = 1.02 M instructions
INSTR_PER_GIVENS_MULT = 3.9   # calibrated: ulab qr 66x33 = 2.48 M instructions / 640 k multiplies
INSTR_PER_ELEMENT = 12        # assumed: ulab binary op / copy / norm, per element


def scenario(seed=0):
    """float64 P0, A, and a generator of (C, sqrtV, z) for the mag and diode batches."""
    rng = onp.random.default_rng(seed)
    X = rng.standard_normal((N, N))
    corr = X @ X.T / N + onp.eye(N)
    d = onp.sqrt(onp.diag(corr))
    P0 = onp.diag(SIG) @ (corr / onp.outer(d, d)) @ onp.diag(SIG)
    A = onp.eye(N)
    w = rng.standard_normal(3) * 0.05
    K = onp.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    A[0:3, 0:3] = onp.eye(3) - K + 0.5 * K @ K        # ~exp(-[w]x dt), dt = 1 s
    A[0:3, 3:6] = -onp.eye(3)

    def batches():
        B = rng.standard_normal(3) * 30.0
        Cm = onp.zeros((3, N))
        Cm[:, 0:3] = -onp.array([[0.0, -B[2], B[1]], [B[2], 0.0, -B[0]], [-B[1], B[0], 0.0]])
        Cm[:, 24:33] = rng.standard_normal((3, 9)) * onp.concatenate([onp.full(6, 20.0), onp.ones(3)])
        svm = onp.full(3, 0.5)
        Cd = onp.zeros((6, N))
        Cd[:, 0:3] = rng.standard_normal((6, 3)) * 0.7
        for j in range(6):
            Cd[j, 6 + j] = 0.5 + 0.5 * rng.random()
            Cd[j, 12 + j] = 0.7 * rng.standard_normal()
            Cd[j, 18 + j] = 0.7 * rng.standard_normal()
        svd = onp.full(6, 0.01)
        return [(Cm, svm, rng.standard_normal(3) * svm * 2), (Cd, svd, rng.standard_normal(6) * svd * 2)]

    return P0, A, batches


def _u(np, x):
    x = onp.asarray(x, dtype=float)
    if x.ndim == 1:
        return np.array([float(v) for v in x])
    return np.array([[float(v) for v in row] for row in x])


def _f64(a):
    return onp.array(a.tolist(), dtype=float)


def naive_step(np, S, A, GQ, meas):
    """The naive step of ulab-on-circuitpython.md section 6.3 (ulab qr, cholesky, inv), sequential batches."""
    n = S.shape[0]
    _, S = np.linalg.qr(np.concatenate((np.dot(S, A.T), GQ), axis=0))        # R is n x n ('reduced')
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


def ref_step(P, A, meas):
    P = A @ P @ A.T + onp.diag(SQRT_W ** 2)
    for C, sv, z in meas:
        V = onp.diag(sv ** 2)
        S = C @ P @ C.T + V
        K = P @ C.T @ onp.linalg.inv(S)
        IKC = onp.eye(len(P)) - K @ C
        P = IKC @ P @ IKC.T + K @ V @ K.T
    return P


def rel_err(P, Pref):
    s = onp.sqrt(onp.diag(Pref))
    return float(onp.max(abs(P - Pref) / onp.outer(s, s)))


# ---------------------------------------------------------------- operation counts

def ours_counts(n, ms, r=None):
    """(dot MACs, elementwise ops) of SqrtKF.predict (A given as its first r rows) + update(m), m in ms."""
    r = n if r is None else r
    dot = n * n * r                                      # F A^T (top rows of A only)
    elt = 3 * n * n                                      # stack copies + zero/diag
    for j in range(n):                                   # predict QR, tail-triangular: n + 1 rows
        k = min(n + 1, 2 * n - j)
        c = n - j - 1
        dot += k * c
        elt += 2 * k * c + 2 * k
    elt += n * n                                         # copy-out
    for m in ms:
        elt += 2 * m * n                                 # whitening
        dot += n * n * m                                 # F C~^T
        elt += (n + m) * m
        for j in range(m):                               # innovation QR
            k = min(n + 1, n + m - j)
            c = m - j - 1
            dot += k * c
            elt += 2 * k * c + 2 * k
        dot += m * m * m // 2                            # G~^-1 by m back-substitutions
        dot += m * n * n + 2 * m * m * n + m * n + m * m  # B, Y, K~^T, dx, NIS
        dot += n * m * n                                 # (F C~^T) K~^T
        elt += 2 * n * n + m * n                         # Joseph stack
        for j in range(n):                               # Joseph QR, dense
            k = n + m - j
            c = n - j - 1
            dot += k * c
            elt += 2 * k * c + 2 * k
        elt += n * n
    return dot, elt


def _givens_mults(m, n):
    """ulab qr: one rotation per subdiagonal entry, applied to a row pair of R (n) and of Q^T (m)."""
    return sum(4 * (n + m) * (m - 1 - j) for j in range(n))


def naive_counts(n, ms):
    """(dot MACs, givens multiplies, elementwise ops) of naive_step."""
    dot = n ** 3
    giv = _givens_mults(2 * n, n)
    elt = 2 * n * n + 3 * (2 * n) * (2 * n)              # concatenate; Q init/copies
    for m in ms:
        dot += n * n * m                                 # S H^T
        dot += m * m * n + m ** 3                        # W
        dot += m ** 3 // 6 + m ** 3                      # cholesky, inv (Gauss-Jordan)
        dot += n * n * m + m ** 3 + n * m * m + n * m    # S^T SH, Li^T Li, K, dx
        dot += n * m * n + n ** 3 + m * m * n            # K H, S IKH^T, GR K^T
        elt += n * n + (n + m) * n + 3 * (n + m) ** 2
        giv += _givens_mults(n + m, n)
    return dot, giv, elt


def instr_estimate(dot, elt, calls, per_call, giv=0):
    return dot * INSTR_PER_DOT_MAC + giv * INSTR_PER_GIVENS_MULT + elt * INSTR_PER_ELEMENT + \
        calls * per_call


# ---------------------------------------------------------------- run

def _measure_ours(np, heap, shim_dir, P0, A, meas64, batched, repeat):
    """Heap, time, accuracy, calls of SqrtKF steps; A passed as its 3 non-identity rows."""
    from adcs.sqrkf import SqrtKF

    def join(b):
        if not batched:
            return b
        return [(onp.vstack([b[0][0], b[1][0]]), onp.concatenate([b[0][1], b[1][1]]),
                 onp.concatenate([b[0][2], b[1][2]]))]

    meas = [join(b) for b in meas64]
    measu = [[(_u(np, C), _u(np, sv), _u(np, z)) for C, sv, z in b] for b in meas]
    Atop = _u(np, A[0:3])
    with heap.measure() as setup:
        kf = SqrtKF(N, 9)
        F = _u(np, onp.linalg.cholesky(P0).T)
        swu = _u(np, SQRT_W)
        dx = np.zeros(N)

    def step(i):
        kf.predict(F, Atop, swu)
        for C, sv, z in measu[i]:
            kf.update(F, C, sv, z, dx=dx)

    with heap.measure() as first:                        # first use of each m (lazy dense buffers)
        step(0)
    with heap.measure() as st:
        step(1)
    P = ref_step(ref_step(P0, A, meas[0]), A, meas[1])
    for i in range(2, 10):
        step(i)
        P = ref_step(P, A, meas[i])
    err = rel_err(_f64(F).T @ _f64(F), P)
    t0 = time.perf_counter()
    for i in range(repeat):
        step(i % 10)
    t = (time.perf_counter() - t0) / repeat
    calls = heap.count_ulab_calls(lambda: step(0))[0]
    return dict(ws=setup.live_bytes + first.live_bytes, kfws=kf.workspace_bytes(), peak=st.peak_bytes,
                largest=st.largest_bytes, live=st.live_bytes, t=t, err=err, calls=calls)


def run(args):
    from boards.twin import shimpath

    shimpath.activate()
    from ulab import numpy as np

    from boards.twin import heap

    repeat = max(1, int(getattr(args, "repeat", 20) or 20))
    P0, A, batches = scenario(0)
    meas64 = [batches() for _ in range(10)]
    Au = _u(np, A)

    seq = _measure_ours(np, heap, shimpath.SHIM, P0, A, meas64, False, repeat)
    bat = _measure_ours(np, heap, shimpath.SHIM, P0, A, meas64, True, repeat)

    # ---- naive (ulab qr, cholesky, inv), the same two sequential batches
    measu = [[(_u(np, C), _u(np, onp.diag(sv)), _u(np, z)) for C, sv, z in b] for b in meas64]
    GQ = _u(np, onp.diag(SQRT_W))
    S = _u(np, onp.linalg.cholesky(P0).T)
    with heap.measure() as nstep:
        S, _ = naive_step(np, S, Au, GQ, measu[0])
    try:
        for i in range(1, 10):
            S, _ = naive_step(np, S, Au, GQ, measu[i])
        Pn = ref_step(P0, A, meas64[0])
        for i in range(1, 10):
            Pn = ref_step(Pn, A, meas64[i])
        naive_err = "%.1e" % rel_err(_f64(S).T @ _f64(S), Pn)
    except ValueError as exc:                            # ulab's epsilon traps
        naive_err = "failed: %s" % exc
    S2 = _u(np, onp.linalg.cholesky(P0).T)
    nrep = max(1, repeat // 4)
    t0 = time.perf_counter()
    for i in range(nrep):
        naive_step(np, S2, Au, GQ, measu[i % 10])
    t_naive = (time.perf_counter() - t0) / nrep
    calls_naive = heap.count_ulab_calls(lambda: naive_step(np, S2, Au, GQ, measu[0]))[0]
    calls_q = heap.count_ulab_calls(lambda: naive_step(np, S2, Au, GQ, measu[0][1:]))[0]

    cs = ours_counts(N, (3, 6), r=3)
    cb = ours_counts(N, (9,), r=3)
    cn = naive_counts(N, (3, 6))
    cq = naive_counts(N, (6,))                           # the quoted configuration (one 6-row update)

    kib = 1024.0
    print("   33 states, per step: predict + magnetometer (3 rows) + diodes (6 rows); gyro-bias sigma 1e-5 rad/s")
    print("   twin accountant = live arrays (as if GC ran at once): a lower bound on device heap")
    print("   %-36s %13s %13s %13s" % ("", "ours 3+6 seq", "ours 9 batch", "naive ulab qr"))

    def row(label, a, b, c, fmt):
        print("   %-36s %13s %13s %13s" % (label, fmt(a), fmt(b), fmt(c) if c is not None else "-"))

    k = lambda x: "%.1f KiB" % (x / kib)
    row("SqrtKF workspace (preallocated)", seq["kfws"], bat["kfws"], None, k)
    row("+ F, inputs, lazy m-buffers", seq["ws"], bat["ws"], None, k)
    row("step transient peak", seq["peak"], bat["peak"], nstep.peak_bytes, k)
    row("persistent + step peak", seq["ws"] + seq["peak"], bat["ws"] + bat["peak"], nstep.peak_bytes, k)
    row("largest single allocation", seq["largest"], bat["largest"], nstep.largest_bytes, k)
    row("desktop time / step (twin)", seq["t"] * 1e3, bat["t"] * 1e3, t_naive * 1e3, lambda x: "%.1f ms" % x)
    print("   %-36s %13s %13s %13s" % ("max|dP_ij|/(s_i s_j) vs f64, 10 steps", "%.1e" % seq["err"],
                                       "%.1e" % bat["err"], naive_err))
    row("multiplies: matrix products (dot)", cs[0], cb[0], cn[0], str)
    row("multiplies: ulab Givens qr", 0, 0, cn[1], str)
    row("elementwise ops", cs[1], cb[1], cn[2], str)
    row("multiplies + elementwise, total", cs[0] + cs[1], cb[0] + cb[1], cn[0] + cn[1] + cn[2], str)
    row("ulab calls / step (counted)", seq["calls"], bat["calls"], calls_naive, str)
    for pc in (1000, 3000):
        row("M4F instructions, %d/call (rough)" % pc,
            instr_estimate(cs[0], cs[1], seq["calls"], pc) / 1e6,
            instr_estimate(cb[0], cb[1], bat["calls"], pc) / 1e6,
            instr_estimate(cn[0], cn[2], calls_naive, pc, cn[1]) / 1e6, lambda x: "%.2f M" % x)
    print("   model check: naive with one 6-row update -> %.2f M instructions at 1000/call (measured ~6.97 M)"
          % (instr_estimate(cq[0], cq[2], calls_q, 1000, cq[1]) / 1e6))
    print("   cost model: %d instr/dot MAC (measured), %.1f/Givens multiply (calibrated on qr 66x33 = 2.48 M),"
          " %d/element (assumed), 1000-3000/ulab call (assumed; ~40 us per small call reported on SAMD51)"
          % (INSTR_PER_DOT_MAC, INSTR_PER_GIVENS_MULT, INSTR_PER_ELEMENT))
    for name, d in (("3+6 sequential", seq), ("9-row batch", bat)):
        tot = d["ws"] + d["peak"]
        print("   budget (%s): persistent + step peak = %.1f KiB <= 32 KiB: %s"
              % (name, tot / kib, "OK" if tot <= 32 * kib else "EXCEEDED"))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

    class _A:
        repeat = 20
    run(_A())
