"""`adcs pointing-mc`: Monte Carlo of the whole mission ending in Sun pointing (issue 14).

    adcs pointing-mc --runs 100 --profile thesis-stated --filter diode-cal --orbits 6 --seed 1 --workers 2 --out out/pointing_mc

Each run is `adcs mission` (the UNCHANGED flight code on the twin, DETUMBLE -> ... -> POINTING)
with simulator seed SeedSequence([S, i]): orbit, attitude, sensor parameters drawn per seed, the
``--profile`` sensor noise (the flight's filter is told that profile's noise figures, as
`adcs montecarlo` does), and a residual dipole drawn uniform in [-R, R] per axis (``--residual``,
default 2e-3 A m^2, issue 14).  Gravity gradient, aero and SRP torques are the scenario's.  The
pointing control uses only the flight's estimates; truth is used here only to score it.

``--start pointing`` (a diagnostic and design shortcut, not the issue's campaign): the store holds
the run's true calibrations (as `adcs faults --start pointing`), the satellite is at rest
(0.2 deg/s per axis, 1 sigma) in a uniformly random attitude and the flight boots into MEKF, so
it is in POINTING after 5-11 minutes instead of 3.4-4.9 h; detumbling and both calibration phases are
skipped, so the filter's calibration errors are not in the loop.  ``--start mission`` (default)
flies the whole mission.

Per run (boards/twin/mission.py sun_pointing_metrics): time to acquire (error < 5 deg held
10 min, sunlit, from POINTING entry), the Sun-axis error in sunlight from POINTING entry + 1
orbit (mean / p95 / max), re-acquisition after each eclipse exit, coil energy per orbit and duty
cycle, and the final-orbit eclipse attitude RMS.  Prints a table over runs (means, p95, worst)
and writes OUT/pointing_mc.json, OUT/pointing_mc.csv and, unless --no-plots, OUT/cdf.png (CDF of
the per-run mean and p95 errors).  Each run's row is appended to OUT/runs.jsonl as it finishes, so
an interrupted campaign loses only the runs in flight: ``--resume`` flies only the runs missing
from it (the same command; a line from other settings is refused by name).  The issue's targets: mean <= 2 deg, p95 <= 5 deg, re-acquired
within 10 min of each eclipse exit, over 100 runs of both profiles.
"""
import csv
import json
import os
import sys
import time
import traceback

NAME = "pointing-mc"
HELP = "Monte Carlo of full missions ending in Sun pointing: acquire time, sunlit Sun-axis error, coil energy"

PROFILES = ("thesis-stated", "thesis-effective")
FILTERS = ("diode-cal", "simultaneous")
STARTS = ("mission", "pointing")


def add_arguments(p):
    p.add_argument("--runs", type=int, default=10, help="runs (default 10)")
    p.add_argument("--scenario", default="pycubed_1u", help="sim scenario (default pycubed_1u)")
    p.add_argument("--profile", choices=PROFILES, default="thesis-stated", help="sensor-noise profile")
    p.add_argument("--filter", choices=FILTERS, default="diode-cal", help="DIODE_CAL filter (default diode-cal)")
    p.add_argument("--orbits", type=float, default=6.0, help="mission length per run in orbits (default 6)")
    p.add_argument("--start", choices=STARTS, default="mission",
                   help="mission: the whole mission (default); pointing: true calibrations in the store, at rest, "
                        "booting into MEKF (POINTING after 5-11 min)")
    p.add_argument("--residual", type=float, default=2e-3,
                   help="residual dipole drawn uniform in [-R, R] A m^2 per axis (default 2e-3)")
    p.add_argument("--seed", type=int, default=1, help="master seed S (run i: SeedSequence([S, i]))")
    p.add_argument("--workers", type=int, default=None, help="parallel processes (default os.cpu_count())")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="extra flight-config override")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plot")
    p.add_argument("--resume", action="store_true",
                   help="keep the runs already in OUT/runs.jsonl (same settings) and fly only the missing ones")


def run_seed(master, i):
    import numpy as np

    return int(np.random.SeedSequence([int(master), int(i)]).generate_state(1)[0])


def residual_for(seed, r):
    """The run's residual dipole: uniform in [-r, r] per axis, from its own stream of the seed."""
    import numpy as np

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 14]))
    return [float(x) for x in rng.uniform(-r, r, 3)]


