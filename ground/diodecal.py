"""Sun-sensor (diode) calibration from recorded HITL testbed data.

Estimates each diode's scale ``C_j``, azimuth ``alpha_j`` and elevation ``eps_j`` of the
thesis's diode model (section 5, Eqs. 5.15-5.16)::

    I_j = C_j * max(0, n_j^T s_B),   n_j = [cos eps_j cos alpha_j, cos eps_j sin alpha_j, sin eps_j]

(the albedo term is absent in the light box) by robust nonlinear least squares
(``scipy.optimize.least_squares``) from a recording of the true body Sun vector and the six
diode readings per sample, and scores the Sun vector the flight code computes from the
readings, before (nominal parameters) and after.

Recording format (``../shared/data/hitl/README.md``): CSV with a header and the columns
``run, k, t_s, s_body_x, s_body_y, s_body_z, lux_px, lux_mx, lux_py, lux_my, lux_pz, lux_mz``.
``s_body`` is in the testbed's cube frame, whose axes are the outward normals of the panels
carrying the six diodes, i.e. the PyCubed *panel frame* P of ``boards/pycubed/pycubed_def.py``.

Frames and diode order.  The flight's diode order is +X, -X, +Y, -Y, +Z, -Z of the panel frame
and its body frame is B = R_y(+45 deg) P (``pycubed_def.DCM_BP``), so that no nominal normal
sits on the azimuth singularity (thesis section 5).  The recording's column ``lux_px`` is
therefore flight diode 0, ``lux_mx`` diode 1, ... ``lux_mz`` diode 5 (same face, same order),
and every Sun vector is rotated ``s_B = DCM_BP s_P`` before fitting, so the fitted ``alpha``,
``eps`` are in the flight's body frame B and start from the flight's nominal values
(``adcs.sunsensor.ALPHA_NOMINAL``/``EPS_NOMINAL``).

What the recordings contain, and how it is handled:

* **dropouts**: rows whose six readings are all 0 (and whose Sun vector the host zeroed) are
  hardware dropouts; they are not used, but the Sun-vector trajectory is interpolated across
  gaps of at most ``MAX_GAP`` rows so that a lagged reading can still be paired with its
  Sun vector.
* **saturated / unreadable diodes**: the satellite script printed ``None`` (TSL2561 saturated,
  or a bus error) as 0.  A reading of exactly 0 whose diode read bright (above
  ``BRIGHT_FRAC`` of its 99th-percentile reading) on the previous used row is taken as such a
  reading: it is left out of the fit, and for the Sun vector it keeps that diode's previous
  reading, as the PyCubed board does with a saturated diode (``boards/pycubed/adcs_board.py``).
  The rule uses the readings only (no truth), so it applies equally to held-out data.
* **dark** readings (a face away from every lit LED: a few lux of stray light) stay in the fit
  as observations of ``max(0, n^T s) = 0``; the Sun vector ignores them through the flight's
  lit threshold.
* **lag**: the satellite slept 0.3 s a loop, the TSL2561 integrates 402 ms and the host
  stepped every 0.2 s, so a reading describes the Sun vector of a few rows earlier.  The lag
  ``L`` (whole samples) is estimated on the calibration data (:func:`estimate_lag`: the full
  fit at every lag 0..``max_lag`` on the same readings; among the lags it cannot tell apart,
  the one with the normals closest to nominal); reading row k is then paired with the Sun
  vector of row k - L.  The same lag (in seconds) is applied to held-out data.
* **repeated readings**: about 9 % of the lit readings repeat the previous row's value (the
  script's sample-and-hold); they are kept (leaving them out of the fit changed the held-out
  mean of day-2 runs 4-5 by 0.01 deg).

The Sun vector is scored with the flight's own ``adcs.sunsensor.sun_vector`` (brighter diode of
each opposite pair, lit threshold 0.05, least squares, opposite-face fallback), run on the strict
twin shim (``boards/twin/shimpath.activate()``), on readings converted to the flight's normalised
signal by one common scale ``unit_lux`` (the median over the diodes of their 99th-percentile
reading on the calibration data), i.e. ``I_j / unit_lux`` with ``C = 1`` before and
``C_j / unit_lux`` after.  "Before" is the thesis's uncalibrated baseline: one common scale and
the face normals (the un-rotated +-x, +-y, +-z of P are exactly the nominal alpha, eps in B).

Calibration store: :func:`write_cal_store` is the one function that writes the flight's
``/adcs_cal``, through the flight's own ``firmware/lib/adcs/calstore.py`` (record and
atomic save), so ground and flight cannot disagree on the format.  The
stored ``C`` is relative (mean 1 over the six diodes), because an LED box has no AM0 reference;
``unit_lux`` can be given to store ``C_j / unit_lux`` instead.
"""
import copy
import csv
import json
import math
import os

