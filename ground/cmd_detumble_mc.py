"""`adcs detumble-mc`: Monte Carlo of the flight's DETUMBLE laws from a fast tumble.

    adcs detumble-mc --runs 20 --laws bdot,bcross,projection --scenario pycubed_1u --seed 1 --out out/detumble_mc

Each run flies the UNCHANGED flight code on the twin (firmware/code.py main, the flight loop's
coil/magnetometer time sharing: coils off, settle_ms, read, actuate) against the truth simulator
with the real coil chain (DRV8830 VSET steps and dead band, coil resistance and saturation, the
scenario's per-axis coils), starting in DETUMBLE with the scenario's sensor priors (uncalibrated
magnetometer, gyro bias N(0, 5 deg/s) per axis) and held in DETUMBLE (exit disabled) up to
``--cap-h`` hours.  Initial rate: ``attitude.initial = "dispersed"``, |w0| uniform in
[--omega0-min-deg-s, --omega0-deg-s] (default exactly 30 deg/s, as Willis et al. 2024) about a
uniform random axis; orbit, attitude, sensor parameters drawn per seed.  Run i has simulator seed
SeedSequence([S, i]) for every law, so the laws fly the same cases (paired comparison).

Recorded per run (the TRUE rate from the simulator): the time after which the true rate stays
below tau_1 (detumble_exit_deg_s) and below 1 deg/s ("stays" = for --settle-s or until the cap);
the run stops once below 1 deg/s for --settle-s.  Also the flight's exit test replayed on what the
flight computed each cycle (|g - beta^| and |db/dt|, adcs.modes._detumbled's condition, held
detumble_hold_s): when it would have left DETUMBLE and the true rate then.

Flight law "dnm" (adcs.detumble: Willis et al. 2024's discrete non-monotonic law with the field
prediction of adcs.detumble.FieldPredictor, the on-board model field rotated by a coarse TRIAD
attitude; the projection law whenever there is no prediction).

Study laws (``--laws dnm-own-rate,dnm-truth-rate``, ground/dnm_law.py, not flight code): Willis et al.
2024's discrete non-monotonic law flies in place of the flight's DETUMBLE law (the flight is
configured with "projection" and that law object's command is replaced before its first use; the
bias tracker, the B-dot fallback until the bias estimate exists, the dead-band modulator and the
coil chain stay the flight's), with its own estimate of the orbital field rate ("dnm-own-rate") or the
simulator's true one ("dnm-truth-rate", a perfect field prediction).

Only "dnm" uses the diodes (for its TRIAD; each run records the predictor's TRIAD count,
``triad_fixes``); when it is not flown the simulator's albedo model is switched off
(sensors.sun.albedo = false) to save time; everything else is the scenario's.

Prints a table per law and writes OUT/detumble_mc.json (per run), OUT/detumble_mc.csv,
OUT/cdf_<law>.png (CDF of the two times per law) and OUT/cdf_all.png.
"""
import csv
import json
import math
import os
import sys
import time
import traceback

from ground import validate as V

NAME = "detumble-mc"
HELP = "Monte Carlo of the DETUMBLE laws from a fast tumble: time to tau_1 and to 1 deg/s, CDF per law"

LAWS = ("bdot", "bcross", "projection", "dnm", "dnm-own-rate", "dnm-truth-rate")
# Study laws (not flight code, ground/dnm_law.py): Willis et al. 2024's discrete non-monotonic law
# in place of the flight's DETUMBLE law (the flight flies "projection" and its command is replaced
# from the first cycle on; the bias tracker, the B-dot fallback, the coil chain stay the flight's),
# with its own estimate of the orbital field rate ("dnm-own-rate") or with the TRUE one ("dnm-truth-rate":
# the simulator's dB_eci/dt rotated by the true attitude, i.e. a perfect field prediction).
STUDY_LAWS = ("dnm-own-rate", "dnm-truth-rate")
DIODE_LAWS = ("dnm",)                 # laws that use the diode Sun vector (albedo stays on)
PROFILES = ("thesis-stated", "thesis-effective")


