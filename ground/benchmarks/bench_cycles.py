"""Flight-cycle cost on a Cortex-M4F: instructions per ADCS cycle per mode, counted on MicroPython
v1.25.0 + ulab 6.5.3 (ports/qemu, board MPS2-AN386, hard single-precision float, the flight code
frozen) under QEMU's instruction counting (``-icount shift=0``: 1 virtual ns per instruction).
See boards/micropython/qemu/README.md for the build, the configuration and the method.

Printed:
* the clock check: a machine-code loop of exactly 2 instructions per iteration, and an empty
  Python loop, at three lengths (slope and linearity);
* per mode (DETUMBLE, MAG_CAL, DIODE_CAL with the 24- and the 33-state filter, FINE_DETUMBLE,
  MEKF, POINTING): instructions of one ``ADCS.step`` (median and range over the measured cycles,
  the synthetic board's truth model taken out), the implied time at 120 MHz (SAMD51, one
  instruction per cycle: a lower bound, flash wait states and multi-cycle loads add to it) and
  the fraction of the 1 s loop;
* the one-off cycle of the batch magnetometer calibration's solve (186 samples, one per cycle);
* the estimator alone (adcs.mekf.MEKF predict and update per step) for 6, 24 and 33 states, and a
  naive 33-state square-root step on ulab's own qr (ground/benchmarks/bench_sqrkf.py's
  ``naive_step``), plus the ulab primitives it is made of;
* where the 33-state cycle's instructions go: per-function totals from timing wrappers put
  around the live objects' methods by the driver (flight code unchanged).

Figures only, nothing is asserted (tests/device/test_qemu_cycles.py checks the method).
Run: ``adcs bench --only cycles`` (needs ``make device-qemu`` first).
"""
import os
from concurrent.futures import ThreadPoolExecutor

TITLE = "flight cycle on a Cortex-M4F (MicroPython ports/qemu MPS2-AN386 + ulab, QEMU -icount): instructions"

F_CPU_HZ = 120e6          # SAMD51 core clock on the PyCubed
LOOP_S = 1.0              # flight loop period (config cycle_ms = 1000)
TARGET_CYCLE_33 = 8e6     # issue 11 item 5
TARGET_FILTER_33 = 5e6

MODES = ("DETUMBLE", "MAG_CAL", "MAG_CAL_SAMPLE", "DIODE_CAL_24", "DIODE_CAL_33", "FINE_DETUMBLE", "MEKF", "POINTING")
FILTERS = ("mekf", "diode-cal", "simultaneous")

# breakdown labels (qdrive._instrument), in the order they are printed among siblings
ORDER = ("sensing", "mode logic", "mode: estimator", "models", "models: IGRF", "estimator: predict",
         "predict: factor", "predict: SqrtKF QR", "albedo", "estimator: update", "update: batch",
         "update: magnetometer rows", "update: diode rows", "update: chi-square gate", "update: apply",
         "update: SqrtKF QRs", "estimator: export", "export: sigma_groups", "telemetry", "gc.collect")


def _median(xs):
    s = sorted(xs)
    n = len(s)
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def _m(x):
    return "%.2f M" % (x / 1e6)


def _ms(x):
    return "%.1f ms" % (1e3 * x / F_CPU_HZ)


def _pct(x):
    return "%.1f %%" % (100.0 * x / F_CPU_HZ / LOOP_S)


def collect(jobs=2):
    """Run every measurement on the emulator -> dict of the device results."""
    from boards.micropython.qemu import host

    calls = [("validate", None)] + [("cycle", m) for m in MODES] + [("filter", f) for f in FILTERS] + \
        [("magcal", None), ("naive", None)]
    with ThreadPoolExecutor(max_workers=jobs) as ex:
        res = list(ex.map(lambda c: host.call(*c), calls))
    out = {"validate": res[0], "cycle": {}, "filter": {}, "magcal": res[-2], "naive": res[-1]}
    for (what, arg), r in zip(calls[1:-2], res[1:-2]):
        out[what][arg] = r
    return out


