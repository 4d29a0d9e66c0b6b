"""`adcs faults`: a fault campaign of the unchanged flight code on the twin (issue 15 item 4).

    adcs faults --runs 46 --orbits 1 --seed 1 --workers 2 --out out/faults

Run i (seed SeedSequence([S, i])) flies one fault class (``--classes``, default all of
boards/twin/faults.py CLASSES, taken in turn: run i has class i mod K) injected once, for 300 s
(windowed classes; at most 20 % of a short run), starting from one of two states, alternately
(run i: start i mod 2, so 2K runs fly every class from both):

* ``pointing``: the calibration store holds the simulator's true magnetometer and diode
  calibrations (both A/B copies: calstore.save mirrors), the satellite is at rest (0.2 deg/s per
  axis, random attitude), the flight goes DETUMBLE -> FINE_DETUMBLE -> MEKF -> POINTING (~7 min)
  and the fault comes at 50-60 % of the run (in POINTING from ~15 min runs on);
* ``diodecal``: the store holds the true magnetometer calibration only, the satellite starts
  "detumbled" (the scenario's start), the flight starts in DIODE_CAL and the fault comes at 25-55 %
  of the run (in the diode calibration: a reset there must not repeat MAG_CAL).

Per run (ground/cmd_faults.py evaluate):
* injected: the fault board logged the fault (boards/twin/faults.py);
* detected: the flight noticed: a read error, a caught fault, a MemoryError, an overrun, a gated
  MEKF measurement, a store refusal or a reset cause it logged, between the fault and 120 s after it;
* survived: the run flew to its end (no exception out of the flight code, no hang, no reset loop) and
  every attitude it exported and every dipole it commanded was finite;
* state lost: over every reset, a calibration the ADCS had and did not restore, or a mode it did not
  resume as the resume rules say (POINTING -> MEKF, a watchdog reset -> SAFE, else the same mode);
  counter increments lost since the last checkpoint are reported apart (``counts_lost``);
* time to recover: from the end of the fault (the injection for one-shot faults) until the flight
  is back in the phase it was in (or further) with its estimate ready (POINTING again, after POINTING);
* final attitude error: mean true attitude error over the last 10 exported estimates.

A run is a fresh process (concurrent.futures, max_tasks_per_child=1): its result depends only on
its seed.  Results: OUT/runs.jsonl (one line per run, written as it finishes, with the settings
that made it), OUT/table.txt and OUT/table.json; ``--resume`` keeps the runs an interrupted campaign
stored and flies only the missing ones.
"""
import json
import math
import os
import sys
import time
import traceback

NAME = "faults"
HELP = "fault campaign on the twin: each fault class injected, detected, survived, state lost, recovery"

STARTS = ("pointing", "diodecal")
DETECT_WORDS = ("reset cause", "store:", "(nvm)", "recovered from safe mode", "not saved", "entering SAFE", "MemoryError",
                "diodes saturated", "position fix lost", "coil axis", "dark in sunlight")


def add_arguments(p):
    from boards.twin.faults import CLASSES
    p.add_argument("--runs", type=int, default=None, help="number of runs (default: one per fault class)")
    p.add_argument("--classes", default="all", help="comma-separated fault classes or 'all' (%s)" % ", ".join(CLASSES))
    p.add_argument("--orbits", type=float, default=1.0, help="orbits per run (default 1)")
    p.add_argument("--duration-s", type=float, default=None, help="run length in s (overrides --orbits)")
    p.add_argument("--start", choices=STARTS + ("alternate",), default="alternate",
                   help="state at the start of each run (default: alternate between them)")
    p.add_argument("--seed", type=int, default=1, help="master seed S (run i: SeedSequence([S, i]))")
    p.add_argument("--workers", type=int, default=None, help="parallel processes (default os.cpu_count())")
    p.add_argument("--out", required=True, help="output directory (runs.jsonl, table.txt, table.json)")
    p.add_argument("--scenario", default="pycubed_1u", help="sim scenario (default pycubed_1u)")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted campaign in --out: keep the runs OUT/runs.jsonl holds (same "
                        "settings), fly only the missing ones")
    p.add_argument("--summarize", action="store_true",
                   help="fly nothing: rebuild OUT/table.txt and table.json from OUT/runs.jsonl (an interrupted campaign)")


