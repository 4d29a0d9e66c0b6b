"""Table 5.4 metrics of one mission run (desktop numpy; independent of the flight code).

Two families of figures are computed from one run's per-cycle record:

* **"as the thesis computed it"** (thesis-reference-code.md section 6), so the
  thesis's Table 5.4 can be reproduced on the same terms:

  ==================  =========================================================================
  row                 definition
  ==================  =========================================================================
  field (deg)         over every cycle of the field-calibration phase (mode MAG_CAL; when a run
                      has no MAG_CAL, e.g. the simultaneous filter, every cycle of the run): the
                      mean angle between T^-1 (B~ - b) and the true B_B. *initial*: T = I, b = 0
                      (the raw reading); *final*: the end-of-run calibration (T_final, b_final)
  sun (deg)           over every cycle of the whole run (in-sample) with ||I~|| > 0.1: the mean
                      angle between the least-squares diode Sun vector and the true s_B, with the
                      nominal (initial) and with the final diode parameters. LS as the thesis
                      code: I~/C, keep diodes with I~ > 0, s = (N^T N)^-1 N^T I~, normalise; all
                      six diodes when the lit set is singular. No albedo removal.
  sun, I~>0.05,       not a thesis row: the same, keeping the diodes with I~/C - a > 0.05 (the
  albedo removed      flight's lit threshold; of an opposite pair both above it, the brighter:
                      the flight's rule) and with the flight's on-board albedo a_j (at its
                      attitude estimate, record key ``albedo_est``) removed, on the cycles where
                      the flight had it (the estimator initialised). Why: the thesis's I~ > 0 rule
                      was harmless only because its diode model was unclipped (a dark diode read
                      -n^T s < 0); with the physical clip a dark diode reads 0 + noise, and each
                      time the noise is positive it joins the fit as "n^T s = 0" and drags the
                      vector (~10 deg mean at sigma 0.01, even with true parameters and albedo)
  attitude (deg)      *final*: the mean over the last 10 cycles of the diode-calibration phase
                      (mode DIODE_CAL, the instant the thesis run stopped) of rad2deg(2 ||g||),
                      g the Cayley map of the error quaternion (the HEAD conversion); also the
                      exact 2 atan ||g|| and the thesis-time unitless ||g||. *initial*: the
                      error of the TRIAD initialisation (the first cycle of DIODE_CAL in which
                      the estimate is ready).
  ==================  =========================================================================

* **"honest"**: RMS over the final orbit (the last ``orbit_period_s`` seconds of
  the run), split into sunlit (true lit_fraction >= 0.99) and eclipse
  (lit_fraction <= 0.01) cycles, for the field the flight used (its own
  calibrated reading ``mag_body_uT``), the Sun vector the flight used
  (``sun_body_est`` where ``sun_valid``, albedo removed once the estimator runs;
  undefined in eclipse), the Sun direction the attitude estimate implies
  (Q(q^)^T s_N with the flight's own Sun model ``sun_eci_model``; defined in
  eclipse too) and the attitude (exact angle, wherever the estimate was ready).

The record (a dict; arrays are numpy, n = number of cycles, units in names)::

    t_s               (n,)    time since the start of the run, s
    mode              (n,)    mode name per cycle (str, e.g. "MAG_CAL", "DIODE_CAL"), or ints with
                              record["mode_names"] a sequence mapping int -> name
    mag_raw_uT        (n,3)   raw magnetometer reading (body), uT
    B_body_true_uT    (n,3)   true field in the body frame, uT
    mag_T_final       (3,3)   final magnetometer calibration matrix T (B~ = T B + b)
    mag_bias_final_uT (3,)    final magnetometer bias b, uT
    sun_meas          (n,6)   diode signals I~
    sun_body_true     (n,3)   true unit satellite->Sun vector, body
    lit_fraction      (n,)    true illumination fraction (1 sunlit, 0 umbra)
    diode_C0, diode_alpha0, diode_eps0           (6,)  initial (nominal) diode parameters, rad
    diode_C_final, diode_alpha_final, diode_eps_final  (6,)  final estimates, rad
    q_est, q_true     (n,4)   scalar-first, body -> inertial
    est_ready         (n,)    bool: the estimator is initialised (q_est meaningful)
  optional (used when present):
    mag_body_uT       (n,3)   the flight's calibrated reading (honest field)
    sun_body_est      (n,3), sun_valid (n,)   the flight's diode Sun vector (honest sun)
    albedo_est        (n,6)   on-board albedo the flight removed (NaN where it did not)
    sun_eci_model     (n,3)   the flight's satellite->Sun unit vector model, inertial
    bias_est_rad_s, bias_true_rad_s (n,3); sigma (n,k) per-state 1-sigma (att rad, bias rad/s, ...)
    diode_C_true, diode_alpha_true, diode_eps_true (6,)  truth: gives the diagnostic sun_truecal_deg
    mag_params_true (6: a, b, c, rho, lam, phi), mag_bias_true_uT (3)  truth, for Figs. 5.7-5.9
    orbit_period_s    float   (default 5578 s)

Quaternion algebra here uses scipy.spatial.transform.Rotation, not the flight
code's quat.py.
"""
import math