def eclipse_rms_final_orbit(a, orbit_s):
    """RMS attitude error (deg) over the last orbit's eclipse cycles with an estimate, or None."""
    import numpy as np

    from boards.twin.mission import q_err_deg

    t = a["t_s"]
    sel = (t >= t[-1] - orbit_s) & (a["lit_true"] < 0.5) & (a["est_ready"] > 0.5)
    if not sel.any():
        return None
    e = q_err_deg(a["q_est"][sel], a["q_true"][sel])
    return float(np.sqrt(np.mean(e * e)))


def pointing_start(seed):
    """Sim overrides of ``--start pointing``: at rest (0.2 deg/s per axis, 1 sigma) in a uniformly
    random attitude, from the run's own stream of the seed."""
    import numpy as np

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 6]))
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    return {"attitude.initial": "fixed", "attitude.q0": [float(x) for x in q],
            "attitude.omega0_rad_s": [float(x) for x in rng.normal(0.0, 0.0035, 3)]}


def one_run(job):
    from boards.twin.mission import run_mission
    from ground.cmd_montecarlo import PROFILE_FLIGHT_NOISE

    try:
        cfg = dict(PROFILE_FLIGHT_NOISE.get(job["profile"], {}))
        cfg.update({"diodecal_filter": job["filter"], "status_every": 0, "beacon_every": 0})
        sim = {"sensors.profile": job["profile"], "spacecraft.residual_dipole_Am2": job["residual"],
               "spacecraft.residual_dipole_sigma_Am2": 0.0}
        drive_init = None
        if job.get("start") == "pointing":
            from ground.cmd_faults import _seed_store      # the true calibrations in the store

            cfg["start_mode"] = "MEKF"
            sim.update(pointing_start(job["seed"]))
            drive_init = _seed_store("pointing")
        cfg.update(job["set"])
        t0 = time.time()
        res = run_mission(job["scenario"], seed=job["seed"], orbits=job["orbits"], config=cfg, sim_overrides=sim,
                          drive_init=drive_init)
        s = res["summary"]
        sp = s.get("sun_pointing") or {}
        w = sp.get("lit_after_1orbit") or {"n": 0}
        row = {"run": job["run"], "seed": job["seed"], "residual_Am2": job["residual"], "ok": True,
               "final_mode": s.get("final_mode"), "faults": s.get("faults"),
               "pointing_entry_s": sp.get("entry_s"), "acquire_s": sp.get("acquire_s"),
               "err_mean_deg": w.get("mean"), "err_p95_deg": w.get("p95"), "err_max_deg": w.get("max"),
               "n_lit": w.get("n", 0), "reacquire_s": sp.get("reacquire_s"),
               "coil_Wh_per_orbit": sp.get("coil_Wh_per_orbit"), "duty": sp.get("duty"),
               "eclipse_att_rms_deg_final_orbit": eclipse_rms_final_orbit(res["arrays"], s["orbit_period_s"]),
               "att_err_deg_final": s.get("att_err_deg_final"),
               # DETUMBLE's TRIAD gyro-bias solves (adcs.detumble.TriadBias; 0: that estimate never flew)
               "detumble_triad_bias_solves": s.get("detumble_triad_bias_solves"), "wall_s": time.time() - t0}
    except Exception as e:  # noqa: BLE001 - a failed run is recorded, not fatal to the set
        row = {"run": job["run"], "seed": job["seed"], "ok": False,
               "error": "%s: %s" % (type(e).__name__, e), "trace": traceback.format_exc()[-2000:]}
    return row


def table(rows, args, out=print):
    import numpy as np

    ok = [r for r in rows if r.get("ok")]
    scored = [r for r in ok if r.get("n_lit")]
    out("Sun pointing Monte Carlo: %d runs (%d flew, %d with POINTING + 1 orbit), %s, filter %s, %g orbits, "
        "residual U(+-%g) A m^2, seed %d, start %s" % (len(rows), len(ok), len(scored), args.profile, args.filter,
                                                         args.orbits, args.residual, args.seed,
                                                         getattr(args, "start", "mission")))

    def col(k):
        return np.array([r[k] for r in scored if r.get(k) is not None], float)

    lines = []
    for k, label in (("err_mean_deg", "sunlit error mean per run (deg)"), ("err_p95_deg", "sunlit error p95 per run (deg)"),
                     ("err_max_deg", "sunlit error max per run (deg)"), ("acquire_s", "time to acquire (s)"),
                     ("coil_Wh_per_orbit", "coil energy (W h / orbit)"), ("duty", "coil duty (fraction of cycles)"),
                     ("eclipse_att_rms_deg_final_orbit", "final-orbit eclipse attitude RMS (deg)")):
        v = col(k)
        if len(v):
            lines.append("  %-40s mean %8.3f  median %8.3f  p95 %8.3f  worst %8.3f  (n=%d)" % (
                label, v.mean(), np.median(v), np.percentile(v, 95), v.max(), len(v)))
    for ln in lines:
        out(ln)
    re = [x for r in scored for x in (r.get("reacquire_s") or [])]
    if re:
        n_late = sum(1 for x in re if x is None or x > 600.0)
        out("  re-acquisition after eclipse exit: %d exits, %d not within 600 s" % (len(re), n_late))
    if scored:
        out("  targets (issue 14): mean <= 2 deg in %d of %d runs, p95 <= 5 deg in %d of %d" % (
            sum(1 for r in scored if r["err_mean_deg"] <= 2.0), len(scored),
            sum(1 for r in scored if r["err_p95_deg"] <= 5.0), len(scored)))
    bad = [r for r in rows if not r.get("ok")]
    for r in bad:
        out("  run %d failed: %s" % (r["run"], r["error"]))


