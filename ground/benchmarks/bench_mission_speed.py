"""Speed of one SIL run on the twin (issue 16 item 2): flight cycles per CPU-second before the
filter starts (DETUMBLE, MAG_CAL) and once it runs, and the CPU time of a whole run
(`adcs mission`, default scenario, seed 1, 3 orbits), for this tree and for a baseline
commit side by side, in fresh processes, alternately (the machine may be shared: CPU time, the
load average printed).

The baseline is ``ADCS_BENCH_BASELINE`` (a git revision; default ``BASELINE``, the last commit
before the speed work) exported with ``git archive`` into a temporary folder and flown with the
same interpreter (an untimed 120 s run starting in DIODE_CAL first fills numba's cache in each
tree, the filter's kernels included); without git
history it is skipped with a note.  It says whether both give the same summary (every key but
the wall time): the speed work itself changes no number (tests/twin/test_speed_paths.py and the
twin's README), but flight-code changes made since the baseline do.  ``ADCS_BENCH_ORBITS``
shortens the run (default 3); ``ADCS_BENCH_REPEATS`` sets the A B pairs (default 2): on a shared
machine whose speed drifts by +-20 % between minutes, the median of the pairs' ratios is the
steadier figure."""
import json
import os
import subprocess
import sys
import tempfile

TITLE = "mission speed: twin flight cycles per CPU-second, before/after (3-orbit SIL run)"
BASELINE = "811c11c"       # main before issue 16 item 2 (twin speed)
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# Runs inside the tree being measured (cwd first on sys.path), so it uses only what both the
# baseline and this tree have: run_mission with a board wrapper that times every cycle's end.
PROBE = r'''
import json, sys, time
from boards.twin.mission import run_mission
marks = []
class Timed:
    def __init__(self, b):
        object.__setattr__(self, "_b", b)
    def __getattr__(self, k):
        return getattr(self._b, k)
    def __setattr__(self, k, v):
        if k == "on_cycle":
            inner = v
            def v(adcs, _inner=inner):
                marks.append((time.process_time(), bool(adcs.est.ready)))
                if _inner is not None:
                    _inner(adcs)
        setattr(self._b, k, v)
orbits = float(sys.argv[1])
warm = {"config": {"start_mode": "DIODE_CAL"}, "duration_s": 120.0} if sys.argv[2:] == ["warm"] else {}
c0 = time.process_time()
res = run_mission("pycubed_1u", seed=1, orbits=orbits, board_wrapper=lambda b, cfg: Timed(b), **warm)
cpu = time.process_time() - c0
k = next((i for i, (_t, on) in enumerate(marks) if on), len(marks))
t_start = marks[0][0] if marks else c0
t_k = marks[k - 1][0] if k else t_start
s = dict(res["summary"])
s.pop("wall_s", None)
print("PROBE " + json.dumps({"cpu_s": cpu, "cycles": len(marks), "pre_cycles": k, "pre_cpu_s": t_k - t_start,
                             "filter_cycles": len(marks) - k, "filter_cpu_s": (marks[-1][0] - t_k) if marks else 0.0,
                             "wall_s": res["summary"]["wall_s"], "summary": json.dumps(s, sort_keys=True, default=str)}))
'''


def _probe(tree, orbits, warm=False):
    env = dict(os.environ)
    env.setdefault("ADCS_SHARED_DIR", os.path.join(os.path.dirname(REPO), "shared"))
    p = subprocess.run([sys.executable, "-c", PROBE, str(orbits)] + (["warm"] if warm else []), cwd=tree, env=env,
                       capture_output=True, text=True)
    for line in p.stdout.splitlines():
        if line.startswith("PROBE "):
            return json.loads(line[6:])
    raise RuntimeError("mission probe in %s failed (exit %d): %s" % (tree, p.returncode, p.stderr[-2000:]))


