"""`adcs calibrate-diodes DATA.csv`: calibrate the six sun-sensor diodes (scale C, azimuth alpha,
elevation eps; thesis Eqs. 5.15-5.16) from a recorded HITL testbed run, score the flight's Sun
vector before/after in-sample and on held-out data, and write the flight calibration store.

Method, frames and data handling: ground/diodecal.py.
"""
import json
import math
import os

NAME = "calibrate-diodes"
HELP = ("calibrate the sun-sensor diodes (C, alpha, eps) from a recorded testbed run; score the "
        "flight's Sun vector before/after, in-sample and held-out; write the flight calibration store")


def add_arguments(parser):
    parser.add_argument("data", metavar="DATA.csv",
                        help="recording: run,k,t_s,s_body_x..z,lux_px,lux_mx,lux_py,lux_my,lux_pz,lux_mz "
                             "(../shared/data/hitl/README.md)")
    parser.add_argument("--test", action="append", default=[], metavar="FILE",
                        help="held-out recording(s) of the same testbed (repeatable); then all of DATA calibrates. "
                             "Without it the last --holdout fraction of every run of DATA is held out")
    parser.add_argument("--holdout", type=float, default=0.3,
                        help="fraction of each run held out, as one contiguous block at its end (default 0.3)")
    parser.add_argument("--lag", type=int, default=None,
                        help="reading lag in whole samples (default: estimated on the calibration data)")
    parser.add_argument("--max-lag", type=int, default=6, help="largest lag tried when estimating (default 6)")
    parser.add_argument("--out", default="out/diodecal/adcs_cal",
                        help="flight calibration record to write (adcs/persist.py: OUT.a / OUT.b; default "
                             "out/diodecal/adcs_cal; the board reads /adcs_cal); "
                             "an existing store's mag_params are kept")
    parser.add_argument("--no-merge", action="store_true", help="do not keep an existing store's mag_params")
    parser.add_argument("--unit-lux", type=float, default=None,
                        help="lux that correspond to the flight's normalised signal 1.0; store C_j/unit. "
                             "Default: store C relative (mean 1), the box has no AM0 reference")
    parser.add_argument("--json", default=None, metavar="PATH",
                        help="write every figure: before/after x in_sample/held_out x mean_deg/p95_deg/max_deg")
    parser.add_argument("--plot", default=None, metavar="PNG",
                        help="write histograms of the Sun-vector error before/after (cf. thesis Fig. 5.6)")
    parser.add_argument("--unit-tol", type=float, default=1e-3,
                        help="tolerance on |s_body| = 1 (default 1e-3)")


def _fmt(x):
    return "   -  " if x is None else "%6.2f" % x