import numpy as np

COLUMNS = ("run", "k", "t_s", "s_body_x", "s_body_y", "s_body_z",
           "lux_px", "lux_mx", "lux_py", "lux_my", "lux_pz", "lux_mz")
LUX_COLUMNS = COLUMNS[6:]
UNIT_TOL = 1e-3            # |s| must be within 1 +- this (or exactly 0 on a dropout row)
MAX_GAP = 3                # dropout rows the Sun-vector trajectory is interpolated across
BRIGHT_FRAC = 0.25         # previous reading above this fraction of the diode's p99: a 0 is "None"
MIN_ROWS = 30              # fewer usable rows than this cannot calibrate 18 parameters
MAX_LAG = 6                # lags tried, 0..MAX_LAG samples
CAL_STORE_VERSION = 1

_C45 = math.cos(math.pi / 4.0)
# R_y(+45 deg): panel frame P -> flight body frame B (boards/pycubed/pycubed_def.py DCM_BP)
DCM_BP = np.array([[_C45, 0.0, _C45], [0.0, 1.0, 0.0], [-_C45, 0.0, _C45]])
# flight nominal normals (adcs.sunsensor, boards/README.md): R_y(45 deg)(+-x, +-y, +-z)
ALPHA_NOMINAL = np.array([0.0, math.pi, 0.5 * math.pi, -0.5 * math.pi, 0.0, math.pi])
EPS_NOMINAL = np.array([-0.25, 0.25, 0.0, 0.0, 0.25, -0.25]) * math.pi


class RecordingError(ValueError):
    """A recording the calibration cannot use; the message names the file, row and problem."""


# ----------------------------------------------------------------------------- reading
class Recording:
    """A validated recording: arrays over rows, in file order."""

    def __init__(self, path, line, run, k, t_s, s_panel, lux):
        self.path = path
        self.line = line            # file line number of each row (header = line 1)
        self.run = run
        self.k = k
        self.t_s = t_s
        self.s_panel = s_panel      # (n, 3) true Sun vector, testbed cube = panel frame
        self.lux = lux              # (n, 6) readings, flight diode order
        self.dropout = np.all(lux == 0.0, axis=1)

    def __len__(self):
        return len(self.k)

    def subset(self, rows):
        rows = np.asarray(rows)
        return Recording(self.path, self.line[rows], self.run[rows], self.k[rows], self.t_s[rows],
                         self.s_panel[rows], self.lux[rows])

    def dt_s(self):
        # host step (s): t_s / k over the rows with k > 0 (median, robust to a stray row)
        m = self.k > 0
        if not np.any(m):
            return 0.2
        return float(np.median(self.t_s[m] / self.k[m]))


