"""One self-contained HTML page for a mission or a Monte Carlo output folder (`adcs report`).

    from ground.report import write_report
    path = write_report("out/mission")          # -> out/mission/report.html

A *mission* folder is what `adcs mission` (and `adcs pil`) write: ``summary.json``,
``mission.npz``, ``flight_log.txt``.  A *campaign* folder is what `adcs montecarlo` writes:
``table.json``, ``runs.json`` (or only ``runs_partial.jsonl`` for an interrupted one),
``run_identity.json``, ``plots/``.

The page has no external asset: plots are PNG (matplotlib, Agg) embedded as base64 ``data:``
URIs, the style is inline, there is no script.  Sections: mission — phase timeline with the true
rate, attitude / rate / gyro-bias errors with the filter's 3-sigma and eclipses shaded,
calibration convergence (magnetometer samples, diode C, alpha, eps and, with the simultaneous
filter, the magnetometer parameters, against truth with 3-sigma), Table 5.4 for this run, the
terminal summary, events, the command that re-flies it; campaign — Table 5.4 (as the thesis
computed it, and honest), CDFs over runs (detumble time, final attitude, final-orbit attitude
RMS, pointing error, field and Sun), the failed runs each with the command that re-flies it, the
worst runs, and run 0's time series when its record was kept.
"""
import base64
import datetime
import html
import io
import json
import math
import os
import shlex

import numpy as np

R2D = 180.0 / math.pi
AX = ("x", "y", "z")
DIODES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")
MODE_COLOURS = {"BOOT": "#bbbbbb", "DETUMBLE": "#d62728", "MAG_CAL": "#ff7f0e", "DIODE_CAL": "#bcbd22",
                "FINE_DETUMBLE": "#9467bd", "MEKF": "#1f77b4", "POINTING": "#2ca02c", "SAFE": "#000000"}
REPORT_NAME = "report.html"


class ReportError(ValueError):
    """The folder is not a mission or campaign output, or its files cannot be read."""


# ------------------------------------------------------------------------------ folder kinds
def folder_kind(d):
    """'mission' or 'campaign' for an output folder; ReportError naming what is missing."""
    if not os.path.isdir(d):
        raise ReportError("%s: is not a folder" % d)
    if os.path.isfile(os.path.join(d, "summary.json")) and os.path.isfile(os.path.join(d, "mission.npz")):
        return "mission"
    if any(os.path.isfile(os.path.join(d, f)) for f in ("runs.json", "runs_partial.jsonl")):
        return "campaign"
    raise ReportError("%s: neither a mission folder (summary.json + mission.npz, as `adcs mission` writes) "
                      "nor a Monte Carlo folder (runs.json or runs_partial.jsonl, as `adcs montecarlo` writes)" % d)


def _load_json(path):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError) as e:
        raise ReportError("%s: cannot be read as JSON (%s)" % (path, e)) from None


# ------------------------------------------------------------------------------ plotting helpers
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig):
    plt = _plt()
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _intervals(mask, t):
    """[(t_start, t_end), ...] of the runs of True in mask (t the sample times)."""
    mask = np.asarray(mask, bool)
    if not mask.any():
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, ends = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0] - 1
    return [(t[a], t[b]) for a, b in zip(starts, ends)]


def _shade_eclipses(ax, s, label=True):
    for k, (a, b) in enumerate(s["eclipses"]):
        ax.axvspan(a, b, color="0.85", lw=0, zorder=0, label="eclipse" if (label and k == 0) else None)


def _mode_lines(ax, s):
    for t0, name in s["transitions"][1:]:
        ax.axvline(t0, color="0.5", lw=0.6, ls=":")


def _band(ax, t, err, sig3, colour, name):
    ax.plot(t, err, color=colour, lw=0.8, label=name)
    if sig3 is not None and np.isfinite(sig3).any():
        ax.plot(t, sig3, color=colour, lw=0.6, ls="--", alpha=0.8)
        ax.plot(t, -sig3, color=colour, lw=0.6, ls="--", alpha=0.8)


# ------------------------------------------------------------------------------ one run's series
def _modes_as_names(mode, names):
    m = np.asarray(mode)
    if m.dtype.kind in "iuf":
        return np.array([names[int(i)] if 0 <= int(i) < len(names) else str(int(i)) for i in m])
    return m.astype(str)


def _series(t, mode_names, lit, extra):
    """Normalised time series of one run: t in minutes, eclipse intervals, mode transitions."""
    t_min = np.asarray(t, float) / 60.0
    s = {"t_min": t_min, "mode": mode_names}
    s["eclipses"] = _intervals(np.asarray(lit, float) < 0.5, t_min) if lit is not None else []
    ch = [0] + list(np.nonzero(mode_names[1:] != mode_names[:-1])[0] + 1) if len(mode_names) else []
    s["transitions"] = [(t_min[i], str(mode_names[i])) for i in ch]
    s.update(extra)
    return s