def add_arguments(p):
    p.add_argument("--runs", type=int, default=10, help="runs per law (default 10)")
    p.add_argument("--laws", default=",".join(LAWS), help="comma-separated DETUMBLE laws (default %s)" % ",".join(LAWS))
    p.add_argument("--scenario", default="pycubed_1u", help="sim scenario (default pycubed_1u)")
    p.add_argument("--profile", choices=PROFILES, default="thesis-stated", help="sensor-noise profile")
    p.add_argument("--seed", type=int, default=1, help="master seed S (run i: SeedSequence([S, i]))")
    p.add_argument("--omega0-deg-s", type=float, default=30.0, help="largest initial rate (default 30)")
    p.add_argument("--omega0-min-deg-s", type=float, default=None, help="smallest initial rate (default = largest)")
    p.add_argument("--cap-h", type=float, default=2.0, help="DETUMBLE held this long at most (default 2 h)")
    p.add_argument("--settle-s", type=float, default=600.0,
                   help="a rate counts as reached once the true rate stays below it this long (default 600 s)")
    p.add_argument("--workers", type=int, default=None, help="parallel processes (default os.cpu_count())")
    p.add_argument("--out", required=True, help="output directory")
    V.add_flight_set_option(p)
    # scenario overrides: --sim as in every subcommand (--sim-set, the old spelling, still works
    # for one release); stored as args.sim_set
    V.add_sim_option(p, dest="sim_set", old="--sim-set")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def _fail(msg):
    print("adcs detumble-mc: %s" % msg, file=sys.stderr)
    return 2


def _parse_sets(items, opt):
    out = {}
    for it in items:
        if "=" not in it:
            raise ValueError("%s needs KEY=VALUE, got %r" % (opt, it))
        k, v = it.split("=", 1)
        try:
            v = json.loads(v.strip())
        except ValueError:
            v = v.strip()
        out[k.strip()] = v
    return out


def run_seed(master, i):
    import numpy as np

    return int(np.random.SeedSequence([int(master), int(i)]).generate_state(1)[0])


def flight_config_for(sc, law, cap_s, extra=None):
    """The flight config a team would put on the drive for this spacecraft: its inertia (the
    diagonal of the scenario's), nominal altitude and per-axis coil limits (the DRV8830 at
    VSET 63), the law, DETUMBLE held (exit off) up to cap_s."""
    import numpy as np

    from sim import sensors as S

    J = np.asarray(sc["spacecraft"]["inertia_kg_m2"], float)
    coils = sc["actuators"]["coils"]
    m_max = (np.asarray(coils["turns"], float) * np.asarray(coils["area_m2"], float)
             / np.asarray(coils["resistance_ohm"], float) * S.DRV8830_VSET_MAX * S.DRV8830_V_PER_STEP)
    alt = sc["orbit"]["alt_km_mean"] if sc["orbit"]["kind"] == "sampled" else sc["orbit"]["a_km"] - 6378.137
    cfg = {"start_mode": "DETUMBLE", "detumble_law": law, "detumble_max_s": int(cap_s) + 60,
           "detumble_hold_s": 86400, "status_every": 0, "beacon_every": 0, "cal_path": "",
           "inertia_kg_m2": [float(J[i, i]) for i in range(3)], "orbit_alt_km": float(alt),
           "dipole_max_Am2": float(m_max.max()), "dipole_max_xyz_Am2": [float(x) for x in m_max]}
    cfg.update(extra or {})
    return cfg


def replay_exit(t_s, w_hat, mag_rate, tau1, hold_s, err_frac=0.0, noise_deg_s=1.0):
    """The flight's DETUMBLE exit condition (adcs.modes._detumbled) on the recorded per-cycle
    values: 0 <= |g - beta^| < tau1 / (1 + err_frac) and |db/dt| < tau1 + noise, held hold_s
    -> index or None."""
    t0 = None
    for k in range(len(t_s)):
        ok = 0.0 <= w_hat[k] < tau1 / (1.0 + err_frac) and mag_rate[k] < tau1 + noise_deg_s
        if not ok:
            t0 = None
            continue
        if t0 is None:
            t0 = t_s[k]
        if t_s[k] - t0 >= hold_s:
            return k
    return None


