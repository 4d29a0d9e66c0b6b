"""`adcs montecarlo`: fly N seeded runs of the unchanged flight code on the twin in
the thesis's setup and print Table 5.4 (as the thesis code computed it, and an
honest version), with per-run results as JSON and CSV and PNG plots of run 0.

    adcs montecarlo --runs 10 --orbits 3 --profile thesis-effective --filter diode-cal --seed 1 --out out/mc

Setup per run (thesis section 5.1, thesis-reference-code.md sections 3.2, 5, 6):
scenario pycubed_1u (a real 1U; see below) with the orbit priors of the
reference code (sampled, e >= 0), epoch 2021-01-01 (the reference code's), a
"detumbled" start, true calibration errors drawn as Tables 5.1-5.2 (sim/), and
the noise profile chosen. Flight config: start in MAG_CAL like the thesis-time
code (186 samples at 60 s = 2 orbits, batch calibration), then DIODE_CAL with
the calibrating MEKF, then the rest of the state machine until ``--orbits``
orbits have passed. ``--filter simultaneous``: no batch calibration; the run
starts in DIODE_CAL with the 33-state filter ('simultaneous').

Run i uses the simulator seed SeedSequence([S, i]).generate_state(1)[0]. Each
run is a fresh process (concurrent.futures, max_tasks_per_child=1), so a run's
result depends only on its seed. A failed run is recorded with its exception
and the rest go on.
"""
import csv
import json
import math
import os
import re
import sys
import time
import traceback

NAME = "montecarlo"
HELP = "Monte Carlo of the flight code on the twin: thesis Table 5.4 (as computed there, and honest)"

THESIS_EPOCH = "2021-01-01T00:00:00"
FILTERS = ("diode-cal", "simultaneous")
ENGINES = ("dask", "pool")
PROFILES = ("thesis-effective", "thesis-stated")
# flight-config keys that may select the calibrating filter (the app's name for it)
FILTER_KEYS = ("diodecal_filter", "cal_filter", "filter_mode", "mekf_mode")

PER_RUN_KEYS = (
    "field_initial_deg", "field_final_deg", "field_n", "sun_initial_deg", "sun_final_deg", "sun_n",
    "sun_truecal_deg", "sun_albrm_initial_deg", "sun_albrm_final_deg", "sun_albrm_truecal_deg", "sun_albrm_n",
    "sun_att_rms_sun_deg", "sun_att_rms_ecl_deg",
    "att_initial_deg", "att_initial_exact_deg", "att_final_deg", "att_final_exact_deg", "att_final_cayley",
    "att_final_t_s", "field_rms_sun_deg", "field_rms_ecl_deg", "sun_rms_sun_deg", "sun_valid_frac_sun",
    "att_rms_sun_deg", "att_rms_ecl_deg", "att_rms_all_deg", "att_ready_frac", "n_sun", "n_ecl",
    "final_orbit_s")
RUN_INFO_KEYS = ("run", "seed", "ok", "error", "wall_s", "sim_s", "cycles", "ms_per_cycle", "final_mode",
                 "magcal_converged", "t_diodecal_start_s", "t_diodecal_end_s", "faults", "orbit_period_s",
                 "field_phase", "simcal_rejected", "simcal_rms_uT", "simcal_batch_rms_uT", "t_detumble_s",
                 "pointing_err_deg")