def _check(args):
    from boards.twin.faults import CLASSES
    from ground import validate as V
    if args.classes == "all":
        classes = list(CLASSES)
    else:
        classes = [c.strip() for c in args.classes.split(",") if c.strip()]
        bad = [c for c in classes if c not in CLASSES]
        if bad or not classes:
            raise V.UsageError("--classes %r: unknown fault class %s; allowed: all, or a comma-separated list of %s"
                               % (args.classes, ", ".join(repr(b) for b in bad) or "(none given)", ", ".join(CLASSES)))
    runs = len(classes) if args.runs is None else args.runs
    V.number("--runs", runs, lo=1, hi=10 ** 6, integer=True)
    V.number("--seed", args.seed, lo=0, integer=True)
    V.number("--orbits", args.orbits, lo=0, hi=50, lo_open=True, unit="orbits")
    if args.duration_s is not None:
        V.number("--duration-s", args.duration_s, lo=120, hi=10 ** 7, unit="s")
    if args.workers is not None:
        V.number("--workers", args.workers, lo=1, hi=512, integer=True)
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise V.UsageError("--out %r exists and is not a directory" % args.out)
    return classes, runs


def run_seed(master, i):
    import numpy as np
    return int(np.random.SeedSequence([int(master), int(i)]).generate_state(1)[0])


def jobs(args, classes, runs):
    out = []
    for i in range(runs):
        start = args.start if args.start != "alternate" else STARTS[i % 2]
        out.append({"run": i, "seed": run_seed(args.seed, i), "fault": classes[i % len(classes)], "start": start,
                    "orbits": args.orbits, "duration_s": args.duration_s, "scenario": args.scenario})
    return out


# ------------------------------------------------------------------------------ one run
def _seed_store(start):
    def init(drive, sim):
        from adcs import calstore
        tr = sim.truth()
        mp = [float(x) for x in tr.mag_params] + [float(x) for x in tr.mag_bias_uT]
        C = [float(x) for x in tr.diode_C] if start == "pointing" else None
        rec = calstore.record(int(tr.t_ns), mp, C, [float(x) for x in tr.diode_alpha],
                              [float(x) for x in tr.diode_eps])
        calstore.save(os.path.join(drive, "adcs_cal"), rec)     # mirrored: copies A and B
    return init


PHASE = {1: 1, 2: 2, 3: 3, 4: 4, 5: 5, 6: 6}      # DETUMBLE..POINTING in flight order; SAFE/BOOT: none