def settle_time(t_s, rate, thr, settle_s, t_end):
    """First time from which `rate` stays below `thr` for settle_s, or until t_end (the cap)
    -> s, or None when it never does."""
    run_start = None
    for i in range(len(t_s)):
        if rate[i] < thr:
            if run_start is None:
                run_start = i
            if t_s[i] - t_s[run_start] >= settle_s:
                return float(t_s[run_start])
        else:
            run_start = None
    if run_start is not None and t_s[-1] >= t_end - 1.5:
        return float(t_s[run_start])        # below until the cap
    return None


class _Stop(BaseException):
    pass


def one_run(job):
    """Worker: fly one (law, run) and return its result dict (never raises)."""
    out = {"law": job["law"], "run": job["run"], "seed": job["seed"], "ok": False, "error": ""}
    t0 = time.perf_counter()
    try:
        import numpy as np

        from boards.twin import shimpath

        shimpath.activate()
        from sim import Simulator, load_scenario
        from boards.twin.adcs_board import Board, MissionComplete
        from boards.twin.mission import FlightCollector, load_code_module
        from adcs import config as fconfig

        sc = load_scenario(job["scenario"], job["sim_over"])
        sim = Simulator(sc, seed=job["seed"])
        cap_s = float(job["cap_s"])
        study = job["law"] in STUDY_LAWS
        cfg = fconfig.Config(flight_config_for(sc, "projection" if study else job["law"], cap_s, job.get("extra")))
        if cfg.errors:
            raise ValueError("flight config rejected: %s" % "; ".join(cfg.errors))
        board = Board(sim, duration_s=cap_s)
        n = int(cap_s * 1000 / cfg.cycle_ms) + 5
        rec = {k: np.full(n, np.nan) for k in ("t", "w", "what", "mrate", "msat")}
        st = {"i": 0, "t0": None, "below": None, "adcs": None}
        settle = float(job["settle_s"])

        collector = FlightCollector()

        def install_study_law(adcs):
            # the flight's DETUMBLE law object keeps its place; its command becomes the study law's
            from ground.dnm_law import DnmLaw
            from sim.simulator import rot_n2b_rows

            dr = adcs.ctl.detumbler_rough
            law = DnmLaw(cfg.inertia_kg_m2, adcs.ctl.dipole_limits(), float(cfg.coil_deadband_Am2),
                         cycle_s=int(cfg.cycle_ms) / 1000.0)
            truth_rate = job["law"] == "dnm-truth-rate"
            def command(omega, B, out, dt_s=None, _ob=None):
                ob = None
                if truth_rate:
                    t, hk = sim.t_s, sim.knot_s          # the truth field's knots (inside the chunk)
                    e = sim._env_at([t - hk, t + hk])
                    dB = (e[1, 6:9] - e[0, 6:9]) / (2.0 * hk)
                    ob = [float(x) for x in rot_n2b_rows(np.asarray(sim.truth_state().q)[None, :], dB[None, :])[0]]
                ok = law.command(omega, B, out, dt_s, bdot_orb=ob)
                dr.saturated = law.saturated
                return ok
            dr.command = command
            dr.reset = law.reset

        def hook(adcs):
            collector.cycle()
            if st["adcs"] is None and study:
                install_study_law(adcs)
            i = st["i"]
            if i >= n:
                return
            t = sim.t_s
            if st["t0"] is None:
                st["t0"] = t
            tt = t - st["t0"]
            w = math.degrees(float(np.linalg.norm(sim.truth_state().omega_rad_s)))
            rec["t"][i] = tt
            rec["w"][i] = w
            rec["what"][i] = adcs.ctl.det_rate_deg_s
            rec["mrate"][i] = adcs.meas.mag_rate_deg_s
            dr = adcs.ctl.detumbler_rough
            rec["msat"][i] = 1.0 if (dr is not None and dr.saturated) else 0.0
            st["i"] = i + 1
            st["adcs"] = adcs
            if w < 1.0:
                if st["below"] is None:
                    st["below"] = tt
                elif tt - st["below"] >= settle:
                    raise _Stop()
            else:
                st["below"] = None

        board.on_cycle = hook
        code = load_code_module()
        collector.start()
        ended = "cap"
        try:
            code.main(board=board, cfg=cfg, log=lambda *a: None)
        except MissionComplete:
            ended = "cap"
        except _Stop:
            ended = "settled"
        finally:
            collector.stop()
        k = st["i"]
        t, w = rec["t"][:k], rec["w"][:k]
        t_end = cap_s if ended == "cap" else float(t[-1]) + 1.0
        tau1 = float(cfg.detumble_exit_deg_s)
        modes = [m for _, m in st["adcs"].timeline] if st["adcs"] is not None else []
        ix = replay_exit(t, rec["what"][:k], rec["mrate"][:k], tau1, 30.0, float(cfg.detumble_rate_err_frac))
        out.update(ok=True, ended=ended, sim_s=float(t[-1]) if k else 0.0, w0_deg_s=float(w[0]) if k else None,
                   w_final_deg_s=float(w[-1]) if k else None, tau1_deg_s=tau1,
                   t_tau1_s=settle_time(t, w, tau1, settle, cap_s if ended == "cap" else 1e30),
                   t_1deg_s=settle_time(t, w, 1.0, settle, cap_s if ended == "cap" else 1e30),
                   t_exit_flight_s=float(t[ix]) if ix is not None else None,
                   w_true_at_exit_deg_s=float(w[ix]) if ix is not None else None,
                   w_hat_at_exit_deg_s=float(rec["what"][ix]) if ix is not None else None,
                   left_detumble=any(m != 1 for m in modes),
                   sat_frac=float(np.nanmean(rec["msat"][:k])) if k else None,
                   bias_true_deg_s=float(np.degrees(np.linalg.norm(sim.truth().gyro_bias_rad_s))))
        if ended == "settled":
            out["t_1deg_s"] = st["below"]
        pred = st["adcs"].ctl.predictor if st["adcs"] is not None else None
        if pred is not None:                # "dnm": TRIAD attitudes its field predictor made
            out["triad_fixes"] = int(pred.n_fix)
            tb = st["adcs"].ctl.triad_bias
            out["triad_bias_solves"] = int(tb.n_sol) if tb is not None else 0
        if job.get("trace_dir"):
            step = 10
            np.savez_compressed(os.path.join(job["trace_dir"], "trace_%s_run%d.npz" % (job["law"], job["run"])),
                                t_s=t[::step], w_true_deg_s=w[::step], w_hat_deg_s=rec["what"][:k][::step],
                                mag_rate_deg_s=rec["mrate"][:k][::step])
    except BaseException as e:  # noqa: BLE001 - a failed run is recorded, the rest go on
        out["error"] = "%s: %s" % (type(e).__name__, e)
        out["traceback"] = traceback.format_exc()
    out["wall_s"] = time.perf_counter() - t0
    return out


