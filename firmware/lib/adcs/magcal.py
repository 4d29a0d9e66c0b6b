# Batch magnetometer calibration on board (thesis §2.3.1 and §5, Eqs. 2.10-2.13, 3.11, 5.2-5.4).
#
# Measurement model (Eq. 3.10/3.11, additive noise):  B~ = T B_B + beta + eta, with the lower-triangular
#     T = [[a, 0, 0], [b sin(rho), b cos(rho), 0], [c sin(lam), c sin(phi) cos(lam), c cos(phi) cos(lam)]].
# Attitude-independent: |T^-1 (B~ - beta)| = |B_B| = |B_pred|, so only the MAGNITUDE of the predicted
# field (on-board IGRF at the on-board position, inertial or body frame alike) is needed.  The lower-
# triangular form of T fixes the rotation that magnitude data cannot see (T and T*Q give the same
# magnitudes for any rotation Q); it is the sensor-frame convention of Eq. 3.11.
#
# Pipeline of solve():
#   1. checks: enough samples, enough field variation in the sensor frame (3x3 scatter of B~);
#   2. first guess:
#        "ellipsoid" (default): linear least squares on magnitudes, (B~-beta)^T M (B~-beta) = |B_pred|^2
#            with M = T^-T T^-1, i.e. B~^T M B~ - 2 v^T B~ + k = |B_pred|^2 (10 unknowns, linear).
#            M -> T^-1 by an upper-lower ("reverse Cholesky") factorisation, beta = M^-1 v.
#            Needs no attitude, unlike Eq. 5.4.
#        "body": the thesis's linear guess, Eqs. 5.2-5.4 (B~ = T B_pred + beta, linear in the entries
#            of T and beta); valid ONLY if the predicted fields given to add_sample() are body-frame
#            (attitude known).  With inertial predictions (the thesis code's defect #12) it is a poor
#            start that Gauss-Newton may or may not rescue.
#        "identity": T = I, beta = 0 (the thesis code's "ideal" initial estimate).
#   3. Gauss-Newton with backtracking (Armijo) line search on the magnitude cost (Eq. 2.13) over
#      p = [a, b, c, rho, lam, phi, x0, y0, z0].  Residual r_i = |B_pred,i| - |T^-1(B~_i - beta)|
#      (default; equal noise weight per sample, i.e. maximum likelihood for isotropic sensor noise)
#      or, with squared_cost=True, Eq. 2.13 literally: r_i = |B_pred,i|^2 - |T^-1(B~_i - beta)|^2.
#      Analytic Jacobian.  The 9x9 normal equations J^T J, J^T r are accumulated over blocks of
#      `chunk` samples (no 3n x 9 matrix, no QR: heap use does not grow with n), Jacobi-scaled to a
#      unit diagonal (against ulab's absolute 1.2e-7 epsilon) and solved by cholesky + two
#      solve_triangular on dense copies.  All fields are handled in units of the mean predicted
#      magnitude s, so every quantity is of order 1.
#   4. outliers: samples whose residual exceeds max(5 robust sigma (MAD), 1 uT) get weight 0, then
#      refine (at most 3 rounds);
#   5. quality gate: convergence, finite, plausible parameters, residual RMS; otherwise converged=False
#      with a reason string and the previous calibration stays active.
#
# Flight code: CircuitPython + ulab 6.5.3 only.
#
# Files: this one (MagCal: samples, correction, result; the public API), adcs/magcal_model.py (Eq. 3.11
# maps, cost pass and Jacobian, first guesses), adcs/magcal_solve.py (Gauss-Newton, outliers, quality
# gate, uncertainty).  Split so that no single file's compile peak is large on the device.
import math

from ulab import numpy as np

from adcs import magcal_solve as _solve
from adcs.magcal_model import (  # noqa: F401 - the REASON_* strings are part of this module's API
    REASON_DIVERGED, REASON_EMPTY, REASON_FEW, REASON_IMPLAUSIBLE, REASON_MAXITER, REASON_NONFINITE,
    REASON_OK, REASON_RESIDUAL, REASON_UNOBSERVED, REASON_VARIATION, _NP, _finite, _lower_inv, _t_from_params, cost_pass, n_eff)