def evaluate(job, res, fb):
    """Per-run verdicts (see the module text) from the run_mission result and the fault board."""
    import numpy as np

    from boards.twin.mission import q_err_deg

    a = res["arrays"]
    s = res["summary"]
    t = a["t_s"]
    mode = a["mode"].astype(int)
    ready = a["est_ready"] > 0.5
    f = fb.f
    injected = bool(fb.log)
    t_inj = fb.log[0]["t_s"] if injected else f.t_s
    one_shot = job["fault"] in ("reset", "brownout", "reset_in_write", "corrupt_cal", "hung_mag", "clock_jump",
                                "gyro_bias_jump")
    t_end = t_inj if one_shot else f.t_s + f.dur_s
    out = {"injected": injected, "t_fault_s": round(t_inj, 1), "fault_log": fb.log[:20]}
    # detected: flight-side evidence from the fault to 120 s after it
    w = (t >= t_inj - 1.0) & (t <= t_end + 120.0)
    before = t < t_inj - 1.0
    ev = False
    why = []
    for k in ("read_errors", "faults", "mem_errors", "slips", "mekf_rejected"):
        if w.any():
            base = a[k][before][-1] if before.any() else 0.0
            if np.nanmax(a[k][w]) > base:
                ev = True
                why.append(k)
    log = res["log"]
    t_log = _event_times(log, res)
    for tt, text in t_log:
        if t_inj - 1.0 <= tt <= t_end + 120.0 and any(wd in text for wd in DETECT_WORDS):
            if "reset cause POWER_ON" in text:
                continue
            ev = True
            why.append(text[:60])
            break
    out["detected"] = ev
    out["detected_by"] = why[:4]
    # survived: flew to the end, finite everywhere
    finite = bool(np.all(np.isfinite(a["q_est"][ready]))) and bool(np.all(np.isfinite(a["dipole_cmd"])))
    out["ended"] = s["ended"]
    out["survived"] = s["ended"] == "duration" and finite
    out["finite"] = finite
    # state lost across resets
    lost = []
    counts = 0
    for b in s.get("boots", []):
        pre, post = b["before"], b["after"]
        for k in ("magcal_done", "diodecal_done", "magcal_failed"):
            if pre[k] and not post[k]:
                lost.append("%s at %.0f s" % (k, pre["t_s"]))
        for k in ("mag_params", "C"):
            if pre[k] is not None and pre.get("magcal_done" if k == "mag_params" else "diodecal_done"):
                if post[k] is None or max(abs(x - y) for x, y in zip(pre[k], post[k])) > 1e-5:
                    lost.append("%s at %.0f s" % (k, pre["t_s"]))
        want = 7 if post["reset_cause"] == "WATCHDOG" else (5 if pre["mode"] == 6 else pre["mode"])
        if post["mode"] != want:
            lost.append("mode %s resumed as %s" % (pre["mode_name"], post["mode_name"]))
        for k in ("faults", "mem_errors", "read_errors"):
            counts += max(0, pre[k] - post[k])
    out["state_lost"] = len(lost)
    out["lost"] = lost
    out["counts_lost"] = counts
    out["resets"] = s.get("resets", 0)
    # time to recover
    i0 = np.nonzero(t >= t_inj - 1.0)[0]
    pre_mode = int(mode[i0[0] - 1]) if len(i0) and i0[0] > 0 else int(mode[0])
    out["mode_at_fault"] = pre_mode
    rec_t = None
    if pre_mode in PHASE:
        ok = np.array([m in PHASE and m >= pre_mode for m in mode]) & (ready | (pre_mode < 3)) & (t >= t_end)
        # recovered means: in that phase at every sample from then to the end, or at least 60 s on
        idx = np.nonzero(ok)[0]
        if len(idx):
            rec_t = float(t[idx[0]]) - t_end
    out["recover_s"] = None if rec_t is None else round(max(0.0, rec_t), 1)
    # final attitude error
    if ready.any():
        err = q_err_deg(a["q_est"][ready], a["q_true"][ready])
        out["att_err_final_deg"] = float(np.mean(err[-10:]))
    else:
        out["att_err_final_deg"] = None
    out["final_mode"] = s.get("final_mode")
    out["faults"] = int(a["faults"][-1]) if len(t) else 0
    return out


def _event_times(log, res):
    """(t_s since the mission start, text) of the flight's event lines; each boot's [T] counts
    from that boot, so the boot times are added back (from the resets recorded)."""
    out = []
    boots = [0.0] + [b["after"]["t_s"] for b in res["summary"].get("boots", [])]
    k = -1
    for line in log:
        line = str(line)
        if "EVT ADCS start" in line:
            k += 1
        if "] EVT " not in line:
            continue
        try:
            ts = float(line[1:line.index("]")])
        except ValueError:
            continue
        off = boots[k] if 0 <= k < len(boots) else 0.0
        out.append((ts + off, line[line.index("EVT ") + 4:]))
    return out


