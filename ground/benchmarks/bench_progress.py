"""How truthful the mission progress is: the ETA of boards/twin/progress.py against the time
really left, and against the naive ETA (cycles left / mean rate so far, what a plain tqdm bar
shows), at a few points of one quick mission (`adcs mission --quick --duration-s 1500`, seed 1:
DETUMBLE, MAG_CAL, then 900 s of the calibrating filter)."""
import time

TITLE = "mission progress: predicted vs actual time left"
DURATION_S = 1500.0


def run(args=None):
    from boards.twin.mission import run_mission
    from ground.cmd_mission import QUICK

    samples = []

    def seen(p):
        samples.append((p.k, p.elapsed_s(), p.eta_s(), p.filter_on))

    t0 = time.perf_counter()
    res = run_mission("pycubed_1u", seed=1, duration_s=DURATION_S, config=dict(QUICK), progress=seen)
    wall = time.perf_counter() - t0
    s = res["summary"]
    n = int(s["cycles"])
    total = samples[-1][1] if samples else wall
    print("  %d cycles in %.1f s of flight loop; filter from cycle %s" % (
        n, total, next((k for k, _e, _t, on in samples if on), "-")))
    print("  %-12s %-10s %-14s %-14s %-14s" % ("at cycle", "elapsed", "actual left", "ETA (ours)", "naive ETA"))
    for frac in (0.1, 0.25, 0.4, 0.5, 0.75, 0.9):
        k_want = frac * n
        row = min(samples, key=lambda r: abs(r[0] - k_want))
        k, el, eta, _on = row
        naive = el / max(1, k) * (n - k)
        print("  %5d (%2d%%) %7.1f s %11.1f s %11s %11.1f s" % (
            k, 100 * k / n, el, total - el, ("%.1f s" % eta) if eta is not None else "?", naive))