def load_recording(path, unit_tol=UNIT_TOL):
    """Read and validate a recording; raise :class:`RecordingError` naming the row and problem."""
    name = os.fspath(path)
    try:
        f = open(name, newline="")
    except OSError as e:
        raise RecordingError("%s: cannot open (%s)" % (name, e.strerror or e)) from None
    with f:
        try:
            rows = list(csv.reader(f))
        except (csv.Error, UnicodeDecodeError) as e:
            raise RecordingError("%s: not a readable CSV file (%s)" % (name, e)) from None
    # skip blank lines but keep file line numbers
    numbered = [(i + 1, r) for i, r in enumerate(rows) if r and any(c.strip() for c in r)]
    if not numbered:
        raise RecordingError("%s: empty file (expected a header with the columns %s)" % (name, ", ".join(COLUMNS)))
    hline, header = numbered[0]
    header = [h.strip() for h in header]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise RecordingError("%s line %d: header lacks the column(s) %s (expected %s)"
                             % (name, hline, ", ".join(missing), ", ".join(COLUMNS)))
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise RecordingError("%s line %d: duplicate column(s) %s" % (name, hline, ", ".join(dup)))
    data = numbered[1:]
    if not data:
        raise RecordingError("%s: no data rows after the header" % name)
    col = [header.index(c) for c in COLUMNS]
    n = len(data)
    vals = np.empty((n, len(COLUMNS)))
    lines = np.empty(n, dtype=int)
    for i, (ln, r) in enumerate(data):
        if len(r) != len(header):
            raise RecordingError("%s line %d: %d cells, the header has %d" % (name, ln, len(r), len(header)))
        for jj, c in enumerate(col):
            cell = r[c].strip()
            try:
                v = float(cell)
            except ValueError:
                raise RecordingError("%s line %d: column %s is %r, not a number"
                                     % (name, ln, COLUMNS[jj], r[c])) from None
            if not math.isfinite(v):
                raise RecordingError("%s line %d: column %s is %s (must be finite)"
                                     % (name, ln, COLUMNS[jj], cell))
            vals[i, jj] = v
        lines[i] = ln
    run, k, t_s = vals[:, 0], vals[:, 1], vals[:, 2]
    s = vals[:, 3:6]
    lux = vals[:, 6:12]
    for i in range(n):
        ln = lines[i]
        if k[i] != int(k[i]) or k[i] < 0:
            raise RecordingError("%s line %d: k = %s must be a non-negative whole number" % (name, ln, data[i][1][col[1]]))
        if run[i] != int(run[i]):
            raise RecordingError("%s line %d: run = %g must be a whole number" % (name, ln, run[i]))
        neg = np.nonzero(lux[i] < 0.0)[0]
        if len(neg):
            j = neg[0]
            raise RecordingError("%s line %d: %s = %g lux is negative (readings are >= 0)"
                                 % (name, ln, LUX_COLUMNS[j], lux[i, j]))
        nrm = float(np.sqrt(np.dot(s[i], s[i])))
        drop = bool(np.all(lux[i] == 0.0))
        if not (abs(nrm - 1.0) <= unit_tol or (drop and nrm == 0.0)):
            raise RecordingError("%s line %d: Sun vector (%g, %g, %g) has norm %.6f, not 1 within %g%s"
                                 % (name, ln, s[i, 0], s[i, 1], s[i, 2], nrm, unit_tol,
                                    "" if drop else " (only a dropout row, all readings 0, may have a zero vector)"))
    # within a run, k must increase and t_s follow it
    for r in np.unique(run):
        idx = np.nonzero(run == r)[0]
        kk = k[idx]
        bad = np.nonzero(np.diff(kk) <= 0)[0]
        if len(bad):
            i = idx[bad[0] + 1]
            raise RecordingError("%s line %d: run %d has k = %d after k = %d (k must increase within a run)"
                                 % (name, lines[i], int(r), int(k[i]), int(k[idx[bad[0]]])))
        bad = np.nonzero(np.diff(t_s[idx]) <= 0)[0]
        if len(bad):
            i = idx[bad[0] + 1]
            raise RecordingError("%s line %d: run %d has t_s = %g after %g (time must increase)"
                                 % (name, lines[i], int(r), t_s[i], t_s[idx[bad[0]]]))
    rec = Recording(name, lines, run.astype(int), k.astype(int), t_s, s, lux)
    nvalid = int(np.sum(~rec.dropout))
    if nvalid < MIN_ROWS:
        raise RecordingError("%s: only %d rows with readings (all-zero rows are dropouts); at least %d are needed"
                             % (name, nvalid, MIN_ROWS))
    return rec


# ----------------------------------------------------------------------------- model
def normals(alpha, eps):
    """Unit normals (thesis Eq. 5.16) as rows, body frame B."""
    alpha = np.asarray(alpha, float)
    eps = np.asarray(eps, float)
    ce = np.cos(eps)
    return np.stack([ce * np.cos(alpha), ce * np.sin(alpha), np.sin(eps)], axis=-1)


def predict(C, alpha, eps, s_body):
    """Readings of the model ``C_j max(0, n_j^T s)`` (thesis Eq. 5.15 without albedo), (n, 6)."""
    return np.asarray(C) * np.maximum(0.0, np.asarray(s_body) @ normals(alpha, eps).T)


class Params:
    def __init__(self, C, alpha, eps):
        self.C = np.asarray(C, float)
        self.alpha = np.asarray(alpha, float)
        self.eps = np.asarray(eps, float)


def nominal_params(unit_lux):
    return Params(np.full(6, float(unit_lux)), ALPHA_NOMINAL.copy(), EPS_NOMINAL.copy())