def run(args):
    from ground import validate as V

    V.number("--runs", args.runs, lo=1, integer=True)
    V.number("--orbits", args.orbits, lo=0.1)
    V.number("--residual", args.residual, lo=0.0, hi=1.0)
    V.seed("--seed", args.seed)
    if args.workers is not None:
        V.number("--workers", args.workers, lo=1, integer=True)
    sets = V.parse_kv(args.set, "--set", toml=False)
    V.flight_config(sets)
    V.scenario(args.scenario, {"sensors.profile": args.profile})
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise V.UsageError("--out %s: is a file, not a folder (command line)" % args.out)
    os.makedirs(args.out, exist_ok=True)
    jobs = []
    for i in range(args.runs):
        sd = run_seed(args.seed, i)
        jobs.append({"run": i, "seed": sd, "scenario": args.scenario, "profile": args.profile,
                     "filter": args.filter, "start": args.start, "orbits": args.orbits, "residual": residual_for(sd, args.residual),
                     "set": sets})
    path = os.path.join(args.out, "runs.jsonl")
    from ground import runstore

    rows, todo = runstore.start(path, jobs, _job_key, args.resume)
    workers = max(1, min(args.workers or os.cpu_count() or 1, len(todo)))
    with open(path, "a" if args.resume else "w") as fout:
        def keep(r):
            rows.append(r)
            fout.write(runstore.line(r, jobs[r["run"]], _job_key))
            fout.flush()
            print("run %d done (%d of %d)" % (r["run"], len(rows), len(jobs)), file=sys.stderr)

        if workers <= 1:
            for j in todo:
                keep(one_run(j))
        else:
            import multiprocessing as mp

            with mp.get_context("spawn").Pool(workers) as pool:
                for r in pool.imap_unordered(one_run, todo):
                    keep(r)
    rows.sort(key=lambda r: r["run"])
    table(rows, args)
    with open(os.path.join(args.out, "pointing_mc.json"), "w") as f:
        json.dump({"args": vars(args), "runs": rows}, f, indent=2, default=str)
    keys = [k for k in rows[0].keys() if k not in ("trace",)] if rows else []
    with open(os.path.join(args.out, "pointing_mc.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=sorted({k for r in rows for k in r if k != "trace"}))
        w.writeheader()
        for r in rows:
            w.writerow({k: v for k, v in r.items() if k != "trace"})
    _ = keys
    if not args.no_plots:
        _plot(rows, os.path.join(args.out, "cdf.png"))
    print("wrote %s" % args.out)
    return 0 if all(r.get("ok") for r in rows) else 1


def _job_key(job):
    # What makes a stored run the run this command would fly (its seed, settings and residual).
    return {k: job[k] for k in ("seed", "scenario", "profile", "filter", "start", "orbits", "residual", "set")}


def _plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(6, 4))
    for k, lab in (("err_mean_deg", "mean"), ("err_p95_deg", "p95")):
        v = np.sort([r[k] for r in rows if r.get("ok") and r.get(k) is not None])
        if len(v):
            ax.step(v, np.arange(1, len(v) + 1) / len(v), where="post", label=lab)
    ax.axvline(2.0, color="k", ls=":", lw=0.8)
    ax.axvline(5.0, color="k", ls="--", lw=0.8)
    ax.set_xlabel("sunlit Sun-axis error per run, from POINTING entry + 1 orbit (deg)")
    ax.set_ylabel("fraction of runs")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