def _export(rev, dest):
    """The tree of ``rev`` in ``dest`` (git archive), or a reason it cannot be had."""
    try:
        a = subprocess.run(["git", "-C", REPO, "archive", "--format=tar", rev], capture_output=True, check=True)
    except (OSError, subprocess.CalledProcessError) as e:
        return "git archive %s failed (%s): no git history here?" % (rev, getattr(e, "stderr", b"") or e)
    subprocess.run(["tar", "-x", "-C", dest], input=a.stdout, check=True)
    return None


def _row(name, r):
    pre = r["pre_cycles"] / r["pre_cpu_s"] if r["pre_cpu_s"] > 0 else float("nan")
    flt = r["filter_cycles"] / r["filter_cpu_s"] if r["filter_cpu_s"] > 0 else float("nan")
    print("  %-22s %8.1f s %9.1f s %8d %13.0f %8d %13.0f" % (name, r["cpu_s"], r["wall_s"], r["pre_cycles"], pre,
                                                        r["filter_cycles"], flt))
    return pre, flt


def run(args=None):
    orbits = float(os.environ.get("ADCS_BENCH_ORBITS", "3"))
    rev = os.environ.get("ADCS_BENCH_BASELINE", BASELINE)
    repeats = max(1, int(os.environ.get("ADCS_BENCH_REPEATS", "2")))
    with tempfile.TemporaryDirectory(prefix="adcs_bench_speed_") as tmp:
        why = _export(rev, tmp)
        load0 = os.getloadavg()
        order = [("this tree", REPO)] + ([("baseline " + rev, tmp)] if why is None else [])
        for _name, tree in order:     # numba's caches of a fresh tree, the filter's kernels too: compiled, not timed
            _probe(tree, 0.01, warm=True)
        res = {}
        for _ in range(repeats if why is None else 1):      # interleaved: A B A B ...
            for name, tree in order:
                res.setdefault(name, []).append(_probe(tree, orbits))
        load1 = os.getloadavg()
    print("  adcs mission, pycubed_1u, seed 1, %g orbits; one core per run, CPU seconds (time.process_time); "
          "load average %.1f -> %.1f on %d cores" % (orbits, load0[0], load1[0], os.cpu_count() or 1))
    if why:
        print("  baseline not measured: %s" % why)
    print("  %-22s %10s %11s %8s %13s %8s %13s" % ("run", "CPU", "wall", "pre-filt", "cycles/CPU-s",
                                                  "filter", "cycles/CPU-s"))
    best = {}
    for name, rs in res.items():
        for r in rs:
            _row(name, r)
        best[name] = min(rs, key=lambda r: r["cpu_s"])
    if why is None:
        a, b = best["this tree"], best["baseline " + rev]

        def ratio(key):
            n, t = key + "_cycles", key + "_cpu_s"
            if not (a[t] > 0 and b[t] > 0 and a[n] and b[n]):
                return "-"
            return "%.2fx" % ((a[n] / a[t]) / (b[n] / b[t]))
        print("  speed-up (best of %d each): whole run %.2fx, before the filter %s, with the filter %s" % (
            len(res["this tree"]), b["cpu_s"] / a["cpu_s"], ratio("pre"), ratio("filter")))
        pairs = sorted(b_["cpu_s"] / a_["cpu_s"] for a_, b_ in zip(res["this tree"], res["baseline " + rev]))
        med = pairs[len(pairs) // 2] if len(pairs) % 2 else 0.5 * (pairs[len(pairs) // 2 - 1] + pairs[len(pairs) // 2])
        print("  whole run, each A B pair flown back to back: %s; median %.2fx (the machine's speed drifts "
              "between pairs)" % (", ".join("%.2fx" % x for x in pairs), med))
        same = all(r["summary"] == res["this tree"][0]["summary"] for rs in res.values() for r in rs)
        print("  same summary from both trees (every key but wall_s): %s" % ("yes" if same else "NO"))