def one_run(job):
    """Worker: fly one fault-injected run; -> its record (never raises)."""
    out = {k: job[k] for k in ("run", "seed", "fault", "start")}
    out.update(ok=False, error="")
    t0 = time.perf_counter()
    try:
        import random

        from boards.twin.faults import Fault, FaultBoard
        from boards.twin.mission import run_mission
        from sim import Simulator, load_scenario

        rng = random.Random(job["seed"])
        sim_over = {}
        if job["start"] == "pointing":
            # a satellite already at rest (0.2 deg/s per axis, 1 sigma) in a random attitude: the
            # flight reaches POINTING in ~7 minutes, and the fault lands there
            q = [rng.gauss(0.0, 1.0) for _ in range(4)]
            n = math.sqrt(sum(x * x for x in q))
            sim_over = {"attitude.initial": "fixed", "attitude.q0": [x / n for x in q],
                        "attitude.omega0_rad_s": [rng.gauss(0.0, 0.0035) for _ in range(3)]}
        sc = load_scenario(job["scenario"], sim_over) if sim_over else load_scenario(job["scenario"])
        period = Simulator(sc, seed=job["seed"]).orbit_period_s
        dur = job["duration_s"] or job["orbits"] * period
        t_f = dur * (rng.uniform(0.5, 0.6) if job["start"] == "pointing" else rng.uniform(0.25, 0.55))
        f_dur = min(300.0, 0.2 * dur)
        fault = Fault(job["fault"], t_s=t_f, dur_s=f_dur, seed=job["seed"])
        holder = {}

        def wrap(board, cfg):
            holder["fb"] = FaultBoard(board, fault)
            return holder["fb"]

        config = {"status_every": 0}
        if job["start"] == "diodecal":
            config["start_mode"] = "DIODE_CAL"
        res = run_mission(job["scenario"], seed=job["seed"], duration_s=dur, config=config,
                          sim_overrides=sim_over or None, board_wrapper=wrap,
                          drive_init=_seed_store(job["start"]), max_resets=60)
        out.update(evaluate(job, res, holder["fb"]))
        out["duration_s"] = dur
        out["cycles"] = int(res["summary"]["cycles"])
        out["ok"] = True
    except BaseException as e:  # noqa: BLE001 - a crashed run is a finding, recorded; the campaign goes on
        out["error"] = "%s: %s" % (type(e).__name__, e)
        out["traceback"] = traceback.format_exc()[-4000:]
        out["survived"] = False
    out["wall_s"] = round(time.perf_counter() - t0, 2)
    return out


# ------------------------------------------------------------------------------ the table
COLS = ("runs", "injected", "detected", "survived", "state lost", "counts lost", "recover s med/max",
        "final att deg med/max")


def table(records, classes):
    rows = []
    for c in classes + ["ALL"]:
        rs = [r for r in records if c == "ALL" or r["fault"] == c]
        if not rs:
            continue
        rec = [r["recover_s"] for r in rs if r.get("recover_s") is not None]
        att = [r["att_err_final_deg"] for r in rs if r.get("att_err_final_deg") is not None]
        nrec = sum(1 for r in rs if r.get("ok") and r.get("recover_s") is None)
        rows.append({
            "class": c, "runs": len(rs), "injected": sum(bool(r.get("injected")) for r in rs),
            "detected": sum(bool(r.get("detected")) for r in rs), "survived": sum(bool(r.get("survived")) for r in rs),
            "state_lost": sum(int(r.get("state_lost") or 0) for r in rs),
            "counts_lost": sum(int(r.get("counts_lost") or 0) for r in rs),
            "recover_s_median": _med(rec), "recover_s_max": max(rec) if rec else None, "not_recovered": nrec,
            "att_deg_median": _med(att), "att_deg_max": max(att) if att else None,
            "crashed": sum(1 for r in rs if not r.get("ok")),
            "phase_at_fault": _phases(rs),
        })
    return rows


def _phases(rs):
    from boards.twin.mission import MODE_NAMES
    n = {}
    for r in rs:
        m = r.get("mode_at_fault")
        if m is not None:
            k = MODE_NAMES[int(m)]
            n[k] = n.get(k, 0) + 1
    return ", ".join("%s %d" % (k, n[k]) for k in sorted(n, key=MODE_NAMES.index))


