"""PNG plots of one Monte Carlo run (thesis Figs. 5.3, 5.4, 5.5, 5.7-5.9); matplotlib Agg.

Every function takes the metrics record of ground/metrics.py (plus, where
truth lines are drawn, a ``truth`` dict: diode_C, diode_alpha, diode_eps (6,),
mag_params (6: a, b, c, rho, lam, phi), mag_bias_uT (3)) and writes one PNG;
it returns the path, or None when the record lacks what the figure needs.
Optional per-cycle record arrays used here: C_est/alpha_est/eps_est (n,6),
sigma (n,k) physical 1-sigma in the MEKF state order (att 3, bias 3, C 6,
alpha 6, eps 6, s 3, zeta 3, beta_B 3), bias_est_rad_s/bias_true_rad_s (n,3),
mag_s_est/mag_zeta_est/mag_bias_est_uT (n,3).
"""
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ground import metrics as M  # noqa: E402

R2D = 180.0 / np.pi
AX = ("x", "y", "z")
DIODES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")


def _save(fig, path):
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _phase_t0(rec, name="DIODE_CAL"):
    """(mask of cycles from the first `name` cycle on, time since that cycle in min)."""
    mode = M._modes(rec)
    t = np.asarray(rec["t_s"], float)
    idx = np.nonzero(mode == name)[0]
    if not len(idx):
        return None, None
    m = np.zeros(len(t), bool)
    m[idx[0]:] = True
    return m, (t - t[idx[0]]) / 60.0


def _mark_phases(ax, rec, t_min, m):
    mode = M._modes(rec)[m]
    tt = t_min[m]
    ch = np.nonzero(mode[1:] != mode[:-1])[0]
    for i in ch:
        ax.axvline(tt[i + 1], color="0.6", lw=0.8, ls=":")
        ax.text(tt[i + 1], 1.0, " " + mode[i + 1], transform=ax.get_xaxis_transform(), fontsize=7,
                va="top", color="0.4", rotation=90)


def field_histogram(rec, path, title=""):
    """Fig. 5.3: field-vector error over the calibration phase, raw vs calibrated."""
    mode = M._modes(rec)
    sel = mode == "MAG_CAL"
    if not sel.any():
        sel = np.ones(len(mode), bool)
    raw = np.asarray(rec["mag_raw_uT"], float)[sel]
    Bt = np.asarray(rec["B_body_true_uT"], float)[sel]
    e0 = M.angle_deg(raw, Bt)
    e1 = M.angle_deg(M.correct_mag(raw, rec["mag_T_final"], rec["mag_bias_final_uT"]), Bt)
    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    for ax, e, lab, c in ((axs[0], e0, "before calibration (raw)", "tab:red"),
                          (axs[1], e1, "after calibration", "tab:blue")):
        ax.hist(e[np.isfinite(e)], bins=40, color=c, alpha=0.8)
        ax.set_xlabel("field vector error (deg)")
        ax.set_ylabel("samples")
        ax.set_title("%s: mean %.2f deg" % (lab, np.nanmean(e)))
        ax.grid(alpha=0.3)
    fig.suptitle("Magnetic field vector error (thesis Fig. 5.3) %s" % title)
    return _save(fig, path)