import numpy as np
from scipy.spatial.transform import Rotation

DEFAULT_ORBIT_S = 5578.0
SUN_NORM_MIN = 0.1        # thesis code: ||I~|| > 0.1
LIT_SUN = 0.99
LIT_ECL = 0.01
N_LAST = 10               # thesis: last 10 samples of the run
LIT_THRESHOLD = 0.05      # the flight's lit threshold (firmware sunsensor.LIT_THRESHOLD)

NOMINAL_ALPHA = np.array([0.0, np.pi, np.pi / 2, -np.pi / 2, 0.0, np.pi])
NOMINAL_EPS = np.array([-np.pi / 4, np.pi / 4, 0.0, 0.0, np.pi / 4, -np.pi / 4])

REQUIRED = ("t_s", "mode", "mag_raw_uT", "B_body_true_uT", "mag_T_final", "mag_bias_final_uT", "sun_meas",
            "sun_body_true", "lit_fraction", "diode_C0", "diode_alpha0", "diode_eps0", "diode_C_final",
            "diode_alpha_final", "diode_eps_final", "q_est", "q_true", "est_ready")


class RecordError(ValueError):
    pass


# ---------------------------------------------------------------------------- primitives
def angle_deg(a, b):
    """Angle in degrees between the rows of a and b (n,3) (atan2 form, accurate near 0 and 180)."""
    a = np.atleast_2d(np.asarray(a, float))
    b = np.atleast_2d(np.asarray(b, float))
    c = np.linalg.norm(np.cross(a, b), axis=1)
    d = np.sum(a * b, axis=1)
    return np.degrees(np.arctan2(c, d))


def diode_normals(alpha, eps):
    """Thesis Eq. 5.16 normals as rows (6,3)."""
    alpha = np.asarray(alpha, float)
    eps = np.asarray(eps, float)
    return np.stack([np.cos(eps) * np.cos(alpha), np.cos(eps) * np.sin(alpha), np.sin(eps)], axis=1)


def mag_T(s, zeta):
    """Thesis Eq. 3.11: T from scale factors s = (a, b, c) and angles zeta = (rho, lambda, phi), rad."""
    a, b, c = s
    rho, lam, phi = zeta
    return np.array([[a, 0.0, 0.0],
                     [b * math.sin(rho), b * math.cos(rho), 0.0],
                     [c * math.sin(lam), c * math.sin(phi) * math.cos(lam), c * math.cos(phi) * math.cos(lam)]])


def correct_mag(raw, T, bias):
    """T^-1 (B~ - b) for rows (n,3)."""
    raw = np.atleast_2d(np.asarray(raw, float))
    return np.linalg.solve(np.asarray(T, float), (raw - np.asarray(bias, float)).T).T