def _fit(pairs):
    # least-squares line through (n, instructions) -> slope, intercept, max relative residual
    n = len(pairs)
    sx = sum(p[0] for p in pairs)
    sy = sum(p[1] for p in pairs)
    sxx = sum(p[0] * p[0] for p in pairs)
    sxy = sum(p[0] * p[1] for p in pairs)
    b = (n * sxy - sx * sy) / (n * sxx - sx * sx)
    a = (sy - b * sx) / n
    worst = max(abs(p[1] - (a + b * p[0])) / p[1] for p in pairs)
    return b, a, worst


def report(d):
    v = d["validate"]
    b, a, w = _fit(v["spin"])
    print("   clock check (QEMU -icount shift=0, CMSDK timer at 25 MHz = 40 instructions per tick):")
    print("     machine-code loop of 2 instructions/iteration, n = %s: slope %.5f instr/iteration;"
          " count - 2n = %s (the call and clock reads)" % ("/".join(str(p[0]) for p in v["spin"]), b,
                                                          "/".join(str(p[1] - 2 * p[0]) for p in v["spin"])))
    b2, a2, w2 = _fit(v["loop"])
    print("     empty Python `for _ in range(n)`, n = %s: %.2f instr/iteration, worst residual %.1e"
          % ("/".join(str(p[0]) for p in v["loop"]), b2, w2))
    bf = v["loop_frozen_bound"][-1]
    print("     (same loop with a bound > 8191 taken from a frozen tuple constant: %.0f instr/iteration -"
          " mpy-tool freezes such ints as long ints)" % (bf[1] / bf[0]))
    print("     one clock read: %d instructions; one timing wrapper (breakdown only): %d instructions/call"
          % (_median(v["clock_read"]), v["wrap_overhead_per_call"]))

    print()
    print("   %-15s %6s %10s %19s %10s %9s %9s %10s %11s" % (
        "mode", "states", "instr", "range", "@120 MHz", "of 1 s", "ADCS init", "heap free", "alloc/cycle"))
    cyc = d["cycle"]
    for name in MODES:
        r = cyc[name]
        c = r["cycles"]
        med = _median(c)
        bad = [m for m in r["modes"] if m != r["mode"]]
        note = "" if not bad else "  (left %s: %s)" % (r["mode"], bad[0])
        if r.get("faults") or r.get("mem_errors"):
            note += "  (faults %s, mem_errors %s: %r)" % (r["faults"], r["mem_errors"], r["events"][-2:])
        print("   %-15s %6s %10s %19s %10s %9s %9s %8.1f KiB %7.1f KiB%s" % (
            name, r["n_states"] or "-", _m(med), "%s - %s" % (_m(min(c)), _m(max(c))), _ms(med), _pct(med),
            _m(r["init_instr"]), r["mem_free_run"] / 1024.0, _median(r["alloc_bytes"]) / 1024.0, note))
    mc = d["magcal"]
    if mc["solve_cycle"] is not None:
        cs = mc["cycles"]
        k = mc["solve_cycle"]
        print("   %-15s %6s %10s  cycle %d of MAG_CAL (%d samples, one per cycle; others: median %s),"
              " %s, %s of the loop; calibration %s" % (
                  "MAG_CAL solve", "-", _m(cs[k]), k, mc["samples"], _m(_median(cs[:k] or [0])), _ms(cs[k]),
                  _pct(cs[k]), "adopted" if mc["magcal_done"] else "not adopted (%s)" % mc["events"][-1:]))
    else:
        print("   MAG_CAL solve: no solve within %d cycles (%r)" % (len(mc["cycles"]), mc["events"][-2:]))
    c33 = _median(cyc["DIODE_CAL_33"]["cycles"])
    print("   target: 33-state cycle <= %s: %s (%s, %.1fx the target)" % (
        _m(TARGET_CYCLE_33), "MET" if c33 <= TARGET_CYCLE_33 else "MISSED", _m(c33), c33 / TARGET_CYCLE_33))

    print()
    print("   estimator alone (adcs.mekf.MEKF on the synthetic board's readings, median of %d steps):"
          % len(d["filter"]["simultaneous"]["predict"]))
    print("   %-13s %6s %10s %10s %12s %10s %19s" % ("filter", "states", "predict", "update", "pred.+upd.",
                                                 "@120 MHz", "alloc pred./upd."))
    for k in FILTERS:
        r = d["filter"][k]
        p = _median(r["predict"])
        u = _median(r["update"])
        ap = _median([x[0] for x in r["alloc_bytes"]]) / 1024.0
        au = _median([x[1] for x in r["alloc_bytes"]]) / 1024.0
        rej = "" if not r.get("rejected") else "  (rejected updates: %s)" % r["rejected"]
        print("   %-13s %6d %10s %10s %12s %10s %8.1f / %5.1f KiB%s" % (
            k, r["n_states"], _m(p), _m(u), _m(p + u), _ms(p + u), ap, au, rej))
    r = d["filter"]["simultaneous"]
    pu = _median(r["predict"]) + _median(r["update"])
    print("   target: 33-state predict + update <= %s: %s (%s, %.1fx the target)" % (
        _m(TARGET_FILTER_33), "MET" if pu <= TARGET_FILTER_33 else "MISSED", _m(pu), pu / TARGET_FILTER_33))
    k = r["n_wrapped"]
    if r.get("parts"):
        print("   33-state filter alone, inside predict and update (%d wrapped steps, per step):" % k)
        _tree(r["parts"], k, pu, indent="       ")
    nv = d["naive"]
    for label, c in nv["naive"].items():
        print("   naive 33-state square-root step on ulab qr/cholesky/inv, %-22s %s (%s)" % (
            label + ":", _m(min(c)), _ms(min(c))))
    print("   ulab primitives: " + "; ".join("%s %s" % (k, ("%.3f M" % (x / 1e6)) if x >= 1e5 else "%d" % x)
                                           for k, x in nv["primitives"].items()))

    for name in ("DIODE_CAL_33", "DIODE_CAL_24", "MEKF"):
        _breakdown(cyc[name])
    return 0