def diode_parameters(rec, truth, path, diode=0, title=""):
    """Fig. 5.4: diode estimates vs truth over time (left: one diode as in the thesis;
    right: estimate - truth for all six)."""
    if "C_est" not in rec or truth is None:
        return None
    m, tm = _phase_t0(rec)
    if m is None:
        return None
    est = {"C": np.asarray(rec["C_est"], float), "alpha": np.asarray(rec["alpha_est"], float) * R2D,
           "eps": np.asarray(rec["eps_est"], float) * R2D}
    tru = {"C": np.asarray(truth["diode_C"]), "alpha": np.asarray(truth["diode_alpha"]) * R2D,
           "eps": np.asarray(truth["diode_eps"]) * R2D}
    ini = {"C": np.asarray(rec["diode_C0"]), "alpha": np.asarray(rec["diode_alpha0"]) * R2D,
           "eps": np.asarray(rec["diode_eps0"]) * R2D}
    sig = np.asarray(rec["sigma"], float) if "sigma" in rec else None
    # show the calibration phase and a margin after it (the estimates are frozen afterwards)
    idx = np.nonzero(M._modes(rec) == "DIODE_CAL")[0]
    t_end = tm[idx[-1]]
    m = m & (tm <= t_end + max(5.0, 0.25 * t_end))
    offs = {"C": 6, "alpha": 12, "eps": 18}
    unit = {"C": "", "alpha": " (deg)", "eps": " (deg)"}
    name = {"C": "scale factor C", "alpha": "azimuth alpha", "eps": "elevation eps"}
    fig, axs = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
    for r, k in enumerate(("C", "alpha", "eps")):
        ax = axs[r, 0]
        ax.plot(tm[m], est[k][m, diode], color="tab:blue", label="estimate")
        if sig is not None and sig.shape[1] > offs[k] + diode:
            s = sig[m, offs[k] + diode] * (R2D if k != "C" else 1.0)
            ax.fill_between(tm[m], est[k][m, diode] - 3 * s, est[k][m, diode] + 3 * s, color="tab:blue",
                            alpha=0.15, label="3 sigma")
        ax.axhline(tru[k][diode], color="k", ls="--", label="truth")
        ax.axhline(ini[k][diode], color="tab:red", ls=":", label="initial guess")
        ax.set_ylabel(name[k] + unit[k])
        ax.set_title("diode %s: %s" % (DIODES[diode], name[k]), fontsize=9)
        ax.grid(alpha=0.3)
        lo, hi = np.nanpercentile(np.concatenate([est[k][m, diode], [tru[k][diode], ini[k][diode]]]), [1, 99])
        pad = 0.3 * max(hi - lo, 1e-3)
        ax.set_ylim(lo - pad, hi + pad)
        if r == 0:
            ax.legend(fontsize=7, loc="best")
        ax = axs[r, 1]
        for j in range(6):
            ax.plot(tm[m], est[k][m, j] - tru[k][j], lw=1, label=DIODES[j])
        ax.axhline(0, color="k", lw=0.8)
        ax.set_ylabel("estimate - truth" + unit[k])
        ax.set_title("all diodes: %s error" % name[k], fontsize=9)
        ax.grid(alpha=0.3)
        if r == 0:
            ax.legend(fontsize=7, ncol=3, loc="best")
    for ax in axs[2]:
        ax.set_xlabel("time since start of diode calibration (min)")
    _mark_phases(axs[0, 1], rec, tm, m)
    fig.suptitle("Sun-sensor calibration (thesis Fig. 5.4) %s" % title)
    return _save(fig, path)


