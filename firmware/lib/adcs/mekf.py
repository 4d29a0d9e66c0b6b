"""Square-root multiplicative extended Kalman filter (thesis section 5, Algorithm 1).

Flight code: CircuitPython + ulab 6.5.3 only, float32.

State (thesis Eqs. 5.5 and 5.31), selectable at run time by ``mode``:

=================  ==================================================  ======
mode               states (error-state order)                          n
=================  ==================================================  ======
``'mekf'``         dphi(3) attitude, beta(3) gyro bias                 6
``'diode-cal'``    + C(N) diode scale, alpha(N), eps(N) normals        6+3N
``'simultaneous'`` + s(3) mag scale, zeta(3) non-orth., beta_B(3) bias 6+3N+9
=================  ==================================================  ======

(N = 6 diodes gives 6, 24 and 33.) The modes are prefixes of each other, so a
mode switch keeps the common marginal covariance exactly.

Attitude error: full-angle rotation vector ``dphi`` applied on the right (body
frame), ``q_true = q (x) exp(dphi)``; the quaternion is updated
multiplicatively, everything else additively (Algorithm 1 line 15).

Physical units (every public attribute and argument): rad, rad/s, uT,
dimensionless diode scale and signal (1.0 = AM0 at normal incidence), and the
magnetometer model of thesis Eqs. 2.10-2.12 / 3.11::

    B~ = T(s, zeta) B_B + beta_B,
    T = [[a, 0, 0], [b sin(rho), b cos(rho), 0],
         [c sin(lam), c sin(phi) cos(lam), c cos(phi) cos(lam)]]

NUMERICAL UNITS (why this is safe against ulab's absolute 1.2e-7 epsilon):
the filter works internally on a *normalised* error state ``x_n = x / D``
where ``D`` is the vector of the configured initial 1-sigma values
(``sigma0_*``: 8 deg, 5.5 deg/s, 0.2, 4 deg, 0.2, 4 deg, 1 uT). The stored
factor ``F`` is the upper square-root factor of the normalised covariance
(``P_n = F^T F``, identity at a full reset, positive diagonal), so
``P = diag(D) F^T F diag(D)`` in physical units. Magnetometer residuals,
Jacobian rows and sigma are divided by ``|B_N|`` (the field magnitude, ~20-60
uT); diode residuals are already order 1. Every state and residual is
therefore order 1e-4..1 (the smallest: calibration process noise per step,
~1e-4 at dt = 1 s), so nothing in F sits near 1.2e-7 even for a converged
gyro bias (~1e-5 rad/s = 1e-4 normalised). On top of that the QR is
adcs.sqrkf's Householder ``qr_r``, which has no absolute threshold, and its
update whitens the rows so the only triangular solve is on a factor with
diagonal >= 1.

NOISE MODEL (derive it from the sensors, see adcs.app ADCS.mekf_config):
attitude ``sqrt(W) = sqrt(q_att^2 dt + (gyro_noise dt)^2)`` per step (the
flight reads ONE gyro sample per cycle and holds it over dt, so its white
noise enters as sigma dt, not as a density); bias ``q_bias sqrt(dt)`` (the
bias random-walk density); magnetometer rows ``sigma^2 = sigma_mag^2 +
(sigma_mag_frac |B_N|)^2`` (the IGRF reference at a noisy position fix and
calibration residuals scale with the field); diode rows ``sigma_diode^2`` plus,
after a diode-cal -> mekf switch with ``consider_diode_cal``, the dropped
calibration states' variance ``sC_j^2 + salpha_j^2 + seps_j^2``.

Square-root steps (adcs.sqrkf.SqrtKF): predict ``F- = qr_r([F A^T; sqrt W])``
(Algorithm 1 line 5) with ``A`` of Eqs. 5.12/5.33 in normalised units and the
diagonal ``sqrt W = density * sqrt(dt) / D``; update = square-root Joseph form
(Eq. 5.28) on one batch: the magnetometer rows (3) and the lit diode rows
(<= N), all linearised at the prior state (Eq. 5.22). Each block is first
chi-square gated on its own normalised innovation (from a small whitened
innovation factor); only the accepted blocks enter the update.

Memory: SqrtKF never forms Q (ulab's ``qr`` would allocate a 66x66 Q); its
workspace and the filter's factor, spare factor and Jacobian rows are
allocated once per ``set_mode``. Measured on the twin (ground/benchmarks/
bench_mekf.py, live ulab arrays): 33 states = 27.0 KB persistent (incl. the
SqrtKF workspace, 13 KB) + 4.9 KB step peak = 31.2 KiB (goal 32 KiB); 24
states 16.8 + 3.7 KB; 6 states 5.2 + 0.9 KB; a TRIAD re-init / covariance
reset peaks at 5.5 KB (33 states).

ROBUSTNESS: ``predict`` and ``update`` never raise on bad data and never store
NaN: non-finite inputs, a non-physical dt, a ValueError/ZeroDivisionError from
ulab's linear algebra, a MemoryError, a chi-square-gated innovation or a
non-finite result are rejected, counted in ``self.rejected[reason]``, and the
last good state is kept. Gate (per block, normalised innovation squared vs
L = ``gate_scale`` x the 99.99 % chi-square quantile): chi2 <= L used as is;
L < chi2 <= ``gate_hard`` L used with its noise inflated by sqrt(chi2/L)
(counted in ``self.inflated``; keeps an overconfident filter from starving;
off by default, gate_hard = 1); beyond that rejected. A diode block beyond ``gate_hard`` L first loses its
worst row (one stuck/shadowed diode; ``rejected['diode_row_dropped']``), and
is never inflated when the magnetometer block was rejected. After ``reinit_after`` consecutive gated updates the
filter flags ``needs_init`` and re-initialises its attitude by TRIAD at the
next sunlit update (calibration states kept), counted in ``self.reinits``.

Fixed defects of the thesis reference code (thesis-reference-code.md section 8):
#1 the attitude/bias block of the dynamics Jacobian is -dt I; #5 the process
noise is a density times sqrt(dt); #4 the filter knows eclipses from the
geometry passed in (``lit_fraction``); #6 the diode model is clipped,
``max(0, n^T s)`` before the albedo is added; #19 the correct d/d(eps) of
Eq. 5.21; #14 the phase-exit norm is unit-consistent (``cal_sigma_ratio``).
The simultaneous-mode attitude Jacobian includes T (the reference branch used
[B]x alone).
"""
import math

from ulab import numpy as np
from ulab.scipy import linalg as spla

from adcs import quat
from adcs import sqrkf
from adcs import sunsensor
from adcs import triad as _triad

