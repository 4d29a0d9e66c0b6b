# Square-root multiplicative extended Kalman filter (thesis section 5, Algorithm 1).
#
# Flight code: CircuitPython + ulab 6.5.3 only, float32.
#
# State (thesis Eqs. 5.5 and 5.31), selectable at run time by ``mode``:
#
# =================  ==================================================  ======
# mode               states (error-state order)                          n
# =================  ==================================================  ======
# ``'mekf'``         dphi(3) attitude, beta(3) gyro bias                 6
# ``'diode-cal'``    + C(N) diode scale, alpha(N), eps(N) normals        6+3N
# ``'simultaneous'`` + s(3) mag scale, zeta(3) non-orth., beta_B(3) bias 6+3N+9
# =================  ==================================================  ======
#
# (N = 6 diodes gives 6, 24 and 33.) The modes are prefixes of each other, so a
# mode switch keeps the common marginal covariance exactly.
#
# Files: this one (MEKF: configuration, modes, covariance resets, calibration I/O, outputs),
# adcs/mekf_models.py (time update and measurement models) and adcs/mekf_update.py (TRIAD
# initialisation, gated square-root measurement update): plain functions of the filter, which
# MEKF's methods of the same names call.  adcs/mekf_config.py holds the defaults and profiles.
#
# Attitude error: full-angle rotation vector ``dphi`` applied on the right (body
# frame), ``q_true = q (x) exp(dphi)``; the quaternion is updated
# multiplicatively, everything else additively (Algorithm 1 line 15).
#
# Physical units (every public attribute and argument): rad, rad/s, uT,
# dimensionless diode scale and signal (1.0 = AM0 at normal incidence), and the
# magnetometer model of thesis Eqs. 2.10-2.12 / 3.11::
#
#     B~ = T(s, zeta) B_B + beta_B,
#     T = [[a, 0, 0], [b sin(rho), b cos(rho), 0],
#          [c sin(lam), c sin(phi) cos(lam), c cos(phi) cos(lam)]]
#
# NUMERICAL UNITS (why this is safe against ulab's absolute 1.2e-7 epsilon):
# the filter works internally on a *normalised* error state ``x_n = x / D``
# where ``D`` is the vector of the configured initial 1-sigma values
# (``sigma0_*``: 8 deg, 5.5 deg/s, 0.2, 4 deg, 0.2, 4 deg, 1 uT). The factor
# ``F`` is the LOWER square-root factor of the normalised covariance
# (``P_n = F^T F``, identity at a full reset, positive diagonal), so
# ``P = diag(D) F^T F diag(D)`` in physical units; it is stored as its transpose
# ``U = F^T`` (upper, ``P_n = U U^T``; ``F`` is the view ``U.T``). Measurement rows
# are whitened (divided by their noise sigma). Every state is order 1e-4..1, and
# the only tolerance-checked routines see well-scaled input: ulab's ``cholesky``
# of ``I + R^T R`` and of the innovation covariance ``I + R R^T`` (exactly
# symmetric, >= I), ``inv`` of the latter, and ``solve_triangular`` on a Cholesky
# factor of diagonal >= 1. The RQ steps (mekf_models.rq_upper) are our own
# Householder reflections, with no absolute threshold.
#
# NOISE MODEL (derive it from the sensors, see adcs.app ADCS.mekf_config):
# attitude ``sqrt(W) = sqrt(q_att^2 dt + (gyro_noise dt)^2)`` per step (the
# flight reads ONE gyro sample per cycle and holds it over dt, so its white
# noise enters as sigma dt, not as a density); bias ``q_bias sqrt(dt)`` (the
# bias random-walk density); magnetometer rows ``sigma^2 = sigma_mag^2 +
# (sigma_mag_frac |B_N|)^2`` (the IGRF reference at a noisy position fix and
# calibration residuals scale with the field); diode rows ``sigma_diode^2`` plus,
# after a diode-cal -> mekf switch with ``consider_diode_cal``, the dropped
# calibration states' variance ``sC_j^2 + salpha_j^2 + seps_j^2``.
#
# Square-root steps (mekf_models.predict, mekf_update._apply): predict
# ``U- U-^T = A U U^T A^T + W`` (Algorithm 1 line 5, ``A`` of Eqs. 5.12/5.33 in
# normalised units): A differs from I in the attitude rows only, so with U upper
# only the 6 x 6 attitude/bias block is re-triangularised, with sqrt(W1) (an RQ of
# a 6 x 12 array); the calibration states' tiny random walk (W2) is added every
# mekf_models.W2_EVERY predicts for the time elapsed (the same total; a full RQ).
# Update on one batch, the magnetometer rows (3) and the lit diode rows (<= N),
# all linearised at the prior state (Eq. 5.22): with R = C~ U (whitened rows),
# ``dx = U R^T (R R^T + I)^-1 z~`` and ``U+ = U L^-T``, ``L L^T = I + R^T R``
# (Woodbury: the Joseph form's P+, Eq. 5.28, as an upper factor from one Cholesky
# and n triangular solves; accurate to ~cond(S~) eps in P's own metric). Each
# block is first chi-square gated on its own normalised innovation (Cholesky of
# its I + R R^T); only the accepted blocks enter the update.
#
# Memory: every array is allocated once, in MEKF() (Estimation makes it at ADCS
# start-up for the largest state set the configuration uses): an n x (n + 6) work
# area [G | U] (the factor and, left of it, the W2 step's noise columns), the n x n
# I + R^T R and the whitened rows C~ U of the update, the Jacobian rows, small
# vectors. set_mode and reset() take views. Nothing a step allocates is larger than
# ~0.5 KB (products and factors are built in blocks of rows into these buffers), so
# a heap cut into small holes by fragmentation still runs it. Cortex-M4F instructions (adcs bench --only
# cycles): 33 states predict 0.45 M + update 2.6 M (was 4.8 + 6.9 M with the
# Householder/Joseph QR of adcs.sqrkf, which the filter no longer uses).
#
# ROBUSTNESS: ``predict`` and ``update`` never raise on bad data and never store
# NaN: non-finite inputs, a non-physical dt, a ValueError/ZeroDivisionError from
# ulab's linear algebra, a MemoryError, a chi-square-gated innovation or a
# non-finite result are rejected, counted in ``self.rejected[reason]``, and the
# last good state is kept. Gate (per block, normalised innovation squared vs
# L = ``gate_scale`` x the 99.99 % chi-square quantile): chi2 <= L used as is;
# L < chi2 <= ``gate_hard`` L used with its noise inflated by sqrt(chi2/L)
# (counted in ``self.inflated``; keeps an overconfident filter from starving;
# off by default, gate_hard = 1); beyond that rejected. A diode block beyond ``gate_hard`` L first loses its
# worst row (one stuck/shadowed diode; ``rejected['diode_row_dropped']``), and
# is never inflated when the magnetometer block was rejected. After ``reinit_after`` consecutive gated updates the
# filter flags ``needs_init`` and re-initialises its attitude by TRIAD at the
# next sunlit update (calibration states kept), counted in ``self.reinits``.
#
# Fixed defects of the thesis reference code (thesis-reference-code.md section 8):
# #1 the attitude/bias block of the dynamics Jacobian is -dt I; #5 the process
# noise is a density times sqrt(dt); #4 the filter knows eclipses from the
# geometry passed in (``lit_fraction``); #6 the diode model is clipped,
# ``max(0, n^T s)`` before the albedo is added; #19 the correct d/d(eps) of
# Eq. 5.21; #14 the phase-exit norm is unit-consistent (``cal_sigma_ratio``).
# The simultaneous-mode attitude Jacobian includes T (the reference branch used
# [B]x alone).
import math

