"""`adcs plot LOG.jsonl [--out PNG]`: draw a run recorded by `adcs monitor`.

Panels against wall time since the first record: the mode timeline (status lines, mode-change
events and beacons), the body rate, the attitude and gyro-bias sigmas (log scale), and the free
heap; reconnection gaps are shaded.  Beacon values are used where there are beacons, the REPL
status line otherwise.
"""
import os

from ground import monitor

NAME = "plot"
HELP = "plot a run recorded by adcs monitor (mode timeline, rates, sigmas, heap)"


def add_arguments(p):
    p.add_argument("log", metavar="LOG.jsonl", help="the record written by adcs monitor --record")
    p.add_argument("--out", metavar="PNG", help="image to write (default: LOG with .png)")


def series(recs):
    """Per-quantity (time, value) lists from the records."""
    tl = monitor.load_telemetry()
    modes = [n for _, n in tl.MODES]
    t0 = recs[0]["t"] if recs else 0.0
    s = {k: ([], []) for k in ("mode", "rate", "sig_att", "sig_bias", "free")}
    gaps, start = [], None

    def add(k, t, v):
        if v is not None:
            s[k][0].append(t - t0)
            s[k][1].append(v)
    for r in recs:
        k, t = r.get("kind"), r.get("t", t0)
        if k == "beacon":
            b = r["beacon"]
            add("mode", t, b.get("mode"))
            add("rate", t, b.get("rate_deg_s"))
            add("sig_att", t, b.get("sigma_att_deg"))
            add("sig_bias", t, b.get("sigma_bias_deg_s"))
            add("free", t, b.get("mem_free"))
        elif k == "status":
            add("mode", t, modes.index(r["mode"]) if r["mode"] in modes else None)
            add("rate", t, r.get("rate"))
            add("sig_att", t, r.get("sig_att"))
            add("free", t, r.get("free"))
        elif k == "event" and r.get("mode_to") in modes:
            add("mode", t, modes.index(r["mode_to"]))
        elif k == "gap":
            if r.get("what") == "start":
                start = t - t0
            elif start is not None:
                gaps.append((start, t - t0))
                start = None
    for k in s:                                 # beacons and status lines interleave: sort by time
        pairs = sorted(zip(*s[k])) if s[k][0] else []
        s[k] = ([p[0] for p in pairs], [p[1] for p in pairs])
    return s, gaps, modes


def plot(log, out=None):
    try:
        recs, bad = monitor.read_record(log)
    except OSError as e:
        print("adcs plot: cannot read %s: %s" % (log, e.strerror or e))
        return 2
    s, gaps, modes = series(recs)
    if not any(s[k][0] for k in s):
        print("adcs plot: %s has no status lines or beacons to plot (%d records%s)"
              % (log, len(recs), ", %d unreadable lines" % bad if bad else ""))
        return 2
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    ax[0].step(*s["mode"], where="post")
    ax[0].set_yticks(range(len(modes)))
    ax[0].set_yticklabels(modes, fontsize=7)
    ax[0].set_ylabel("mode")
    ax[1].plot(*s["rate"], ".-", ms=3)
    ax[1].set_ylabel("rate [deg/s]")
    ax[2].semilogy(*s["sig_att"], ".-", ms=3, label="attitude 1-sigma [deg]")
    if s["sig_bias"][0]:
        ax[2].semilogy(*s["sig_bias"], ".-", ms=3, label="gyro bias 1-sigma [deg/s]")
    ax[2].legend(fontsize=8)
    ax[2].set_ylabel("sigma")
    ax[3].plot(*s["free"], ".-", ms=3)
    ax[3].set_ylabel("free heap [B]")
    ax[3].set_xlabel("wall time since the first record [s]")
    for a in ax:
        for g0, g1 in gaps:
            a.axvspan(g0, g1, color="red", alpha=0.2)
        a.grid(alpha=0.3)
    fig.suptitle("%s: %d records, %d gap%s" % (os.path.basename(log), len(recs), len(gaps), "" if len(gaps) == 1 else "s"))
    out = out or os.path.splitext(log)[0] + ".png"
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    print("adcs plot: %s (%d points of mode, %d of rate, %d gaps)" % (out, len(s["mode"][0]), len(s["rate"][0]), len(gaps)))
    return 0


def run(args):
    return plot(args.log, args.out)