def ls_sun_vector(I, C, alpha, eps, albedo=None, threshold=0.0, pairs=False):
    """The thesis code's least-squares diode Sun vector for rows I (n,6) -> (n,3) unit (NaN if none).

    I/C, keep the diodes with I > 0, s = (N^T N)^-1 N^T I, normalise; if the lit set
    is singular (fewer than 3 independent normals), use all six diodes.
    ``albedo`` (n,6), optional: subtracted after the division (I/C - a), the
    flight's albedo removal (sunsensor.sun_vector step 1). ``threshold``: keep the
    diodes with I > threshold (the thesis code: 0). ``pairs``: the flight's rule for
    the opposite pairs (0,1), (2,3), (4,5): when both are above the threshold only the
    brighter is kept (opposite faces cannot both see the Sun; the dimmer reads albedo)."""
    I = np.atleast_2d(np.asarray(I, float)) / np.asarray(C, float)[None, :]
    if albedo is not None:
        I = I - np.atleast_2d(np.asarray(albedo, float))
    N = diode_normals(alpha, eps)
    out = np.full((I.shape[0], 3), np.nan)
    lit = I > threshold
    if pairs:
        for a, b in ((0, 1), (2, 3), (4, 5)):
            both = lit[:, a] & lit[:, b]
            lit[both & (I[:, a] >= I[:, b]), b] = False
            lit[both & (I[:, a] < I[:, b]), a] = False
    for k in range(I.shape[0]):
        m = lit[k]
        Nm = N[m]
        A = Nm.T @ Nm
        if m.sum() >= 3 and np.linalg.matrix_rank(A) == 3:
            s = np.linalg.solve(A, Nm.T @ I[k, m])
        else:
            A = N.T @ N
            s = np.linalg.solve(A, N.T @ I[k])
        n = np.linalg.norm(s)
        if n > 0 and np.isfinite(n):
            out[k] = s / n
    return out


def _rot(q):
    q = np.atleast_2d(np.asarray(q, float))
    return Rotation.from_quat(q[:, [1, 2, 3, 0]])   # scipy is scalar-last


def attitude_error(q_est, q_true):
    """-> (angle_deg exact, cayley_norm ||g||) for rows (n,4).

    Error rotation R_true^-1 R_est (body-frame error, thesis Cayley q_e = L(q_true)^T q_est),
    g = q_e,v / q_e,s, ||g|| = tan(theta/2); the exact angle theta = 2 atan ||g||."""
    r = _rot(q_true).inv() * _rot(q_est)
    qe = r.as_quat()                                 # x, y, z, w
    g = np.linalg.norm(qe[:, :3], axis=1) / np.abs(qe[:, 3])
    return np.degrees(r.magnitude()), g


def attitude_error_vector(q_est, q_true):
    """Body-frame error rotation vector (n,3), rad (R_est = R_true exp([e]x))."""
    return (_rot(q_true).inv() * _rot(q_est)).as_rotvec()


# ---------------------------------------------------------------------------- record handling
def _modes(rec):
    m = np.asarray(rec["mode"])
    if m.dtype.kind in "iu":
        names = rec.get("mode_names")
        if names is None:
            raise RecordError("record: 'mode' holds ints but 'mode_names' is missing")
        m = np.array([names[int(i)] for i in m])
    return m.astype(str)


def check_record(rec):
    missing = [k for k in REQUIRED if k not in rec]
    if missing:
        raise RecordError("record is missing %s" % ", ".join(missing))
    n = len(rec["t_s"])
    if n == 0:
        raise RecordError("record has no cycles (t_s is empty)")
    for k, shape in (("mag_raw_uT", (n, 3)), ("B_body_true_uT", (n, 3)), ("sun_meas", (n, 6)),
                     ("sun_body_true", (n, 3)), ("q_est", (n, 4)), ("q_true", (n, 4)), ("lit_fraction", (n,)),
                     ("est_ready", (n,)), ("mode", (n,))):
        if np.shape(rec[k]) != shape:
            raise RecordError("record: %s has shape %s, expected %s" % (k, np.shape(rec[k]), shape))
    return n


def _ms(x):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.mean(x)) if len(x) else float("nan")


def _rms(x):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if len(x) else float("nan")


