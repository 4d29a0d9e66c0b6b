"""Monte Carlo throughput of the two engines side by side in one run: the same runs (seed 1,
short runs starting in DIODE_CAL) on the process pool (a fresh spawned process per run) and on a
dask LocalCluster (long-lived worker processes), both with the same number of workers; runs per
hour per core, and a check that both gave the same numbers."""
import json
import os
import tempfile
import time

TITLE = "Monte Carlo engines: process pool vs dask LocalCluster"
RUNS, DURATION_S, WORKERS = 4, 120, 2


def run(args=None):
    from ground import cli

    out = {}
    with tempfile.TemporaryDirectory(prefix="adcs_bench_mc_") as tmp:
        for engine in ("pool", "dask"):
            d = os.path.join(tmp, engine)
            t0 = time.perf_counter()
            rc = cli.main(["montecarlo", "--engine", engine, "--workers", str(WORKERS), "--runs", str(RUNS),
                           "--seed", "1", "--duration-s", str(DURATION_S), "--set", "start_mode=DIODE_CAL",
                           "--no-plots", "--out", d])
            wall = time.perf_counter() - t0
            with open(os.path.join(d, "runs.json")) as f:
                runs = json.load(f)
            out[engine] = (rc, wall, runs)
    print("  %d runs of %d s (start DIODE_CAL), %d workers on %d cores" % (RUNS, DURATION_S, WORKERS,
                                                                          os.cpu_count() or 1))
    print("  %-6s %-10s %-20s %-22s" % ("engine", "wall", "runs/hour/core", "mean wall per run"))
    for engine, (rc, wall, runs) in out.items():
        cores = min(WORKERS, os.cpu_count() or 1)
        print("  %-6s %7.1f s %14.1f %17.1f s%s" % (engine, wall, RUNS * 3600.0 / wall / cores,
                                                    sum(r["wall_s"] for r in runs) / len(runs),
                                                    "" if rc == 0 else "  (exit %d)" % rc))
    same = [{k: v for k, v in r.items() if k not in ("wall_s", "ms_per_cycle")} for r in out["pool"][2]] == \
        [{k: v for k, v in r.items() if k not in ("wall_s", "ms_per_cycle")} for r in out["dask"][2]]
    print("  same numbers from both engines: %s" % ("yes" if same else "NO"))