def _tree(parts, k, total, indent="     "):
    """Print per-call-path totals (keys "a/b/c", values [instructions, calls]) as a tree, each
    parent followed by its children and the remainder the children do not cover."""
    def rank(label):
        return ORDER.index(label) if label in ORDER else len(ORDER)

    def kids(prefix):
        depth = prefix.count("/") + 1 if prefix else 0
        out = [p for p in parts if p.count("/") == depth and (not prefix or p.startswith(prefix + "/"))]
        return sorted(out, key=lambda p: rank(p.rsplit("/", 1)[-1]))

    def show(path):
        depth = path.count("/")
        x = parts[path][0] / float(k)
        kib = parts[path][2] / float(k) / 1024.0 if len(parts[path]) > 2 else 0.0
        print("%s%-40s %10s %6.1f %%  %5.1f calls %7.1f KiB" % (
            indent, "  " * depth + path.rsplit("/", 1)[-1], _m(x), 100.0 * x / total, parts[path][1] / float(k), kib))
        ch = kids(path)
        for c in ch:
            show(c)
        if ch:
            rest = x - sum(parts[c][0] / float(k) for c in ch)
            print("%s%-40s %10s %6.1f %%" % (indent, "  " * (depth + 1) + "(rest of %s)" % path.rsplit("/", 1)[-1],
                                             _m(rest), 100.0 * rest / total))

    top = kids("")
    for p in top:
        show(p)
    return sum(parts[p][0] / float(k) for p in top)


def _breakdown(r):
    k = r["n_wrapped"]
    wc = sum(r["wrapped_cycles"]) / float(k)
    print()
    print("   where the %s cycle goes (%d cycles with timing wrappers: %s per cycle, vs %s without;" % (
        r["scenario"], k, _m(wc), _m(_median(r["cycles"]))))
    print("   inclusive instructions and bytes allocated per cycle, callees indented under their caller;")
    print("   an automatic collection (~0.6 M, about one per filter cycle at this heap) counts in whichever part was")
    print("   allocating when the heap filled, so a part can read ~1 M high; compare runs or parts' KiB):")
    top = _tree(r["parts"], k, wc)
    rest = wc - top
    print("     %-40s %10s %6.1f %%" % ("(step body, board reads, wrappers)", _m(rest), 100.0 * rest / wc))


def run(args):
    from boards.micropython.qemu import host

    if not os.path.isfile(host.ELF):
        print("   not run: %s is missing; build it with `make device-qemu`" % host.ELF)
        return 1
    return report(collect())


if __name__ == "__main__":
    import sys
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    run(None)
