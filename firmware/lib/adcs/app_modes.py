# The ADCS application (adcs/app.py), part 4 of 5: the mode handlers.  Mode entry, one step of
# each mode with its exit tests (thesis Fig. 5.1), the estimator adapter (adcs.mekf: W and V from
# the sensor noise figures, calibration hand-over, export) and pointing; the calibration phases
# are in adcs/app_cal.py.  adcs.app.ADCS inherits these methods; see adcs/app.py.
import gc
import math

from adcs.app_cal import _Cal
from adcs.gyrobias import GyroBias
from adcs.app_support import (D2R, DETUMBLE, DIODE_CAL, FINE_DETUMBLE, MAG_CAL, MEKF, POINTING, R2D, SAFE,
                              NS, _EV_INIT, _EV_TIMEOUT, _norm3)


class _Modes(_Cal):
    # ------------------------------------------------------------------ modes
    def _enter(self, mode):
        cfg = self.cfg
        if mode == MAG_CAL:
            self._magcal_last_ns = None
        elif mode == DIODE_CAL:
            kind = "diode-cal" if self.simcal_rejected else cfg.diodecal_filter
            self._est_new(kind)                     # 'diode-cal' or 'simultaneous' (thesis 5.2)
            self._bias_init_reset()
            if kind == "simultaneous" and self.magcal is not None:
                self.magcal.reset()                 # samples for the attitude-independent check
                self._magcal_last_ns = None
        elif mode in (FINE_DETUMBLE, MEKF):
            self._est_new("mekf")
        elif mode == POINTING:
            pm = self.mods["pointing"]
            if pm is not None and self.pointer is None:
                self.pointer = self._try(lambda: self._make_pointer(pm), "pointing init")
        elif mode == SAFE:
            self.est = None
            self.est_ready = False
            self.est_t0_ns = None
            self.pointer = None
            gc.collect()
        _ = cfg

    def _mode_step(self, dt_s):
        mode = self.mode
        cfg = self.cfg
        ms = self._mode_s()
        if mode == DETUMBLE:
            raw = _norm3(self.gyro) * R2D
            if self.ok_mag:
                dr = self.detumbler_rough
                if dr is not None and dr.mode == "bdot":
                    dr.command(self.gyro, self.mag_body, self.dipole, dt_s)
                elif self.ok_gyro:
                    self._bcross(self.gyro, self.mag_body)
            tau1 = float(cfg.detumble_exit_deg_s)
            slow = (self.ok_gyro and raw < tau1) or (cfg.detumble_law == "bdot" and self.mag_rate_deg_s < tau1)
            if self._held(slow, cfg.detumble_hold_s):
                self.set_mode(self._next_after_detumble(), "|w~| = %.2f deg/s, |db/dt| = %.2f deg/s < tau_1"
                              % (raw, self.mag_rate_deg_s))
            elif ms >= int(cfg.detumble_max_s):
                self.event(_EV_TIMEOUT, "DETUMBLE time cap %d s (|w~| = %.2f deg/s)" % (ms, raw))
                self.set_mode(self._next_after_detumble(), "time cap")
        elif mode == MAG_CAL:
            self._magcal_step()
        elif mode == DIODE_CAL:
            self._estimate(dt_s, True)
            if self.est_kind == "simultaneous":
                self._simcal_sample()
            self._diodecal_exit(ms)
        elif mode == FINE_DETUMBLE:
            self._estimate(dt_s, False)
            if self.ok_gyro and self.ok_mag:
                self._bcross(self.omega_est, self.mag_body)
            if self._held(self.ok_gyro and self.rate_deg_s < float(cfg.fine_exit_deg_s), cfg.fine_hold_s):
                self.set_mode(MEKF, "|w~ - b^| = %.3f deg/s < tau_2" % self.rate_deg_s)
            elif ms >= int(cfg.fine_max_s):
                self.event(_EV_TIMEOUT, "FINE_DETUMBLE time cap %d s (%.3f deg/s)" % (ms, self.rate_deg_s))
                self.set_mode(MEKF, "time cap")
        elif mode == MEKF:
            self._estimate(dt_s, False)
            if (cfg.pointing_enable and self.mods["pointing"] is not None and not self.pointing_failed
                    and ms >= int(cfg.mekf_min_s)
                    and self.est_ready and self.sigma_att_deg < float(cfg.mekf_sigma_att_deg)
                    and self.sigma_bias_deg_s < float(cfg.mekf_sigma_bias_deg_s)):
                self.set_mode(POINTING, "sigma att %.2f deg, bias %.4f deg/s"
                              % (self.sigma_att_deg, self.sigma_bias_deg_s))
        elif mode == POINTING:
            self._estimate(dt_s, False)
            if self.ok_gyro and self.rate_deg_s > float(cfg.pointing_max_rate_deg_s):
                # safety envelope: magnetic pointing can pump energy in; damp first
                self.pointing_aborts += 1
                if self.pointing_aborts >= int(cfg.pointing_max_aborts):
                    self.pointing_failed = True
                self.event(_EV_TIMEOUT, "POINTING rate %.2f deg/s above %.2f (abort %d)"
                           % (self.rate_deg_s, float(cfg.pointing_max_rate_deg_s), self.pointing_aborts))
                self.set_mode(FINE_DETUMBLE, "rate too high for POINTING")
                return
            if self.pointer is not None and self.est_ready:
                if self.sigma_att_deg <= float(cfg.pointing_max_sigma_deg):
                    self._point()
                elif self.ok_gyro and self.ok_mag:
                    # attitude too uncertain to point (eclipse): damp the rate instead
                    self._bcross(self.omega_est, self.mag_body)
                    self.pointing_err_deg = float("nan")
            elif self.pointer is None:
                self.pointing_failed = True
                self.set_mode(MEKF, "no pointing controller")
        elif mode == SAFE:
            if ms >= int(cfg.safe_hold_s):
                self.set_mode(DETUMBLE, "SAFE hold over")

    # -- estimator adapter (adcs.mekf) ---------------------------------------------------------
    def _est_new(self, kind):
        # Enter estimator kind 'diode-cal' or 'mekf'.  One MEKF instance is
        # kept across DIODE_CAL -> FINE_DETUMBLE -> MEKF (set_mode keeps the
        # attitude/bias covariance); after SAFE it is rebuilt.
        mm = self.mods["mekf"]
        if mm is None:
            return
        est = self.est
        if est is not None:
            if est.mode != kind:
                est.set_mode(kind, reset="none")
            self.est_kind = kind
            return
        self.est_ready = False
        self.est_t0_ns = None
        gc.collect()
        mc = self.mekf_config(kind)
        est = self._try(lambda: mm.MEKF(mc), "mekf init")
        if est is None:
            self.est_kind = None
            return
        self.est = est
        self.est_kind = kind
        self._est_load_calibration()

    def mekf_config(self, kind):
        # MEKF config dict (adcs.mekf keys) of estimator ``kind`` from the flight
        # config's sensor noise figures: W from the gyro (one sample held per cycle:
        # sigma dt per step, plus the model-error density) and the bias random walk;
        # V_mag = magnetometer noise (+) reference-field error, per axis, as a
        # fraction of |B|: a position error sigma_r moves a dipole field by
        # ~2.3 |B| sigma_r / r per axis (|grad B| ~ 3 |B| / r, averaged over
        # direction and latitude), (+) the configured residual; V_diode = noise
        # (+) albedo residual.  ((+) = root sum of squares.)
        cfg = self.cfg
        r_km = 6378.137 + float(cfg.orbit_alt_km)
        fp = 2.3 * float(cfg.mekf_pos_sigma_km) / r_km
        fr = float(cfg.mekf_mag_ref_frac)
        dn = float(cfg.mekf_diode_noise)
        dr = float(cfg.mekf_diode_resid)
        # the simultaneous filter starts from a TRIAD on the uncalibrated magnetometer
        s0 = cfg.simcal_sigma0_att_deg if kind == "simultaneous" else cfg.mekf_sigma0_att_deg
        return {"mode": kind, "sigma0_att_rad": float(s0) * D2R,
                "q_att_rad_rts": float(cfg.mekf_att_noise_rad_rts),
                "gyro_noise_rad_s": float(cfg.mekf_gyro_noise_rad_s),
                "q_bias_rad_s_rts": float(cfg.mekf_gyro_walk_rad_s_rts),
                "sigma_mag_uT": float(cfg.mekf_mag_noise_uT),
                "sigma_mag_frac": math.sqrt(fp * fp + fr * fr),
                "sigma_diode": math.sqrt(dn * dn + dr * dr),
                "albedo_rel_err": float(cfg.mekf_albedo_rel_err) if self.albedo is not None else 0.0,
                "consider_diode_cal": bool(cfg.mekf_diode_cal_consider)}

    def _est_load_calibration(self):
        # Hand the magnetometer calibration and the current diode parameters
        # to the MEKF (it corrects the raw magnetometer itself).
        est = self.est
        p = self.mag_params
        if p is not None:
            est.set_mag_params((p[0], p[1], p[2]), (p[3], p[4], p[5]), (p[6], p[7], p[8]))
        if self.C_est is not None:
            est.set_diode_params(self.C_est, self.alpha_est, self.eps_est)

    def _bias_init_reset(self):
        self._bi = GyroBias()
        self._bi_t0 = None
        self._bi_done = False
        self.bias_init = None               # the estimate (rad/s), once made

    def _bias_init_step(self):
        # Gyro bias before the first TRIAD from the calibrated field direction
        # (adcs.gyrobias), over bias_init_s seconds (up to 3x that while the field has
        # not turned enough).  -> True while collecting (TRIAD waits), else False.
        cfg = self.cfg
        span = int(cfg.bias_init_s)
        if span <= 0 or self._bi_done or not self.magcal_done:
            return False
        if self._bi_t0 is None:
            self._bi_t0 = self.t_ns
        age = (self.t_ns - self._bi_t0) // NS
        m = self.mag_body
        n = _norm3(m)
        if self.ok_mag and self.ok_gyro and n > 1.0:
            g = self.gyro
            self._bi.add(m[0] / n, m[1] / n, m[2] / n, g[0], g[1], g[2], self.t_ns)
        if age < span:
            return True
        b = self._bi.solve()
        if b is not None:
            self._bi_done = True
            self.bias_init = b
            self.event(_EV_INIT, "gyro bias from the magnetometer (%d s): [%.3f %.3f %.3f] deg/s"
                       % (self._bi.n, b[0] * R2D, b[1] * R2D, b[2] * R2D))
            return False
        if age < 3 * span:
            return True
        self._bi_done = True                 # give up: TRIAD with the prior bias
        self.event(_EV_INIT, "gyro bias not estimated (the field did not turn in the body frame)")
        return False

    def _estimate(self, dt_s, calibrating):
        est = self.est
        if est is None:
            return
        if not est.initialized and est.reinits == 0 and self._bias_init_step():
            return                           # TRIAD waits for the gyro bias
        models = self._models()
        if est.initialized and self.ok_gyro and dt_s > 0.0:
            est.predict(self.gyro, dt_s)
        if not models:
            if est.initialized:
                self._est_export(calibrating)
            return
        lit = 1.0 if self._lit() else 0.0
        alb = None
        if lit > 0.0 and est.initialized and self.albedo is not None:
            alb = self._albedo_now()
        r = est.update(self.mag_raw if self.ok_mag else None, self.sun_raw if self.ok_sun else None,
                       self.B_eci, self.s_eci, lit, alb)
        if r == 2:
            self.event(_EV_INIT, "%s initialised by TRIAD (re-inits %d)" % (est.mode, est.reinits))
            if est.reinits == 0:
                self.est_t0_ns = self.t_ns       # DIODE_CAL's minimum time counts from here
            b = self.bias_init
            if b is not None and est.reinits == 0:
                est.reset_covariance("all", sigma_bias_rad_s=float(self.cfg.bias_init_sigma_deg_s) * D2R)
                for i in range(3):
                    est.bias_rad_s[i] = b[i]
                self.bias_init = None            # used once
        if est.initialized:
            self.est_ready = True
            self._est_export(calibrating)

    def _est_export(self, calibrating):
        est = self.est
        q = est.q
        for i in range(4):
            self.q_est[i] = q[i]
        for i in range(3):
            self.bias_est[i] = est.bias_rad_s[i]
        g = est.sigma_groups()
        self.sigma_att_deg = g["att_deg"]
        self.sigma_bias_deg_s = g["bias_deg_s"]
        self.sig_groups = g
        if calibrating and self.C_est is not None:
            for j in range(6):
                self.C_est[j] = est.C[j]
                self.alpha_est[j] = est.alpha[j]
                self.eps_est[j] = est.eps[j]
            # the diode Sun vector uses the parameters being estimated (C and normals together)
            self.normals[:, :] = est.normals

    # -- POINTING ----------------------------------------------------------------
    def _make_pointer(self, pm):
        cls = getattr(pm, "MagPointing", None)
        if cls is None:
            return None
        cfg = self.cfg
        return cls(cfg.inertia_kg_m2, float(cfg.dipole_max_Am2), omega_n_rad_s=float(cfg.pointing_wn_rad_s))

    def _point(self):
        # Point the configured body axis at the Sun (estimated attitude and the
        # on-board Sun model, so it also works in eclipse).
        qm = self.mods["quat"]
        qm.rotate_inv(self.q_est, self.s_eci, self._sun_B)
        self.pointer.command_direction(self.omega_est, self.mag_body, self._axis_B, self._sun_B, self.dipole)
        self.pointing_err_deg = self.pointer.error_rad * R2D