def mission_series(arrays, summary):
    """Series of an `adcs mission` folder (mission.npz arrays + summary.json)."""
    from boards.twin.mission import MODE_NAMES

    a = arrays
    mode = _modes_as_names(a["mode"], MODE_NAMES)
    extra = {k: a[k] for k in ("q_est", "q_true", "sigma", "C_est", "alpha_est", "eps_est", "mag_s_est",
                               "mag_zeta_est", "mag_bias_est", "magcal_n") if k in a}
    extra["ready"] = a["est_ready"] > 0.5
    extra["bias_est"], extra["bias_true"] = a["bias_est"], a["bias_true"]
    extra["omega_true"], extra["gyro"] = a.get("omega_true"), a.get("gyro")
    extra["truth"] = summary.get("truth_cal")
    return _series(a["t_s"], mode, a["lit_true"], extra)


def record_series(rec):
    """Series of a Monte Carlo run record (plots/runK_record.npz, ground/metrics.py keys)."""
    from boards.twin.mission import MODE_NAMES

    mode = _modes_as_names(rec["mode"], MODE_NAMES)
    extra = {k: rec[k] for k in ("q_est", "q_true", "sigma", "C_est", "alpha_est", "eps_est", "mag_s_est",
                                 "mag_zeta_est") if k in rec}
    if "mag_bias_est_uT" in rec:
        extra["mag_bias_est"] = rec["mag_bias_est_uT"]
    extra["ready"] = np.asarray(rec["est_ready"], bool)
    extra["bias_est"], extra["bias_true"] = rec.get("bias_est_rad_s"), rec.get("bias_true_rad_s")
    truth = None
    if "diode_C_true" in rec:
        truth = {"diode_C": rec["diode_C_true"], "diode_alpha": rec["diode_alpha_true"],
                 "diode_eps": rec["diode_eps_true"]}
        if "mag_params_true" in rec:
            truth["mag_params"], truth["mag_bias_uT"] = rec["mag_params_true"], rec["mag_bias_true_uT"]
    extra["truth"] = truth
    return _series(rec["t_s"], mode, rec.get("lit_fraction"), extra)


# ------------------------------------------------------------------------------ the figures of one run
def fig_timeline(s):
    """Phase timeline (one bar per mode interval) over the true body rate, eclipses shaded."""
    plt = _plt()
    fig, (ax0, ax1) = plt.subplots(2, 1, figsize=(10, 3.6), sharex=True, gridspec_kw={"height_ratios": [1, 2.2]})
    t = s["t_min"]
    tr = s["transitions"]
    end = t[-1] if len(t) else 0.0
    for k, (t0, name) in enumerate(tr):
        t1 = tr[k + 1][0] if k + 1 < len(tr) else end
        ax0.broken_barh([(t0, max(t1 - t0, 1e-9))], (0, 1), color=MODE_COLOURS.get(name, "0.5"))
        if t1 - t0 > 0.04 * max(end, 1e-9):
            ax0.text((t0 + t1) / 2, 0.5, name, ha="center", va="center", fontsize=7, color="white",
                     fontweight="bold")
    _shade_eclipses(ax1, s)
    ax0.set_yticks([])
    ax0.set_title("phase timeline (flight modes); eclipses shaded below", fontsize=9)
    if s.get("omega_true") is not None:
        w = np.linalg.norm(np.asarray(s["omega_true"], float), axis=1) * R2D
        ax1.plot(t, w, lw=0.8, color="k", label="true |omega|")
        if np.nanmax(w) > 10 * max(np.nanmin(w), 1e-4):
            ax1.set_yscale("log")
        ax1.set_ylabel("body rate, deg/s")
    elif s.get("sigma") is not None:
        sg = np.asarray(s["sigma"], float)[:, 0:3] * R2D
        ax1.semilogy(t, np.nanmax(sg, axis=1), lw=0.8, color="k", label="attitude 1-sigma (max axis)")
        ax1.set_ylabel("deg")
    _mode_lines(ax1, s)
    ax1.set_xlabel("mission time, min")
    ax1.legend(fontsize=7, loc="upper right")
    return _png(fig)


def _att_err(s):
    from ground import metrics as M

    ready = np.asarray(s["ready"], bool)
    n = len(s["t_min"])
    ev = np.full((n, 3), np.nan)
    ang = np.full(n, np.nan)
    if ready.any():
        ev[ready] = M.attitude_error_vector(np.asarray(s["q_est"], float)[ready],
                                            np.asarray(s["q_true"], float)[ready]) * R2D
        ang[ready] = M.attitude_error(np.asarray(s["q_est"], float)[ready], np.asarray(s["q_true"], float)[ready])[0]
    return ready, ev, ang