def add_arguments(p):
    p.add_argument("--runs", type=int, default=10, help="number of runs (default 10)")
    p.add_argument("--orbits", type=float, default=3.0, help="orbits per run (default 3)")
    p.add_argument("--profile", choices=PROFILES, default="thesis-effective", help="sensor-noise profile")
    p.add_argument("--filter", choices=FILTERS, default="diode-cal",
                   help="diode-cal: batch magcal then calibrating MEKF; simultaneous: 33-state filter, no batch magcal")
    p.add_argument("--seed", type=int, default=1, help="master seed S (run i: SeedSequence([S, i]))")
    p.add_argument("--out", required=True, help="output directory (table, per-run JSON/CSV, plots)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes of the LocalCluster or the pool (default os.cpu_count())")
    p.add_argument("--engine", choices=ENGINES, default="dask",
                   help="dask: a dask.distributed cluster (default; a LocalCluster on loopback unless --scheduler); "
                        "pool: a local process pool, a fresh process per run")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="fly on this running dask scheduler's workers (start one with `dask scheduler` and "
                        "`dask worker tcp://HOST:8786 --nthreads 1`; README)")
    p.add_argument("--batch", type=int, default=1, metavar="N",
                   help="runs per dask task (default 1; larger for many very short runs)")
    p.add_argument("--scenario", default="pycubed_1u", help="sim scenario (default pycubed_1u)")
    p.add_argument("--epoch", default=THESIS_EPOCH, help="epoch UTC (default the reference code's %s)" % THESIS_EPOCH)
    p.add_argument("--duration-s", type=float, default=None, help="run length in s (overrides --orbits; for tests)")
    p.add_argument("--allow-short", action="store_true",
                   help="fly runs too short for the magnetometer calibration they ask for (refused otherwise)")
    p.add_argument("--cycle-ms", type=int, default=1000, help="flight cycle period (default 1000; thesis 200)")
    p.add_argument("--magcal-samples", type=int, default=None, help="override magcal_samples (default 186 = 2 orbits)")
    from ground import validate as V

    V.add_flight_set_option(p)
    # stored as args.sim_set (its name in table.json and run_identity.json); --sim-set is the old spelling
    V.add_sim_option(p, dest="sim_set", old="--sim-set")
    V.add_igrf_option(p)
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots and records of the kept runs")
    p.add_argument("--keep-runs", default="0", metavar="K,K,...",
                   help="runs whose full per-cycle record and plots are kept in OUT/plots (default 0); every "
                        "run's metrics go to runs.json either way")
    p.add_argument("--only-run", type=int, default=None, metavar="K",
                   help="fly only run K of the N-run set (same seed, same result as in the set), with its plots "
                        "and record; to look into one run of a finished Monte Carlo")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted Monte Carlo in OUT: keep its finished runs (same arguments and "
                        "same code commit, else refused), fly the missing and the failed ones")
    p.add_argument("--summarize", action="store_true",
                   help="fly nothing: rebuild the tables from OUT/runs_partial.jsonl (an interrupted Monte Carlo)")


# ------------------------------------------------------------------------------ one run
def run_seed(master, i):
    import numpy as np

    return int(np.random.SeedSequence([int(master), int(i)]).generate_state(1)[0])


# The sensor noise figures the flight filter is configured with, per profile: the
# flight cannot sense the simulator's profile, so, as an engineer would from the
# datasheets, the drive's config carries them.  thesis-stated = the flight
# defaults (Table 5.3); thesis-effective = what the thesis code actually used
# (thesis-reference-code.md 3.4: gyro 5.46e-5 rad/s, bias walk ~3.4e-6 rad/s/rt s,
# magnetometer effectively noiseless).
PROFILE_FLIGHT_NOISE = {
    "thesis-stated": {},
    "thesis-effective": {"mekf_gyro_noise_rad_s": 5.46e-5, "mekf_gyro_walk_rad_s_rts": 3.4e-6,
                         "mekf_mag_noise_uT": 0.01},
}


def flight_config(filt, cycle_ms=1000, magcal_samples=None, extra=None, profile=None):
    """The flight-config overrides of the thesis setup for filter `filt` (and the
    sensor noise figures of `profile`, see PROFILE_FLIGHT_NOISE)."""
    from boards.twin import shimpath

    shimpath.activate()
    from adcs import config as fconfig

    cfg = {"cycle_ms": int(cycle_ms)}
    if filt == "diode-cal":
        cfg["start_mode"] = "MAG_CAL"
        if magcal_samples:
            cfg["magcal_samples"] = int(magcal_samples)
    elif filt == "simultaneous":
        key = next((k for k in FILTER_KEYS if fconfig.spec(k) is not None), None)
        if key is None:
            raise RuntimeError("the flight config (firmware/lib/adcs/config_spec.py KEYS) has no key selecting the "
                               "'simultaneous' calibrating filter (looked for %s)" % ", ".join(FILTER_KEYS))
        cfg[key] = "simultaneous"
        cfg["start_mode"] = "DIODE_CAL"
    else:
        raise ValueError("unknown filter %r (expected %s)" % (filt, ", ".join(FILTERS)))
    cfg.update(PROFILE_FLIGHT_NOISE.get(profile, {}))
    for k, v in (extra or {}).items():
        cfg[k] = v
    errs = fconfig.Config(cfg).errors
    if errs:
        raise ValueError("flight config rejected: %s" % "; ".join(errs))
    return cfg


def _f(a):
    import numpy as np

    try:
        return np.array([float(a[i]) for i in range(len(a))])
    except TypeError:
        return np.asarray(a, float)