def law_stats(rows, cap_h, key):
    """Times (h) of `key` over the runs of one law -> dict (None = not reached within the cap)."""
    import numpy as np

    ok = [r for r in rows if r["ok"]]
    ts = np.array([r[key] / 3600.0 if r.get(key) is not None else np.inf for r in ok])
    n = len(ts)
    if not n:
        return {"n": 0}
    fin = ts[np.isfinite(ts)]
    return {"n": n, "done_frac": float(len(fin)) / n,
            "within_1p5h_frac": float(np.sum(ts <= 1.5)) / n,
            "median_h": float(np.median(ts)), "p90_h": float(np.quantile(ts, 0.9)),
            "max_h": float(np.max(ts))}


def table(per_run, laws, args):
    lines = []
    lines.append("DETUMBLE Monte Carlo: %s, %s, |w0| %s deg/s, %d runs per law, cap %.2f h, seed %d"
                 % (args.scenario, args.profile, _w0_text(args), args.runs, args.cap_h, args.seed))
    lines.append("times in hours after which the TRUE rate stays below the threshold (inf = not within the cap)")
    hdr = "%-11s %-5s | %-27s | %-34s | %-24s" % ("law", "runs", "below tau_1: done  med   p90   max",
                                                   "below 1 deg/s: done <=1.5h med  p90  max",
                                                   "flight exit: t_med  w_true max")
    lines.append(hdr)
    import numpy as np

    summary = {}
    for law in laws:
        rows = [r for r in per_run if r["law"] == law]
        a = law_stats(rows, args.cap_h, "t_tau1_s")
        b = law_stats(rows, args.cap_h, "t_1deg_s")
        ex = [r for r in rows if r["ok"] and r.get("t_exit_flight_s") is not None]
        ex_t = np.median([r["t_exit_flight_s"] for r in ex]) / 3600.0 if ex else float("nan")
        ex_w = max(r["w_true_at_exit_deg_s"] for r in ex) if ex else float("nan")
        summary[law] = {"tau1": a, "1deg": b, "exit_n": len(ex), "exit_t_median_h": ex_t, "exit_w_true_max": ex_w}
        f = lambda s, k: ("%5.2f" % s[k]) if s.get("n") else "  n/a"  # noqa: E731
        lines.append("%-11s %-5d | %4.0f%% %s %s %s | %4.0f%% %4.0f%%  %s %s %s | %2d/%-2d %5.2f  %5.1f" % (
            law, a.get("n", 0), 100 * a.get("done_frac", 0), f(a, "median_h"), f(a, "p90_h"), f(a, "max_h"),
            100 * b.get("done_frac", 0), 100 * b.get("within_1p5h_frac", 0), f(b, "median_h"), f(b, "p90_h"),
            f(b, "max_h"), len(ex), a.get("n", 0), ex_t, ex_w))
    failed = [r for r in per_run if not r["ok"]]
    lines.append("target (issue 14): 100 %% below tau_1 and below 1 deg/s within 1.5 h, median <= 0.6 h; "
                 "failed runs: %d" % len(failed))
    for r in failed[:5]:
        lines.append("  failed %s run %d: %s" % (r["law"], r["run"], r["error"]))
    return lines, summary