# ----------------------------------------------------------------------------- preparation
def _sun_trajectory(rec):
    """Body-frame (B) true Sun vector at every row, interpolated across dropout gaps of at most
    MAX_GAP rows within a run; NaN where unknown.  Keyed by (run, k)."""
    out = {}
    for r in np.unique(rec.run):
        idx = np.nonzero((rec.run == r) & ~rec.dropout)[0]
        if len(idx) == 0:
            continue
        kk = rec.k[idx]
        sv = rec.s_panel[idx]
        for a in range(len(idx)):
            out[(r, int(kk[a]))] = sv[a]
            if a + 1 < len(idx):
                gap = kk[a + 1] - kk[a]
                if 1 < gap <= MAX_GAP + 1:
                    for m in range(1, gap):
                        w = m / gap
                        v = (1.0 - w) * sv[a] + w * sv[a + 1]
                        out[(r, int(kk[a] + m))] = v / np.linalg.norm(v)
    return {key: DCM_BP @ v for key, v in out.items()}


def mark_invalid(rec, p99=None):
    """(held readings, invalid mask): a 0 reading after a bright one (above BRIGHT_FRAC of the
    diode's p99 reading) is a ``None`` of the satellite script (saturated TSL2561 / bus error);
    it keeps the previous reading, as the PyCubed board does.  Uses readings only."""
    lux = rec.lux.copy()
    bad = np.zeros(lux.shape, bool)
    if p99 is None:
        p99 = diode_p99(rec)
    for r in np.unique(rec.run):
        idx = np.nonzero((rec.run == r) & ~rec.dropout)[0]
        for a in range(1, len(idx)):
            i, h = idx[a], idx[a - 1]
            for j in range(6):
                if lux[i, j] == 0.0 and (lux[h, j] > BRIGHT_FRAC * p99[j] or bad[h, j]):
                    lux[i, j] = lux[h, j]
                    bad[i, j] = True
    return lux, bad


def diode_p99(rec):
    v = rec.lux[~rec.dropout]
    return np.array([max(float(np.percentile(v[:, j], 99)), 1e-9) for j in range(6)])


class Samples:
    """Readings paired with the Sun vector ``lag`` rows earlier: ``lux`` (n, 6) as used for the
    Sun vector (invalid ones held), ``fit_mask`` (n, 6) readings usable in the fit, ``s_body``
    (n, 3) true Sun vector in B, ``rows`` indices into the recording."""

    def __init__(self, rec, lag, p99=None):
        traj = _sun_trajectory(rec)
        held, bad = mark_invalid(rec, p99)
        rows, s = [], []
        for i in np.nonzero(~rec.dropout)[0]:
            v = traj.get((rec.run[i], int(rec.k[i]) - lag))
            if v is None:
                continue
            rows.append(i)
            s.append(v)
        self.rec = rec
        self.lag = lag
        self.rows = np.array(rows, dtype=int)
        self.lux = held[self.rows] if rows else np.zeros((0, 6))
        self.fit_mask = ~bad[self.rows] if rows else np.zeros((0, 6), bool)
        self.s_body = np.array(s) if s else np.zeros((0, 3))
        self.n_invalid = int(np.sum(bad[self.rows])) if rows else 0

    def __len__(self):
        return len(self.rows)


# ----------------------------------------------------------------------------- fitting
SIGMA_I = 0.01             # reading noise, fraction of unit_lux (thesis Table 5.3: sun sensor 0.01)
F_SCALE = 2.0              # robust-loss scale, in units of SIGMA_I (beyond 2 sigma: soft L1)
SIGMA_ANGLE = math.radians(4.0)   # prior on alpha, eps about nominal (thesis Table 5.1: 4 deg)
ANGLE_BOUND = math.radians(30.0)