def build_record(res):
    """run_mission result -> (metrics record, truth dict) (see ground/metrics.py)."""
    import numpy as np

    from ground import metrics as M
    from boards.twin.mission import MODE_NAMES

    a = res["arrays"]
    adcs = res["adcs"]
    n = len(a["t_s"])
    rec = {"t_s": a["t_s"], "mode": a["mode"].astype(int), "mode_names": MODE_NAMES,
           "mag_raw_uT": a["mag_raw"], "B_body_true_uT": a["B_body_true"], "mag_body_uT": a["mag_body"],
           "sun_meas": a["sun_raw"], "sun_body_true": a["sun_body_true"], "lit_fraction": a["lit_true"],
           "sun_body_est": a["sun_body_est"], "sun_valid": a["sun_valid"] > 0.5,
           "albedo_est": a["albedo_est"], "sun_eci_model": a["sun_eci_model"],
           "q_est": a["q_est"], "q_true": a["q_true"], "est_ready": a["est_ready"] > 0.5,
           "bias_est_rad_s": a["bias_est"], "bias_true_rad_s": a["bias_true"],
           "diode_C0": np.ones(6), "diode_alpha0": M.NOMINAL_ALPHA.copy(), "diode_eps0": M.NOMINAL_EPS.copy(),
           "orbit_period_s": float(res["summary"]["orbit_period_s"])}
    C = a["C_est"]
    have_diodes = n and np.any(C[-1] != 0)
    rec["C_est"], rec["alpha_est"], rec["eps_est"] = C, a["alpha_est"], a["eps_est"]
    rec["diode_C_final"] = C[-1] if have_diodes else np.ones(6)
    rec["diode_alpha_final"] = a["alpha_est"][-1] if have_diodes else M.NOMINAL_ALPHA.copy()
    rec["diode_eps_final"] = a["eps_est"][-1] if have_diodes else M.NOMINAL_EPS.copy()
    for k_src, k_dst in (("sigma", "sigma"), ("mag_s_est", "mag_s_est"), ("mag_zeta_est", "mag_zeta_est"),
                         ("mag_bias_est", "mag_bias_est_uT")):
        if k_src in a:
            rec[k_dst] = a[k_src]
    # final magnetometer calibration: the batch result, else the simultaneous filter's, else none
    T, b = np.eye(3), np.zeros(3)
    est = getattr(adcs, "est", None)
    mc = getattr(adcs, "magcal", None)
    if mc is not None and getattr(mc, "calibrated", False):
        T = np.linalg.inv(np.array([[float(mc.T_inv[i, j]) for j in range(3)] for i in range(3)]))
        b = _f(mc.bias)
    elif est is not None and getattr(est, "mode", None) == "simultaneous":
        T = M.mag_T(_f(est.mag_s), _f(est.mag_zeta))
        b = _f(est.mag_bias_uT)
    elif "mag_s_est" in a and n and np.all(np.isfinite(a["mag_s_est"][-1])):
        T = M.mag_T(a["mag_s_est"][-1], a["mag_zeta_est"][-1])
        b = a["mag_bias_est"][-1]
    rec["mag_T_final"], rec["mag_bias_final_uT"] = T, b
    truth = None
    sim = getattr(getattr(adcs, "board", None), "sim", None)
    if sim is not None:
        tr = sim.truth()
        truth = {"diode_C": np.asarray(tr.diode_C), "diode_alpha": np.asarray(tr.diode_alpha),
                 "diode_eps": np.asarray(tr.diode_eps), "mag_params": np.asarray(tr.mag_params),
                 "mag_bias_uT": np.asarray(tr.mag_bias_uT), "mag_T": np.asarray(tr.mag_T)}
        rec["diode_C_true"], rec["diode_alpha_true"], rec["diode_eps_true"] = (
            truth["diode_C"], truth["diode_alpha"], truth["diode_eps"])
        rec["mag_params_true"], rec["mag_bias_true_uT"] = truth["mag_params"], truth["mag_bias_uT"]
    return rec, truth


def _phase_times(rec):
    import numpy as np

    from ground import metrics as M

    mode = M._modes(rec)
    t = np.asarray(rec["t_s"], float)
    idx = np.nonzero(mode == "DIODE_CAL")[0]
    if not len(idx):
        return None, None
    return float(t[idx[0]]), float(t[idx[-1]])


