"""`adcs mission`: fly the unchanged flight software on the desktop twin
against the truth simulator, print the phase timeline and a summary table,
and save out/<dir>/mission.npz + summary.json + flight_log.txt."""
import os

NAME = "mission"
HELP = "software-in-the-loop mission: flight code on the twin vs the truth simulator"

# Default: 4 orbits at 1 Hz (thesis: 3 orbits at 5 Hz).  Magnetometer
# calibration alone takes the thesis's 2 orbits (186 samples, 60 s apart), so
# 4 orbits leave time for diode calibration, fine detumble, MEKF and pointing.
# About 3-4 min on a 2-core machine.
DEFAULT_ORBITS = 4.0


def add_arguments(p):
    from ground import validate as V

    p.add_argument("--scenario", default="pycubed_1u", help="sim scenario name or .toml path (default pycubed_1u)")
    p.add_argument("--seed", type=int, default=1, help="truth seed (default 1)")
    V.add_length_options(p, DEFAULT_ORBITS, "mission")
    p.add_argument("--out", default="out/mission", help="output directory (default out/mission)")
    p.add_argument("--config", default=None, help="flight config file (JSON or key = value) as on the drive")
    V.add_flight_set_option(p)
    V.add_sim_option(p)
    V.add_igrf_option(p)
    p.add_argument("--board", choices=("twin", "drivers"), default="twin",
                   help="the board the flight code talks to: the twin board (default), or the PyCubed's own board "
                        "module and chip drivers on register-level fakes fed by the simulator "
                        "(boards/twin/driver_board.py)")
    p.add_argument("--quick", action="store_true",
                   help="shortened phases (mag-cal every 10 s x 60, shorter caps) for a fast look")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--verbose", action="store_true", help="print the flight REPL output")


QUICK = {"magcal_sample_s": 10, "magcal_samples": 60, "diodecal_min_s": 300, "diodecal_max_s": 1500,
         "fine_max_s": 1200, "mekf_min_s": 120}


def _fmt(v, unit="", nd=2):
    if v is None:
        return "-"
    if isinstance(v, float):
        return ("%." + str(nd) + "f%s") % (v, unit)
    return "%s%s" % (v, unit)


