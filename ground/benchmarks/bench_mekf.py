"""Square-root MEKF (firmware/lib/adcs/mekf.py) per filter configuration, on the strict twin.

For each mode -- 'mekf' (attitude + gyro bias, 6 states), 'diode-cal' (+ 6 diodes x (C, alpha,
eps), 24) and 'simultaneous' (+ magnetometer s, zeta, beta_B, 33) -- one filter is flown on a
seeded synthetic scenario (constant-rate tumble ~3 deg/s, slowly rotating inertial field, fixed
Sun, noisy sensors) at 1 Hz and these figures are printed:

* persistent: device bytes of the arrays the filter keeps (its factor, spare factor, the
  SqrtKF workspace, Jacobian rows; counted around the constructor);
* step peak: transient device-heap peak of one predict + update (magnetometer 3 rows + lit
  diodes), largest single allocation, and persistent + step peak (the number the 32 KiB goal
  is about);
* peaks of the phase-change calls (TRIAD re-initialisation, covariance reset);
* desktop time per step (CPython + the numpy shim: NOT a device timing), median of --repeat.

The accountant counts live ulab arrays (as if the GC ran at once): a lower bound of the heap the
device needs; garbage that lingers until gc.collect() is not in it.

Run: ``adcs bench --only mekf`` or ``PYTHONPATH=/work/main python -m ground.benchmarks.bench_mekf``.
"""
import math
import time

import numpy as onp

TITLE = "square-root MEKF per configuration: device heap per step, desktop time per step"

BUDGET = 32 * 1024


def _scenario(n_steps, seed=0):
    """float64 inputs for n_steps at 1 Hz: (gyro, mag, currents, B_N, s_N, lit) per step."""
    from scipy.spatial.transform import Rotation
    rng = onp.random.default_rng(seed)
    R0 = Rotation.random(random_state=rng)
    w = onp.radians([2.0, -1.5, 1.8])
    bias = onp.radians([0.3, -0.2, 0.25])
    s = onp.array([0.5, -0.7, 0.3])
    s /= onp.linalg.norm(s)
    al = onp.array([0, math.pi, math.pi / 2, -math.pi / 2, 0, math.pi]) + onp.radians(4) * rng.normal(size=6)
    ep = onp.array([-math.pi / 4, math.pi / 4, 0, 0, math.pi / 4, -math.pi / 4]) + onp.radians(4) * rng.normal(size=6)
    N = onp.stack([onp.cos(ep) * onp.cos(al), onp.cos(ep) * onp.sin(al), onp.sin(ep)], 1)
    C = 1 + 0.15 * rng.normal(size=6)
    out = []
    for k in range(n_steps):
        R = R0 * Rotation.from_rotvec(w * k)
        BN = Rotation.from_rotvec(onp.array([0.3, 0.2, 0.93]) / 1.0 * (2 * math.pi / 2700) * k).apply(
            [25.0, -15.0, 30.0])
        gyro = w + bias + 2.7e-4 * rng.normal(size=3)
        mag = R.inv().apply(BN) + 0.3 * rng.normal(size=3)
        cur = onp.maximum(0.0, C * onp.maximum(0.0, N @ R.inv().apply(s)) + 0.01 * rng.normal(size=6))
        out.append((gyro, mag, cur, BN, s, 1.0))
    return out, (C, al, ep)


def run(args):
    from boards.twin import shimpath

    shimpath.activate()
    from ulab import numpy as np
    from boards.twin import heap
    from adcs import mekf

    def u(x):
        return np.array([float(v) for v in onp.ravel(x)])

    repeat = max(3, int(getattr(args, "repeat", 20) or 20))
    warm = 30
    data, truth_cal = _scenario(warm + repeat + 1)
    udata = [tuple(u(x) if i < 5 else x for i, x in enumerate(d)) for d in data]
    print("   %-13s %3s %11s %11s %11s %13s %10s %10s %11s" % (
        "mode", "n", "persistent", "step peak", "largest", "pers.+peak", "reinit pk", "reset pk", "desk ms"))
    rows = []
    for mode in mekf.MODES:
        # persistent = what the filter still holds after construction and a warm-up
        # (includes workspace that is allocated lazily on first use)
        with heap.measure() as mc:
            f = mekf.MEKF({"mode": mode})
            if mode == "mekf":    # attitude-only filter: flown after calibration (true diode params)
                f.set_diode_params(u(truth_cal[0]), u(truth_cal[1]), u(truth_cal[2]))
            for k in range(warm):
                g, m, c, B, s, lit = udata[k]
                if k:
                    f.predict(g, 1.0)
                f.update(m, c, B, s, lit)
        persistent = mc.live_bytes
        peak = 0
        largest = 0
        times = []
        for k in range(warm, warm + repeat):
            g, m, c, B, s, lit = udata[k]
            t0 = time.perf_counter()
            with heap.measure() as ms:
                f.predict(g, 1.0)
                f.update(m, c, B, s, lit)
            times.append(time.perf_counter() - t0)
            peak = max(peak, ms.peak_bytes)
            largest = max(largest, ms.largest_bytes)
        g, m, c, B, s, lit = udata[warm + repeat]
        with heap.measure() as mi:
            f.init_triad(m, c, B, s)
        with heap.measure() as mr:
            f.reset_covariance("attitude")
        ok = f.rejected_total() == 0
        times.sort()
        ms_step = 1e3 * times[len(times) // 2]
        rows.append((mode, f.n, persistent, peak, largest, persistent + peak, mi.peak_bytes, mr.peak_bytes, ms_step))
        print("   %-13s %3d %9d B %9d B %9d B %11d B %8d B %8d B %9.1f %s" % (
            mode, f.n, persistent, peak, largest, persistent + peak, mi.peak_bytes, mr.peak_bytes, ms_step,
            "" if ok else "(rejections: %r)" % (f.rejected,)))
    full = rows[-1]
    print("   33-state goal: persistent + step peak = %d B (%.1f KiB) vs %d B: %s" % (
        full[5], full[5] / 1024.0, BUDGET, "MET" if full[5] <= BUDGET else "MISSED"))
    print("   (step peak = transient live arrays of predict + mag/diode update; the accountant assumes an")
    print("    immediate GC, so the device needs this plus uncollected garbage and fragmentation slack)")
    return 0


if __name__ == "__main__":
    class _A:
        repeat = 20
    run(_A())