def _w0_text(args):
    lo = args.omega0_min_deg_s if args.omega0_min_deg_s is not None else args.omega0_deg_s
    return ("%g" % args.omega0_deg_s) if lo == args.omega0_deg_s else ("%g-%g" % (lo, args.omega0_deg_s))


def plots(per_run, laws, out_dir, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    paths = []

    def cdf(ax, rows, key, label, style):
        ok = [r for r in rows if r["ok"]]
        ts = np.sort([r[key] / 3600.0 if r.get(key) is not None else np.inf for r in ok])
        if not len(ts):
            return
        y = np.arange(1, len(ts) + 1) / len(ts)
        fin = np.isfinite(ts)
        ax.step(np.concatenate([[0.0], ts[fin]]), np.concatenate([[0.0], y[fin]]), where="post",
                linestyle=style, label=label)

    def deco(ax):
        ax.axvline(1.5, color="k", lw=0.8, ls=":")
        ax.axvline(0.6, color="gray", lw=0.8, ls=":")
        ax.axhline(0.5, color="gray", lw=0.5)
        ax.set_xlabel("time (h)")
        ax.set_ylabel("fraction of runs detumbled")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")

    for law in laws:
        rows = [r for r in per_run if r["law"] == law]
        fig, ax = plt.subplots(figsize=(6, 4))
        tau1 = next((r["tau1_deg_s"] for r in rows if r["ok"]), 15.0)
        cdf(ax, rows, "t_tau1_s", "true rate < tau_1 = %g deg/s" % tau1, "--")
        cdf(ax, rows, "t_1deg_s", "true rate < 1 deg/s", "-")
        ax.set_title("DETUMBLE %s %s" % (law, title), fontsize=9)
        deco(ax)
        p = os.path.join(out_dir, "cdf_%s.png" % law)
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    fig, ax = plt.subplots(figsize=(6, 4))
    for law in laws:
        cdf(ax, [r for r in per_run if r["law"] == law], "t_1deg_s", "%s < 1 deg/s" % law, "-")
    ax.set_title("DETUMBLE, true rate below 1 deg/s %s" % title, fontsize=9)
    deco(ax)
    p = os.path.join(out_dir, "cdf_all.png")
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths


def run(args):
    laws = [x.strip() for x in args.laws.split(",") if x.strip()]
    bad = [x for x in laws if x not in LAWS]
    if bad or not laws:
        return _fail("--laws: unknown law %r (allowed: %s)" % ((bad or [""])[0], ", ".join(LAWS)))
    if args.runs < 1:
        return _fail("--runs must be at least 1, got %d" % args.runs)
    if not (0.01 <= args.cap_h <= 48.0):
        return _fail("--cap-h must be in [0.01, 48] h, got %g" % args.cap_h)
    lo = args.omega0_min_deg_s if args.omega0_min_deg_s is not None else args.omega0_deg_s
    if not (0.0 <= lo <= args.omega0_deg_s <= 360.0):
        return _fail("initial rates must satisfy 0 <= --omega0-min-deg-s (%g) <= --omega0-deg-s (%g) <= 360"
                     % (lo, args.omega0_deg_s))
    if args.settle_s < 0:
        return _fail("--settle-s must be >= 0, got %g" % args.settle_s)
    try:
        extra = _parse_sets(args.set, "--set")
        sim_extra = _parse_sets(args.sim_set, "--sim")
    except ValueError as e:
        return _fail(str(e))
    sim_over = {"attitude.initial": "dispersed", "attitude.omega0_min_deg_s": float(lo),
                "attitude.omega0_max_deg_s": float(args.omega0_deg_s), "sensors.profile": args.profile,
                "sensors.sun.albedo": any(law in DIODE_LAWS for law in laws)}
    sim_over.update(sim_extra)
    # validate once here (one clear error), not in every worker
    try:
        from boards.twin import shimpath

        shimpath.activate()
        from sim import load_scenario
        from adcs import config as fconfig

        sc = load_scenario(args.scenario, sim_over)
        errs = fconfig.Config(flight_config_for(sc, laws[0], args.cap_h * 3600.0, extra)).errors
    except (ValueError, OSError) as e:
        return _fail(str(e))
    if errs:
        return _fail("flight config rejected: %s" % "; ".join(errs))
    os.makedirs(args.out, exist_ok=True)
    trace_dir = os.path.join(args.out, "traces")
    os.makedirs(trace_dir, exist_ok=True)
    jobs = [{"law": law, "run": i, "seed": run_seed(args.seed, i), "scenario": args.scenario,
             "sim_over": sim_over, "cap_s": args.cap_h * 3600.0, "settle_s": args.settle_s, "extra": extra,
             "trace_dir": trace_dir}
            for i in range(args.runs) for law in laws]
    workers = max(1, min(args.workers or os.cpu_count() or 1, len(jobs)))
    per_run = []
    t0 = time.perf_counter()
    from tqdm import tqdm

    if workers == 1:
        for j in tqdm(jobs, desc="detumble-mc", unit="run"):
            per_run.append(one_run(j))
    else:
        import concurrent.futures as cf
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, max_tasks_per_child=1) as ex:
            futs = [ex.submit(one_run, j) for j in jobs]
            for f in tqdm(cf.as_completed(futs), total=len(futs), desc="detumble-mc", unit="run"):
                per_run.append(f.result())
    per_run.sort(key=lambda r: (r["law"], r["run"]))
    lines, summary = table(per_run, laws, args)
    lines.append("wall %.0f s, %d workers" % (time.perf_counter() - t0, workers))
    print("\n".join(lines))
    with open(os.path.join(args.out, "detumble_mc.json"), "w") as f:
        json.dump({"args": vars(args), "summary": summary, "runs": per_run}, f, indent=1,
                  default=lambda o: o.item() if hasattr(o, "item") else str(o))
    keys = ["law", "run", "seed", "ok", "ended", "w0_deg_s", "bias_true_deg_s", "t_tau1_s", "t_1deg_s",
            "t_exit_flight_s", "w_true_at_exit_deg_s", "w_hat_at_exit_deg_s", "w_final_deg_s", "sat_frac",
            "wall_s", "error"]
    with open(os.path.join(args.out, "detumble_mc.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in per_run:
            w.writerow(r)
    with open(os.path.join(args.out, "table.txt"), "w") as f:
        f.write("\n".join(lines) + "\n")
    if not args.no_plots:
        ps = plots(per_run, laws, args.out, "(%s, %d runs)" % (args.scenario, args.runs))
        print("wrote %s" % ", ".join(ps))
    return 0 if all(r["ok"] for r in per_run) else 1