from ulab import numpy as np

from adcs import quat
from adcs import sunsensor
from adcs.mekf_config import (  # noqa: F401 - MODES, PROFILES, profile, n_states, UPD_* are this module's API
    _DEG, DEFAULTS, INFLATED, MODES, PROFILES, REASONS, n_states, profile)
from adcs import mekf_models as _models
from adcs import mekf_update as _update
from adcs.mekf_models import _finite, _finite_vec
from adcs.mekf_update import UPD_INIT, UPD_NONE, UPD_OK  # noqa: F401 - update()'s return values


def _parse(config):
    # DEFAULTS updated with ``config`` and checked (unknown keys and bad values raise ValueError).
    cfg = dict(DEFAULTS)
    if config is not None:
        for k in config:
            if k not in DEFAULTS:
                raise ValueError("MEKF config: unknown key %r" % (k,))
            cfg[k] = config[k]
    for k in cfg:
        if k == "sigma_mag_frac":
            if not (_finite(float(cfg[k])) and float(cfg[k]) >= 0.0):
                raise ValueError("MEKF config: sigma_mag_frac must be >= 0")
        elif k.startswith("sigma0_") or k.startswith("sigma_"):
            if not (_finite(float(cfg[k])) and float(cfg[k]) > 0.0):
                raise ValueError("MEKF config: %s must be a positive number" % k)
        elif k.startswith("q_") or k in ("gyro_noise_rad_s", "albedo_rel_err"):
            if not (_finite(float(cfg[k])) and float(cfg[k]) >= 0.0):
                raise ValueError("MEKF config: %s must be >= 0" % k)
    for k in ("triad_min_sep_deg", "triad_max_mismatch_deg"):
        if not (_finite(float(cfg[k])) and 0.0 <= float(cfg[k]) <= 90.0):
            raise ValueError("MEKF config: %s must be in 0..90 deg" % k)
    n_states(cfg["mode"], 1)
    return cfg