# ---------------------------------------------------------------------------- the metrics
def thesis_metrics(rec):
    """Table 5.4 rows as the thesis code computed them -> dict of floats (degrees unless noted)."""
    check_record(rec)
    mode = _modes(rec)
    out = {}
    # --- magnetic field vector
    sel = mode == "MAG_CAL"
    out["field_phase"] = "MAG_CAL" if sel.any() else "all"
    if not sel.any():
        sel = np.ones(len(mode), bool)
    raw = np.asarray(rec["mag_raw_uT"], float)[sel]
    Bt = np.asarray(rec["B_body_true_uT"], float)[sel]
    out["field_initial_deg"] = _ms(angle_deg(raw, Bt))
    out["field_final_deg"] = _ms(angle_deg(correct_mag(raw, rec["mag_T_final"], rec["mag_bias_final_uT"]), Bt))
    out["field_n"] = int(sel.sum())
    # --- sun vector (whole run, in-sample)
    I = np.asarray(rec["sun_meas"], float)
    sel = np.linalg.norm(I, axis=1) > SUN_NORM_MIN
    st = np.asarray(rec["sun_body_true"], float)[sel]
    s0 = ls_sun_vector(I[sel], rec["diode_C0"], rec["diode_alpha0"], rec["diode_eps0"])
    s1 = ls_sun_vector(I[sel], rec["diode_C_final"], rec["diode_alpha_final"], rec["diode_eps_final"])
    out["sun_initial_deg"] = _ms(angle_deg(s0, st)) if sel.any() else float("nan")
    out["sun_final_deg"] = _ms(angle_deg(s1, st)) if sel.any() else float("nan")
    out["sun_n"] = int(sel.sum())
    # diagnostic (not a thesis row): the same metric with the TRUE diode parameters, i.e. the floor
    # set by noise and unremoved albedo (optional record keys diode_C_true, diode_alpha_true, diode_eps_true)
    out["sun_truecal_deg"] = float("nan")
    if sel.any() and all(k in rec for k in ("diode_C_true", "diode_alpha_true", "diode_eps_true")):
        s2 = ls_sun_vector(I[sel], rec["diode_C_true"], rec["diode_alpha_true"], rec["diode_eps_true"])
        out["sun_truecal_deg"] = _ms(angle_deg(s2, st))
    # not a thesis row: the same metric with the flight's lit threshold (I~ > 0.05 instead of
    # I~ > 0: with clipped diodes, a dark diode whose noise is positive joins the fit as
    # n^T s = 0 and drags s; see the module docstring) and its on-board albedo (at its
    # attitude estimate) removed, on the cycles where the flight had it (record key albedo_est)
    out.update(sun_albrm_initial_deg=float("nan"), sun_albrm_final_deg=float("nan"),
               sun_albrm_truecal_deg=float("nan"), sun_albrm_n=0)
    if "albedo_est" in rec:
        A = np.asarray(rec["albedo_est"], float)
        sa = sel & np.all(np.isfinite(A), axis=1)
        if sa.any():
            Ia, Aa = I[sa], A[sa]
            sta = np.asarray(rec["sun_body_true"], float)[sa]
            out["sun_albrm_n"] = int(sa.sum())
            th = LIT_THRESHOLD
            out["sun_albrm_initial_deg"] = _ms(angle_deg(
                ls_sun_vector(Ia, rec["diode_C0"], rec["diode_alpha0"], rec["diode_eps0"], Aa, th, True), sta))
            out["sun_albrm_final_deg"] = _ms(angle_deg(
                ls_sun_vector(Ia, rec["diode_C_final"], rec["diode_alpha_final"], rec["diode_eps_final"], Aa, th, True),
                sta))
            if all(k in rec for k in ("diode_C_true", "diode_alpha_true", "diode_eps_true")):
                out["sun_albrm_truecal_deg"] = _ms(angle_deg(
                    ls_sun_vector(Ia, rec["diode_C_true"], rec["diode_alpha_true"], rec["diode_eps_true"], Aa, th, True),
                    sta))
    # --- attitude
    ready = np.asarray(rec["est_ready"], bool)
    dc = np.nonzero((mode == "DIODE_CAL") & ready)[0]
    nan = float("nan")
    out.update(att_initial_deg=nan, att_initial_exact_deg=nan, att_final_deg=nan, att_final_exact_deg=nan,
               att_final_cayley=nan, att_final_t_s=nan)
    if len(dc):
        qe, qt = np.asarray(rec["q_est"], float), np.asarray(rec["q_true"], float)
        ang, g = attitude_error(qe[dc[:1]], qt[dc[:1]])
        out["att_initial_deg"] = float(np.degrees(2.0 * g[0]))
        out["att_initial_exact_deg"] = float(ang[0])
        # last contiguous DIODE_CAL block: its last N_LAST ready cycles
        last = dc[-N_LAST:]
        ang, g = attitude_error(qe[last], qt[last])
        out["att_final_deg"] = float(np.mean(np.degrees(2.0 * g)))
        out["att_final_exact_deg"] = float(np.mean(ang))
        out["att_final_cayley"] = float(np.mean(g))
        out["att_final_t_s"] = float(np.asarray(rec["t_s"], float)[last[-1]])
    return out


