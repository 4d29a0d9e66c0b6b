# The ADCS application (adcs/app.py), part 2 of 5: sensors and on-board models.  The preallocated
# arrays, the flight modules (imported by name; a missing one is logged, not fatal), sensor reads
# and the calibrated magnetometer, the field-direction rate, the diode Sun vector with its
# hysteresis flag and albedo removal, position (board fix or the on-board propagator), IGRF and
# Sun models, the eclipse decision, the fallback B-cross law and the on-board albedo at the
# current attitude estimate.  adcs.app.ADCS inherits these methods; see adcs/app.py.
import math

from ulab import numpy as np

from adcs.app_support import R2D, _EV_MISSING, _Support, _import, _norm3


class _Sensing(_Support):
    # ------------------------------------------------------------------ sensors, models
    def _read(self):
        b = self.board
        self.ok_gyro = b.read_gyro(self.gyro)
        self.ok_mag = b.read_mag(self.mag_raw)
        self.ok_sun = b.read_sun(self.sun_raw)
        self.ok_pos = b.read_position(self.pos)
        if not self.ok_gyro:
            self.read_errors += 1
        if not self.ok_mag:
            self.read_errors += 1
        if not self.ok_sun:
            self.read_errors += 1
        if self.ok_mag:
            if self.magcal is not None and self.magcal.calibrated:
                self.magcal.correct(self.mag_raw, self.mag_body)
            else:
                for i in range(3):
                    self.mag_body[i] = self.mag_raw[i]
            self._mag_rate()
        g = self.gyro
        bb = self.bias_est
        for i in range(3):
            self.omega_est[i] = g[i] - bb[i]
        self.rate_deg_s = _norm3(self.omega_est) * R2D
        self._sun_from_diodes()

    def _mag_rate(self):
        # Angular rate of the field direction in the body frame, |b^_k - b^_k-1| / dt
        # (deg/s).  It sees the rotation perpendicular to B without the gyro bias,
        # so the rough detumble can end even when |bias| exceeds tau_1 (the
        # thesis's raw-gyro test alone would then never pass).
        m = self.mag_body
        n = _norm3(m)
        if not (n > 1.0):
            return
        bx, by, bz = m[0] / n, m[1] / n, m[2] / n
        p = self._bhat_prev
        tp = self._t_prev_mag
        self._bhat_prev = (bx, by, bz)
        self._t_prev_mag = self.t_ns
        if p is None or tp is None or self.t_ns <= tp:
            return
        dx, dy, dz = bx - p[0], by - p[1], bz - p[2]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        ang = 2.0 * math.asin(d / 2.0) if d < 2.0 else math.pi
        self.mag_rate_deg_s = ang / ((self.t_ns - tp) / 1e9) * R2D

    def _sun_from_diodes(self):
        # Diode Sun vector and the thesis hysteresis flag on |I / C|.
        ss = self.mods["sunsensor"]
        if ss is None or not self.ok_sun:
            self.sun_valid = False
            self.in_sun = False
            return
        C = self.C_est
        acc = 0.0
        for j in range(6):
            v = self.sun_raw[j] / C[j]
            acc += v * v
        mag = math.sqrt(acc)
        if self.in_sun:
            self.in_sun = mag > float(self.cfg.sun_off)
        else:
            self.in_sun = mag > float(self.cfg.sun_on)
        # Earth albedo removed (I~_j / C_j - a_j, sunsensor.sun_vector) once the
        # attitude is known: a_j from the on-board model at the last estimate.
        # Before that (TRIAD), and without the model, the raw least squares.
        alb = None
        est = self.est
        if self.albedo is not None and est is not None and est.initialized and self._models():
            alb = self._albedo_now()
            sa = self.sun_albedo
            for j in range(6):
                sa[j] = alb[j]              # kept for telemetry/the record: _alb is reused
        self.sun_albedo_removed = alb is not None
        r = ss.sun_vector(self.sun_raw, C, self.normals, albedo=alb, out=self.sun_body)
        self.sun_valid = r is not None
        if not self.sun_valid:
            self.sun_body[0] = self.sun_body[1] = self.sun_body[2] = 0.0

    def _position(self):
        if self.ok_pos:
            self.pos_valid = True
            return True
        if self.orbit is not None:
            self.pos_valid = bool(self.orbit.position(self.t_ns, self.pos))
            return self.pos_valid
        self.pos_valid = False
        return False

    def _models(self):
        # IGRF field and Sun direction at the current time/position (once per t).
        if self.models_t_ns == self.t_ns:
            return self.pos_valid
        self.models_t_ns = self.t_ns
        if not self._position():
            return False
        if self.igrf is not None:
            self.igrf.field_eci(self.pos, self.t_ns, self.B_eci)
        sm = self.mods["sun"]
        if sm is not None:
            sm.sun_eci(self.t_ns, self.s_earth)
            sm.sun_from_sat(self.pos, self.t_ns, self.s_eci)
            self.lit_model = bool(sm.in_sunlight(self.pos, self.s_earth))
        return True

    def _lit(self):
        # Sunlit for the estimator: the diode hysteresis flag, and the
        # geometric eclipse model too when configured and available.
        if not self.in_sun or not self.sun_valid:
            return False
        if self.cfg.use_eclipse_model and self.pos_valid and self.mods["sun"] is not None:
            return self.lit_model
        return True

    # ------------------------------------------------------------------ controllers
    def _bcross(self, omega, B):
        # Thesis Eq. 5.1 as a dipole: m = (k/|B|) (w x b^), so that
        # tau = m x B = -k (I - b^ b^T) w; per-axis saturation by scaling.
        det = self.detumbler
        if det is not None:
            det.command(omega, B, self.dipole)
            return
        bn = _norm3(B)
        if not (bn > 1e-3):
            return
        k = float(self.cfg.bcross_gain) or 5.0e-6      # N m s (anchors.md D1, 1U)
        k = k / (bn * bn * 1e-6)                        # m = k (w x B) / |B|^2, B in uT -> T
        wx, wy, wz = omega[0], omega[1], omega[2]
        bx, by, bz = B[0], B[1], B[2]
        mx = k * (wy * bz - wz * by)
        my = k * (wz * bx - wx * bz)
        mz = k * (wx * by - wy * bx)
        mmax = float(self.cfg.dipole_max_Am2)
        big = max(abs(mx), abs(my), abs(mz))
        if big > mmax:
            s = mmax / big
            mx *= s
            my *= s
            mz *= s
        self.dipole[0] = mx
        self.dipole[1] = my
        self.dipole[2] = mz

    def _albedo_now(self):
        # Per-diode albedo (AM0 units) at the current attitude estimate.
        qm = self.mods["quat"]
        q = self.est.q
        n = self._nadir_N
        rn = _norm3(self.pos)
        for i in range(3):
            n[i] = -self.pos[i] / rn
        qm.rotate_inv(q, n, self._nadir_B)
        qm.rotate_inv(q, self.s_earth, self._sun_B)
        pole = None
        if self.albedo.zonal:
            pole = qm.rotate_inv(q, self._pole_N, self._pole_B)
        self.albedo.diode_albedo(self.est.normals, self._nadir_B, self._sun_B, rn, self._alb, pole)
        return self._alb

    def _init_arrays(self):
        # ADCS.__init__, part: preallocated sensor and model arrays, state flags
        # --- sensor and model arrays (preallocated) -------------------------
        self.gyro = np.zeros(3)          # raw gyro, body, rad/s
        self.mag_raw = np.zeros(3)       # raw magnetometer, body, uT
        self.mag_body = np.zeros(3)      # calibrated magnetometer, uT
        self.sun_raw = np.zeros(6)       # diode signals
        self.pos = np.zeros(3)           # r_N, km
        self.B_eci = np.zeros(3)         # predicted field, ECI, uT
        self.s_earth = np.zeros(3)       # Earth->Sun unit, ECI
        self.s_eci = np.zeros(3)         # satellite->Sun unit, ECI
        self.sun_body = np.zeros(3)      # diode Sun vector, body
        self.omega_est = np.zeros(3)     # gyro - bias, rad/s
        self.q_est = np.array([1.0, 0.0, 0.0, 0.0])
        self.bias_est = np.zeros(3)
        self.dipole = np.zeros(3)
        self.ok_gyro = self.ok_mag = self.ok_sun = self.ok_pos = False
        self.pos_valid = False
        self.models_t_ns = None
        self.lit_model = True
        self.in_sun = False
        self.sun_valid = False
        self.sun_albedo_removed = False  # sun_body had the on-board albedo removed ...
        self.sun_albedo = np.zeros(6)    # ... this one (AM0 units per diode)
        self.rate_deg_s = 0.0
        self.mag_rate_deg_s = 360.0      # |d b^/dt| of the calibrated field direction (bias-free rate bound)
        self._bhat_prev = None
        self._t_prev_mag = None
        self.sigma_att_deg = 180.0
        self.sigma_bias_deg_s = 100.0
        self._coils_on = False

    def _init_modules(self):
        # ADCS.__init__, part: import the flight modules (adcs.<name>) and build their objects
        cfg = self.cfg
        # --- modules ---------------------------------------------------------
        self.mods = {}
        for name in ("igrf", "sun", "orbit", "magcal", "sunsensor", "triad", "quat",
                     "detumble", "mekf", "pointing", "albedo"):
            m, err = _import(name)
            self.mods[name] = m
            if err is not None and name != "albedo":
                self.event(_EV_MISSING, err)
        m = self.mods
        self.igrf = self._try(lambda: m["igrf"].IGRF(int(cfg.igrf_degree)), "igrf init") if m["igrf"] else None
        self.orbit = None
        if m["orbit"]:
            self.orbit = self._try(lambda: self._orbit_from_file(m["orbit"]), "orbit init")
        self.magcal = None
        if m["magcal"]:
            n_max = int(cfg.magcal_samples) + int(cfg.magcal_extend_samples) * (int(cfg.magcal_max_tries) - 1)
            if n_max > 600:
                n_max = 600
            self.magcal = self._try(lambda: m["magcal"].MagCal(n_max=n_max), "magcal init")
        self.magcal_target = int(cfg.magcal_samples)
        self.magcal_tries = 0
        self.magcal_done = False
        self.magcal_failed = False
        self.mag_params = None           # [a, b, c, rho, lam, phi, x0, y0, z0] of the active calibration
        self._magcal_last_ns = None
        ss = m["sunsensor"]
        if ss:
            self.C_est = np.ones(6)
            self.alpha_est = ss.nominal_alpha()
            self.eps_est = ss.nominal_eps()
            self.normals = ss.normals(self.alpha_est, self.eps_est)
        else:
            self.C_est = self.alpha_est = self.eps_est = self.normals = None
        self.diodecal_done = False
        self.detumbler = None            # B-cross with the bias-corrected gyro (FINE_DETUMBLE)
        self.detumbler_rough = None      # the DETUMBLE law (B-dot by default)
        if m["detumble"]:
            self.detumbler = self._try(lambda: self._make_detumbler(m["detumble"]), "detumble init")
            if cfg.detumble_law == "bdot":
                self.detumbler_rough = self._try(lambda: self._make_detumbler(m["detumble"], "bdot"),
                                                 "detumble init")
            else:
                self.detumbler_rough = self.detumbler
        self.est = None                  # MEKF instance (created on entry to DIODE_CAL / MEKF)
        self.est_kind = None
        self.simcal_rejected = False     # the simultaneous filter's result failed its check: diode-cal path
        self.simcal_rms_uT = -1.0        # |B| residual of its magnetometer calibration (-1: not checked)
        self.simcal_ref_rms_uT = -1.0    # ... and of the batch fit of the same samples
        self.est_ready = False
        self.est_t0_ns = None
        self.sig_groups = None
        self.pointer = None
        self.pointing_err_deg = 0.0
        self.pointing_failed = False
        self.pointing_aborts = 0
        self._sun_B = np.zeros(3)
        self._nadir_N = np.zeros(3)
        self._nadir_B = np.zeros(3)
        self._pole_N = np.array([0.0, 0.0, 1.0])   # Earth's spin axis (ECI z; the CIP is < 0.2 deg off)
        self._pole_B = np.zeros(3)
        self._alb = np.zeros(6)
        ax = cfg.pointing_axis
        an = _norm3(ax) or 1.0
        self._axis_B = np.array([ax[0] / an, ax[1] / an, ax[2] / an])
        self.albedo = None
        if cfg.use_albedo and m["albedo"] is not None:
            self.albedo = self._try(lambda: m["albedo"].Albedo(zonal=bool(cfg.albedo_zonal)), "albedo init")
        self._hold_t0 = None