def one_run(job):
    """Worker: fly run job['run'] and return its per-run result dict (never raises)."""
    out = {"run": job["run"], "seed": job["seed"], "ok": False, "error": ""}
    t0 = time.perf_counter()
    try:
        import numpy as np

        from boards.twin.mission import run_mission
        from ground import metrics as M

        cfg = flight_config(job["filter"], job["cycle_ms"], job.get("magcal_samples"), job.get("extra"),
                            profile=job["profile"])
        q = job.get("progress_queue")
        report = (lambda p: q.put((job["run"], p.fraction_done()))) if q is not None else False  # noqa: E731
        res = run_mission(job["scenario"], seed=job["seed"], duration_s=job.get("duration_s"),
                          orbits=job["orbits"], config=cfg, progress=report,
                          sim_overrides=dict(job.get("sim_extra") or {}, **{"sensors.profile": job["profile"],
                                                                            "epoch.utc": job["epoch"]}))
        s = res["summary"]
        if s.get("config_errors"):
            raise RuntimeError("flight config rejected: %s" % "; ".join(s["config_errors"]))
        rec, truth = build_record(res)
        d = M.run_metrics(rec)
        out.update({k: d.get(k) for k in PER_RUN_KEYS})
        out["field_phase"] = d.get("field_phase")
        t_dc0, t_dc1 = _phase_times(rec)
        out.update(ok=True, sim_s=float(s["duration_s"]), cycles=int(s["cycles"]), final_mode=s.get("final_mode"),
                   magcal_converged=(s.get("magcal") or {}).get("converged"), t_diodecal_start_s=t_dc0,
                   t_diodecal_end_s=t_dc1, faults=s.get("faults"), orbit_period_s=float(s["orbit_period_s"]),
                   ms_per_cycle=1e3 * float(s["wall_s"]) / max(1, int(s["cycles"])))
        # detumble time: when the flight first left DETUMBLE (None: the run did not start in it);
        # pointing error: the configured axis against the true Sun over POINTING (None: never reached)
        tl = s.get("timeline") or []
        for k, e in enumerate(tl[:-1]):
            if e["mode"] == "DETUMBLE":
                out["t_detumble_s"] = float(tl[k + 1]["t_s"])
                break
        out["pointing_err_deg"] = s.get("pointing_err_deg_true")
        sc = s.get("simcal")
        if sc:
            out.update(simcal_rejected=sc["rejected"], simcal_rms_uT=sc["rms_uT"],
                       simcal_batch_rms_uT=sc["batch_rms_uT"])
        if job.get("plot_dir"):
            from ground import plots

            title = "(run %d, seed %d, %s, %s)" % (job["run"], job["seed"], job["profile"], job["filter"])
            out["plots"] = plots.all_plots(rec, truth, job["plot_dir"], title)
            np.savez_compressed(os.path.join(job["plot_dir"], "run%d_record.npz" % job["run"]),
                                **{k: np.asarray(v) for k, v in rec.items() if k != "mode_names"})
    except BaseException as e:  # noqa: BLE001 - a failed run is recorded, the Monte Carlo goes on
        out["error"] = "%s: %s" % (type(e).__name__, e)
        out["traceback"] = traceback.format_exc()
    out["wall_s"] = time.perf_counter() - t0
    return out


# ------------------------------------------------------------------------------ tables
def _fmt(ms):
    m, s, n = ms
    if n == 0 or not math.isfinite(m):
        return "n/a"
    return "%.2f (%.2f)" % (m, s)