class MagCalResult:
    # Outcome of MagCal.solve().  Always finite: on failure T = I, bias = 0, params nominal.
    #
    # T (3x3, Eq. 3.11), T_inv (3x3, lower), bias (3, uT), params (9: a, b, c, rho, lam, phi [rad],
    # x0, y0, z0 [uT]), params_sigma (9, 1-sigma from the final normal equations, same units),
    # converged (bool), iterations (int), residual_rms_uT (RMS of |B_pred| - |corrected B~|),
    # initial_rms_uT (same, at the first guess), reason (REASON_OK or the failure), n_samples,
    # first_guess (which first guess was used).

    def __init__(self):
        self.T = np.eye(3)
        self.T_inv = np.eye(3)
        self.bias = np.zeros(3)
        self.params = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        self.params_sigma = np.zeros(_NP)
        self.converged = False
        self.iterations = 0
        self.residual_rms_uT = 0.0
        self.initial_rms_uT = 0.0
        self.reason = REASON_EMPTY
        self.n_samples = 0
        self.n_outliers = 0
        self.first_guess = ""

    def _set(self, p, s):
        t = _t_from_params(p)
        ti = _lower_inv(t[0], t[1], t[2], t[3], t[4], t[5])
        self.T[0, 0] = t[0]
        self.T[1, 0] = t[1]
        self.T[1, 1] = t[2]
        self.T[2, 0] = t[3]
        self.T[2, 1] = t[4]
        self.T[2, 2] = t[5]
        self.T_inv[0, 0] = ti[0]
        self.T_inv[1, 0] = ti[1]
        self.T_inv[1, 1] = ti[2]
        self.T_inv[2, 0] = ti[3]
        self.T_inv[2, 1] = ti[4]
        self.T_inv[2, 2] = ti[5]
        for i in range(6):
            self.params[i] = p[i]
        for i in range(3):
            self.params[6 + i] = p[6 + i] * s
            self.bias[i] = p[6 + i] * s

    def __repr__(self):
        return "MagCalResult(converged=%s, reason=%r, iterations=%d, rms=%.3f uT, n=%d)" % (
            self.converged, self.reason, self.iterations, self.residual_rms_uT, self.n_samples)