def attitude_bias(rec, path, title=""):
    """Fig. 5.5: attitude error (per body axis and norm) and gyro-bias estimate, with 3-sigma bounds."""
    m, tm = _phase_t0(rec)
    if m is None:
        m = np.asarray(rec["est_ready"], bool)
        tm = np.asarray(rec["t_s"], float) / 60.0
    m = m & np.asarray(rec["est_ready"], bool)
    if not m.any():
        return None
    ev = M.attitude_error_vector(np.asarray(rec["q_est"])[m], np.asarray(rec["q_true"])[m]) * R2D
    ang, g = M.attitude_error(np.asarray(rec["q_est"])[m], np.asarray(rec["q_true"])[m])
    sig = np.asarray(rec["sigma"], float)[m] if "sigma" in rec else None
    t = tm[m]
    fig, axs = plt.subplots(3, 1, figsize=(11, 10), sharex=True)
    ax = axs[0]
    ax.semilogy(t, np.maximum(ang, 1e-4), color="k", lw=1, label="error angle 2 atan|g|")
    ax.semilogy(t, np.maximum(np.degrees(2 * g), 1e-4), color="tab:orange", lw=0.8, ls="--",
                label="rad2deg(2|g|) (thesis)")
    if sig is not None:
        ax.semilogy(t, 3 * R2D * np.sqrt(np.nansum(sig[:, 0:3] ** 2, axis=1)), color="tab:blue", lw=0.8,
                    label="3 sigma (rss of axes)")
    ax.set_ylabel("attitude error (deg)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    _mark_phases(ax, rec, tm, m)
    ax = axs[1]
    for i, c in enumerate(("tab:red", "tab:green", "tab:blue")):
        ax.plot(t, ev[:, i], color=c, lw=0.8, label="error %s" % AX[i])
        if sig is not None:
            ax.plot(t, 3 * R2D * sig[:, i], color=c, lw=0.6, ls="--")
            ax.plot(t, -3 * R2D * sig[:, i], color=c, lw=0.6, ls="--")
    ax.set_ylabel("attitude error per axis (deg)\n(dashed: +-3 sigma)")
    lim = np.nanpercentile(np.abs(ev), 99) * 1.5 if len(ev) else 1.0
    ax.set_ylim(-lim, lim)
    ax.legend(fontsize=8, ncol=3)
    ax.grid(alpha=0.3)
    ax = axs[2]
    if "bias_est_rad_s" in rec:
        be = np.asarray(rec["bias_est_rad_s"], float)[m] * R2D
        bt = np.asarray(rec["bias_true_rad_s"], float)[m] * R2D
        err = be - bt
        for i, c in enumerate(("tab:red", "tab:green", "tab:blue")):
            ax.plot(t, err[:, i], color=c, lw=1, label="%s: est - truth (truth %.3f deg/s, final est %.3f)"
                    % (AX[i], bt[-1, i], be[-1, i]))
            if sig is not None:
                ax.plot(t, 3 * R2D * sig[:, 3 + i], color=c, lw=0.6, ls="--")
                ax.plot(t, -3 * R2D * sig[:, 3 + i], color=c, lw=0.6, ls="--")
        tail = slice(max(1, len(t) // 20), None)          # skip the initial transient for the limits
        lim = np.nanpercentile(np.abs(err[tail]), 99.5) if len(err[tail]) else 1.0
        if sig is not None and len(err[tail]):
            lim = max(lim, np.nanpercentile(3 * R2D * sig[tail, 3:6], 95))
        lim = 1.5 * lim if np.isfinite(lim) and lim > 0 else 1.0
        ax.set_ylim(-lim, lim)
        ax.set_ylabel("gyro-bias estimate error (deg/s)\n(dashed: +-3 sigma)")
        ax.legend(fontsize=7, ncol=1)
    ax.grid(alpha=0.3)
    ax.set_xlabel("time since start of diode calibration (min)")
    fig.suptitle("Attitude error and gyro-bias estimate (thesis Fig. 5.5) %s" % title)
    return _save(fig, path)


def mag_parameters(rec, truth, path, title=""):
    """Figs. 5.7-5.9: scale factors, non-orthogonality angles and biases of the magnetometer
    estimated by the simultaneous filter, with truth and 3-sigma bands."""
    if "mag_s_est" not in rec or truth is None:
        return None
    s_est = np.asarray(rec["mag_s_est"], float)
    # The magnetometer states exist only while the 33-state filter runs; the record holds
    # NaN before and after (the 6-state filter carries on with the adopted calibration).
    ready = np.asarray(rec["est_ready"], bool) & np.all(np.isfinite(s_est), axis=1)
    if not ready.any() or np.allclose(s_est[ready], 1.0):
        return None
    t = np.asarray(rec["t_s"], float) / 60.0
    sig = np.asarray(rec["sigma"], float) if "sigma" in rec else None
    tp = np.asarray(truth["mag_params"], float)
    groups = (("scale factors s = (a, b, c) (Fig. 5.7)", s_est, tp[0:3], 1.0, 24, ("a", "b", "c"), ""),
              ("non-orthogonality zeta = (rho, lambda, phi) (Fig. 5.8)", np.asarray(rec["mag_zeta_est"], float) * R2D,
               tp[3:6] * R2D, R2D, 27, ("rho", "lambda", "phi"), " (deg)"),
              ("bias beta_B (Fig. 5.9)", np.asarray(rec["mag_bias_est_uT"], float),
               np.asarray(truth["mag_bias_uT"], float), 1.0, 30, ("x0", "y0", "z0"), " (uT)"))
    fig, axs = plt.subplots(3, 1, figsize=(11, 10), sharex=True)
    for ax, (name, est, tru, f, off, labs, unit) in zip(axs, groups):
        for i, c in enumerate(("tab:red", "tab:green", "tab:blue")):
            ax.plot(t[ready], est[ready, i], color=c, lw=1, label="%s estimate" % labs[i])
            ax.axhline(tru[i], color=c, ls="--", lw=0.8)
            if sig is not None and sig.shape[1] > off + i:
                s = sig[ready, off + i] * f
                ax.fill_between(t[ready], est[ready, i] - 3 * s, est[ready, i] + 3 * s, color=c, alpha=0.12)
        ax.set_ylabel(name.split(" (")[0].split(" ")[0] + unit)
        ax.set_title(name + ": dashed = truth, band = 3 sigma", fontsize=9)
        ax.legend(fontsize=8, ncol=3)
        ax.grid(alpha=0.3)
    axs[-1].set_xlabel("time since start of run (min)")
    fig.suptitle("Magnetometer calibration in the simultaneous filter %s" % title)
    return _save(fig, path)


def all_plots(rec, truth, out_dir, title=""):
    """Write every figure the record supports into out_dir -> list of paths."""
    paths = [field_histogram(rec, os.path.join(out_dir, "fig5_3_field_error_hist.png"), title),
             diode_parameters(rec, truth, os.path.join(out_dir, "fig5_4_diode_params.png"), title=title),
             attitude_bias(rec, os.path.join(out_dir, "fig5_5_attitude_bias.png"), title),
             mag_parameters(rec, truth, os.path.join(out_dir, "fig5_7-9_mag_params.png"), title)]
    return [p for p in paths if p]