def tables(per_run, args):
    from ground import metrics as M

    ok = [r for r in per_run if r["ok"]]
    S = M.summarize(ok)
    z = (float("nan"), float("nan"), 0)
    g = lambda k: S.get(k, z)  # noqa: E731
    th = M.THESIS_TABLE
    rows = [
        ("Magnetic field vector", "field", g("field_initial_deg"), g("field_final_deg")),
        ("Sun vector", "sun", g("sun_initial_deg"), g("sun_final_deg")),
        ("Sun, I~>0.05, albedo removed", "sun", g("sun_albrm_initial_deg"), g("sun_albrm_final_deg")),
        ("Attitude rad2deg(2|g|)", "attitude", g("att_initial_deg"), g("att_final_deg")),
        ("Attitude 2 atan|g| (exact)", "attitude", g("att_initial_exact_deg"), g("att_final_exact_deg")),
    ]
    thesis_rows = []
    for name, key, ini, fin in rows:
        (ti, tis), (tf, tfs) = th[key]
        thesis_rows.append({"row": name, "initial": {"mean": ini[0], "std": ini[1], "n": ini[2]},
                            "final": {"mean": fin[0], "std": fin[1], "n": fin[2]},
                            "thesis_initial": [ti, tis], "thesis_final": [tf, tfs],
                            "target_final_mean": M.ISSUE_TARGET[key],
                            "meets_target": bool(fin[2] and fin[0] <= M.ISSUE_TARGET[key])})
    honest_rows = []
    HONEST = (("Magnetic field vector", "field_rms_sun_deg", "field_rms_ecl_deg"),
              ("Sun vector (flight diodes)", "sun_rms_sun_deg", None),
              ("Sun from attitude Q^T s_N", "sun_att_rms_sun_deg", "sun_att_rms_ecl_deg"),
              ("Attitude (exact angle)", "att_rms_sun_deg", "att_rms_ecl_deg"))
    for name, ksun, kecl in HONEST:
        a, b = g(ksun), (g(kecl) if kecl else z)
        honest_rows.append({"row": name, "sunlit": {"mean": a[0], "std": a[1], "n": a[2]},
                            "eclipse": {"mean": b[0], "std": b[1], "n": b[2]}})
    length = ("%.3g orbits" % args.orbits) if args.duration_s is None else ("%g s" % args.duration_s)
    hdr = ("Table 5.4 as the thesis computed it: profile %s, filter %s, %d ok of %d runs, %s, seed %d"
           % (args.profile, args.filter, len(ok), len(per_run), length, args.seed))
    lines = [hdr, "%-28s %-16s %-16s %-28s %s" % ("", "initial mu (sd)", "final mu (sd)", "thesis init -> final",
                                                  "target")]
    for r, (name, key, ini, fin) in zip(thesis_rows, rows):
        (ti, tis), (tf, tfs) = th[key]
        lines.append("%-28s %-16s %-16s %-28s <= %.2f %s" % (
            name, _fmt(ini), _fmt(fin), "%.2f (%.2f) -> %.2f (%.2f)" % (ti, tis, tf, tfs), M.ISSUE_TARGET[key],
            "MET" if r["meets_target"] else "missed"))
    tc = g("sun_truecal_deg")
    if tc[2]:
        lines.append("%-28s %-16s %-16s (diagnostic: sun metric with the TRUE diode parameters = noise + "
                     "unremoved-albedo floor)" % ("Sun vector, true diodes", "", _fmt(tc)))
    tc = g("sun_albrm_truecal_deg")
    if tc[2]:
        lines.append("%-28s %-16s %-16s (diagnostic: albedo removed, TRUE diode parameters = noise + on-board "
                     "albedo-model floor)" % ("  ... true diodes", "", _fmt(tc)))
    lines.append("(degrees; field over MAG_CAL with raw vs final calibration; sun over the whole run with "
                 "|I|>0.1, nominal vs final diodes, I~ > 0 and no albedo removal (as the thesis), and I~ > 0.05 "
                 "with the flight's on-board albedo removed where the estimator ran; attitude: TRIAD init -> mean of the last "
                 "10 DIODE_CAL cycles)")
    lines.append("")
    lines.append("Honest version: RMS over the final orbit (deg), mean (sd) over runs")
    lines.append("%-28s %-16s %-16s" % ("", "sunlit", "eclipse"))
    for r, (name, ksun, kecl) in zip(honest_rows, HONEST):
        lines.append("%-28s %-16s %-16s" % (r["row"], _fmt(g(ksun)), _fmt(g(kecl)) if kecl else "n/a (no Sun)"))
    walls = [r["wall_s"] for r in per_run]
    lines.append("")
    rej = [r for r in ok if r.get("simcal_rejected") is not None]
    if rej:
        nrej = sum(1 for r in rej if r["simcal_rejected"])
        lines.append("simultaneous calibration: accepted in %d of %d runs; rejected by the |B| check (batch "
                     "fallback, then the 24-state diode calibration) in %d" % (len(rej) - nrej, len(rej), nrej))
    lines.append("wall time per run: mean %.1f s (min %.1f, max %.1f); failed runs: %d"
                 % (sum(walls) / len(walls), min(walls), max(walls), len(per_run) - len(ok)))
    for r in per_run:
        if not r["ok"]:
            lines.append("  run %d (seed %d) failed: %s" % (r["run"], r["seed"], r["error"]))
    return {"thesis": thesis_rows, "honest": honest_rows, "summary": {k: list(v) for k, v in S.items()}}, lines


def _jsonable(o):
    import numpy as np

    if isinstance(o, dict):
        return {k: _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, (np.floating, float)):
        v = float(o)
        return v if math.isfinite(v) else None
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o


def _git_state():
    """HEAD commit and whether firmware/, sim/, boards/ or ground/ had uncommitted changes at start."""
    import subprocess

    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True,
                              timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "firmware", "sim", "boards", "ground"],
                               cwd=repo, capture_output=True, text=True, timeout=10).stdout.strip()
        return {"head": head, "dirty_files": dirty.splitlines()}
    except (OSError, subprocess.SubprocessError):
        return None