def fit(samples, unit_lux, init=None, prior=True, fix_angles=False):
    """Robust nonlinear least squares of (C, alpha, eps), 18 parameters (MAP with a prior).

    Data residuals ``(C_j max(0, n_j^T s) - I_j) / (SIGMA_I unit_lux)`` over the usable readings
    (Eq. 5.15 without albedo, Jacobian Eqs. 5.19-5.21), soft-L1 loss with scale F_SCALE; prior
    residuals ``(alpha_j - alpha_nom_j) / SIGMA_ANGLE`` and the same for eps (the thesis's initial
    uncertainty, Table 5.1), so a diode the recording seldom lights stays near nominal and a
    reading lag is not absorbed by tilting the normals.  alpha, eps bounded to +-30 deg of
    nominal, C > 0.  ``fix_angles``: fit C only, with the nominal normals (True) or those of
    the given Params (used to find the lag).
    Returns (Params, scipy result); ``result.n_data`` = data residuals."""
    from scipy.optimize import least_squares

    S = samples.s_body
    I = samples.lux / unit_lux
    M = samples.fit_mask
    nd = int(np.sum(M))
    wp = 1.0 if prior else 0.0
    if init is None:
        # initial scale per diode: linear least squares on the nominal normals
        g = np.maximum(0.0, S @ normals(ALPHA_NOMINAL, EPS_NOMINAL).T)
        c0 = np.array([max(float(np.sum(g[M[:, j], j] * I[M[:, j], j]) / max(np.sum(g[M[:, j], j] ** 2), 1e-9)), 0.05)
                       for j in range(6)])
        p0 = np.concatenate([c0, ALPHA_NOMINAL, EPS_NOMINAL])
    else:
        p0 = np.concatenate([init.C / unit_lux, init.alpha, init.eps])
    ang0 = np.concatenate([ALPHA_NOMINAL, EPS_NOMINAL])

    def resid(p):
        r = (predict(p[:6], p[6:12], p[12:], S) - I)[M] / SIGMA_I
        return np.concatenate([r, wp * (p[6:] - ang0) / SIGMA_ANGLE])

    def jac(p):
        C, a, e = p[:6], p[6:12], p[12:]
        ce, se, ca, sa = np.cos(e), np.sin(e), np.cos(a), np.sin(a)
        N = np.stack([ce * ca, ce * sa, se], axis=-1)
        dots = S @ N.T
        on = dots > 0.0
        dA = np.stack([-ce * sa, ce * ca, np.zeros(6)], axis=-1)       # Eq. 5.20
        dE = np.stack([-se * ca, -se * sa, ce], axis=-1)               # Eq. 5.21 (correct form)
        n = len(S)
        Jfull = np.zeros((n, 6, 18))
        for j in range(6):
            Jfull[:, j, j] = np.where(on[:, j], dots[:, j], 0.0)          # Eq. 5.19
            Jfull[:, j, 6 + j] = np.where(on[:, j], C[j] * (S @ dA[j]), 0.0)
            Jfull[:, j, 12 + j] = np.where(on[:, j], C[j] * (S @ dE[j]), 0.0)
        Jp = np.zeros((12, 18))
        Jp[:, 6:] = np.eye(12) * (wp / SIGMA_ANGLE)
        return np.concatenate([Jfull[M] / SIGMA_I, Jp])

    if fix_angles is not False:
        fa = (ALPHA_NOMINAL, EPS_NOMINAL) if fix_angles is True else (fix_angles.alpha, fix_angles.eps)
        ga = S @ normals(fa[0], fa[1]).T
        gp = np.maximum(0.0, ga)

        def resid_c(c):
            return ((c * gp - I)[M]) / SIGMA_I

        def jac_c(c):
            Jf = np.zeros((len(S), 6, 6))
            for j in range(6):
                Jf[:, j, j] = gp[:, j]
            return Jf[M] / SIGMA_I

        res = least_squares(resid_c, np.maximum(p0[:6], 1e-3), jac=jac_c, bounds=(1e-3, np.inf),
                            loss="soft_l1", f_scale=F_SCALE, x_scale="jac", max_nfev=200, tr_solver="lsmr")
        res.n_data = nd
        return Params(res.x * unit_lux, np.array(fa[0], float), np.array(fa[1], float)), res
    lo = np.concatenate([np.full(6, 1e-3), ALPHA_NOMINAL - ANGLE_BOUND, EPS_NOMINAL - ANGLE_BOUND])
    hi = np.concatenate([np.full(6, np.inf), ALPHA_NOMINAL + ANGLE_BOUND, EPS_NOMINAL + ANGLE_BOUND])
    p0 = np.clip(p0, lo + 1e-9, np.where(np.isfinite(hi), hi - 1e-9, np.inf))
    res = least_squares(resid, p0, jac=jac, bounds=(lo, hi), loss="soft_l1", f_scale=F_SCALE,
                        x_scale="jac", max_nfev=200, tr_solver="lsmr")
    res.n_data = nd
    p = res.x
    return Params(p[:6] * unit_lux, p[6:12], p[12:]), res


