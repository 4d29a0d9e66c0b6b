# Calibration: the batch magnetometer calibration phase (thesis 2.3.1, Eqs. 5.2-5.4, run by
# adcs.magcal), the diode parameters the Sun vector uses (C, alpha, eps and their normals, thesis
# Eqs. 5.6-5.9), the end of the diode calibration, the attitude-independent check of the
# simultaneous filter's magnetometer result (thesis 5.2) and the calibration store.
#
#     cal = Calibration(cfg, magcal_mod, sunsensor_mod, log, health)
#     outcome = cal.magcal_step(meas, env)       # MAG_CAL: sample, solve, retry -> MAGCAL_*
#     cal.simcal_sample(meas, env)               # DIODE_CAL, simultaneous filter: check samples
#     cal.take_diodes(filter)                    # DIODE_CAL: the filter's estimates become active
#     ok = cal.finish_diodecal(filter, est_ready, sigma_att_deg, why)   # False: rejected
#
# State (read by the mode manager, telemetry and the ground): ``magcal`` (adcs.magcal.MagCal or
# None), ``magcal_done``, ``magcal_failed``, ``magcal_tries``, ``magcal_target``,
# ``mag_params`` (9 or None), ``C_est``/``alpha_est``/``eps_est`` (6 each) and ``normals``
# (6 x 3; all None without adcs.sunsensor), ``diodecal_done``, ``simcal_rejected``,
# ``simcal_rms_uT``/``simcal_ref_rms_uT`` (-1: not checked).
#
# CircuitPython + ulab 6.5.3 only.
import math

from ulab import numpy as np

from adcs import calstore
from adcs.events import EV_CONFIG, EV_DIODE, EV_FAULT, EV_INIT, EV_MAG_FAIL, EV_MAG_OK, NS

MAGCAL_NONE = 0         # still sampling (or a failed try that extends / restarts)
MAGCAL_SOLVED = 1
MAGCAL_GAVE_UP = 2      # magcal_max_tries failed: fly on the raw magnetometer
MAGCAL_MISSING = 3      # no adcs.magcal