def _parse_set(items, flag="--set"):
    """['k=v', ...] -> dict with the shared value syntax (ground/validate.py); flight-config values
    (--set) without TOML lists, as this command always parsed them (its run identity stays the same)."""
    from ground import validate as V

    return V.parse_kv(items, flag, toml=(flag != "--set"))


def check(args, extra, sim_extra):
    """Everything `adcs montecarlo` checks before it flies or writes anything (ground/validate.py):
    arguments, the scenario with its overrides, the flight config, the IGRF span of the epoch and
    whether the runs are long enough for the magnetometer calibration they ask for."""
    from ground import validate as V

    V.number("--runs", args.runs, lo=1, integer=True)
    V.number("--workers", args.workers, lo=1, integer=True)
    V.number("--batch", getattr(args, "batch", 1), lo=1, integer=True)
    sch = getattr(args, "scheduler", None)
    if sch is not None:
        if getattr(args, "engine", "dask") != "dask":
            raise V.UsageError("--scheduler %s: needs --engine dask (command line)" % sch)
        if not re.match(r"^(tcp|tls|inproc|ucx)://[^/\s:]+(:\d+)?$", sch):
            raise V.UsageError("--scheduler %s: expected a dask scheduler address tcp://HOST:PORT (command line)"
                               % sch)
    V.seed("--seed", args.seed)
    V.length(args)
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise V.UsageError("--out %s: is a file, not a folder (command line)" % args.out)
    fconfig = V._fconfig()
    for opt, key, v in (("--cycle-ms", "cycle_ms", args.cycle_ms), ("--magcal-samples", "magcal_samples",
                                                                      args.magcal_samples)):
        _d, _t, lo, hi = fconfig.spec(key)
        V.number(opt, v, lo=lo, hi=hi, integer=True, unit="(flight config %s)" % key)
    for key, opt in (("sensors.profile", "--profile"), ("epoch.utc", "--epoch")):
        if key in sim_extra:      # each run sets it from the option, which would win silently
            raise V.UsageError("--sim %s=%s: set it with %s in adcs montecarlo" % (key, sim_extra[key], opt))
    sc = V.scenario(args.scenario, dict(sim_extra, **{"sensors.profile": args.profile, "epoch.utc": args.epoch}),
                    sources={"sensors.profile": "--profile", "epoch.utc": "--epoch"})
    base = flight_config(args.filter, args.cycle_ms, args.magcal_samples, None, profile=args.profile)
    cfg = V.flight_config(extra, None, base)
    period = sc["orbit"]["period_s"]
    length = args.duration_s if args.duration_s is not None else args.orbits * period
    if length < cfg.cycle_ms / 1000.0:
        raise V.UsageError("run length %g s: must be at least one flight cycle (cycle_ms = %d)" % (length, cfg.cycle_ms))
    V.igrf_span(args.epoch, length, args.igrf_extrapolate, source="--epoch")
    V.scenario(args.scenario, dict(sim_extra, **{"sensors.profile": args.profile, "epoch.utc": args.epoch}),
               build_seed=run_seed(args.seed, 0))                   # what only the simulator checks
    if args.filter == "diode-cal" and cfg.start_mode in ("DETUMBLE", "MAG_CAL") and not args.allow_short:
        need = cfg.magcal_samples * cfg.magcal_sample_s + cfg.diodecal_min_s
        if length < need:
            given = ("--duration-s %g" % args.duration_s) if args.duration_s is not None else (
                "--orbits %g (%.0f s)" % (args.orbits, length))
            raise V.UsageError(
                "%s is too short for the magnetometer calibration it asks for: magcal_samples %d x "
                "magcal_sample_s %d s = %d s of MAG_CAL, then DIODE_CAL (diodecal_min_s %d s) for Table 5.4's rows, "
                "%d s = %.2f orbits; use --orbits >= %.2f (thesis set-up: 3), fewer --magcal-samples, or "
                "--allow-short to fly it anyway" % (
                    given, cfg.magcal_samples, cfg.magcal_sample_s, cfg.magcal_samples * cfg.magcal_sample_s,
                    cfg.diodecal_min_s, need, need / period, math.ceil(100.0 * need / period) / 100.0))
    return cfg