def fig_attitude(s):
    """Attitude error per body axis with the filter's +-3 sigma, and the total angle."""
    plt = _plt()
    ready, ev, ang = _att_err(s)
    if not ready.any():
        return None
    t = s["t_min"]
    t0 = t[np.nonzero(ready)[0][0]]
    sig = np.asarray(s["sigma"], float)[:, 0:3] * R2D if s.get("sigma") is not None else None
    fig, axs = plt.subplots(4, 1, figsize=(10, 7.5), sharex=True)
    for i in range(3):
        ax = axs[i]
        _shade_eclipses(ax, s, label=(i == 0))
        _band(ax, t, ev[:, i], 3 * sig[:, i] if sig is not None else None, "C%d" % i, "error %s" % AX[i])
        lim = np.nanpercentile(np.abs(ev[ready, i]), 99) if ready.any() else 1.0
        if sig is not None:
            s3 = 3 * sig[ready, i]
            s3 = s3[np.isfinite(s3)]
            if len(s3):
                lim = max(lim, float(np.percentile(s3, 90)))
        ax.set_ylim(-1.3 * lim, 1.3 * lim)
        _mode_lines(ax, s)
        ax.set_ylabel("%s, deg" % AX[i])
        ax.legend(fontsize=7, loc="upper right", ncol=2)
    axs[0].set_title("attitude error (body-frame rotation vector, estimate vs truth); dashed: filter +-3 sigma",
                     fontsize=9)
    ax = axs[3]
    _shade_eclipses(ax, s, label=False)
    ax.semilogy(t, np.where(np.isfinite(ang), np.maximum(ang, 1e-3), np.nan), lw=0.8, color="k", label="angle")
    if sig is not None:
        ax.semilogy(t, 3 * np.sqrt(np.nansum(sig ** 2, axis=1)), lw=0.6, ls="--", color="C3",
                    label="3 sigma (rss of axes)")
    _mode_lines(ax, s)
    ax.set_ylabel("total, deg")
    ax.set_xlabel("mission time, min")
    ax.set_xlim(t0 - 0.02 * (t[-1] - t0 + 1e-9), t[-1])
    ax.legend(fontsize=7, loc="upper right")
    return _png(fig)


def fig_rate_bias(s):
    """Rate-estimate error (gyro - bias estimate - true rate) and gyro-bias error, with the filter's
    +-3 sigma of the bias (the part of the rate error the filter tracks)."""
    plt = _plt()
    ready = np.asarray(s["ready"], bool)
    if not ready.any() or s.get("bias_est") is None or s.get("bias_true") is None:
        return None
    t = s["t_min"]
    sig = np.asarray(s["sigma"], float)[:, 3:6] * R2D if s.get("sigma") is not None else None
    be = (np.asarray(s["bias_est"], float) - np.asarray(s["bias_true"], float)) * R2D
    be[~ready] = np.nan
    have_rate = s.get("gyro") is not None and s.get("omega_true") is not None
    rows = 2 if have_rate else 1
    fig, axs = plt.subplots(rows, 1, figsize=(10, 2.9 * rows), sharex=True, squeeze=False)
    axs = axs[:, 0]
    k = 0
    if have_rate:
        re = (np.asarray(s["gyro"], float) - np.asarray(s["bias_est"], float) - np.asarray(s["omega_true"], float)) * R2D
        re[~ready] = np.nan
        ax = axs[0]
        _shade_eclipses(ax, s)
        for i in range(3):
            _band(ax, t, re[:, i], 3 * sig[:, i] if sig is not None else None, "C%d" % i, AX[i])
        lim = float(np.nanpercentile(np.abs(re[ready]), 99.5)) if ready.any() else 1.0
        ax.set_ylim(-1.3 * lim, 1.3 * lim)
        _mode_lines(ax, s)
        ax.set_ylabel("rate error, deg/s")
        ax.set_title("rate estimate (gyro - bias estimate) minus true rate; dashed: +-3 sigma of the bias estimate",
                     fontsize=9)
        ax.legend(fontsize=7, loc="upper right", ncol=4)
        k = 1
    ax = axs[k]
    _shade_eclipses(ax, s, label=not have_rate)
    for i in range(3):
        _band(ax, t, be[:, i], 3 * sig[:, i] if sig is not None else None, "C%d" % i, AX[i])
    lim = float(np.nanpercentile(np.abs(be[ready]), 99)) if ready.any() else 1.0
    if sig is not None and np.isfinite(sig[ready]).any():
        lim = max(lim, float(np.nanpercentile(3 * sig[ready], 75)))
    ax.set_ylim(-1.3 * lim, 1.3 * lim)
    _mode_lines(ax, s)
    ax.set_ylabel("bias error, deg/s")
    ax.set_title("gyro-bias error (estimate - truth); dashed: filter +-3 sigma", fontsize=9)
    ax.legend(fontsize=7, loc="upper right", ncol=4)
    ax.set_xlabel("mission time, min")
    t0 = t[np.nonzero(ready)[0][0]]
    ax.set_xlim(t0 - 0.02 * (t[-1] - t0 + 1e-9), t[-1])
    return _png(fig)