def run(args):
    from ground import diodecal as D

    def fail(msg, note="nothing written"):
        print("adcs calibrate-diodes: %s" % msg)
        if note:
            print(note)
        return 2

    if not 0.0 < args.holdout < 1.0:
        return fail("--holdout %g must be in (0, 1)" % args.holdout)
    if args.lag is not None and not 0 <= args.lag <= 100:
        return fail("--lag %d must be in 0..100 samples" % args.lag)
    if not 0 <= args.max_lag <= 100:
        return fail("--max-lag %d must be in 0..100 samples" % args.max_lag)
    if args.unit_lux is not None and not (args.unit_lux > 0 and math.isfinite(args.unit_lux)):
        return fail("--unit-lux %g must be a positive number" % args.unit_lux)
    if not (args.unit_tol > 0 and args.unit_tol < 0.5):
        return fail("--unit-tol %g must be in (0, 0.5)" % args.unit_tol)
    try:
        rec = D.load_recording(args.data, args.unit_tol)
        tests = [D.load_recording(p, args.unit_tol) for p in args.test]
        if tests:
            train, held = rec, tests
            how = "held-out: %s" % ", ".join(args.test)
        else:
            cal, test = D.blocked_split(rec, args.holdout)
            train, held = rec.subset(cal), [rec.subset(test)]
            how = "held-out: the last %.0f %% of every run of %s (contiguous blocks)" % (100 * args.holdout, args.data)
        R = D.calibrate(train, held, max_lag=args.max_lag, lag=args.lag)
    except D.RecordingError as e:
        return fail(str(e))

    p = R.params
    print("calibration data: %s, %d rows with readings (%d used at the lag), %d readings in the fit, "
          "%d saturated/unreadable (0 after bright) left out" % (
              args.data, int((~train.dropout).sum()), R.n_fit_rows, R.n_fit_readings, R.n_invalid))
    print(how)
    if R.lag_table:
        print("reading lag: %d samples = %.2f s (by lag: fit cost per reading / normals' tilt rms: %s)" % (
            R.lag, R.lag_s, ", ".join("%d: %.3f/%.1f deg" % (l, c, t) for l, (c, t) in sorted(R.lag_table.items()))))
    else:
        print("reading lag: %d samples = %.2f s (given)" % (R.lag, R.lag_s))
    for path, h in R.held_out_lag.items():
        note = "" if h["best_lag_check"] in (None, h["lag_used"]) else "  (WARNING: differs; this recording may be aligned differently)"
        print("  held-out %s: %d rows at lag %d; check, its own best lag with the parameters fixed: %s%s"
              % (path, h["rows"], h["lag_used"], h["best_lag_check"], note))
    print("unit: %.0f lux = flight signal 1.0 for scoring (median of the diodes' p99 readings)" % R.unit_lux)
    names = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")
    print("diode   C [lux]   C/unit  alpha [deg] (nominal)  eps [deg] (nominal)")
    for j in range(6):
        print("  %s  %8.0f   %6.3f   %8.2f (%7.1f)   %8.2f (%6.1f)" % (
            names[j], p.C[j], p.C[j] / R.unit_lux, math.degrees(p.alpha[j]), math.degrees(D.ALPHA_NOMINAL[j]),
            math.degrees(p.eps[j]), math.degrees(D.EPS_NOMINAL[j])))
    print("Sun-vector error (flight adcs.sunsensor.sun_vector on the twin shim), degrees:")
    print("                      n   none    mean    p95     max")
    for when in ("before", "after"):
        for where in ("in_sample", "held_out"):
            f = R.figures[when].get(where)
            if f is None:
                continue
            print("  %-6s %-9s %5d  %4d  %s  %s  %s" % (when, where, f["n"], f["n_none"], _fmt(f["mean_deg"]),
                                                      _fmt(f["p95_deg"]), _fmt(f["max_deg"])))
    nl = R.no_lag
    nan = float("nan")
    print("  (without lag compensation, in-sample: before %.2f, after %.2f mean)"
          % (nl["before"]["mean_deg"] or nan, nl["after"]["mean_deg"] or nan))
    if R.no_lag_held_out:
        print("  (without lag compensation, held-out: before %.2f, after %.2f mean)"
              % (R.no_lag_held_out["before"]["mean_deg"] or nan, R.no_lag_held_out["after"]["mean_deg"] or nan))

    try:
        d = D.write_cal_store(args.out, p, D.now_t_ns(), args.unit_lux, merge=not args.no_merge)
    except OSError as e:
        return fail("cannot write %s (%s)" % (args.out, e.strerror or e))
    print("calibration store -> %s (diode_C %s)%s" % (
        args.out, "C/%g lux" % args.unit_lux if args.unit_lux else "relative, mean 1",
        ", mag_params kept" if "mag_params" in d else ""))
    if args.json:
        out = {"before": R.figures["before"], "after": R.figures["after"],
               "lag_samples": R.lag, "lag_s": R.lag_s, "lag_table": {str(k): {"cost_per_reading": v[0], "tilt_rms_deg": v[1]} for k, v in R.lag_table.items()},
               "unit_lux": R.unit_lux, "n_fit_rows": R.n_fit_rows, "n_invalid": R.n_invalid,
               "no_lag_in_sample": R.no_lag, "no_lag_held_out": R.no_lag_held_out, "held_out_lag": R.held_out_lag,
               "params": {"C_lux": [float(x) for x in p.C], "alpha_rad": [float(x) for x in p.alpha],
                          "eps_rad": [float(x) for x in p.eps]},
               "sun_vector": "flight adcs.sunsensor.sun_vector on the twin shim",
               "data": args.data, "test": args.test, "holdout": None if args.test else args.holdout}
        try:
            os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
            with open(args.json, "w") as f:
                json.dump(out, f, indent=1)
        except OSError as e:
            return fail("cannot write %s (%s)" % (args.json, e.strerror or e), "the store %s was written" % args.out)
        print("figures -> %s" % args.json)
    if args.plot:
        try:
            os.makedirs(os.path.dirname(os.path.abspath(args.plot)), exist_ok=True)
            D.plot_errors(args.plot, R, "%s, lag %d samples" % (os.path.basename(args.data), R.lag))
        except OSError as e:
            return fail("cannot write %s (%s)" % (args.plot, e.strerror or e), "the store %s was written" % args.out)
        print("error histograms -> %s" % args.plot)
    return 0