MODES = ("mekf", "diode-cal", "simultaneous")

_DEG = math.pi / 180.0
_RTS02 = math.sqrt(0.2)      # the thesis W (Eq. 5.29) is per step at dt = 0.2 s

# Configuration keys and defaults (units in the names; ``_rts`` = per sqrt(second)).
DEFAULTS = {
    "mode": "mekf",
    "n_diodes": 6,
    # initial 1-sigma (thesis section 5, reference code P0, Tables 5.1-5.2); these
    # are also the normalisation scales D of the internal error state
    "sigma0_att_rad": 8.0 * _DEG,
    "sigma0_bias_rad_s": 5.5 * _DEG,
    "sigma0_C": 0.2,
    "sigma0_alpha_rad": 4.0 * _DEG,
    "sigma0_eps_rad": 4.0 * _DEG,
    "sigma0_s": 0.2,
    "sigma0_zeta_rad": 4.0 * _DEG,
    "sigma0_bmag_uT": 1.0,
    # process-noise densities: thesis Eq. 5.29 (per step at 0.2 s) / sqrt(0.2 s);
    # magnetometer terms from the section 5.2 branch (1e-5, 0.01 deg, 1e-5 uT per step)
    "q_att_rad_rts": 5e-4 / _RTS02,
    "q_bias_rad_s_rts": 5e-5 / _RTS02,
    "q_C_rts": 1e-5 / _RTS02,
    "q_alpha_rad_rts": 0.01 * _DEG / _RTS02,
    "q_eps_rad_rts": 0.01 * _DEG / _RTS02,
    "q_s_rts": 1e-5 / _RTS02,
    "q_zeta_rad_rts": 0.01 * _DEG / _RTS02,
    "q_bmag_uT_rts": 1e-5 / _RTS02,
    # gyro white noise per SAMPLE (rad/s, 1-sigma) when one sample is held over the
    # whole step (the flight reads one gyro sample per cycle): attitude noise
    # sqrt(W) = sigma * dt per step, added to q_att_rad_rts^2 dt (0 = off)
    "gyro_noise_rad_s": 0.0,
    # measurement noise (thesis Table 5.3: 0.3 uT, 0.01)
    "sigma_mag_uT": 0.3,
    "sigma_diode": 0.01,
    # reference-field error per component as a fraction of |B_N| (IGRF at a noisy
    # position: ~2.3 sigma_r / r for a dipole; calibration residual), added to
    # sigma_mag_uT in quadrature: sigma^2 = sigma_mag_uT^2 + (sigma_mag_frac |B_N|)^2
    "sigma_mag_frac": 0.0,
    # on a switch that drops the diode calibration states (diode-cal -> mekf), add
    # their remaining variance to the diode rows (see set_mode)
    "consider_diode_cal": False,
    # eclipse / dark-diode handling
    "lit_min": 0.9,          # skip all diode rows when lit_fraction is below this
    "dark_margin": 0.02,     # drop a diode row when predicted n^T s_B <= this
    "sun_threshold": 0.05,   # lit threshold of the TRIAD sun vector (sunsensor)
    # robustness
    "gate": True,            # chi-square gate on the normalised innovation
    "gate_scale": 1.0,       # multiplies the 99.99 % chi-square quantile (the gate L)
    "gate_hard": 1.0,        # L < chi2 <= gate_hard L: use the block with its noise inflated
                             # by sqrt(chi2/L) (bounded influence); above: reject it. 1.0 =
                             # plain gate (default: on the twin, with unmodelled albedo, 9.0
                             # helped one seed and let biased diode rows in on another)
    "max_dt_s": 60.0,        # predict rejects dt outside (0, max_dt_s]
    "max_rate_rad_s": 10.0,  # predict rejects |gyro| above this
    "reinit_after": 30,      # consecutive gated updates before a TRIAD re-init (0 = never)
}

# Noise profiles: config overrides for MEKF(profile(name, mode=...)). W and V are the
# filter's models; "thesis-*" follow thesis-reference-code.md section 3.4.
PROFILES = {
    # thesis Table 5.3 (specification sheets) with W of Eq. 5.29 as densities: the defaults
    "thesis-stated": {"sigma_mag_uT": 0.3, "sigma_diode": 0.01},
    # the same sensors with W and V derived from them as the flight does it (adcs.app
    # ADCS.mekf_config with the flight-config defaults): one held gyro sample of
    # 2.73e-4 rad/s per cycle, bias walk 1.45e-5, 20 km position fix (0.68 % of |B|)
    # (+) 0.3 % calibration residual, diodes 0.01 (+) 0.02 albedo/calibration residual
    "thesis-stated-derived": {"sigma_mag_uT": 0.3, "sigma_mag_frac": 0.0074, "gyro_noise_rad_s": 2.73e-4,
                              "q_att_rad_rts": 2e-5, "q_bias_rad_s_rts": 1.45e-5,
                              "sigma_diode": 0.0224, "consider_diode_cal": True},
    # what the thesis simulator produced: magnetometer noise ~0, gyro 5.46e-5 rad/s per
    # sample, bias walk 3.4e-6 rad/s/sqrt(s); the 20 km position error puts 0.68 % of |B|
    # per axis into the on-board IGRF reference; diodes 0.01 (+) 0.02 residual
    "thesis-effective": {"sigma_mag_uT": 0.01, "sigma_mag_frac": 0.0074, "gyro_noise_rad_s": 5.46e-5,
                         "q_att_rad_rts": 2e-5, "q_bias_rad_s_rts": 3.4e-6,
                         "sigma_diode": 0.0224, "consider_diode_cal": True},
    # the V the thesis code ran with: "8 deg" = 0.1396 applied to uT residuals; diodes 0.05
    "thesis-code": {"sigma_mag_uT": 0.1396, "sigma_diode": 0.05},
}


def profile(name, **overrides):
    """Config dict of the noise profile ``name`` (see PROFILES) updated with ``overrides``."""
    if name not in PROFILES:
        raise ValueError("unknown MEKF noise profile %r (expected one of %s)"
                         % (name, ", ".join(sorted(PROFILES))))
    cfg = dict(PROFILES[name])
    for k in overrides:
        cfg[k] = overrides[k]
    return cfg


# 99.99 % chi-square quantiles, 1..9 degrees of freedom
_CHI2 = (15.137, 18.421, 21.108, 23.513, 25.745, 27.856, 29.878, 31.828, 33.720)

REASONS = ("nonfinite_input", "bad_dt", "linalg", "memory", "gate_mag", "gate_sun",
           "nonfinite_result", "absurd_step", "diode_row_dropped")