def fig_calibration(s):
    """Calibration convergence: magnetometer samples collected; diode C, alpha, eps error against
    truth with the filter's +-3 sigma; with the simultaneous filter its magnetometer parameters."""
    plt = _plt()
    t = s["t_min"]
    panels = []
    if s.get("magcal_n") is not None and np.nanmax(np.asarray(s["magcal_n"], float), initial=0) > 0:
        panels.append("magcal")
    C = np.asarray(s["C_est"], float) if s.get("C_est") is not None else None
    have_d = C is not None and np.any(np.isfinite(C) & (C != 0))
    truth = s.get("truth") or {}
    if have_d:
        panels += ["C", "alpha", "eps"]
    ms = np.asarray(s["mag_s_est"], float) if s.get("mag_s_est") is not None else None
    have_m = ms is not None and np.isfinite(ms).any() and "mag_params" in truth
    if have_m:
        panels += ["mag_s", "mag_b"]
    if not panels:
        return None
    fig, axs = plt.subplots(len(panels), 1, figsize=(10, 2.3 * len(panels)), sharex=True, squeeze=False)
    axs = axs[:, 0]
    sig = np.asarray(s["sigma"], float) if s.get("sigma") is not None else None
    on = np.any(np.isfinite(C) & (C != 0), axis=1) if have_d else None
    for ax, p in zip(axs, panels):
        _shade_eclipses(ax, s, label=(p == panels[0]))
        if p == "magcal":
            ax.plot(t, s["magcal_n"], color="C1", lw=1.0, label="samples collected")
            ax.set_ylabel("mag-cal samples")
            ax.set_title("magnetometer batch calibration: samples collected", fontsize=9)
        elif p in ("C", "alpha", "eps"):
            key, lo, scale, unit = {"C": ("C_est", 6, 1.0, ""), "alpha": ("alpha_est", 12, R2D, "deg"),
                                    "eps": ("eps_est", 18, R2D, "deg")}[p]
            est = np.asarray(s[key], float)
            tv = truth.get("diode_" + p)
            for j in range(6):
                e = (est[:, j] - (tv[j] if tv is not None else 0.0)) * scale
                e[~on] = np.nan
                sj = 3 * sig[:, lo + j] * scale if sig is not None else None
                if sj is not None:
                    sj = np.where(on, sj, np.nan)
                _band(ax, t, e, sj, "C%d" % j, DIODES[j])
            ax.set_ylabel(("%s error, %s" % (p, unit)).rstrip(", ") if tv is not None else "%s %s" % (p, unit))
            ax.set_title("diode %s: estimate %s; dashed: +-3 sigma" % (
                p, "- truth" if tv is not None else "(no truth in this folder)"), fontsize=9)
            ax.legend(fontsize=6, loc="upper right", ncol=6)
        elif p == "mag_s":
            tp = np.asarray(truth["mag_params"], float)
            for j in range(3):
                _band(ax, t, ms[:, j] - tp[j], 3 * sig[:, 24 + j] if sig is not None else None, "C%d" % j,
                      "s_%s" % AX[j])
            ax.set_ylabel("scale error")
            ax.set_title("simultaneous filter: magnetometer scale - truth; dashed: +-3 sigma", fontsize=9)
            ax.legend(fontsize=7, loc="upper right", ncol=3)
        elif p == "mag_b":
            tb = np.asarray(truth["mag_bias_uT"], float)
            mb = np.asarray(s["mag_bias_est"], float)
            for j in range(3):
                _band(ax, t, mb[:, j] - tb[j], 3 * sig[:, 30 + j] if sig is not None else None, "C%d" % j,
                      "b_%s" % AX[j])
            ax.set_ylabel("bias error, uT")
            ax.set_title("simultaneous filter: magnetometer bias - truth; dashed: +-3 sigma", fontsize=9)
            ax.legend(fontsize=7, loc="upper right", ncol=3)
        _mode_lines(ax, s)
    for ax, p in zip(axs, panels):
        if p in ("C", "alpha", "eps", "mag_s", "mag_b"):
            vals = [ln.get_ydata() for ln in ax.get_lines() if ln.get_linestyle() == "-"]
            v = np.concatenate([np.asarray(x, float) for x in vals]) if vals else np.array([])
            v = v[np.isfinite(v)]
            if len(v):
                lim = float(np.percentile(np.abs(v), 99))
                ax.set_ylim(-1.4 * lim - 1e-12, 1.4 * lim + 1e-12)
    axs[-1].set_xlabel("mission time, min")
    return _png(fig)