class MagCal:
    # Batch magnetometer calibration (thesis §2.3.1, §5).
    #
    # cal = MagCal(n_max=200)
    # cal.add_sample(B_meas_uT, B_pred_uT)   # once a minute, coils off; -> bool accepted
    # res = cal.solve()                      # -> MagCalResult; applied if res.converged
    # cal.correct(B_meas_uT, out)            # out = T^-1 (B~ - beta) with the active calibration
    #
    # Parameters: n_max (storage), min_samples, min_spread (smallest std of B~ along any direction, as
    # a fraction of the RMS measured |B~|), first_guess ("ellipsoid" | "body" | "identity"),
    # squared_cost (Eq. 2.13 literally), max_iter, max_residual_uT, max_bias_uT, chunk (samples per
    # normal-equation block; bounds the transient heap), outlier_k / outlier_floor_uT (after
    # convergence, samples with |residual| > max(outlier_k * 1.4826 * median|residual|, floor) get
    # weight 0 and the fit is refined; at most three rounds; outlier_k = 0 disables), max_sigma (the
    # largest accepted 1-sigma of the three scale factors and the three axis angles (rad), from the
    # fit's own normal equations: samples that do not observe them -- too few field directions,
    # e.g. a slow tumble -- fail with REASON_UNOBSERVED however small the residual; 0 disables).

    def __init__(self, n_max=200, min_samples=20, min_spread=0.1, first_guess="ellipsoid",
                 squared_cost=False, max_iter=50, max_residual_uT=3.0, max_bias_uT=200.0, chunk=32,
                 outlier_k=5.0, outlier_floor_uT=1.0, max_sigma=0.05):
        if n_max < 10 or chunk < 1:
            raise ValueError("MagCal: n_max must be >= 10 and chunk >= 1")
        if first_guess not in ("ellipsoid", "body", "identity"):
            raise ValueError("MagCal: first_guess must be 'ellipsoid', 'body' or 'identity'")
        self.n_max = n_max
        self.min_samples = max(int(min_samples), _NP + 1)
        self.min_spread = min_spread
        self.first_guess = first_guess
        self.squared_cost = squared_cost
        self.max_iter = max_iter
        self.max_residual_uT = max_residual_uT
        self.max_bias_uT = max_bias_uT
        self.chunk = chunk
        self.outlier_k = outlier_k
        self.outlier_floor_uT = outlier_floor_uT
        self.max_sigma = float(max_sigma)
        # sample storage: measured B~ (uT), predicted B (uT) and |predicted B| (uT), one array per axis
        self._mx = np.zeros(n_max)
        self._my = np.zeros(n_max)
        self._mz = np.zeros(n_max)
        self._px = np.zeros(n_max)
        self._py = np.zeros(n_max)
        self._pz = np.zeros(n_max)
        self._pm = np.zeros(n_max)
        self._wt = np.ones(n_max)  # 1 = used, 0 = rejected as an outlier
        self._abs = np.zeros(n_max)  # outlier rejection's residuals (magcal_solve.mark_outliers)
        self._n = 0
        self.n_rejected = 0
        # work arrays for the blocked normal equations
        self._J = np.zeros((_NP + 1, chunk))
        self._r = np.zeros(chunk)
        self._N = np.zeros((_NP + 1, _NP + 1))
        self._g = np.zeros(_NP + 1)
        self._N2 = np.zeros((_NP, _NP))
        self._g2 = np.zeros(_NP)
        # active calibration (identity until a solve converges or set_calibration is called)
        self.calibrated = False
        self.T_inv = np.eye(3)
        self.bias = np.zeros(3)
        self._ti = (1.0, 0.0, 1.0, 0.0, 0.0, 1.0)
        self._b = (0.0, 0.0, 0.0)
        self.result = None

    # ---------------------------------------------------------------- samples
    @property
    def n(self):
        return self._n

    def full(self):
        return self._n >= self.n_max

    def reset(self):
        # Forget the samples (the active calibration is kept).
        self._n = 0
        self.n_rejected = 0

    def add_sample(self, B_meas_uT, B_pred_uT):
        # Store one sample (coils off).  B_pred_uT: on-board IGRF at the on-board position; only its
        # magnitude is used unless first_guess='body'.  Returns False (and counts it in n_rejected) for
        # a non-finite or implausible sample or when the storage is full.
        if len(B_meas_uT) != 3 or len(B_pred_uT) != 3:
            raise ValueError("MagCal.add_sample: B_meas_uT and B_pred_uT must have 3 components")
        if self._n >= self.n_max:
            self.n_rejected += 1
            return False
        mx, my, mz = float(B_meas_uT[0]), float(B_meas_uT[1]), float(B_meas_uT[2])
        px, py, pz = float(B_pred_uT[0]), float(B_pred_uT[1]), float(B_pred_uT[2])
        for v in (mx, my, mz, px, py, pz):
            if not _finite(v) or abs(v) > 1.0e4:
                self.n_rejected += 1
                return False
        pm = math.sqrt(px * px + py * py + pz * pz)
        if pm < 1.0:  # |B| < 1 uT is not a LEO field: a bad prediction
            self.n_rejected += 1
            return False
        i = self._n
        self._mx[i] = mx
        self._my[i] = my
        self._mz[i] = mz
        self._px[i] = px
        self._py[i] = py
        self._pz[i] = pz
        self._pm[i] = pm
        self._wt[i] = 1.0
        self._n = i + 1
        return True

    # ---------------------------------------------------------------- correction
    def set_calibration(self, T, bias_uT):
        # Make (T, bias) the active calibration (e.g. uplinked or restored); T lower-triangular.
        t00, t10, t11 = float(T[0, 0]), float(T[1, 0]), float(T[1, 1])
        t20, t21, t22 = float(T[2, 0]), float(T[2, 1]), float(T[2, 2])
        if not (abs(t00) > 1e-3 and abs(t11) > 1e-3 and abs(t22) > 1e-3):
            raise ValueError("MagCal.set_calibration: T is singular")
        ti = _lower_inv(t00, t10, t11, t20, t21, t22)
        self._ti = ti
        self._b = (float(bias_uT[0]), float(bias_uT[1]), float(bias_uT[2]))
        self.T_inv[:, :] = 0.0
        self.T_inv[0, 0] = ti[0]
        self.T_inv[1, 0] = ti[1]
        self.T_inv[1, 1] = ti[2]
        self.T_inv[2, 0] = ti[3]
        self.T_inv[2, 1] = ti[4]
        self.T_inv[2, 2] = ti[5]
        for i in range(3):
            self.bias[i] = self._b[i]
        self.calibrated = True

    def correct(self, B_meas_uT, out):
        # out[0:3] = T^-1 (B~ - beta) (uT), with the precomputed lower-triangular inverse. -> bool.
        ti = self._ti
        b = self._b
        d0 = B_meas_uT[0] - b[0]
        d1 = B_meas_uT[1] - b[1]
        d2 = B_meas_uT[2] - b[2]
        out[0] = ti[0] * d0
        out[1] = ti[1] * d0 + ti[2] * d1
        out[2] = ti[3] * d0 + ti[4] * d1 + ti[5] * d2
        return _finite(out[0]) and _finite(out[1]) and _finite(out[2])

    # ---------------------------------------------------------------- solver (adcs/magcal_solve.py)
    def solve(self, apply=True):
        # Run the calibration on the stored samples.  Returns a MagCalResult (never raises on bad
        # data, never returns non-finite numbers).  If it converged and apply is True, the result
        # becomes the active calibration used by correct().
        res = MagCalResult()
        self.result = res
        return _solve.solve(self, res, apply)

    def _pass(self, p, s, want_jac, squared):
        # one cost pass at p (adcs.magcal_model.cost_pass; the Jacobian test calls it)
        return cost_pass(self, p, s, want_jac, squared)

    def residual_rms_uT(self, params):
        # |B| residual RMS (uT) of a calibration found elsewhere (e.g. by the simultaneous
        # filter, thesis 5.2), p = [a, b, c, rho, lam, phi, x0, y0, z0] (bias in uT), on the
        # stored samples: r_i = |B_pred,i| - |T^-1 (B~_i - beta)|, attitude-independent
        # (Eq. 2.13's residual).  None with fewer than min_samples or a singular T.
        n = self._n
        if n < self.min_samples or len(params) != _NP:
            return None
        s = float(np.mean(self._pm[:n]))
        if not (_finite(s) and s > 0.0):
            return None
        p = [float(params[i]) for i in range(6)] + [float(params[i]) / s for i in range(6, 9)]
        self._wt[:n] = 1.0
        c = cost_pass(self, p, s, False, False)
        if not _finite(c):
            return None
        return math.sqrt(2.0 * c / n_eff(self)) * s