def _med(x):
    if not x:
        return None
    x = sorted(x)
    n = len(x)
    return x[n // 2] if n % 2 else 0.5 * (x[n // 2 - 1] + x[n // 2])


def _g(v, fmt="%.0f"):
    return "-" if v is None else fmt % v


def format_table(rows, header):
    lines = [header, "| class | runs | injected | detected | survived | state lost | counts lost | recover s (median / max; not recovered) | final attitude error deg (median / max) | phase at the fault |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append("| %s | %d | %d | %d | %d | %d | %d | %s / %s; %d | %s / %s | %s |" % (
            r["class"], r["runs"], r["injected"], r["detected"], r["survived"], r["state_lost"], r["counts_lost"],
            _g(r["recover_s_median"]), _g(r["recover_s_max"]), r["not_recovered"],
            _g(r["att_deg_median"], "%.2f"), _g(r["att_deg_max"], "%.2f"), r.get("phase_at_fault", "")))
    return "\n".join(lines)


def run(args):
    classes, runs = _check(args)
    path = os.path.join(args.out, "runs.jsonl")
    workers = args.workers or os.cpu_count() or 1
    t0 = time.perf_counter()
    recs = []
    if args.summarize:
        from ground import validate as V
        if not os.path.exists(path):
            raise V.UsageError("--summarize: %s not found (no campaign in --out %r)" % (path, args.out))
        recs = [json.loads(x) for x in open(path) if x.strip()]
        classes = [c for c in classes if any(r["fault"] == c for r in recs)]
        runs = len(recs)
        return _report(args, recs, classes, runs, sum(r.get("wall_s", 0.0) for r in recs) / max(1, workers),
                       workers)
    os.makedirs(args.out, exist_ok=True)
    js = jobs(args, classes, runs)
    from ground import runstore

    recs, todo = runstore.start(path, js, _job_key, args.resume)
    with open(path, "a" if args.resume else "w") as fout:
        def keep(r):
            recs.append(r)
            fout.write(runstore.line(r, js[r["run"]], _job_key))
            fout.flush()
            _progress(r, len(recs), runs)

        if workers == 1 or len(todo) <= 1:
            for j in todo:
                keep(one_run(j))
        else:
            import concurrent.futures as cf
            import multiprocessing as mp
            ctx = mp.get_context("spawn")
            with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, max_tasks_per_child=1) as ex:
                for r in ex.map(one_run, todo):
                    keep(r)
    recs.sort(key=lambda r: r["run"])
    return _report(args, recs, classes, runs, time.perf_counter() - t0, workers)


def _job_key(job):
    # What makes a stored run the run this command would fly (its seed, class, start and length).
    return {k: job[k] for k in ("seed", "fault", "start", "orbits", "duration_s", "scenario")}


def _report(args, recs, classes, runs, wall, workers):
    rows = table(recs, classes)
    durs = sorted({round(float(r["duration_s"])) for r in recs if r.get("duration_s")})
    length = ("%g orbit(s)" % args.orbits) if args.duration_s is None else ("%g s" % args.duration_s)
    if len(durs) > 3:
        # an orbit-long campaign: each run's orbit is its own length
        length = "%d-%d s (%s)" % (durs[0], durs[-1], length)
    elif durs:
        length = "/".join("%d" % d for d in durs) + " s"
    crashed = sum(1 for r in recs if not r.get("ok"))
    nan = sum(1 for r in recs if r.get("ok") and not r.get("finite"))
    hung = sum(1 for r in recs if r.get("ok") and r.get("ended") != "duration")
    header = ("Fault campaign: %d runs of %s, %d classes, seed %d, starts %s; %d crashed, %d with NaN, %d hung "
              "or reset-looped; wall %.0f s with %d workers" % (runs, length, len(classes), args.seed, args.start,
                                                                 crashed, nan, hung, wall, workers))
    text = format_table(rows, header)
    print(text)
    with open(os.path.join(args.out, "table.txt"), "w") as f:
        f.write(text + "\n")
    with open(os.path.join(args.out, "table.json"), "w") as f:
        json.dump({"header": header, "rows": rows, "args": {k: v for k, v in vars(args).items() if k != "_run"}},
                  f, indent=1, default=str)
    return 0 if crashed == 0 else 1


def _progress(r, k, n):
    print("[%d/%d] run %d %s (%s): %s%s" % (
        k, n, r["run"], r["fault"], r["start"], "survived" if r.get("survived") else "NOT survived",
        (" error " + r["error"]) if r.get("error") else ""), file=sys.stderr, flush=True)