def model_cost(samples, params, unit_lux):
    """Mean soft-L1 cost per usable reading of fixed parameters on ``samples`` (as in :func:`fit`)."""
    r = ((predict(params.C, params.alpha, params.eps, samples.s_body) - samples.lux)[samples.fit_mask]
         / (SIGMA_I * unit_lux))
    z = (r / F_SCALE) ** 2
    return float(np.mean(F_SCALE ** 2 * (np.sqrt(1.0 + z) - 1.0))) if len(r) else float("nan")


def mean_cost(res):
    """Robust cost (data + prior) per data residual of a fit (comparable across lags)."""
    return float(res.cost) / max(getattr(res, "n_data", len(res.fun)), 1)


def _restrict(smp, rows):
    """The samples of ``smp`` at the recording rows ``rows`` (a subset of smp.rows)."""
    i = np.searchsorted(smp.rows, rows)
    t = copy.copy(smp)
    t.rows = smp.rows[i]
    t.lux = smp.lux[i]
    t.fit_mask = smp.fit_mask[i]
    t.s_body = smp.s_body[i]
    t.n_invalid = int(np.sum(~t.fit_mask))
    return t


def tilt_rms_deg(params):
    d = np.concatenate([params.alpha - ALPHA_NOMINAL, params.eps - EPS_NOMINAL])
    return float(np.degrees(np.sqrt(np.mean(d * d))))


LAG_DCHI2 = 4.0            # lags whose fit is within this chi^2 of the best cannot be told apart (2 sigma)


def estimate_lag(rec, unit_lux, max_lag=MAX_LAG, p99=None):
    """(lag, table) with the lag in whole samples and table = {lag: (cost per reading, tilt rms deg)}.

    Every lag 0..max_lag is fitted in full (:func:`fit`) on the SAME readings (the rows usable
    at every lag, so that a row dropped at one lag does not favour it).  A lag shifts the Sun
    vector by about omega x s x lag; while the body rate omega_B stays nearly constant over
    the recording, that is one fixed rotation of every Sun vector, which a common rotation of
    the six normals absorbs exactly: lag and normal tilt are then not separable from the data
    (on day-2 run 5 the fit's cost is flat over lags 0..6).  So the lags whose cost is within
    LAG_DCHI2 (chi^2, with the noise scale estimated from the best fit) of the best are treated
    as equally likely and the one whose normals stay closest to nominal is taken (the prior:
    the diodes are mounted on the faces)."""
    smps = {}
    for lag in range(max_lag + 1):
        smp = Samples(rec, lag, p99)
        if len(smp) >= MIN_ROWS:
            smps[lag] = smp
    if not smps:
        raise RecordingError("%s: too few rows with a known Sun vector to estimate the reading lag" % rec.path)
    common = None
    for smp in smps.values():
        common = smp.rows if common is None else np.intersect1d(common, smp.rows)
    if len(common) < MIN_ROWS:
        raise RecordingError("%s: only %d rows usable at every lag 0..%d; give --lag or a smaller --max-lag"
                             % (rec.path, len(common), max_lag))
    table = {}
    costs = {}
    for lag, smp in smps.items():
        P, res = fit(_restrict(smp, common), unit_lux)
        costs[lag] = float(res.cost)
        table[lag] = (mean_cost(res), tilt_rms_deg(P))
        nd = res.n_data
    best = min(costs, key=lambda l: (costs[l], l))
    s2 = max(2.0 * costs[best] / max(nd, 1), 1e-12)          # residual variance (SIGMA_I units)
    cands = [l for l in costs if 2.0 * (costs[l] - costs[best]) / s2 <= LAG_DCHI2]
    lag = min(cands, key=lambda l: (table[l][1], l))
    return lag, table


# ----------------------------------------------------------------------------- scoring
def _flight():
    from boards.twin import shimpath
    shimpath.activate()
    from ulab import numpy as unp
    from adcs import sunsensor
    return unp, sunsensor


def sun_vectors(lux, params, unit_lux):
    """The flight's ``adcs.sunsensor.sun_vector`` (on the twin shim) for each row of ``lux``:
    (n, 3) array, NaN rows where the flight returns None."""
    unp, ss = _flight()
    C = unp.array([float(c) / unit_lux for c in params.C])
    nrm = ss.normals(unp.array([float(a) for a in params.alpha]), unp.array([float(e) for e in params.eps]))
    cur = unp.zeros(6)
    out = unp.zeros(3)
    res = np.full((len(lux), 3), np.nan)
    for i in range(len(lux)):
        for j in range(6):
            cur[j] = float(lux[i, j]) / unit_lux
        r = ss.sun_vector(cur, C, nrm, out=out)
        if r is not None:
            res[i] = (float(out[0]), float(out[1]), float(out[2]))
    return res