def honest_metrics(rec):
    """RMS over the final orbit, sunlit and eclipse separately -> dict (degrees)."""
    n = check_record(rec)
    t = np.asarray(rec["t_s"], float)
    T = float(rec.get("orbit_period_s", DEFAULT_ORBIT_S) or DEFAULT_ORBIT_S)
    last = t >= t[-1] - T
    lit = np.asarray(rec["lit_fraction"], float)
    groups = {"sun": last & (lit >= LIT_SUN), "ecl": last & (lit <= LIT_ECL)}
    out = {"final_orbit_s": float(min(T, t[-1] - t[0]))}
    mag = np.asarray(rec.get("mag_body_uT", None) if "mag_body_uT" in rec else
                     correct_mag(rec["mag_raw_uT"], rec["mag_T_final"], rec["mag_bias_final_uT"]), float)
    ef = angle_deg(mag, rec["B_body_true_uT"])
    if "sun_body_est" in rec:
        se = np.asarray(rec["sun_body_est"], float)
        valid = np.asarray(rec.get("sun_valid", np.ones(n, bool)), bool) & (np.linalg.norm(se, axis=1) > 0)
    else:
        se = ls_sun_vector(rec["sun_meas"], rec["diode_C_final"], rec["diode_alpha_final"], rec["diode_eps_final"])
        valid = np.isfinite(se[:, 0])
    es = np.full(n, np.nan)
    es[valid] = angle_deg(se[valid], np.asarray(rec["sun_body_true"], float)[valid])
    ready = np.asarray(rec["est_ready"], bool)
    ea = np.full(n, np.nan)
    if ready.any():
        ea[ready] = attitude_error(np.asarray(rec["q_est"], float)[ready], np.asarray(rec["q_true"], float)[ready])[0]
    for g, m in groups.items():
        out["field_rms_%s_deg" % g] = _rms(ef[m])
        out["att_rms_%s_deg" % g] = _rms(ea[m])
        out["n_%s" % g] = int(m.sum())
    # the Sun direction the attitude estimate implies, Q(q^)^T s_N (flight's own Sun model):
    # what pointing uses; defined in eclipse too
    if "sun_eci_model" in rec and ready.any():
        sN = np.asarray(rec["sun_eci_model"], float)
        ok = ready & (np.linalg.norm(sN, axis=1) > 0.5)
        eq = np.full(n, np.nan)
        if ok.any():
            sB = _rot(np.asarray(rec["q_est"], float)[ok]).inv().apply(sN[ok])
            eq[ok] = angle_deg(sB, np.asarray(rec["sun_body_true"], float)[ok])
        for g, m in groups.items():
            out["sun_att_rms_%s_deg" % g] = _rms(eq[m])
    out["sun_rms_sun_deg"] = _rms(es[groups["sun"]])
    out["sun_valid_frac_sun"] = float(np.mean(np.isfinite(es[groups["sun"]]))) if groups["sun"].any() else float("nan")
    out["att_rms_all_deg"] = _rms(ea[last])
    out["att_ready_frac"] = float(np.mean(ready[last]))
    return out


def run_metrics(rec):
    """thesis_metrics and honest_metrics merged (keys are distinct)."""
    d = thesis_metrics(rec)
    d.update(honest_metrics(rec))
    return d


THESIS_TABLE = {   # Table 5.4: (initial mean, sigma), (final mean, sigma), degrees
    "field": ((8.04, 3.24), (0.26, 0.09)),
    "sun": ((7.33, 1.8), (2.85, 0.77)),
    "attitude": ((8.97, 4.23), (1.07, 0.52)),
}
ISSUE_TARGET = {"field": 0.2, "sun": 1.5, "attitude": 0.5}


def summarize(per_run):
    """Mean and (sample) sigma over runs for each numeric key -> {key: (mean, std, n)}."""
    keys = sorted({k for r in per_run for k, v in r.items() if isinstance(v, (int, float)) and not isinstance(v, bool)})
    out = {}
    for k in keys:
        x = np.array([float(r[k]) for r in per_run if k in r and r[k] is not None], float)
        x = x[np.isfinite(x)]
        if len(x) == 0:
            out[k] = (float("nan"), float("nan"), 0)
        else:
            out[k] = (float(np.mean(x)), float(np.std(x, ddof=1)) if len(x) > 1 else 0.0, int(len(x)))
    return out