def fig_cdfs(runs, keys):
    """Empirical CDFs over runs, one panel per (key, label, unit) that has at least one value."""
    plt = _plt()
    have = []
    for key, label, unit in keys:
        x = np.array([float(r[key]) for r in runs if r.get(key) is not None], float)
        x = x[np.isfinite(x)]
        if len(x):
            have.append((key, label, unit, np.sort(x)))
    if not have:
        return None, []
    ncol = 2
    nrow = (len(have) + 1) // 2
    fig, axs = plt.subplots(nrow, ncol, figsize=(10, 2.8 * nrow), squeeze=False)
    for ax, (key, label, unit, x) in zip(axs.ravel(), have):
        y = np.arange(1, len(x) + 1) / len(x)
        ax.step(np.concatenate([[x[0]], x]), np.concatenate([[0.0], y]), where="post", color="C0")
        for q, ls in ((0.5, "--"), (0.95, ":")):
            v = float(np.quantile(x, q))
            ax.axvline(v, color="0.4", ls=ls, lw=0.8, label="p%d %.3g %s" % (100 * q, v, unit))
        ax.set_xlabel("%s, %s" % (label, unit))
        ax.set_ylabel("fraction of runs")
        ax.set_ylim(0, 1.02)
        ax.set_title("%s (n = %d)" % (label, len(x)), fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
        ax.grid(alpha=0.3)
    for ax in axs.ravel()[len(have):]:
        ax.set_visible(False)
    return _png(fig), [k for k, _l, _u, _x in have]


# ------------------------------------------------------------------------------ HTML
CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;max-width:1100px;
padding:1em 1.5em;color:#222;background:#fff}
h1{font-size:1.5em;border-bottom:2px solid #1f77b4;padding-bottom:.2em}
h2{font-size:1.2em;margin-top:1.6em;color:#1f4e79}
table{border-collapse:collapse;margin:.5em 0;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:left;vertical-align:top}
th{background:#eef3f8}
td.num{text-align:right;font-variant-numeric:tabular-nums}
pre,code{font-family:ui-monospace,SFMono-Regular,Menlo,Consolas,monospace;font-size:.85em}
pre{background:#f6f8fa;padding:.6em;overflow-x:auto;border:1px solid #e1e4e8}
pre.cmd{white-space:pre-wrap;word-break:break-all}
td code{word-break:break-all}
img{max-width:100%;height:auto;display:block;margin:.4em 0;border:1px solid #eee}
.ok{color:#2ca02c;font-weight:bold}.bad{color:#d62728;font-weight:bold}.note{color:#555;font-size:.9em}
nav a{margin-right:1em}
"""


def _e(x):
    return html.escape(str(x), quote=True)


def _num(v, nd=2, unit=""):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return "%d%s" % (v, unit)
    try:
        return ("%." + str(nd) + "f%s") % (float(v), unit)
    except (TypeError, ValueError):
        return _e(v)


class Page:
    def __init__(self, title):
        self.title = title
        self.parts = []
        self.toc = []

    def h2(self, text, anchor):
        self.toc.append((anchor, text))
        self.parts.append('<h2 id="%s">%s</h2>' % (_e(anchor), _e(text)))

    def p(self, text, cls=None):
        self.parts.append("<p%s>%s</p>" % (' class="%s"' % cls if cls else "", text))

    def raw(self, s):
        self.parts.append(s)

    def img(self, b64, alt):
        if b64:
            self.parts.append('<img alt="%s" src="data:image/png;base64,%s">' % (_e(alt), b64))
        else:
            self.p("(%s: nothing to plot in this folder)" % _e(alt), "note")

    def table(self, header, rows, num_cols=()):
        out = ["<table><thead><tr>%s</tr></thead><tbody>" % "".join("<th>%s</th>" % _e(h) for h in header)]
        for r in rows:
            out.append("<tr>%s</tr>" % "".join(
                '<td%s>%s</td>' % (' class="num"' if i in num_cols else "", c) for i, c in enumerate(r)))
        out.append("</tbody></table>")
        self.parts.append("".join(out))

    def pre(self, text):
        self.parts.append("<pre>%s</pre>" % _e(text))

    def html(self, subtitle=""):
        nav = " ".join('<a href="#%s">%s</a>' % (_e(a), _e(t)) for a, t in self.toc)
        now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
                "<link rel=\"icon\" href=\"data:,\">"
                "<title>%s</title><style>%s</style></head><body>\n<h1>%s</h1>\n<p class=\"note\">%s"
                "written by <code>adcs report</code> %s</p>\n<nav>%s</nav>\n%s\n</body></html>\n"
                % (_e(self.title), CSS, _e(self.title), subtitle, _e(now), nav, "\n".join(self.parts)))


def _thesis_row(key):
    from ground import metrics as M

    (ti, tis), (tf, tfs) = M.THESIS_TABLE[key]
    return "%.2f (%.2f) → %.2f (%.2f)" % (ti, tis, tf, tfs)


# ------------------------------------------------------------------------------ mission report
def mission_command(summary, out_dir):
    """The `adcs mission` command that re-flies this mission (same seed, length, overrides)."""
    from ground.cmd_mission import QUICK

    cmd = ["adcs", "mission", "--scenario", str(summary.get("scenario", "pycubed_1u")),
           "--seed", str(summary.get("seed", 1)), "--duration-s", repr(float(summary.get("duration_s", 0.0)))]
    if summary.get("config_file"):
        cmd += ["--config", str(summary["config_file"])]
    over = dict(summary.get("config_overrides") or {})
    if all(k in over for k in QUICK):          # --quick, then --set for what differs from it
        cmd.append("--quick")
        over = {k: v for k, v in over.items() if k not in QUICK or QUICK[k] != v}
    for k, v in sorted(over.items()):
        cmd += ["--set", "%s=%s" % (k, _kv(v))]
    for k, v in sorted((summary.get("sim_overrides") or {}).items()):
        cmd += ["--sim", "%s=%s" % (k, _kv(v))]
    cmd += ["--out", out_dir]
    return " ".join(shlex.quote(c) for c in cmd)


def _kv(v):
    """A KEY=VALUE option's VALUE as ground/validate.py parses it back."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return json.dumps(list(v))           # a TOML list: [0, 0, 1]
    return str(v)


def mission_report(d):
    summary = _load_json(os.path.join(d, "summary.json"))
    try:
        with np.load(os.path.join(d, "mission.npz"), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise ReportError("%s: cannot be read (%s)" % (os.path.join(d, "mission.npz"), e)) from None
    if "t_s" not in arrays or not len(arrays["t_s"]):
        raise ReportError("%s: holds no cycles" % os.path.join(d, "mission.npz"))
    s = mission_series(arrays, summary)
    faults = summary.get("faults") or 0
    title = "Mission report: %s, seed %s" % (summary.get("scenario"), summary.get("seed"))
    pg = Page(title)
    st = '<span class="%s">%s</span>' % ("ok" if not faults else "bad",
                                         "0 faults" if not faults else "%s faults" % faults)
    sub = ("%s: %.0f s = %.2f orbits, %s cycles at %s ms, final mode %s, %s. "
           % (_e(os.path.abspath(d)), summary.get("duration_s", 0.0),
              summary.get("duration_s", 0.0) / max(1e-9, summary.get("orbit_period_s", 1.0)),
              summary.get("cycles"), summary.get("cycle_ms"), _e(summary.get("final_mode")), st))
    pg.h2("Phase timeline", "timeline")
    tl = summary.get("timeline", [])
    rows = []
    for i, e in enumerate(tl):
        end = tl[i + 1]["t_s"] if i + 1 < len(tl) else summary.get("duration_s", e["t_s"])
        rows.append([_num(e["t_s"], 0, " s"), _e(e["mode"]), _num(end - e["t_s"], 0, " s")])
    pg.img(fig_timeline(s), "phase timeline and true body rate")
    pg.table(["start", "mode", "length"], rows, num_cols=(0, 2))
    pg.h2("Attitude error", "attitude")
    pg.img(fig_attitude(s), "attitude error with 3-sigma")
    pg.h2("Rate and gyro-bias error", "bias")
    pg.img(fig_rate_bias(s), "rate and bias error with 3-sigma")
    pg.h2("Calibration convergence", "calibration")
    pg.img(fig_calibration(s), "calibration convergence")
    mc = summary.get("magcal")
    if mc:
        pg.p("Magnetometer batch calibration: %s (%s), %d samples, %d tries, residual %.2f uT rms; error vs truth: "
             "scale %.4f, angle %.2f deg, bias %.2f uT (max abs)." % (
                 "converged" if mc["converged"] else '<span class="bad">FAILED</span>', _e(mc["reason"]),
                 mc["n_samples"], mc["tries"], mc["residual_rms_uT"], mc["scale_err_max"],
                 mc["angle_err_deg_max"], mc["bias_err_uT_max"]))
    dd = summary.get("diode")
    if dd:
        pg.p("Diodes: C error (mean abs) %.3f → %.3f; normal-angle error %.2f → %.2f deg." % (
            dd["C_err_initial_mean"], dd["C_err_mean"], dd["angle_err_deg_initial_mean"], dd["angle_err_deg_mean"]))
    pg.h2("Table 5.4 (this run)", "table54")
    g = summary.get
    pg.table(["row (degrees)", "thesis, 20-30 runs: initial (sd) → final (sd)", "this run: initial → final"],
             [["magnetic field vector (over MAG_CAL)", _thesis_row("field"),
               "%s → %s" % (_num(g("field_err_deg_initial")), _num(g("field_err_deg_final")))],
              ["sun vector (LS, albedo in)", _thesis_row("sun"),
               "%s → %s" % (_num(g("sun_err_deg_initial")), _num(g("sun_err_deg_final")))],
              ["sun vector (true albedo removed)", "-",
               "%s → %s" % (_num(g("sun_err_deg_initial_no_albedo")), _num(g("sun_err_deg_final_no_albedo")))],
              ["attitude: first estimate → last 10 cycles", _thesis_row("attitude"),
               "%s → %s" % (_num(g("att_err_deg_first")), _num(g("att_err_deg_final")))]])
    pg.p("Thesis rows as run by the thesis code (3 orbits, its noise); a single mission is one sample of them. "
         "A Monte Carlo (<code>adcs montecarlo</code>) gives the table over runs.", "note")
    pg.h2("Summary", "summary")
    from ground.cmd_mission import print_report

    lines = []
    print_report(summary, out=lines.append)
    pg.pre("\n".join(lines).strip("\n"))
    ev = summary.get("events") or []
    if ev:
        pg.h2("Flight events", "events")
        pg.table(["t", "event"], [[_num(e["t_s"], 1, " s"), _e(e["text"])] for e in ev[:300]], num_cols=(0,))
        if len(ev) > 300:
            pg.p("(%d more in flight_log.txt)" % (len(ev) - 300), "note")
    pg.h2("Re-fly this mission", "refly")
    pg.raw('<pre class="cmd">%s</pre>' % _e(mission_command(summary, d.rstrip("/") + "-refly")))
    pg.p("Same seed and length give the same numbers (the truth simulator and the flight code are deterministic). "
         "Files: summary.json, mission.npz (per-cycle record), flight_log.txt (the flight's REPL output).", "note")
    return pg.html(sub)


# ------------------------------------------------------------------------------ campaign report
CDF_KEYS = (
    ("t_detumble_s", "detumble time", "s"),
    ("att_final_deg", "final attitude error (last 10 DIODE_CAL cycles)", "deg"),
    ("att_rms_all_deg", "attitude RMS over the final orbit", "deg"),
    ("pointing_err_deg", "pointing error (axis to true Sun, POINTING mean)", "deg"),
    ("field_final_deg", "field-vector error, final calibration", "deg"),
    ("sun_albrm_final_deg", "Sun-vector error, flight rule, albedo removed", "deg"),
)


def _campaign_runs(d):
    p = os.path.join(d, "runs.json")
    if os.path.isfile(p):
        runs = _load_json(p)
        return runs, False
    runs = []
    with open(os.path.join(d, "runs_partial.jsonl")) as f:
        for line in f:
            line = line.strip()
            if line:
                try:
                    runs.append(json.loads(line))
                except ValueError:
                    continue            # a line cut by an interruption
    runs.sort(key=lambda r: r.get("run", -1))
    return runs, True


def montecarlo_command(meta, ident, run, out_dir):
    """The `adcs montecarlo --only-run K` command that re-flies run K of the campaign alone."""
    ident = ident or {}
    g = lambda k, dflt=None: ident.get(k, meta.get(k, dflt))  # noqa: E731
    runs = meta.get("runs_requested") or meta.get("runs") or (run + 1)
    cmd = ["adcs", "montecarlo", "--runs", str(max(int(runs), run + 1)), "--seed", str(g("seed", 1)),
           "--profile", str(g("profile")), "--filter", str(g("filter")), "--scenario", str(g("scenario")),
           "--epoch", str(g("epoch"))]
    if g("duration_s") is not None:
        cmd += ["--duration-s", "%g" % float(g("duration_s"))]
    else:
        cmd += ["--orbits", "%g" % float(g("orbits", 3.0))]
    if g("cycle_ms") not in (None, 1000):
        cmd += ["--cycle-ms", str(g("cycle_ms"))]
    if g("magcal_samples") is not None:
        cmd += ["--magcal-samples", str(g("magcal_samples"))]
    extra = ident.get("extra")
    sets = ["%s=%s" % (k, _kv(v)) for k, v in sorted(extra.items())] if isinstance(extra, dict) else list(meta.get("set") or [])
    for kv in sets:
        cmd += ["--set", kv]
    sim = ident.get("sim_extra")
    sims = ["%s=%s" % (k, _kv(v)) for k, v in sorted(sim.items())] if isinstance(sim, dict) else list(meta.get("sim_set") or [])
    for kv in sims:
        cmd += ["--sim", kv]
    cmd += ["--allow-short"] if meta.get("allow_short") else []
    cmd += ["--igrf-extrapolate"] if meta.get("igrf_extrapolate") else []
    cmd += ["--only-run", str(run), "--out", os.path.join(out_dir, "run%d" % run)]
    return " ".join(shlex.quote(c) for c in cmd)


def campaign_report(d):
    runs, partial = _campaign_runs(d)
    tpath = os.path.join(d, "table.json")
    tab = _load_json(tpath) if os.path.isfile(tpath) else {"meta": {}, "table": None}
    meta = tab.get("meta") or {}
    ipath = os.path.join(d, "run_identity.json")
    ident = _load_json(ipath) if os.path.isfile(ipath) else {}
    ok = [r for r in runs if r.get("ok")]
    bad = [r for r in runs if not r.get("ok")]
    title = "Monte Carlo report: %d runs, %s, %s" % (len(runs), ident.get("profile", meta.get("profile")),
                                                     ident.get("filter", meta.get("filter")))
    pg = Page(title)
    st = '<span class="%s">%d failed</span>' % ("bad" if bad else "ok", len(bad))
    sub = "%s: %d runs, %d ok, %s%s. " % (_e(os.path.abspath(d)), len(runs), len(ok), st,
                                           " (interrupted: from runs_partial.jsonl)" if partial else "")
    pg.h2("Set-up", "setup")
    rows = [["command", "<code>%s</code>" % _e(meta.get("command") or "-")]]
    for k in ("seed", "profile", "filter", "scenario", "epoch", "orbits", "duration_s", "cycle_ms", "magcal_samples"):
        v = ident.get(k, meta.get(k))
        if v is not None:
            rows.append([_e(k), _e(v)])
    for k in ("extra", "sim_extra"):
        if ident.get(k):
            rows.append([_e(k), "<code>%s</code>" % _e(json.dumps(ident[k]))])
    if ident.get("commit"):
        rows.append(["commit", "<code>%s</code>%s" % (_e(ident["commit"]),
                                                        " (uncommitted changes)" if ident.get("dirty_files") else "")])
    walls = [float(r.get("wall_s") or 0.0) for r in runs]
    if walls:
        rows.append(["wall time per run", "mean %.1f s (min %.1f, max %.1f)" % (np.mean(walls), min(walls), max(walls))])
    if meta.get("wall_total_s"):
        rows.append(["campaign wall time", "%.1f s with %s workers" % (meta["wall_total_s"], meta.get("workers"))])
    pg.table(["", ""], rows)
    pg.h2("Table 5.4", "table54")
    t = tab.get("table")
    if t and t.get("thesis"):
        trows = []
        for r in t["thesis"]:
            ini, fin = r["initial"], r["final"]
            th_i, th_f = r.get("thesis_initial"), r.get("thesis_final")
            trows.append([_e(r["row"]),
                          "%s (%s) → %s (%s)" % (_num(th_i[0]), _num(th_i[1]), _num(th_f[0]), _num(th_f[1]))
                          if th_i else "-",
                          "%s (%s) → %s (%s)" % (_num(ini["mean"]), _num(ini["std"]), _num(fin["mean"]),
                                                      _num(fin["std"])),
                          _num(fin.get("n"), 0), _num(r.get("target_final_mean"))])
        pg.table(["row (degrees)", "thesis: initial (sd) → final (sd)", "this campaign", "n", "target final"],
                 trows, num_cols=(3, 4))
        if t.get("honest"):
            hrows = []
            for r in t["honest"]:
                cell = lambda x: "%s (%s)" % (_num(x["mean"]), _num(x["std"])) if x else "-"  # noqa: E731
                hrows.append([_e(r["row"]), cell(r.get("sunlit")), cell(r.get("eclipse"))])
            pg.p("Honest version: RMS over the final orbit, mean (sd) over runs, degrees.")
            pg.table(["", "sunlit", "eclipse"], hrows)
    elif os.path.isfile(os.path.join(d, "table.txt")):
        with open(os.path.join(d, "table.txt")) as f:
            pg.pre(f.read())
    else:
        pg.p("No table.json in this folder (an interrupted campaign: <code>adcs montecarlo --summarize</code> "
             "writes it from runs_partial.jsonl).", "note")
    pg.h2("Distributions over runs", "cdfs")
    img, shown = fig_cdfs(ok, CDF_KEYS)
    pg.img(img, "CDFs over runs")
    missing = [label for key, label, _u in CDF_KEYS if key not in shown]
    if missing:
        why = {"detumble time": "no run had a DETUMBLE phase (the thesis set-up starts in MAG_CAL, detumbled)",
               "pointing error (axis to true Sun, POINTING mean)": "no run reached POINTING"}
        pg.p("Not shown: " + "; ".join("%s (%s)" % (_e(m), _e(why.get(m, "no values in runs.json")))
                                       for m in missing) + ".", "note")
    pg.h2("Failed runs", "failures")
    if not bad:
        pg.p('<span class="ok">None.</span>')
    else:
        frows = []
        for r in bad:
            run = int(r.get("run", -1))
            cmd = montecarlo_command(meta, ident, run, d.rstrip("/") + "-refly") if run >= 0 else "-"
            frows.append([_num(run, 0), _num(r.get("seed"), 0), _e(r.get("error", "")), "<code>%s</code>" % _e(cmd)])
        pg.table(["run", "seed", "error", "re-fly it alone"], frows, num_cols=(0,))
    if ok:
        pg.h2("Runs (worst final attitude first)", "runs")
        key = "att_final_deg"
        srt = sorted(ok, key=lambda r: -(r.get(key) if r.get(key) is not None and math.isfinite(r.get(key)) else -1))
        cols = [("run", 0), ("seed", 0), ("final_mode", None), ("att_final_deg", 3), ("att_rms_all_deg", 3),
                ("field_final_deg", 3), ("sun_albrm_final_deg", 3), ("pointing_err_deg", 2), ("wall_s", 1)]
        rrows = []
        for r in srt[:50]:
            rrows.append([(_num(r.get(c), nd) if nd is not None else _e(r.get(c, "-"))) for c, nd in cols])
        pg.table([c for c, _ in cols], rrows, num_cols=(0, 1, 3, 4, 5, 6, 7, 8))
        if len(srt) > 50:
            pg.p("(the %d others are in runs.csv)" % (len(srt) - 50), "note")
        pg.p("Re-fly a run alone (same seed, same numbers as in the campaign; its plots and record are kept), "
             "the %d worst first:" % min(10, len(srt)))
        pg.raw('<pre class="cmd">%s</pre>' % "\n".join(
            _e(montecarlo_command(meta, ident, int(r["run"]), d.rstrip("/") + "-refly")) for r in srt[:10]))
    pdir = os.path.join(d, "plots")
    recs = sorted(f for f in os.listdir(pdir) if f.startswith("run") and f.endswith("_record.npz")) \
        if os.path.isdir(pdir) else []
    if recs:
        f = recs[0]
        try:
            with np.load(os.path.join(pdir, f), allow_pickle=False) as z:
                rec = {k: z[k] for k in z.files}
            s = record_series(rec)
        except (OSError, ValueError, KeyError) as e:
            s = None
            pg.p("(%s unreadable: %s)" % (_e(f), _e(e)), "note")
        if s is not None:
            name = f[:-len("_record.npz")]
            pg.h2("%s: time series" % name, "runrecord")
            pg.img(fig_timeline(s), "%s phase timeline" % name)
            pg.img(fig_attitude(s), "%s attitude error with 3-sigma" % name)
            pg.img(fig_rate_bias(s), "%s bias error with 3-sigma" % name)
            pg.img(fig_calibration(s), "%s calibration convergence" % name)
    pngs = sorted(f for f in os.listdir(pdir) if f.endswith(".png")) if os.path.isdir(pdir) else []
    if pngs:
        pg.h2("Thesis figures of the kept run", "figures")
        for f in pngs:
            with open(os.path.join(pdir, f), "rb") as fh:
                pg.img(base64.b64encode(fh.read()).decode("ascii"), f)
    return pg.html(sub)


# ------------------------------------------------------------------------------ entry
def build_report(d):
    """-> (kind, html text) for an output folder."""
    kind = folder_kind(d)
    return kind, (mission_report(d) if kind == "mission" else campaign_report(d))


def write_report(d, out=None):
    """Write the report of folder d (default d/report.html); returns the path."""
    _kind, text = build_report(d)
    path = out or os.path.join(d, REPORT_NAME)
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, path)
    return path