def angle_errors_deg(est, truth):
    d = np.sum(est * truth, axis=1) / (np.linalg.norm(est, axis=1) * np.linalg.norm(truth, axis=1))
    return np.degrees(np.arccos(np.clip(d, -1.0, 1.0)))


def summarize(err):
    """{'n', 'n_none', 'mean_deg', 'p95_deg', 'max_deg'}; rows without an estimate (None) are
    counted in n_none and left out of the statistics."""
    ok = np.isfinite(err)
    e = err[ok]
    if len(e) == 0:
        return {"n": int(len(err)), "n_none": int(np.sum(~ok)), "mean_deg": None, "p95_deg": None, "max_deg": None}
    return {"n": int(len(err)), "n_none": int(np.sum(~ok)), "mean_deg": float(np.mean(e)),
            "p95_deg": float(np.percentile(e, 95)), "max_deg": float(np.max(e))}


def score(samples, params, unit_lux):
    est = sun_vectors(samples.lux, params, unit_lux)
    return angle_errors_deg(est, samples.s_body)


# ----------------------------------------------------------------------------- splitting
def blocked_split(rec, holdout=0.3):
    """(calibration rows, held-out rows): in every run, the last ``holdout`` fraction of its rows
    (a contiguous block in time) is held out, the first part calibrates."""
    if not 0.0 < holdout < 1.0:
        raise ValueError("holdout fraction %g must be in (0, 1)" % holdout)
    cal, test = [], []
    for r in np.unique(rec.run):
        idx = np.nonzero(rec.run == r)[0]
        cut = int(round(len(idx) * (1.0 - holdout)))
        cal.extend(idx[:cut])
        test.extend(idx[cut:])
    return np.array(cal, dtype=int), np.array(test, dtype=int)


# ----------------------------------------------------------------------------- the whole job
class Result:
    pass


def calibrate(train, tests, max_lag=MAX_LAG, lag=None):
    """Calibrate on ``train`` (a Recording); score before/after in-sample and on each held-out
    Recording of ``tests`` (list, pooled).  ``lag``: fixed lag in samples, or None to estimate."""
    p99 = diode_p99(train)
    unit_lux = float(np.median(p99))
    R = Result()
    R.unit_lux = unit_lux
    if lag is None:
        R.lag, R.lag_table = estimate_lag(train, unit_lux, max_lag, p99)
    else:
        R.lag, R.lag_table = int(lag), {}
    dt = train.dt_s()
    R.dt_s = dt
    R.lag_s = R.lag * dt
    smp = Samples(train, R.lag, p99)
    if len(smp) < MIN_ROWS:
        raise RecordingError("%s: only %d rows usable at lag %d; at least %d are needed"
                             % (train.path, len(smp), R.lag, MIN_ROWS))
    R.params, R.fit_result = fit(smp, unit_lux)
    R.nominal = nominal_params(unit_lux)
    R.n_fit_rows = len(smp)
    R.n_fit_readings = int(np.sum(smp.fit_mask))
    R.n_invalid = smp.n_invalid
    R.figures = {"before": {}, "after": {}}
    R.errors = {"before": {"in_sample": score(smp, R.nominal, unit_lux)},
                "after": {"in_sample": score(smp, R.params, unit_lux)}}
    R.figures["before"]["in_sample"] = summarize(R.errors["before"]["in_sample"])
    R.figures["after"]["in_sample"] = summarize(R.errors["after"]["in_sample"])
    # the same figures without lag compensation (the thesis's pairing), for reference
    s0 = Samples(train, 0, p99)
    R.no_lag = {"before": summarize(score(s0, R.nominal, unit_lux)),
                "after": summarize(score(s0, R.params, unit_lux))}
    R.held_out_lag = {}
    R.no_lag_held_out = None
    if tests:
        eb, ea = [], []
        for t in tests:
            tl = int(round(R.lag_s / t.dt_s())) if t.dt_s() > 0 else R.lag
            st = Samples(t, tl, diode_p99(t))
            eb.append(score(st, R.nominal, unit_lux))
            ea.append(score(st, R.params, unit_lux))
            # diagnostic only: which alignment the held-out data itself prefers with the
            # calibrated parameters held fixed (model cost; not used for the figures)
            mc = {}
            for l2 in range(max_lag + 1):
                s2 = Samples(t, l2, diode_p99(t))
                if len(s2):
                    mc[l2] = model_cost(s2, R.params, unit_lux)
            best = (min(mc, key=mc.get), mc[min(mc, key=mc.get)]) if mc else None
            R.held_out_lag[t.path] = {"lag_used": tl, "rows": len(st), "best_lag_check": best[0] if best else None}
        e0b, e0a = [], []
        for t in tests:
            s0t = Samples(t, 0, diode_p99(t))
            e0b.append(score(s0t, R.nominal, unit_lux))
            e0a.append(score(s0t, R.params, unit_lux))
        R.no_lag_held_out = {"before": summarize(np.concatenate(e0b)), "after": summarize(np.concatenate(e0a))}
        R.errors["before"]["held_out"] = np.concatenate(eb)
        R.errors["after"]["held_out"] = np.concatenate(ea)
        R.figures["before"]["held_out"] = summarize(R.errors["before"]["held_out"])
        R.figures["after"]["held_out"] = summarize(R.errors["after"]["held_out"])
    return R