def run(args):
    extra = _parse_set(args.set)
    sim_extra = _parse_set(getattr(args, "sim_set", []) or [], "--sim")
    if getattr(args, "summarize", False):
        return _summarize_partial(args)
    check(args, extra, sim_extra)
    from ground.validate import UsageError

    only = getattr(args, "only_run", None)
    if only is not None and not 0 <= only < args.runs:
        raise UsageError("--only-run %d: is not a run of --runs %d (0..%d)" % (only, args.runs, args.runs - 1))
    if only is not None and getattr(args, "resume", False):
        raise UsageError("--only-run and --resume do not go together")
    workers = args.workers or os.cpu_count() or 1
    workers = max(1, min(workers, args.runs if only is None else 1))
    engine = getattr(args, "engine", "dask")
    keep = _keep_runs(getattr(args, "keep_runs", "0"), args.runs)
    os.makedirs(args.out, exist_ok=True)
    plot_dir = None if args.no_plots else os.path.join(args.out, "plots")
    if plot_dir:
        os.makedirs(plot_dir, exist_ok=True)
    jobs = [{"run": i, "seed": run_seed(args.seed, i), "filter": args.filter, "profile": args.profile,
             "scenario": args.scenario, "epoch": args.epoch, "orbits": args.orbits, "duration_s": args.duration_s,
             "cycle_ms": args.cycle_ms, "magcal_samples": args.magcal_samples, "extra": extra, "sim_extra": sim_extra,
             "plot_dir": plot_dir if (i == only if only is not None else i in keep) else None}
            for i in range(args.runs)]
    if only is not None:
        jobs = [jobs[only]]
    from tqdm import tqdm

    git_state = _git_state()
    partial = os.path.join(args.out, "runs_partial.jsonl")
    ident = _run_identity(args, extra, git_state, sim_extra)
    results = []
    if getattr(args, "resume", False):
        try:
            results = _resume_results(args.out, ident, jobs)
        except ValueError as e:
            print("montecarlo: --resume: %s" % e, file=sys.stderr)
            return 2
        done = {r["run"] for r in results}
        print("resuming: %d of %d runs already done in %s" % (len(done), len(jobs), partial), file=sys.stderr)
        jobs = [j for j in jobs if j["run"] not in done]
        with open(partial, "w") as f:              # keep only the runs that count
            for r in results:
                f.write(json.dumps(r) + "\n")
    else:
        if os.path.exists(partial):
            os.remove(partial)
    with open(os.path.join(args.out, "run_identity.json"), "w") as f:
        json.dump(ident, f, indent=2)
    t0 = time.perf_counter()
    from ground import mc_engines

    if not jobs:
        events = iter(())
    elif engine == "pool":
        events = mc_engines.pool_events(jobs, workers)
    else:
        events = mc_engines.dask_events(jobs, workers, scheduler=args.scheduler, batch=args.batch,
                                        log=lambda m: print("montecarlo: " + m, file=sys.stderr))
    # the bar moves as the runs in flight fly, not only when one finishes: each run reports the
    # expected fraction of its time done (boards/twin/progress.py) every 0.5 s
    with tqdm(total=len(jobs) + len(results), initial=len(results), unit="run", desc="montecarlo",
              file=sys.stderr, bar_format="{l_bar}{bar}| {n:.2f}/{total_fmt} runs [{elapsed}<{remaining}{postfix}]"
              ) as bar:
        done_n = float(len(results))
        flying, landed = {}, set()
        for kind, x in events:
            if kind == "progress":
                run, frac = x
                if run not in landed:
                    flying[run] = min(0.999, max(flying.get(run, 0.0), float(frac)))
                continue
            if kind == "result":
                r = x
                flying.pop(r["run"], None)
                landed.add(r["run"])
                results.append(r)
                with open(partial, "a") as f:       # survives an interrupted Monte Carlo
                    f.write(json.dumps(_jsonable({k: v for k, v in r.items() if k != "traceback"})) + "\n")
                done_n += 1.0
                bar.set_postfix(failed=sum(1 for y in results if not y["ok"]), refresh=False)
            bar.n = done_n + sum(flying.values())
            bar.refresh()
    results.sort(key=lambda r: r["run"])
    meta = {"workers": workers, "engine": engine, "scheduler": args.scheduler, "batch": args.batch,
            "extra_config": extra, "wall_total_s": time.perf_counter() - t0, "git": git_state}
    if only is not None:
        meta["only_run"] = only
    return _write_outputs(args, results, meta, plot_dir)


# what must match for runs of two invocations to belong to one Monte Carlo
_IDENTITY_ARGS = ("orbits", "profile", "filter", "seed", "scenario", "epoch", "duration_s", "cycle_ms",
                  "magcal_samples")


def _keep_runs(text, runs):
    """'0,5,17' -> {0, 5, 17}, each a run of the campaign (UsageError naming a bad one)."""
    from ground.validate import UsageError

    out = set()
    for part in str(text or "").split(","):
        part = part.strip()
        if not part:
            continue
        if not part.isdigit() or int(part) >= runs:
            raise UsageError("--keep-runs %s: %r is not a run of --runs %d (0..%d) (command line)"
                             % (text, part, runs, runs - 1))
        out.add(int(part))
    return out