class Calibration:
    def __init__(self, cfg, magcal_mod, sunsensor_mod, log, health):
        self.cfg = cfg
        self.log = log
        self.ss = sunsensor_mod
        self.magcal = None
        if magcal_mod:
            n_max = int(cfg.magcal_samples) + int(cfg.magcal_extend_samples) * (int(cfg.magcal_max_tries) - 1)
            if n_max > 600:
                n_max = 600
            ms = float(cfg.magcal_max_sigma)
            self.magcal = health.call(lambda: magcal_mod.MagCal(n_max=n_max, max_sigma=ms), "magcal init")
        self.magcal_target = int(cfg.magcal_samples)
        self.magcal_tries = 0
        self.magcal_done = False
        self.magcal_failed = False
        self.mag_params = None           # [a, b, c, rho, lam, phi, x0, y0, z0] of the active calibration
        self.outcome = MAGCAL_NONE       # of the last magcal_step
        self._last_sample_ns = None
        ss = sunsensor_mod
        if ss:
            self.C_est = np.ones(6)
            self.alpha_est = ss.nominal_alpha()
            self.eps_est = ss.nominal_eps()
            self.normals = ss.normals(self.alpha_est, self.eps_est)
        else:
            self.C_est = self.alpha_est = self.eps_est = self.normals = None
        self.diodecal_done = False
        self.simcal_rejected = False     # the simultaneous filter's result failed its check: diode-cal path
        self.simcal_rms_uT = -1.0        # |B| residual of its magnetometer calibration (-1: not checked)
        self.simcal_ref_rms_uT = -1.0    # ... and of the batch fit of the same samples

    def C_mean(self):
        return (sum(self.C_est[j] for j in range(6)) / 6.0) if self.C_est is not None else 0.0

    # -- MAG_CAL ---------------------------------------------------------------------
    def start_sampling(self):
        # A new sampling run (entry to MAG_CAL): the next reading is due at once.
        self._last_sample_ns = None

    def _sample(self, meas, env):
        # One raw magnetometer sample + the on-board field, every magcal_sample_s.
        last = self._last_sample_ns
        t = meas.t_ns
        if last is None or t - last >= int(self.cfg.magcal_sample_s) * NS:
            if self.ok_sample(meas, env) and self.magcal.add_sample(meas.mag_raw, env.B_eci):
                self._last_sample_ns = t

    def ok_sample(self, meas, env):
        return meas.ok_mag and env.update(meas)

    def magcal_step(self, meas, env):
        # MAG_CAL: sample; once magcal_target samples are in, solve (thesis Eqs. 5.2-5.4 first
        # guess, Gauss-Newton); on failure extend the sample set or restart, up to
        # magcal_max_tries.  -> MAGCAL_NONE / _SOLVED / _GAVE_UP / _MISSING.
        self.outcome = self._magcal_step(meas, env)
        return self.outcome

    def _magcal_step(self, meas, env):
        cfg = self.cfg
        mc = self.magcal
        if mc is None:
            self.magcal_failed = True
            return MAGCAL_MISSING
        self._sample(meas, env)
        if mc.n >= self.magcal_target or mc.full():
            res = mc.solve()
            self.magcal_tries += 1
            if res.converged:
                self.magcal_done = True
                self.mag_params = [float(res.params[i]) for i in range(9)]
                self.save(meas.t_ns)
                b = res.bias
                self.log.event(EV_MAG_OK, "magnetometer calibrated: n=%d rms=%.2f uT bias=[%.1f %.1f %.1f] uT"
                               % (res.n_samples, res.residual_rms_uT, b[0], b[1], b[2]))
                return MAGCAL_SOLVED
            self.log.event(EV_MAG_FAIL, "magnetometer calibration failed: %s (try %d, n=%d)"
                           % (res.reason, self.magcal_tries, res.n_samples))
            if self.magcal_tries >= int(cfg.magcal_max_tries):
                self.magcal_failed = True
                self.save(meas.t_ns)             # a reset must not start the calibration again
                return MAGCAL_GAVE_UP
            ext = int(cfg.magcal_extend_samples)
            if ext > 0 and not mc.full():
                self.magcal_target = min(mc.n + ext, mc.n_max)
            else:
                mc.reset()
                self.magcal_target = int(cfg.magcal_samples)
        return MAGCAL_NONE

    def apply_mag_params(self, p):
        # Make [a, b, c, rho, lam, phi, x0, y0, z0] the active magnetometer calibration (T of
        # Eq. 3.11, bias in uT).
        a, b, c, rho, lam, phi = p[0], p[1], p[2], p[3], p[4], p[5]
        cl = math.cos(lam)
        T = np.array([[a, 0.0, 0.0], [b * math.sin(rho), b * math.cos(rho), 0.0],
                      [c * math.sin(lam), c * math.sin(phi) * cl, c * math.cos(phi) * cl]])  # Eq. 3.11
        self.magcal.set_calibration(T, (p[6], p[7], p[8]))
        self.mag_params = [float(x) for x in p]
        self.magcal_done = True

    # -- diodes ------------------------------------------------------------------------
    def take_diodes(self, flt):
        # While the calibrating filter runs, its diode estimates are the active ones (the Sun
        # vector uses C and the normals together).
        if self.C_est is None:
            return
        for j in range(6):
            self.C_est[j] = flt.C[j]
            self.alpha_est[j] = flt.alpha[j]
            self.eps_est[j] = flt.eps[j]
        self.normals[:, :] = flt.normals

    def reset_diodes(self):
        # Back to the nominal diode parameters (C = 1, nominal normals).
        if self.C_est is None:
            return
        ss = self.ss
        for j in range(6):
            self.C_est[j] = 1.0
            self.alpha_est[j] = ss.ALPHA_NOMINAL[j]
            self.eps_est[j] = ss.EPS_NOMINAL[j]
        ss.normals(self.alpha_est, self.eps_est, self.normals)

    def start_simcal_sampling(self):
        # Entry to DIODE_CAL with the simultaneous filter: collect raw magnetometer samples for
        # the attitude-independent check of its result.
        if self.magcal is not None:
            self.magcal.reset()
            self._last_sample_ns = None

    def simcal_sample(self, meas, env):
        # While the simultaneous filter runs: one raw magnetometer sample (coils are off in
        # DIODE_CAL) + the on-board field every magcal_sample_s.
        mc = self.magcal
        if mc is None or mc.full() or not meas.ok_mag:
            return
        self._sample(meas, env)

    def finish_diodecal(self, flt, est_ready, sigma_att_deg, why, t_ns, health):
        # End of DIODE_CAL (converged or time cap).  The diode normals follow the final angles;
        # the diodes count as calibrated if the filter had started.  After the simultaneous
        # filter its magnetometer result is checked and adopted (simcal_check).  Saves the store.
        # -> True when finished, False when the simultaneous result was rejected (the caller
        # then starts a new filter in DIODE_CAL, or goes to MAG_CAL when no calibration exists).
        ss = self.ss
        if ss is not None and self.C_est is not None:
            ss.normals(self.alpha_est, self.eps_est, self.normals)
        self.diodecal_done = est_ready
        if self.diodecal_done and flt is not None and flt.mode == "simultaneous" and self.magcal is not None:
            # thesis 5.2: the filter calibrated the magnetometer too; adopt it if it passes
            p = [flt.mag_s[0], flt.mag_s[1], flt.mag_s[2], flt.mag_zeta[0], flt.mag_zeta[1],
                 flt.mag_zeta[2], flt.mag_bias_uT[0], flt.mag_bias_uT[1], flt.mag_bias_uT[2]]
            if not self.simcal_check(p, t_ns, health):
                return False
            health.call(lambda: self.apply_mag_params(p), "adopt simultaneous magcal")
            self.log.event(EV_MAG_OK, "magnetometer calibrated by the simultaneous filter (|B| residual %.2f uT)"
                           % self.simcal_rms_uT)
        if self.diodecal_done:
            self.save(t_ns)
        self.log.event(EV_DIODE, "diodes calibrated (%s): mean C %.3f, sigma att %.2f deg"
                       % (why, self.C_mean(), sigma_att_deg))
        return True

    def simcal_check(self, p, t_ns, health):
        # Attitude-independent check of the simultaneous filter's magnetometer calibration.
        #
        # The 33-state filter has a weakly observable common rotation (diode normals, T and the
        # attitude trade against each other, held only by their priors): from a poor TRIAD
        # start it can settle, confident, on a wrong solution.  |T^-1 (B~ - beta)| = |B| does
        # not depend on the attitude (Eq. 2.13), so the result's |B| residual on the samples
        # taken during DIODE_CAL tells.  Accept if it is below simcal_check_rms_uT and not much
        # worse than the batch fit of the same samples (1.5x + 0.3 uT).  Otherwise: adopt the
        # batch fit when it converged, reset the diode parameters to nominal and mark the
        # simultaneous path rejected (the caller calibrates the diodes again with the 24-state
        # filter).  -> True = accepted.
        mc = self.magcal
        cfg = self.cfg
        rms = health.call(lambda: mc.residual_rms_uT(p), "simcal check")
        res = health.call(lambda: mc.solve(apply=False), "simcal batch reference")
        ref = res.residual_rms_uT if (res is not None and res.converged) else None
        self.simcal_rms_uT = rms if rms is not None else -1.0
        self.simcal_ref_rms_uT = ref if ref is not None else -1.0
        ok = rms is not None and rms <= float(cfg.simcal_check_rms_uT)
        if ok and ref is not None:
            ok = rms <= 1.5 * ref + 0.3
        if ok:
            return True
        self.log.event(EV_MAG_FAIL, "simultaneous magnetometer calibration rejected: |B| residual %s uT "
                       "(batch fit of the same %d samples: %s uT)"
                       % ("%.2f" % rms if rms is not None else "n/a", mc.n,
                          "%.2f" % ref if ref is not None else "not converged"))
        self.simcal_rejected = True
        self.diodecal_done = False
        if ref is not None:
            self.magcal_done = True
            self.mag_params = [float(res.params[i]) for i in range(9)]
            mc.set_calibration(res.T, res.bias)
            self.log.event(EV_MAG_OK, "magnetometer calibrated by the batch fit of the DIODE_CAL samples: "
                           "n=%d rms=%.2f uT" % (res.n_samples, ref))
            self.save(t_ns)
        self.reset_diodes()
        return False

    # -- uplinked calibrations (adcs/telecommand.py UPLOAD_CAL, CLEAR_CAL) ---------------
    def upload(self, mag, diodes, t_ns):
        # Make uplinked calibrations active and store them: mag = the 9 Eq. 3.11 parameters,
        # diodes = C (6), alpha (6), eps (6) rad; either may be None.  -> None, or the reason.
        if mag is not None:
            if self.magcal is None:
                return "no magnetometer calibration module"
            self.apply_mag_params(mag)
        if diodes is not None:
            if self.C_est is None:
                return "no sun-sensor module"
            for j in range(6):
                self.C_est[j] = diodes[j]
                self.alpha_est[j] = diodes[6 + j]
                self.eps_est[j] = diodes[12 + j]
            self.ss.normals(self.alpha_est, self.eps_est, self.normals)
            self.diodecal_done = True
        self.save(t_ns)
        return None

    def clear(self, mag, diodes, t_ns):
        # Forget calibrations (their phases run again after the next DETUMBLE) and store that.
        if mag:
            self.magcal_done = self.magcal_failed = False
            self.mag_params = None
            self.magcal_tries = 0
            if self.magcal is not None:
                self.magcal.calibrated = False
                self.magcal.reset()
        if diodes:
            self.diodecal_done = False
            self.reset_diodes()
        self.save(t_ns)

    # -- the store (adcs/calstore.py on adcs/persist.py) ----------------------------------
    def save(self, t_ns):
        # Write the finished calibrations (and a magnetometer calibration given up) as the
        # newest copy of record cal_path.  No writable medium is logged, not fatal.
        path = self.cfg.cal_path
        if not path:
            return
        C = self.C_est if (self.diodecal_done and self.C_est is not None) else None
        mp = self.mag_params if self.magcal_done else None
        try:
            where = calstore.save(path, calstore.record(t_ns, mp, C, self.alpha_est, self.eps_est,
                                                        self.magcal_failed and not self.magcal_done))
            self.log.event(EV_INIT, "calibration saved to %s (%s)" % (path, where))
        except Exception as e:  # noqa: BLE001 - read-only drive etc.
            self.log.event(EV_FAULT, "calibration not saved (%s): %s" % (path, e))

    def load(self):
        # Restore calibrations from record cal_path (flags set, so their phases are skipped).
        # A refused copy (torn, bad CRC) is logged; the older good copy is used.
        path = self.cfg.cal_path
        if not path:
            return
        d, note = calstore.load(path)
        if note is not None and not (d is None and note.endswith(": no record")):
            self.log.event(EV_CONFIG, "calibration store: %s" % note)
        if d is None:
            return
        try:
            p = d["mag_params"]
            if p is not None and self.magcal is not None:
                self.apply_mag_params(p)
            elif d["magcal_failed"]:
                self.magcal_failed = True
            C = d["diode_C"]
            if C is not None and self.C_est is not None:
                for j in range(6):
                    self.C_est[j] = C[j]
                    self.alpha_est[j] = d["diode_alpha"][j]
                    self.eps_est[j] = d["diode_eps"][j]
                self.ss.normals(self.alpha_est, self.eps_est, self.normals)
                self.diodecal_done = True
            self.log.event(EV_INIT, "calibration restored from %s (mag %s, diodes %s)"
                           % (path, self.magcal_done, self.diodecal_done))
        except Exception as e:  # noqa: BLE001
            self.magcal_done = self.diodecal_done = False
            self.mag_params = None
            self.log.event(EV_CONFIG, "calibration store %s invalid (%s); recalibrating" % (path, e))