def plot_errors(path, R, title=""):
    """PNG: histograms of the Sun-vector error before/after, in-sample and held-out (cf. thesis
    Fig. 5.6, which is in-sample only)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    wheres = [w for w in ("in_sample", "held_out") if w in R.errors["after"]]
    fig, axs = plt.subplots(1, len(wheres), figsize=(5.2 * len(wheres), 3.6), squeeze=False)
    for a, w in zip(axs[0], wheres):
        eb = R.errors["before"][w]
        ea = R.errors["after"][w]
        top = max(float(np.nanpercentile(eb, 99)), float(np.nanpercentile(ea, 99)), 1.0)
        bins = np.linspace(0.0, top, 40)
        a.hist(eb[np.isfinite(eb)], bins=bins, alpha=0.6, label="before (nominal): mean %.2f deg" % np.nanmean(eb))
        a.hist(ea[np.isfinite(ea)], bins=bins, alpha=0.6, label="after: mean %.2f deg" % np.nanmean(ea))
        a.set_xlabel("Sun-vector error [deg]")
        a.set_ylabel("samples")
        a.set_title("%s (%d samples)" % (w.replace("_", "-"), len(ea)), fontsize=9)
        a.legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- the flight store
def _calstore():
    """The flight's calibration-store module (``adcs.calstore`` on ``adcs.persist``: plain
    Python, no ulab), imported from firmware/lib."""
    import sys
    lib = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "firmware", "lib")
    if lib not in sys.path:
        sys.path.append(lib)
    from adcs import calstore
    return calstore


def cal_store_dict(params, t_ns, unit_lux=None, base=None):
    """The flight calibration store (``adcs.calstore.record``):
    ``{"version": 1, "t_ns": int, "diode_C": [6], "diode_alpha": [6 rad], "diode_eps": [6 rad]}``,
    plus the ``mag_params`` of ``base`` (an existing store) when it has them.  ``C`` is stored
    relative (mean 1) unless ``unit_lux`` is given (then ``C_j / unit_lux``)."""
    C = np.asarray(params.C, float)
    Cs = C / unit_lux if unit_lux else C / float(np.mean(C))
    mp = None
    if base is not None and isinstance(base.get("mag_params"), list) and len(base["mag_params"]) == 9:
        mp = [float(x) for x in base["mag_params"]]
    return _calstore().record(int(t_ns), mp, [float(x) for x in Cs], [float(x) for x in params.alpha],
                              [float(x) for x in params.eps])


def write_cal_store(path, params, t_ns, unit_lux=None, merge=True):
    """Write the flight calibration store, record ``path`` of the flight's persistent store
    (``adcs/persist.py``: the files ``path.a``/``path.b``, CRC-32, sequence number; the board's
    record is ``/adcs_cal``), through the flight's own ``calstore.save``: the ONE place the store
    is written from the ground.  With ``merge``, an existing valid record's ``mag_params`` are
    kept.  Returns the dict."""
    cs = _calstore()
    base = None
    if merge:
        got, _ = cs.load(path)
        if got is not None and got.get("mag_params") is not None:
            base = {"mag_params": got["mag_params"]}
    d = cal_store_dict(params, t_ns, unit_lux, base)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    cs.save(path, d)
    return d


def now_t_ns():
    """Current UTC time as the board's t_ns (ns since J2000 12:00 UTC, UTC days of 86400 s)."""
    import time
    return time.time_ns() - 946728000 * 1000000000