def print_report(s, out=print):
    out("")
    out("Phase timeline (flight transitions, mission time):")
    tl = s.get("timeline", [])
    for i, e in enumerate(tl):
        end = tl[i + 1]["t_s"] if i + 1 < len(tl) else s["duration_s"]
        out("  %8.0f s  %-14s (%6.0f s)" % (e["t_s"], e["mode"], end - e["t_s"]))
    out("")
    rows = [
        ("scenario / seed", "%s / %d" % (s["scenario"], s["seed"])),
        ("duration", "%.0f s = %.2f orbits, %d cycles at %d ms" % (
            s["duration_s"], s["duration_s"] / s["orbit_period_s"], s["cycles"], s["cycle_ms"])),
        ("final mode", s.get("final_mode")),
        ("true rate initial -> final", "%s -> %s" % (_fmt(s.get("rate_true_deg_s_initial"), " deg/s"),
                                                      _fmt(s.get("rate_true_deg_s_final"), " deg/s"))),
        ("attitude error, first estimate", _fmt(s.get("att_err_deg_first"), " deg")),
        ("attitude error, final (last 10)", _fmt(s.get("att_err_deg_final"), " deg")),
    ]
    for ph in ("DIODE_CAL", "FINE_DETUMBLE", "MEKF", "POINTING"):
        e = s.get("att_err_deg_%s" % ph)
        if e:
            rows.append(("attitude error in %s" % ph, "mean %.2f, median %.2f deg (n=%d)" % (
                e["mean"], e["median"], e["n"])))
    for tag in ("lit", "eclipse"):
        e = s.get("att_err_deg_after_cal_%s" % tag)
        if e:
            rows.append(("attitude error after cal, %s" % tag, "mean %.2f, median %.2f deg (n=%d)" % (
                e["mean"], e["median"], e["n"])))
    rows += [
        ("gyro-bias error, final", _fmt(s.get("bias_err_deg_s_final"), " deg/s", 4)),
        ("field-vector error (MAG_CAL window)", "%s -> %s" % (_fmt(s.get("field_err_deg_initial"), " deg"),
                                                              _fmt(s.get("field_err_deg_final"), " deg"))),
        ("sun-vector error (LS, with albedo)", "%s -> %s" % (_fmt(s.get("sun_err_deg_initial"), " deg"),
                                                             _fmt(s.get("sun_err_deg_final"), " deg"))),
        ("sun-vector error (true albedo removed)", "%s -> %s" % (
            _fmt(s.get("sun_err_deg_initial_no_albedo"), " deg"), _fmt(s.get("sun_err_deg_final_no_albedo"), " deg"))),
    ]
    mc = s.get("magcal")
    if mc:
        rows.append(("mag-cal", "%s (%s), n=%d, tries=%d, rms %.2f uT" % (
            "converged" if mc["converged"] else "FAILED", mc["reason"], mc["n_samples"], mc["tries"],
            mc["residual_rms_uT"])))
        rows.append(("mag-cal error vs truth", "scale %.4f, angle %.2f deg, bias %.2f uT (max abs)" % (
            mc["scale_err_max"], mc["angle_err_deg_max"], mc["bias_err_uT_max"])))
    d = s.get("diode")
    if d:
        rows.append(("diode C error (mean abs)", "%.3f -> %.3f" % (d["C_err_initial_mean"], d["C_err_mean"])))
        rows.append(("diode normal-angle error", "%.2f -> %.2f deg" % (d["angle_err_deg_initial_mean"],
                                                                       d["angle_err_deg_mean"])))
    pe = s.get("pointing_err_deg")
    if pe:
        rows.append(("pointing error (axis to Sun, true)", _fmt(s.get("pointing_err_deg_true"), " deg mean")))
    sp = s.get("sun_pointing")
    if sp:
        rows.append(("Sun pointing: time to acquire", "-" if sp["acquire_s"] is None else "%.0f s after POINTING entry "
                     "(< %g deg for %g s, sunlit)" % (sp["acquire_s"], sp["acquired_deg"], sp["settle_s"])))
        w = sp["lit_after_1orbit"]
        rows.append(("Sun-axis error, sunlit, entry + 1 orbit",
                     "mean %.2f, p95 %.2f, max %.2f deg (n=%d); target mean <= 2, p95 <= 5 (issue 14): %s" % (
                         w["mean"], w["p95"], w["max"], w["n"],
                         "met" if w["mean"] <= 2.0 and w["p95"] <= 5.0 else "NOT met")
                     if w["n"] else "- (POINTING shorter than 1 orbit)"))
        if sp["reacquire_s"]:
            rows.append(("re-acquired after eclipse exit", ", ".join("-" if x is None else "%.0f s" % x
                                                                     for x in sp["reacquire_s"])))
        rows.append(("coils in POINTING", "%.3f W h per orbit, on in %.0f %% of cycles" % (
            sp["coil_Wh_per_orbit"], 100.0 * sp["duty"])))
    mk = s.get("mekf")
    if mk:
        rej = ", ".join("%s %d" % (k, v) for k, v in sorted(mk["rejected"].items()) if v)
        rows.append(("MEKF re-inits / rejected", "%d / %s" % (mk["reinits"], rej or "none")))
    rows += [
        ("faults / MemoryError / read errors", "%s / %s / %s" % (s.get("faults"), s.get("mem_errors"),
                                                                 s.get("read_errors"))),
        ("device heap peak (twin accountant)", "%d B of %d B (arrays %d B + the rest %d B, calibrated on the device)"
         % (s["heap_peak_bytes"] + s.get("heap_resident_bytes", 0), s["heap_device_bytes"], s["heap_peak_bytes"],
            s.get("heap_resident_bytes", 0))),
        ("wall time", "%.1f s" % s["wall_s"]),
    ]
    w = max(len(r[0]) for r in rows)
    out("Summary:")
    for k, v in rows:
        out("  %-*s  %s" % (w, k, v))
    out("")
    out("Thesis Table 5.4 for reference (20-30 runs, 3 orbits, thesis-as-run noise; final attitude is the")
    out("calibrating filter's): field 8.04 -> 0.26 deg, sun 7.33 -> 2.85 deg (albedo in), attitude 8.97 -> 1.07 deg.")
    if s.get("config_errors"):
        out("")
        out("Config errors (defaults used): " + "; ".join(s["config_errors"]))


def check(args):
    """Everything `adcs mission` checks before it flies or writes anything (ground/validate.py):
    -> (flight-config overrides, scenario overrides, duration in s or None)."""
    from ground import validate as V

    V.seed("--seed", args.seed)
    V.length(args)
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise V.UsageError("--out %s: is a file, not a folder (command line)" % args.out)
    sets = V.parse_kv(args.set, "--set", toml=False)
    sim_over = V.parse_kv(args.sim, "--sim")
    sc = V.scenario(args.scenario, sim_over)
    cfg = dict(QUICK) if args.quick else {}
    fcfg = V.flight_config(sets, args.config, cfg)
    cfg.update(sets)
    dur = args.duration_s if args.duration_s is not None else args.orbits * sc["orbit"]["period_s"]
    if dur < fcfg.cycle_ms / 1000.0:
        raise V.UsageError("mission length %g s: must be at least one flight cycle (cycle_ms = %d) (%s)"
                           % (dur, fcfg.cycle_ms, "--duration-s" if args.duration_s is not None else "--orbits"))
    V.igrf_span(sc["epoch"]["utc"], dur, args.igrf_extrapolate, source="epoch.utc (scenario %s)" % sc["_source"])
    V.scenario(args.scenario, sim_over, build_seed=args.seed)       # what only the simulator checks
    return cfg, sim_over, args.duration_s


def run(args):
    cfg, sim_over, duration_s = check(args)
    from boards.twin.mission import run_mission
    wrapper = None
    if getattr(args, "board", "twin") == "drivers":
        from boards.twin.driver_board import drivers_wrapper as wrapper
    res = run_mission(args.scenario, seed=args.seed, duration_s=duration_s, out_dir=args.out,
                      config=cfg, config_path=args.config, progress=not args.no_progress,
                      log=print if args.verbose else None, orbits=args.orbits, sim_overrides=sim_over or None,
                      board_wrapper=wrapper)
    s = res["summary"]
    print_report(s)
    print("")
    print("wrote %s" % ", ".join(os.path.join(args.out, f) for f in ("mission.npz", "summary.json", "flight_log.txt")))
    return 0 if s.get("faults", 0) == 0 else 1