# counted in MEKF.inflated (not rejections): blocks used with inflated noise
INFLATED = ("mag", "sun")

# update() return values
UPD_NONE = 0       # nothing applied (no usable data, not initialised, or all rejected)
UPD_OK = 1         # at least one measurement block applied
UPD_INIT = 2       # attitude (re)initialised by TRIAD in this call


def _finite(x):
    return x == x and -3.0e38 < x < 3.0e38


def _finite_vec(a, n):
    for i in range(n):
        x = a[i]
        if not (x == x and -3.0e38 < x < 3.0e38):
            return False
    return True


def _chi2_limit(m):
    if m <= len(_CHI2):
        return _CHI2[m - 1]
    return m + 6.0 * math.sqrt(2.0 * m)


def n_states(mode, n_diodes=6):
    """Error-state dimension of ``mode``."""
    if mode == "mekf":
        return 6
    if mode == "diode-cal":
        return 6 + 3 * n_diodes
    if mode == "simultaneous":
        return 15 + 3 * n_diodes
    raise ValueError("unknown MEKF mode %r (expected one of %s)" % (mode, ", ".join(MODES)))


class MEKF:
    """Square-root MEKF; see the module docstring for states, units and numerics.

    ``MEKF(config)``: ``config`` is a dict overriding :data:`DEFAULTS` (unknown
    keys raise ValueError naming the key).

    Public state (physical units, ulab float arrays, read them, do not resize):
    ``q`` (4, body->inertial), ``bias_rad_s`` (3), ``C`` (N), ``alpha`` (N, rad),
    ``eps`` (N, rad), ``normals`` (N x 3), ``mag_s`` (3), ``mag_zeta`` (3, rad:
    rho, lambda, phi), ``mag_bias_uT`` (3); ``F`` (n x n upper factor of the
    normalised covariance) and ``D`` (scales: ``P = diag(D) F^T F diag(D)``);
    ``mode``, ``n``, ``initialized``, ``needs_init``, ``rejected`` (dict),
    ``reinits``, ``last_chi2_mag``, ``last_chi2_sun``, ``last_rows``.
    """

    def __init__(self, config=None):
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
            elif k.startswith("q_") or k in ("gyro_noise_rad_s", "sigma_mag_frac"):
                if not (_finite(float(cfg[k])) and float(cfg[k]) >= 0.0):
                    raise ValueError("MEKF config: %s must be >= 0" % k)
        self.cfg = cfg
        N = int(cfg["n_diodes"])
        if N < 1:
            raise ValueError("MEKF config: n_diodes must be >= 1")
        self.N = N
        self.i_C = 6
        self.i_alpha = 6 + N
        self.i_eps = 6 + 2 * N
        self.i_s = 6 + 3 * N
        self.i_zeta = self.i_s + 3
        self.i_bmag = self.i_s + 6
        nmax = self.i_s + 9
        self.n_max = nmax
        # scales D (physical units per normalised unit) and process-noise
        # densities in normalised units per sqrt(s), for every possible state
        D = np.zeros(nmax)
        wd = np.zeros(nmax)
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
            w = float(cfg[g[3]]) / d
            for i in range(g[0], g[0] + g[1]):
                D[i] = d
                wd[i] = w
        self.D = D
        self._wd = wd
        self._wg = float(cfg["gyro_noise_rad_s"]) / float(cfg["sigma0_att_rad"])
        # physical state
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.bias_rad_s = np.zeros(3)
        self.C = np.ones(N)
        if N == sunsensor.N_DIODES:
            self.alpha = sunsensor.nominal_alpha()
            self.eps = sunsensor.nominal_eps()
        else:
            self.alpha = np.zeros(N)
            self.eps = np.zeros(N)
        self.normals = sunsensor.normals(self.alpha, self.eps)
        self.mag_s = np.ones(3)
        self.mag_zeta = np.zeros(3)
        self.mag_bias_uT = np.zeros(3)
        # bookkeeping
        self.initialized = False
        self.needs_init = True
        self.rejected = {}
        for r in REASONS:
            self.rejected[r] = 0
        self.reinits = 0
        self.inflated = {"mag": 0, "sun": 0}
        self.n_predict = 0
        self.n_update = 0
        self.n_eclipse = 0
        self.last_chi2_mag = 0.0
        self.last_chi2_sun = 0.0
        self.last_rows = 0
        self._gated_run = 0
        # small work arrays (allocated once)
        self._tmp3 = np.zeros(3)
        self._tmp3b = np.zeros(3)
        self._dq = np.zeros(4)
        self._qc = np.zeros(4)
        self._y = np.zeros(3 + N)        # measured (mag rows first, then lit diodes)
        self._h = np.zeros(3 + N)        # predicted
        self._sig = np.zeros(3 + N)      # noise sigma, physical
        self._scale = np.zeros(3 + N)    # row normalisation (|B_N| for mag rows, 1 for diodes)
        # per-diode signal variance from calibration states no longer estimated
        # (set when a mode switch drops C, alpha, eps; see set_mode)
        self.diode_var_cal = np.zeros(N)
        self.mode = None
        self.n = 0
        self.F = None
        self.set_mode(cfg["mode"], reset="all")

    # ------------------------------------------------------------------ modes
    def set_mode(self, mode, reset="attitude"):
        """Switch the estimated state set (``'mekf'``, ``'diode-cal'``, ``'simultaneous'``).

        Parameter estimates are always kept. Covariance rules: the marginal
        covariance of the states common to both modes is kept exactly (the
        modes are prefixes of each other); newly estimated states start
        uncorrelated at their initial sigma. Then ``reset`` is applied:
        ``'attitude'`` (default: attitude block back to sigma0, correlations
        with it dropped), ``'attitude+bias'``, ``'all'`` or ``'none'``.
        """
        n = n_states(mode, self.N)
        if reset not in ("attitude", "attitude+bias", "all", "none"):
            raise ValueError("set_mode: reset must be 'attitude', 'attitude+bias', 'all' or 'none'")
        if self.F is not None and self.n > 6 and n <= 6 and self.cfg["consider_diode_cal"]:
            # dropping the diode calibration: its remaining uncertainty becomes
            # measurement noise of the diode rows ("consider" variance; |dh/dC|,
            # |dh/dalpha|, |dh/deps| <= 1): var_j = sC_j^2 + salpha_j^2 + seps_j^2
            sg = self.sigma()
            for j in range(self.N):
                self.diode_var_cal[j] = (sg[self.i_C + j] * sg[self.i_C + j]
                                         + sg[self.i_alpha + j] * sg[self.i_alpha + j]
                                         + sg[self.i_eps + j] * sg[self.i_eps + j])
            sg = None
        elif n > 6:
            self.diode_var_cal[:] = 0.0
        Fn = np.eye(n)
        if self.F is not None:
            k = min(n, self.n)
            Fn[0:k, 0:k] = self.F[0:k, 0:k]
        self.F = Fn
        self.mode = mode
        self.n = n
        mm = 3 + self.N                   # one batch: 3 magnetometer rows + up to N diodes
        self._kf = None                   # drop the old workspace before the new one
        self._kf = sqrkf.SqrtKF(n, mm)    # preallocated QR / gain workspace
        # spare factor: update results land here and are swapped in when accepted;
        # predict uses it as the buffer of its dynamics Jacobian A (Eq. 5.12/5.33)
        self._Fb = np.eye(n)
        self._sw = np.zeros(n)            # sqrt(W) diagonal for this dt
        self._dx = np.zeros(n)
        self._H = np.zeros((mm, n))       # Jacobian rows (physical, then normalised in place)
        self._z = np.zeros(mm)            # innovation (normalised)
        self._sv = np.zeros(mm)           # sqrt(V) diagonal (normalised)
        if reset != "none":
            self.reset_covariance(reset)

    def reset_covariance(self, part="attitude", sigma_att_rad=None, sigma_bias_rad_s=None):
        """Reset part of the covariance (phase changes, re-initialisation).

        ``part``: ``'attitude'`` (attitude rows/columns to ``sigma_att_rad``,
        default sigma0; everything else keeps its marginal covariance),
        ``'attitude+bias'`` (also the gyro bias), ``'all'`` (diagonal sigma0
        for every state; attitude/bias sigmas overridable).
        """
        n = self.n
        sa = 1.0 if sigma_att_rad is None else float(sigma_att_rad) / self.D[0]
        sb = 1.0 if sigma_bias_rad_s is None else float(sigma_bias_rad_s) / self.D[3]
        if not (_finite(sa) and sa > 0.0 and _finite(sb) and sb > 0.0):
            raise ValueError("reset_covariance: sigmas must be positive and finite")
        if part == "all":
            self.F = np.eye(n)
            for i in range(3):
                self.F[i, i] = sa
                self.F[3 + i, 3 + i] = sb
            return
        if part == "attitude":
            k = 3
        elif part == "attitude+bias":
            k = 6
        else:
            raise ValueError("reset_covariance: part must be 'attitude', 'attitude+bias' or 'all'")
        F = self.F
        Fn = self._Fb
        Fn[:, :] = 0.0
        if n > k:
            # marginal factor of states k.. : qr_r(F[:, k:])  (F[:, k:]^T F[:, k:] = P_n[k:, k:]),
            # factored in place in one dense copy, written into the spare factor
            M = F[:, k:].copy()
            sqrkf.qr_r(M, out=Fn[k:, k:], overwrite=True, chunk_bytes=1024)
            M = None
        for i in range(3):
            Fn[i, i] = sa
        if k == 6:
            for i in range(3, 6):
                Fn[i, i] = sb
        self._Fb = F
        self.F = Fn

    # --------------------------------------------------------- calibration I/O
    def set_diode_params(self, C=None, alpha=None, eps=None):
        """Set diode scale factors and normal angles (rad); recomputes ``normals``."""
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
        """Set the magnetometer calibration (thesis Eq. 2.10-2.12): scale factors
        ``s = [a, b, c]``, non-orthogonality ``zeta = [rho, lambda, phi]`` (rad),
        bias ``beta_B`` (uT). In 'mekf'/'diode-cal' modes these correct the raw
        reading; in 'simultaneous' mode they are the initial estimate."""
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
        """Corrected body field ``T^-1 (B~ - beta_B)`` (uT) from the raw reading."""
        if out is None:
            out = np.zeros(3)
        a = self.mag_s[0]
        b = self.mag_s[1]
        c = self.mag_s[2]
        rho = self.mag_zeta[0]
        lam = self.mag_zeta[1]
        phi = self.mag_zeta[2]
        r0 = raw_uT[0] - self.mag_bias_uT[0]
        r1 = raw_uT[1] - self.mag_bias_uT[1]
        r2 = raw_uT[2] - self.mag_bias_uT[2]
        x = r0 / a
        y = (r1 - b * math.sin(rho) * x) / (b * math.cos(rho))
        cl = math.cos(lam)
        z = (r2 - c * math.sin(lam) * x - c * math.sin(phi) * cl * y) / (c * math.cos(phi) * cl)
        out[0] = x
        out[1] = y
        out[2] = z
        return out

    # ----------------------------------------------------------- initialisation
    def set_attitude(self, q):
        """Set the attitude estimate directly (e.g. from the ground); marks the filter initialised."""
        if len(q) != 4 or not _finite_vec(q, 4):
            raise ValueError("set_attitude: q must be 4 finite values")
        for i in range(4):
            self.q[i] = q[i]
        quat.normalize(self.q)
        self.initialized = True
        self.needs_init = False

    def sun_body(self, sun, albedo=None, out=None):
        """Diode least-squares Sun vector in B with the current calibration (or None)."""
        return sunsensor.sun_vector(sun, self.C, self.normals, albedo, out,
                                    float(self.cfg["sun_threshold"]))

    def init_triad(self, mag_uT, sun, B_eci_uT, s_eci_unit, albedo=None):
        """(Re)initialise the attitude by TRIAD: primary = diode Sun vector,
        secondary = corrected magnetometer; references = on-board Sun and IGRF.

        First initialisation: covariance reset ``'all'``; a re-initialisation
        resets only the attitude block (calibration and bias kept). ``albedo``
        (per-diode, AM0 units) is subtracted from the currents before the Sun
        fit; pass None unless it was evaluated with a usable prior attitude.
        Returns True on success (False: no usable Sun vector or degenerate).
        """
        try:
            if not (_finite_vec(mag_uT, 3) and _finite_vec(sun, self.N)
                    and _finite_vec(B_eci_uT, 3) and _finite_vec(s_eci_unit, 3)):
                return False
            sb = self.sun_body(sun, albedo, self._tmp3)
            if sb is None:
                return False
            bb = self.correct_mag(mag_uT, self._tmp3b)
            qn = _triad.triad(sb, bb, s_eci_unit, B_eci_uT, self._qc)
            if qn is None or not _finite_vec(qn, 4):
                return False
        except (ValueError, ZeroDivisionError):
            return False
        try:
            if self.initialized:
                self.reset_covariance("attitude")
                self.reinits += 1
            else:
                self.reset_covariance("all")
        except MemoryError:
            self.rejected["memory"] += 1
            return False
        for i in range(4):
            self.q[i] = qn[i]
        self.initialized = True
        self.needs_init = False
        self._gated_run = 0
        return True

    # -------------------------------------------------------------- prediction
    def dynamics_jacobian(self, gyro_rad_s, dt_s):
        """Physical error-state transition A (n x n, new array), thesis Eqs. 5.12/5.33:
        ``[[exp(-[w - beta]x dt), -dt I, 0], [0, I, 0], [0, 0, I]]``."""
        n = self.n
        A = np.eye(n)
        g = self._tmp3
        for i in range(3):
            g[i] = (gyro_rad_s[i] - self.bias_rad_s[i]) * dt_s
        dq = quat.exp_rv(g, self._dq)
        PhiT = quat.Q(dq)
        for i in range(3):
            for j in range(3):
                A[i, j] = PhiT[j, i]
            A[i, 3 + i] = -dt_s
        return A

    def predict(self, gyro_rad_s, dt_s):
        """Time update (thesis Eqs. 5.6-5.12, Algorithm 1 lines 4-5). Returns True if applied.

        ``q <- q (x) exp((w~ - beta) dt)``; parameters constant; the factor is
        propagated with ``A`` of Eq. 5.12 (attitude/bias block ``-dt I``) and the
        process noise ``sqrt(W) = density * sqrt(dt)`` (Eq. 5.29 as densities).
        On a linear-algebra failure the attitude is still propagated (the
        factor is kept, the failure counted).
        """
        try:
            dt = float(dt_s)
        except (TypeError, ValueError):
            self.rejected["bad_dt"] += 1
            return False
        if not (_finite(dt) and 0.0 < dt <= float(self.cfg["max_dt_s"])):
            self.rejected["bad_dt"] += 1
            return False
        if gyro_rad_s is None or len(gyro_rad_s) != 3 or not _finite_vec(gyro_rad_s, 3):
            self.rejected["nonfinite_input"] += 1
            return False
        g = self._tmp3
        rmax = float(self.cfg["max_rate_rad_s"])
        for i in range(3):
            g[i] = gyro_rad_s[i] - self.bias_rad_s[i]
            if abs(g[i]) > rmax:
                self.rejected["nonfinite_input"] += 1
                return False
        for i in range(3):
            g[i] = g[i] * dt
        dq = quat.exp_rv(g, self._dq)                 # Eqs. 5.7-5.9
        qc = quat.qmul(self.q, dq, self._qc)
        try:
            quat.normalize(qc)
        except ValueError:
            self.rejected["nonfinite_result"] += 1
            return False
        ok = True
        try:
            self._predict_factor(dq, dt)
        except (ValueError, ZeroDivisionError):
            self.rejected["linalg"] += 1
            ok = False
        except MemoryError:
            self.rejected["memory"] += 1
            ok = False
        if not ok:
            self._check_factor()
        for i in range(4):
            self.q[i] = qc[i]
        self.n_predict += 1
        return ok

    def _check_factor(self):
        # After a failed in-place predict: keep F if it is still a valid factor
        # (the normal case: the failure happened before F was written), else
        # fall back to the initial covariance (never keep a broken factor).
        F = self.F
        good = _finite(np.sum(F))
        if good:
            for i in range(self.n):
                if not (F[i, i] > 0.0):
                    good = False
                    break
        if not good:
            self.reset_covariance("all")
            self.rejected["nonfinite_result"] += 1

    def _predict_factor(self, dq, dt):
        # F- = qr_r([F A^T; sqrt(W)]) (Algorithm 1 line 5) in normalised units, into
        # the spare buffer; raises on failure (self.F untouched).
        n = self.n
        A = self._Fb
        A[:, :] = 0.0
        for i in range(n):
            A[i, i] = 1.0
        c = -dt * self.D[3] / self.D[0]          # -dt I of Eq. 5.12 in normalised units
        Phi = quat.Q(dq, A[0:3, 0:3])            # Q(dq) = exp([w]x dt), written in place ...
        for i in range(3):
            for j in range(i + 1, 3):            # ... and transposed: exp(-[w]x dt) = Q(dq)^T
                t = Phi[i, j]
                Phi[i, j] = Phi[j, i]
                Phi[j, i] = t
            A[i, 3 + i] = c
        rdt = math.sqrt(dt)
        sw = self._sw
        wd = self._wd
        for i in range(n):
            sw[i] = wd[i] * rdt                  # sqrt(W): density * sqrt(dt)
        wg = self._wg * dt                       # held gyro sample: sigma * dt per step
        if wg > 0.0:
            for i in range(3):
                sw[i] = math.sqrt(sw[i] * sw[i] + wg * wg)
        # in place: SqrtKF.predict reads F and A first and writes F only at the end
        self._kf.predict(self.F, A, sw, out=self.F)

    # ------------------------------------------------------ measurement models
    def _mag_rows(self, mag_uT, B_eci_uT):
        # Magnetometer rows (thesis Eqs. 5.13-5.14; simultaneous: 2.10-2.12, 5.34-5.36).
        # Fills self._y, self._h (uT), self._H rows 0..2 (physical). Returns |B_N|.
        H = self._H
        n = self.n
        b = quat.rotate_inv(self.q, B_eci_uT, self._tmp3)      # B_B = Q(q)^T B_N
        bx = b[0]
        by = b[1]
        bz = b[2]
        for r in range(3):
            H[r, :] = 0.0
        if self.mode == "simultaneous":
            a = self.mag_s[0]
            bs = self.mag_s[1]
            c = self.mag_s[2]
            sr = math.sin(self.mag_zeta[0])
            cr = math.cos(self.mag_zeta[0])
            sl = math.sin(self.mag_zeta[1])
            cl = math.cos(self.mag_zeta[1])
            sp = math.sin(self.mag_zeta[2])
            cp = math.cos(self.mag_zeta[2])
            T = ((a, 0.0, 0.0), (bs * sr, bs * cr, 0.0), (c * sl, c * sp * cl, c * cp * cl))
            for r in range(3):
                self._h[r] = T[r][0] * bx + T[r][1] * by + T[r][2] * bz + self.mag_bias_uT[r]
                self._y[r] = mag_uT[r]
                # d/d dphi = T [B_B]x
                H[r, 0] = T[r][1] * bz - T[r][2] * by
                H[r, 1] = -T[r][0] * bz + T[r][2] * bx
                H[r, 2] = T[r][0] * by - T[r][1] * bx
            i = self.i_s                                          # Eq. 5.34
            H[0, i] = bx
            H[1, i + 1] = bx * sr + by * cr
            H[2, i + 2] = bx * sl + by * cl * sp + bz * cl * cp
            i = self.i_zeta                                       # Eq. 5.35
            H[1, i] = bs * (bx * cr - by * sr)
            H[2, i + 1] = c * (bx * cl - by * sl * sp - bz * sl * cp)
            H[2, i + 2] = c * (by * cl * cp - bz * cl * sp)
            i = self.i_bmag                                       # Eq. 5.36
            H[0, i] = 1.0
            H[1, i + 1] = 1.0
            H[2, i + 2] = 1.0
        else:
            yc = self.correct_mag(mag_uT, self._tmp3b)
            for r in range(3):
                self._y[r] = yc[r]
            self._h[0] = bx
            self._h[1] = by
            self._h[2] = bz
            # d/d dphi = [B_B]x (Eq. 5.14)
            H[0, 1] = -bz
            H[0, 2] = by
            H[1, 0] = bz
            H[1, 2] = -bx
            H[2, 0] = -by
            H[2, 1] = bx
        Bn = math.sqrt(B_eci_uT[0] * B_eci_uT[0] + B_eci_uT[1] * B_eci_uT[1]
                       + B_eci_uT[2] * B_eci_uT[2])
        return Bn

    def _sun_rows(self, sun, s_eci_unit, lit, albedo, r0=0):
        # Diode rows (thesis Eqs. 5.15-5.21, clipped, albedo per diode in AM0 units).
        # Rows of dark diodes (predicted n^T s_B <= dark_margin) are dropped.
        # Fills self._y, self._h, self._H rows r0..r0+m-1 (physical). Returns m.
        H = self._H
        n = self.n
        N = self.N
        nrm = self.normals
        sn = math.sqrt(s_eci_unit[0] * s_eci_unit[0] + s_eci_unit[1] * s_eci_unit[1]
                       + s_eci_unit[2] * s_eci_unit[2])
        if not (sn > 0.5):
            return 0
        s = quat.rotate_inv(self.q, s_eci_unit, self._tmp3)    # s_B = Q(q)^T s_N
        sx = s[0] / sn
        sy = s[1] / sn
        sz = s[2] / sn
        margin = float(self.cfg["dark_margin"])
        sd2 = float(self.cfg["sigma_diode"])
        sd2 = sd2 * sd2
        cal = n > 6
        m = r0
        for j in range(N):
            nx = nrm[j, 0]
            ny = nrm[j, 1]
            nz = nrm[j, 2]
            cos_j = nx * sx + ny * sy + nz * sz
            if cos_j <= margin:
                continue
            Cj = self.C[j]
            aj = 0.0 if albedo is None else albedo[j]
            self._sig[m] = math.sqrt(sd2 + self.diode_var_cal[j])
            H[m, :] = 0.0
            self._y[m] = sun[j]
            self._h[m] = Cj * (lit * cos_j + aj)                   # Eq. 5.15 (clipped)
            k = Cj * lit
            # d/d dphi = C n^T [s_B]x = C (n x s_B)^T   (Eq. 5.17)
            H[m, 0] = k * (ny * sz - nz * sy)
            H[m, 1] = k * (nz * sx - nx * sz)
            H[m, 2] = k * (nx * sy - ny * sx)
            if cal:
                H[m, self.i_C + j] = lit * cos_j + aj              # Eq. 5.19 (+ albedo)
                a = self.alpha[j]
                e = self.eps[j]
                da = sunsensor.dnormal_dalpha(a, e)
                de = sunsensor.dnormal_deps(a, e)
                H[m, self.i_alpha + j] = k * (da[0] * sx + da[1] * sy + da[2] * sz)   # Eq. 5.20
                H[m, self.i_eps + j] = k * (de[0] * sx + de[1] * sy + de[2] * sz)     # Eq. 5.21 (correct)
            m += 1
        return m - r0

    def measurement_model(self, B_eci_uT, s_eci_unit, lit_fraction=1.0, albedo=None,
                          mag_uT=None, sun=None):
        """Predicted measurements and Jacobians at the current state, physical units
        (for tests and ground tools; allocates). Returns
        ``(h_mag (3,), H_mag (3 x n), h_sun (m,), H_sun (m x n), rows)`` where ``rows``
        lists the diode index of each sun row (the lit ones). Jacobians are with
        respect to the physical error state (dphi rad, beta rad/s, C, alpha rad,
        eps rad, s, zeta rad, beta_B uT). ``h_mag`` is the predicted *raw* reading
        in 'simultaneous' mode and the predicted body field otherwise.
        """
        n = self.n
        mg = mag_uT if mag_uT is not None else np.zeros(3)
        self._mag_rows(mg, B_eci_uT)
        hm = self._h[0:3].copy()
        Hm = self._H[0:3, :].copy()
        sv = sun if sun is not None else np.zeros(self.N)
        m = self._sun_rows(sv, s_eci_unit, float(lit_fraction), albedo)
        hs = np.zeros(m)
        Hs = np.zeros((m, n))
        rows = []
        if m > 0:
            hs[:] = self._h[0:m]
            Hs[:, :] = self._H[0:m, :]
        # recover which diodes were used
        s = quat.rotate_inv(self.q, s_eci_unit)
        for j in range(self.N):
            c = self.normals[j, 0] * s[0] + self.normals[j, 1] * s[1] + self.normals[j, 2] * s[2]
            if c > float(self.cfg["dark_margin"]):
                rows.append(j)
        return hm, Hm, hs, Hs, rows

    # ------------------------------------------------------------------ update
    def update(self, mag_uT, sun, B_eci_uT, s_eci_unit, lit_fraction, albedo=None):
        """Measurement update (Algorithm 1 lines 7-15). Returns UPD_NONE/UPD_OK/UPD_INIT.

        ``mag_uT``: RAW magnetometer reading in B (uT) or None. In 'mekf' and
        'diode-cal' modes it is corrected with the stored calibration
        (``set_mag_params``); in 'simultaneous' mode the raw reading is
        modelled as ``T(s, zeta) Q(q)^T B_N + beta_B``.
        ``sun``: the N diode signals (AM0 units) or None. ``B_eci_uT``: on-board
        IGRF field in the inertial frame. ``s_eci_unit``: unit satellite->Sun
        vector, inertial. ``lit_fraction``: geometric illumination in [0, 1]
        (0 = umbra; diode rows are skipped below ``lit_min``, and the direct
        term is scaled by it otherwise). ``albedo``: per-diode albedo
        irradiance in AM0 units (N) evaluated at the current attitude
        estimate, or None; it is treated as known (no Jacobian with respect
        to the attitude).

        Not initialised (or ``needs_init``): tries TRIAD (needs sunlight) and
        returns UPD_INIT on success.
        """
        self.last_rows = 0
        mag_ok = False
        sun_ok = False
        try:
            if B_eci_uT is None or len(B_eci_uT) != 3 or not _finite_vec(B_eci_uT, 3):
                self.rejected["nonfinite_input"] += 1
                return UPD_NONE
            if mag_uT is not None:
                if len(mag_uT) == 3 and _finite_vec(mag_uT, 3):
                    mag_ok = True
                else:
                    self.rejected["nonfinite_input"] += 1
            lit = 0.0
            if sun is not None:
                lit = float(lit_fraction)
                if (len(sun) == self.N and _finite_vec(sun, self.N) and s_eci_unit is not None
                        and len(s_eci_unit) == 3 and _finite_vec(s_eci_unit, 3) and _finite(lit)
                        and (albedo is None or (len(albedo) == self.N and _finite_vec(albedo, self.N)))):
                    sun_ok = True
                else:
                    self.rejected["nonfinite_input"] += 1
            if sun_ok and lit < float(self.cfg["lit_min"]):
                sun_ok = False
                self.n_eclipse += 1
            if lit > 1.0:
                lit = 1.0
        except (TypeError, ValueError):
            self.rejected["nonfinite_input"] += 1
            return UPD_NONE
        if not self.initialized or self.needs_init:
            # (albedo is attitude-dependent: not used for the TRIAD of an unknown attitude)
            if mag_ok and sun_ok and self.init_triad(mag_uT, sun, B_eci_uT, s_eci_unit, None):
                return UPD_INIT
            if not self.initialized:
                return UPD_NONE
        applied = False
        gated = False
        try:
            r = self._batch(mag_ok, mag_uT, B_eci_uT, sun_ok, sun, s_eci_unit, lit, albedo)
            if r == 1:
                applied = True
            elif r == 2:
                gated = True
        except (ValueError, ZeroDivisionError):
            self.rejected["linalg"] += 1
        except MemoryError:
            self.rejected["memory"] += 1
        if applied:
            self._gated_run = 0
            self.n_update += 1
        elif gated:
            self._gated_run += 1
            lim = int(self.cfg["reinit_after"])
            if lim > 0 and self._gated_run >= lim:
                self.needs_init = True
        return UPD_OK if applied else UPD_NONE

    def _batch(self, mag_ok, mag_uT, B_eci_uT, sun_ok, sun, s_eci_unit, lit, albedo):
        # Stack the magnetometer rows (0..2) and the lit diode rows (then on), all
        # linearised at the prior state, normalise them, chi-square gate each block
        # on its own normalised innovation, and apply the accepted rows in ONE
        # square-root update. Returns 1 applied, 2 all gated, 0 nothing usable.
        n = self.n
        D = self.D
        H = self._H
        mm = 0
        if mag_ok:
            Bn = self._mag_rows(mag_uT, B_eci_uT)
            if Bn > 1.0:                 # < 1 uT: no usable field
                sig = float(self.cfg["sigma_mag_uT"])
                fr = float(self.cfg["sigma_mag_frac"]) * Bn
                if fr > 0.0:
                    sig = math.sqrt(sig * sig + fr * fr)
                for r in range(3):
                    self._scale[r] = Bn
                    self._sig[r] = sig
                mm = 3
            else:
                self.rejected["nonfinite_input"] += 1
        ms = 0
        if sun_ok:
            ms = self._sun_rows(sun, s_eci_unit, lit, albedo, mm)   # (sets their _sig)
            for r in range(mm, mm + ms):
                self._scale[r] = 1.0
        m = mm + ms
        if m == 0:
            return 0
        z = self._z
        sv = self._sv
        Dn = D[0:n]
        for r in range(m):
            k = 1.0 / self._scale[r]
            z[r] = (self._y[r] - self._h[r]) * k
            sv[r] = self._sig[r] * k
            H[r, :] *= Dn
            H[r, :] *= k
        if not _finite_vec(z, m):
            self.rejected["nonfinite_result"] += 1
            return 0
        # per-block gates (thesis has none; an absurd innovation must not enter)
        a = 0
        b = m
        gated = False
        if mm:
            chi2 = self._block_chi2(0, mm)
            self.last_chi2_mag = chi2
            if self._gate(chi2, 0, mm, "gate_mag", "mag", True):
                a = mm
                gated = True
        if ms:
            chi2 = self._block_chi2(mm, ms)
            if ms >= 3 and not (mm and a) and self._over(chi2, ms) > float(self.cfg["gate_hard"]):
                # one bad diode (stuck, shadowed, glint) must not veto the others:
                # drop the row with the largest standardised innovation, gate again
                # (only when the magnetometer block, if any, agreed with the state)
                ms = self._drop_worst_row(mm, ms)
                chi2 = self._block_chi2(mm, ms)
                self.rejected["diode_row_dropped"] += 1
            self.last_chi2_sun = chi2
            b = mm + ms
            # (no inflation for the diodes when the magnetometer block was rejected)
            if self._gate(chi2, mm, ms, "gate_sun", "sun", not (mm and a)):
                b = mm
                gated = True
        if b <= a:
            return 2 if gated else 0
        return self._apply(a, b)

    def _over(self, chi2, m):
        # chi2 / L (L = the gate); 0 when gating is off
        if not self.cfg["gate"]:
            return 0.0
        return chi2 / (float(self.cfg["gate_scale"]) * _chi2_limit(m))

    def _gate(self, chi2, r0, m, reason, block, may_inflate):
        # True = reject the block. Between the gate L and gate_hard L the block is
        # kept with its noise inflated by sqrt(chi2 / L) (so its chi2 drops to <= L):
        # an overconfident filter (model errors not in V) keeps using good data,
        # while garbage (far beyond the gate) is rejected.
        if not _finite(chi2):
            self.rejected["nonfinite_result"] += 1
            return True
        r = self._over(chi2, m)
        if r <= 1.0:
            return False
        if may_inflate and r <= float(self.cfg["gate_hard"]):
            k = math.sqrt(r)
            for i in range(r0, r0 + m):
                self._sv[i] *= k
            self.inflated[block] += 1
            return False
        self.rejected[reason] += 1
        return True

    def _drop_worst_row(self, r0, m):
        # Remove, among rows r0..r0+m-1, the one with the largest |z_r| / sqrt(S_rr)
        # (S_rr = |F H_r^T|^2 + sv_r^2); the last row moves into its slot. Returns m - 1.
        F = self.F
        H = self._H
        z = self._z
        sv = self._sv
        worst = r0
        wv = -1.0
        for r in range(r0, r0 + m):
            c = np.dot(F, H[r, :])
            srr = np.dot(c, c) + sv[r] * sv[r]
            v = z[r] * z[r] / srr
            if v > wv:
                wv = v
                worst = r
        last = r0 + m - 1
        if worst != last:
            H[worst, :] = H[last, :]
            z[worst] = z[last]
            sv[worst] = sv[last]
        return m - 1

    def _block_chi2(self, r0, m):
        # Normalised innovation squared z^T S^-1 z of rows r0..r0+m-1, S = H P H^T + V,
        # from the whitened innovation factor G = qr_r([F H~^T; I]) (G^T G = S~ >= I):
        # chi2 = |G^-T z~|^2 (whitened: H~ = H / sqrt V, z~ = z / sqrt V).
        n = self.n
        M = np.zeros((n + m, m))
        zt = np.zeros(m)
        M[0:n, :] = np.dot(self.F, self._H[r0:r0 + m, :].transpose())
        for i in range(m):
            k = 1.0 / self._sv[r0 + i]
            M[0:n, i] *= k
            M[n + i, i] = 1.0
            zt[i] = self._z[r0 + i] * k
        G = sqrkf.qr_r(M, overwrite=True)
        M = None
        w = spla.solve_triangular(G.transpose().copy(), zt, lower=True)
        return np.dot(w, w)

    def _apply(self, a, b):
        # Square-root update with rows a..b-1 (Algorithm 1 lines 8-15, square-root
        # Joseph form Eq. 5.28, by adcs.sqrkf.SqrtKF.update) in normalised units. The
        # new factor goes to the spare buffer and is committed only if finite.
        n = self.n
        D = self.D
        m = b - a
        H = self._H
        z = self._z
        sv = self._sv
        if a > 0:                       # move the accepted rows to the top ...
            for i in range(m):
                H[i, :] = H[a + i, :]
                z[i] = z[a + i]
                sv[i] = sv[a + i]
        for i in range(m, H.shape[0]):  # ... and pad with null rows (H = 0, z = 0: no effect),
            H[i, :] = 0.0               # so SqrtKF always sees one batch size (one workspace)
            z[i] = 0.0
            sv[i] = 1.0
        kf = self._kf
        dx, Fn = kf.update(self.F, H, sv, z, dx=self._dx, out=self._Fb)
        if not _finite_vec(dx, n) or not _finite(np.sum(Fn)):
            self.rejected["nonfinite_result"] += 1
            return 0
        # physical correction
        p = self._tmp3b
        for i in range(3):
            p[i] = dx[i] * D[i]
        if not (p[0] * p[0] + p[1] * p[1] + p[2] * p[2] < 1.0):   # > 57 deg in one step
            self.rejected["absurd_step"] += 1
            return 2
        dq = quat.exp_rv(p, self._dq)
        qc = quat.qmul(self.q, dq, self._qc)
        quat.normalize(qc)
        if n > 6:
            for j in range(self.N):
                if not (self.C[j] + dx[self.i_C + j] * D[self.i_C + j] > 0.05):
                    self.rejected["absurd_step"] += 1
                    return 2
            if n > self.i_s:
                for i in range(3):
                    if not (self.mag_s[i] + dx[self.i_s + i] * D[self.i_s + i] > 0.05):
                        self.rejected["absurd_step"] += 1
                        return 2
        # commit (Algorithm 1 line 15): multiplicative attitude, additive rest
        self._Fb = self.F
        self.F = Fn
        for i in range(4):
            self.q[i] = qc[i]
        for i in range(3):
            self.bias_rad_s[i] = self.bias_rad_s[i] + dx[3 + i] * D[3 + i]
        if n > 6:
            for j in range(self.N):
                i = self.i_C + j
                self.C[j] = self.C[j] + dx[i] * D[i]
                i = self.i_alpha + j
                self.alpha[j] = self.alpha[j] + dx[i] * D[i]
                i = self.i_eps + j
                self.eps[j] = self.eps[j] + dx[i] * D[i]
            sunsensor.normals(self.alpha, self.eps, self.normals)
            if n > self.i_s:
                for i in range(3):
                    k = self.i_s + i
                    self.mag_s[i] = self.mag_s[i] + dx[k] * D[k]
                    k = self.i_zeta + i
                    self.mag_zeta[i] = self.mag_zeta[i] + dx[k] * D[k]
                    k = self.i_bmag + i
                    self.mag_bias_uT[i] = self.mag_bias_uT[i] + dx[k] * D[k]
        self.last_rows = m
        return 1

    # --------------------------------------------------------------- outputs
    def sigma(self):
        """1-sigma of every state in physical units (n,): ``D_j |F[:, j]|``
        (rad, rad/s, -, rad, rad, -, rad, uT in state order)."""
        n = self.n
        out = np.zeros(n)
        F = self.F
        for j in range(n):
            col = F[0:j + 1, j]
            out[j] = math.sqrt(np.dot(col, col)) * self.D[j]
        return out

    def sigma_groups(self):
        """Largest 1-sigma per group, display units: dict with 'att_deg', 'bias_deg_s'
        and, when estimated, 'C', 'alpha_deg', 'eps_deg', 's', 'zeta_deg', 'bmag_uT'."""
        s = self.sigma()
        r2d = 1.0 / _DEG
        N = self.N

        def mx(i0, k, f):
            v = 0.0
            for i in range(i0, i0 + k):
                if s[i] > v:
                    v = s[i]
            return v * f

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
        """Unit-consistent covariance norm for the phase-exit threshold (fixes defect #14).

        RMS over the calibration states of the current mode of sigma_j / sigma0_j
        (= ``|F[:, cal]|_Frobenius / sqrt(n_cal)`` in the normalised units):
        1.0 at a full reset, -> 0 as the calibration converges. In 'mekf' mode
        (no calibration states) it is taken over attitude and bias.
        """
        F = self.F
        n = self.n
        j0 = 6 if n > 6 else 0
        acc = 0.0
        for j in range(j0, n):
            col = F[0:j + 1, j]
            acc += np.dot(col, col)
        return math.sqrt(acc / (n - j0))

    def rejected_total(self):
        t = 0
        for k in self.rejected:
            t += self.rejected[k]
        return t