def _run_identity(args, extra, git_state, sim_extra=None):
    d = {k: getattr(args, k) for k in _IDENTITY_ARGS}
    d["extra"] = extra
    if sim_extra:                       # only when given: older run_identity.json files stay comparable
        d["sim_extra"] = sim_extra
    if getattr(args, "only_run", None) is not None:
        d["only_run"] = args.only_run
    d["commit"] = (git_state or {}).get("head")
    d["dirty_files"] = (git_state or {}).get("dirty_files")
    return d


def _resume_results(out, ident, jobs):
    """The finished runs of OUT that belong to this Monte Carlo (raises ValueError naming a mismatch)."""
    path = os.path.join(out, "run_identity.json")
    partial = os.path.join(out, "runs_partial.jsonl")
    if not os.path.exists(path) or not os.path.exists(partial):
        raise ValueError("%s has no run_identity.json and runs_partial.jsonl to resume from" % out)
    with open(path) as f:
        old = json.load(f)
    for k in list(_IDENTITY_ARGS) + ["extra", "commit"]:
        if old.get(k) != ident.get(k):
            raise ValueError("%s differs: first run %r, now %r (runs of different set-ups or code must not be "
                             "mixed)" % (k, old.get(k), ident.get(k)))
    if old.get("dirty_files") or ident.get("dirty_files"):
        raise ValueError("uncommitted changes in firmware/sim/boards/ground (then or now): the code of the two "
                         "parts cannot be shown to be the same")
    seeds = {j["run"]: j["seed"] for j in jobs}
    keep = {}
    with open(partial) as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                r = json.loads(line)
            except ValueError:      # a line cut by the interruption: that run is flown again
                print("montecarlo: --resume: %s line %d is not JSON; its run is flown again" % (partial, n),
                      file=sys.stderr)
                continue
            if r.get("ok") and seeds.get(r.get("run")) == r.get("seed"):
                keep[r["run"]] = r
    return [keep[i] for i in sorted(keep)]


def _summarize_partial(args):
    path = os.path.join(args.out, "runs_partial.jsonl")
    if not os.path.exists(path):
        print("montecarlo: %s does not exist (nothing to summarize)" % path, file=sys.stderr)
        return 2
    with open(path) as f:
        results = [json.loads(line) for line in f if line.strip()]
    if not results:
        print("montecarlo: %s holds no runs" % path, file=sys.stderr)
        return 2
    results.sort(key=lambda r: r["run"])
    print("summarizing %d finished runs from %s (--runs says %d)" % (len(results), path, args.runs))
    return _write_outputs(args, results, {"partial": True, "runs_requested": args.runs, "git": _git_state()}, None)


def _write_outputs(args, results, extra_meta, plot_dir):
    tab, lines = tables(results, args)
    text = "\n".join(lines)
    print(text)
    meta = {"command": "adcs " + " ".join(sys.argv[1:]) if sys.argv and "adcs" in sys.argv[0] else None,
            "runs": len(results), "orbits": args.orbits, "profile": args.profile, "filter": args.filter,
            "seed": args.seed, "scenario": args.scenario, "epoch": args.epoch, "duration_s": args.duration_s,
            "cycle_ms": args.cycle_ms, "set": list(args.set), "sim_set": list(getattr(args, "sim_set", []) or []),
            "magcal_samples": args.magcal_samples, "allow_short": bool(getattr(args, "allow_short", False)),
            "igrf_extrapolate": bool(getattr(args, "igrf_extrapolate", False)),
            "n_ok": sum(1 for r in results if r["ok"]),
            "n_failed": sum(1 for r in results if not r["ok"])}
    meta.update(extra_meta)
    with open(os.path.join(args.out, "table.json"), "w") as f:
        json.dump(_jsonable({"meta": meta, "table": tab}), f, indent=2)
    with open(os.path.join(args.out, "table.txt"), "w") as f:
        f.write(text + "\n")
    with open(os.path.join(args.out, "runs.json"), "w") as f:
        json.dump(_jsonable(results), f, indent=2)
    cols = list(RUN_INFO_KEYS) + list(PER_RUN_KEYS)
    with open(os.path.join(args.out, "runs.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in results:
            w.writerow(["" if r.get(c) is None else r.get(c) for c in cols])
    print("wrote %s/{table.txt,table.json,runs.json,runs.csv}%s" % (args.out, " and plots/" if plot_dir else ""))
    return 0 if meta["n_ok"] > 0 else 1