class MEKF:
    # Square-root MEKF; see the comments at the top of this file for states, units and numerics.
    #
    # ``MEKF(config)``: ``config`` is a dict overriding :data:`DEFAULTS` (unknown
    # keys raise ValueError naming the key).
    #
    # Public state (physical units, ulab float arrays, read them, do not resize):
    # ``q`` (4, body->inertial), ``bias_rad_s`` (3), ``C`` (N), ``alpha`` (N, rad),
    # ``eps`` (N, rad), ``normals`` (N x 3), ``mag_s`` (3), ``mag_zeta`` (3, rad:
    # rho, lambda, phi), ``mag_bias_uT`` (3); ``F`` (n x n upper factor of the
    # normalised covariance) and ``D`` (scales: ``P = diag(D) F^T F diag(D)``);
    # ``mode``, ``n``, ``initialized``, ``needs_init``, ``rejected`` (dict),
    # ``reinits``, ``last_chi2_mag``, ``last_chi2_sun``, ``last_rows``.

    def __init__(self, config=None, n_max=None):
        # Every array the filter works in is allocated here, once, for ``n_max`` states (default:
        # the largest mode, 15 + 3 N); set_mode and reset() only take views of these buffers, so
        # a long mission never asks the heap for a large block again (fragmentation).
        cfg = _parse(config)
        N = int(cfg["n_diodes"])
        if N < 1:
            raise ValueError("MEKF config: n_diodes must be >= 1")
        self.N = N
        nfull = 15 + 3 * N
        nm = nfull if n_max is None else int(n_max)
        if not 6 <= nm <= nfull:
            raise ValueError("MEKF: n_max must be in 6..%d, got %r" % (nfull, n_max))
        self.n_max = nm
        mm = 3 + N                       # one batch: 3 magnetometer rows + up to N diodes
        self.D = np.zeros(nfull)         # scales (physical units per normalised unit)
        self._wd = np.zeros(nfull)       # process-noise densities, normalised per sqrt(s)
        # one n x (n + 6) work area [G | U]: the factor U and, left of it, six columns for the
        # calibration-noise step (mekf_models.add_cal_noise)
        self._Zf = np.zeros(nm * (nm + 6))
        self._Hf = np.zeros(mm * nm)     # Jacobian rows (physical, then whitened in place)
        self._dxf = np.zeros(nm)
        self._Gf = np.zeros(nm * nm)     # I + R^T R of the update (mekf_update._apply)
        self._FCf = np.zeros(mm * nm)    # whitened C~ U of the update (mekf_update._batch)
        self._Bf = np.zeros(72)          # 6 x 12 [attitude/bias block | sqrt W1] of predict
        self._B = self._Bf.reshape((6, 12))
        self._Bd = self._Bf[6:72:13]     # its sqrt(W1) diagonal
        self._sw = np.zeros(6)
        self._Phi = np.zeros((3, 3))
        self._tmp3 = np.zeros(3)
        self._tmp3b = np.zeros(3)
        self._dq = np.zeros(4)
        self._qc = np.zeros(4)
        self._y = np.zeros(mm)           # measured (mag rows first, then lit diodes)
        self._h = np.zeros(mm)           # predicted
        self._sig = np.zeros(mm)         # noise sigma, physical
        self._z = np.zeros(mm)           # whitened innovation
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.bias_rad_s = np.zeros(3)
        self.C = np.ones(N)
        self.alpha = np.zeros(N)
        self.eps = np.zeros(N)
        self.normals = np.zeros((N, 3))
        self.mag_s = np.ones(3)
        self.mag_zeta = np.zeros(3)
        self.mag_bias_uT = np.zeros(3)
        self.diode_var_cal = np.zeros(N)
        self.rejected = {}
        self.inflated = {"mag": 0, "sun": 0}
        self._FCt = None                 # whitened C~ U of the update in progress
        self.reset(cfg)

    def reset(self, config=None):
        # A fresh filter in the buffers of this one (config as for MEKF(); same n_diodes, and
        # its mode must fit n_max): state, calibration, counters and covariance.
        cfg = _parse(config)
        N = self.N
        if int(cfg["n_diodes"]) != N:
            raise ValueError("MEKF.reset: n_diodes must stay %d" % N)
        if n_states(cfg["mode"], N) > self.n_max:
            raise ValueError("MEKF.reset: mode %r needs more than n_max = %d states" % (cfg["mode"], self.n_max))
        self.cfg = cfg
        self.i_C = 6
        self.i_alpha = 6 + N
        self.i_eps = 6 + 2 * N
        self.i_s = 6 + 3 * N
        self.i_zeta = self.i_s + 3
        self.i_bmag = self.i_s + 6
        D = self.D
        wd = self._wd
        groups = (
            (0, 3, "sigma0_att_rad", "q_att_rad_rts"),
            (3, 3, "sigma0_bias_rad_s", "q_bias_rad_s_rts"),
            (self.i_C, N, "sigma0_C", "q_C_rts"),
            (self.i_alpha, N, "sigma0_alpha_rad", "q_alpha_rad_rts"),
            (self.i_eps, N, "sigma0_eps_rad", "q_eps_rad_rts"),
            (self.i_s, 3, "sigma0_s", "q_s_rts"),
            (self.i_zeta, 3, "sigma0_zeta_rad", "q_zeta_rad_rts"),
            (self.i_bmag, 3, "sigma0_bmag_uT", "q_bmag_uT_rts"),
        )
        for g in groups:
            d = float(cfg[g[2]])
            D[g[0]:g[0] + g[1]] = d
            wd[g[0]:g[0] + g[1]] = float(cfg[g[3]]) / d
        self._wg = float(cfg["gyro_noise_rad_s"]) / float(cfg["sigma0_att_rad"])
        # physical state
        q = self.q
        q[:] = 0.0
        q[0] = 1.0
        self.bias_rad_s[:] = 0.0
        self.C[:] = 1.0
        if N == sunsensor.N_DIODES:
            self.alpha[:] = sunsensor.nominal_alpha()
            self.eps[:] = sunsensor.nominal_eps()
        else:
            self.alpha[:] = 0.0
            self.eps[:] = 0.0
        sunsensor.normals(self.alpha, self.eps, self.normals)
        self.mag_s[:] = 1.0
        self.mag_zeta[:] = 0.0
        self.mag_bias_uT[:] = 0.0
        # bookkeeping
        self.initialized = False
        self.needs_init = True
        for r in REASONS:
            self.rejected[r] = 0
        self.reinits = 0
        self.inflated["mag"] = 0
        self.inflated["sun"] = 0
        self.n_predict = 0
        self.n_update = 0
        self.n_eclipse = 0
        self.last_chi2_mag = 0.0
        self.last_chi2_sun = 0.0
        self.last_rows = 0
        self._gated_run = 0
        self._mag_gated_run = 0          # consecutive lockout-like magnetometer gatings
        self._w2_k = 0                   # predicts since the last calibration-noise step
        self._w2_c = 0                   # the block of six calibration states it does next
        self._w2_acc = [0.0] * ((self.n_max - 1) // 6)   # s of walk not yet added, per block
        # per-diode signal variance from calibration states no longer estimated
        # (set when a mode switch drops C, alpha, eps; see set_mode)
        self.diode_var_cal[:] = 0.0
        self.mode = None
        self.n = 0
        self._U = None
        self.F = None
        self.set_mode(cfg["mode"], reset="all")

    # ------------------------------------------------- time and measurement update
    def predict(self, gyro_rad_s, dt_s, hold_rad_s=0.0):
        # Time update (mekf_models.predict): True if applied.  ``hold_rad_s`` > 0: the rate is
        # a held sample (a gyro outage), with that much extra rate noise (1 sigma) this step.
        return _models.predict(self, gyro_rad_s, dt_s, hold_rad_s)

    def dynamics_jacobian(self, gyro_rad_s, dt_s):
        # Physical error-state transition A of Eqs. 5.12/5.33 (mekf_models.dynamics_jacobian).
        return _models.dynamics_jacobian(self, gyro_rad_s, dt_s)

    def measurement_model(self, B_eci_uT, s_eci_unit, lit_fraction=1.0, albedo=None, mag_uT=None, sun=None):
        # Predicted measurements and Jacobian rows (mekf_models.measurement_model; tests, ground).
        return _models.measurement_model(self, B_eci_uT, s_eci_unit, lit_fraction, albedo, mag_uT, sun)

    def init_triad(self, mag_uT, sun, B_eci_uT, s_eci_unit, albedo=None):
        # (Re)initialise the attitude by TRIAD (mekf_update.init_triad): True on success.
        return _update.init_triad(self, mag_uT, sun, B_eci_uT, s_eci_unit, albedo)

    def update(self, mag_uT, sun, B_eci_uT, s_eci_unit, lit_fraction, albedo=None):
        # Gated square-root measurement update (mekf_update.update): UPD_NONE / UPD_OK / UPD_INIT.
        return _update.update(self, mag_uT, sun, B_eci_uT, s_eci_unit, lit_fraction, albedo)

    # ------------------------------------------------------------------ modes
    def set_mode(self, mode, reset="attitude"):
        # Switch the estimated state set (``'mekf'``, ``'diode-cal'``, ``'simultaneous'``).
        #
        # Parameter estimates are always kept. Covariance rules: the marginal
        # covariance of the states common to both modes is kept exactly (the
        # modes are prefixes of each other); newly estimated states start
        # uncorrelated at their initial sigma. Then ``reset`` is applied:
        # ``'attitude'`` (default: attitude block back to sigma0, correlations
        # with it dropped), ``'attitude+bias'``, ``'all'`` or ``'none'``.
        n = n_states(mode, self.N)
        if n > self.n_max:
            raise ValueError("set_mode: %r needs %d states, this filter holds n_max = %d" % (mode, n, self.n_max))
        if reset not in ("attitude", "attitude+bias", "all", "none"):
            raise ValueError("set_mode: reset must be 'attitude', 'attitude+bias', 'all' or 'none'")
        if self._U is not None and self.n > 6 and n <= 6 and self.cfg["consider_diode_cal"]:
            # dropping the diode calibration: its remaining uncertainty becomes
            # measurement noise of the diode rows ("consider" variance; |dh/dC|,
            # |dh/dalpha|, |dh/deps| <= 1): var_j = sC_j^2 + salpha_j^2 + seps_j^2
            sg = self.sigma()
            sg *= sg
            N = self.N
            dv = self.diode_var_cal
            dv[:] = sg[self.i_C:self.i_C + N]
            dv += sg[self.i_alpha:self.i_alpha + N]
            dv += sg[self.i_eps:self.i_eps + N]
            sg = None
        elif n > 6:
            self.diode_var_cal[:] = 0.0
        # the new factor: P[0:k, 0:k] of the old one (U upper, P = U U^T: the marginal of the
        # leading k states is the RQ factor of U[0:k, :]), new states at I.  The layout of the
        # work area depends on n, so the kept block is copied out first (at most k x k floats).
        U = self._U
        k = self.n
        T = None
        if U is not None:
            if n < k:
                _models.rq_upper(U, n, k, k - n)        # rows 0..n-1 of U, in place
                T = U[0:n, k - n:k].copy()
            else:
                T = U.copy()
        U = None
        self._layout(n)
        self._Z[:, :] = 0.0
        dg = self._diag()
        if T is None:
            dg[:] = 1.0
        else:
            j = T.shape[0]
            self._U[0:j, 0:j] = T
            dg[j:n] = 1.0
        T = None
        self.mode = mode
        self._w2_reset()
        if reset != "none":
            self.reset_covariance(reset)

    def _layout(self, n):
        # views of the work area for n states: Z = [G | U] (n x (n + 6)), U = F^T
        Z = self._Zf[0:n * (n + 6)].reshape((n, n + 6))
        self.n = n
        self._Z = Z
        self._U = Z[:, 6:n + 6]
        self.F = self._U.T
        self._H = self._Hf[0:(3 + self.N) * n].reshape((3 + self.N, n))
        self._dx = self._dxf[0:n]
        self._G = self._Gf[0:n * n].reshape((n, n))
        self._FC = self._FCf[0:(3 + self.N) * n].reshape((3 + self.N, n))

    def _diag(self):
        # U's diagonal, as a (strided) view of the work area
        n = self.n
        return self._Zf[6:6 + (n - 1) * (n + 7) + 1:n + 7]

    def _w2_reset(self):
        self._w2_k = 0
        self._w2_c = 0
        a = self._w2_acc
        for i in range(len(a)):
            a[i] = 0.0

    def reset_covariance(self, part="attitude", sigma_att_rad=None, sigma_bias_rad_s=None):
        # Reset part of the covariance (phase changes, re-initialisation).
        #
        # ``part``: ``'attitude'`` (attitude rows/columns to ``sigma_att_rad``,
        # default sigma0; everything else keeps its marginal covariance),
        # ``'attitude+bias'`` (also the gyro bias), ``'all'`` (diagonal sigma0
        # for every state; attitude/bias sigmas overridable).
        # With P = U U^T and U upper, rows k.. of U do not touch the states 0..k-1, so the
        # marginal of states k.. is kept by zeroing rows 0..k-1 (no factorisation).
        n = self.n
        sa = 1.0 if sigma_att_rad is None else float(sigma_att_rad) / self.D[0]
        sb = 1.0 if sigma_bias_rad_s is None else float(sigma_bias_rad_s) / self.D[3]
        if not (_finite(sa) and sa > 0.0 and _finite(sb) and sb > 0.0):
            raise ValueError("reset_covariance: sigmas must be positive and finite")
        if part == "all":
            k = n
        elif part == "attitude":
            k = 3
        elif part == "attitude+bias":
            k = 6
        else:
            raise ValueError("reset_covariance: part must be 'attitude', 'attitude+bias' or 'all'")
        self._U[0:k, :] = 0.0
        dg = self._diag()
        if k == n:
            dg[:] = 1.0
        dg[0:3] = sa
        if k != 3:
            dg[3:6] = sb
        if k == n:
            self._w2_reset()

    # --------------------------------------------------------- calibration I/O
    def set_diode_params(self, C=None, alpha=None, eps=None):
        # Set diode scale factors and normal angles (rad); recomputes ``normals``.
        for a, name in ((C, "C"), (alpha, "alpha"), (eps, "eps")):
            if a is not None:
                if len(a) != self.N or not _finite_vec(a, self.N):
                    raise ValueError("set_diode_params: %s must be %d finite values" % (name, self.N))
        for j in range(self.N):
            if C is not None:
                self.C[j] = C[j]
            if alpha is not None:
                self.alpha[j] = alpha[j]
            if eps is not None:
                self.eps[j] = eps[j]
        sunsensor.normals(self.alpha, self.eps, self.normals)

    def set_mag_params(self, s=None, zeta_rad=None, bias_uT=None):
        # Set the magnetometer calibration (thesis Eq. 2.10-2.12): scale factors
        # ``s = [a, b, c]``, non-orthogonality ``zeta = [rho, lambda, phi]`` (rad),
        # bias ``beta_B`` (uT). In 'mekf'/'diode-cal' modes these correct the raw
        # reading; in 'simultaneous' mode they are the initial estimate.
        for a, name in ((s, "s"), (zeta_rad, "zeta_rad"), (bias_uT, "bias_uT")):
            if a is not None:
                if len(a) != 3 or not _finite_vec(a, 3):
                    raise ValueError("set_mag_params: %s must be 3 finite values" % name)
        if s is not None:
            for i in range(3):
                if not (s[i] > 0.05):
                    raise ValueError("set_mag_params: scale factors must be > 0.05")
                self.mag_s[i] = s[i]
        if zeta_rad is not None:
            for i in range(3):
                self.mag_zeta[i] = zeta_rad[i]
        if bias_uT is not None:
            for i in range(3):
                self.mag_bias_uT[i] = bias_uT[i]

    def correct_mag(self, raw_uT, out=None):
        # Corrected body field ``T^-1 (B~ - beta_B)`` (uT) from the raw reading.
        if out is None:
            out = np.zeros(3)
        a, b, c = self.mag_s             # (ndarrays unpack without allocating)
        rho, lam, phi = self.mag_zeta
        r0, r1, r2 = raw_uT
        b0, b1, b2 = self.mag_bias_uT
        r0 -= b0
        r1 -= b1
        r2 -= b2
        x = r0 / a
        y = (r1 - b * math.sin(rho) * x) / (b * math.cos(rho))
        cl = math.cos(lam)
        z = (r2 - c * math.sin(lam) * x - c * math.sin(phi) * cl * y) / (c * math.cos(phi) * cl)
        out[0:3] = (x, y, z)
        return out

    # ----------------------------------------------------------- initialisation
    def set_attitude(self, q):
        # Set the attitude estimate directly (e.g. from the ground); marks the filter initialised.
        if len(q) != 4 or not _finite_vec(q, 4):
            raise ValueError("set_attitude: q must be 4 finite values")
        for i in range(4):
            self.q[i] = q[i]
        quat.normalize(self.q)
        self.initialized = True
        self.needs_init = False

    def sun_body(self, sun, albedo=None, out=None):
        # Diode least-squares Sun vector in B with the current calibration (or None).
        return sunsensor.sun_vector(sun, self.C, self.normals, albedo, out,
                                    float(self.cfg["sun_threshold"]))

    # --------------------------------------------------------------- outputs
    def sigma(self):
        # 1-sigma of every state in physical units (n,): ``D_j |U[j, :]|`` (P = U U^T)
        # (rad, rad/s, -, rad, rad, -, rad, uT in state order).
        # (ulab's norm along an axis allocates only the result; U * U would be an n x n
        # transient, 4.4 KB at 33 states)
        out = np.linalg.norm(self._U, axis=1)
        out *= self.D[0:self.n]
        return out

    def sigma_groups(self):
        # Largest 1-sigma per group, display units: dict with 'att_deg', 'bias_deg_s'
        # and, when estimated, 'C', 'alpha_deg', 'eps_deg', 's', 'zeta_deg', 'bmag_uT'.
        s = self.sigma()
        r2d = 1.0 / _DEG
        N = self.N

        def mx(i0, k, f):
            return float(np.max(s[i0:i0 + k])) * f

        out = {"att_deg": mx(0, 3, r2d), "bias_deg_s": mx(3, 3, r2d)}
        if self.n > 6:
            out["C"] = mx(self.i_C, N, 1.0)
            out["alpha_deg"] = mx(self.i_alpha, N, r2d)
            out["eps_deg"] = mx(self.i_eps, N, r2d)
        if self.n > self.i_s:
            out["s"] = mx(self.i_s, 3, 1.0)
            out["zeta_deg"] = mx(self.i_zeta, 3, r2d)
            out["bmag_uT"] = mx(self.i_bmag, 3, 1.0)
        return out

    def cal_sigma_ratio(self):
        # Unit-consistent covariance norm for the phase-exit threshold (fixes defect #14).
        #
        # RMS over the calibration states of the current mode of sigma_j / sigma0_j
        # (= ``|U[cal, :]|_Frobenius / sqrt(n_cal)`` in the normalised units):
        # 1.0 at a full reset, -> 0 as the calibration converges. In 'mekf' mode
        # (no calibration states) it is taken over attitude and bias.
        n = self.n
        j0 = 6 if n > 6 else 0
        return np.linalg.norm(self._U[j0:n, :]) / math.sqrt(n - j0)

    def rejected_total(self):
        t = 0
        for k in self.rejected:
            t += self.rejected[k]
        return t
