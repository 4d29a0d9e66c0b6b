# The ADCS application (adcs/app.py), part 3 of 5: the calibration phases.  MAG_CAL (batch
# magnetometer calibration: sampling, solve, retry/extend/give up), the DIODE_CAL exit test and
# its end, and the simultaneous calibration (thesis 5.2): its sampling and the attitude-
# independent check of its magnetometer result, with the batch-fit fallback.  adcs.app.ADCS
# inherits these methods; see adcs/app.py.
import gc

from adcs.app_sense import _Sensing
from adcs.app_support import (DETUMBLE, DIODE_CAL, FINE_DETUMBLE, MAG_CAL, NS, R2D, _EV_DIODE, _EV_MAG_FAIL,
                              _EV_MAG_OK, _EV_MODE, _EV_TIMEOUT, _norm3)


class _Cal(_Sensing):
    # -- MAG_CAL ---------------------------------------------------------------------
    def _magcal_step(self):
        cfg = self.cfg
        mc = self.magcal
        if mc is None:
            self.magcal_failed = True
            self.set_mode(self._next_after_detumble(), "no magcal module")
            return
        raw = _norm3(self.gyro) * R2D
        tau1 = float(cfg.detumble_exit_deg_s)
        if self.ok_gyro and raw > 2.0 * tau1 and self.mag_rate_deg_s > tau1:
            self.set_mode(DETUMBLE, "rate %.1f deg/s > 2 tau_1 during MAG_CAL" % raw)
            return
        last = self._magcal_last_ns
        if last is None or self.t_ns - last >= int(cfg.magcal_sample_s) * NS:
            if self.ok_mag and self._models():
                if mc.add_sample(self.mag_raw, self.B_eci):
                    self._magcal_last_ns = self.t_ns
        if mc.n >= self.magcal_target or mc.full():
            res = mc.solve()
            self.magcal_tries += 1
            if res.converged:
                self.magcal_done = True
                self.mag_params = [float(res.params[i]) for i in range(9)]
                self._save_cal()
                b = res.bias
                self.event(_EV_MAG_OK, "magnetometer calibrated: n=%d rms=%.2f uT bias=[%.1f %.1f %.1f] uT"
                           % (res.n_samples, res.residual_rms_uT, b[0], b[1], b[2]))
                self.set_mode(self._next_after_detumble(), "magcal converged")
                return
            self.event(_EV_MAG_FAIL, "magnetometer calibration failed: %s (try %d, n=%d)"
                       % (res.reason, self.magcal_tries, res.n_samples))
            if self.magcal_tries >= int(cfg.magcal_max_tries):
                self.magcal_failed = True
                self.set_mode(self._next_after_detumble(), "magcal gave up, raw magnetometer")
                return
            ext = int(cfg.magcal_extend_samples)
            if ext > 0 and not mc.full():
                self.magcal_target = min(mc.n + ext, mc.n_max)
            else:
                mc.reset()
                self.magcal_target = int(cfg.magcal_samples)

    def _diodecal_exit(self, ms):
        cfg = self.cfg
        if self.est is None:
            if ms >= 10:
                self.set_mode(FINE_DETUMBLE, "no calibrating MEKF")
            return
        done = False
        g = self.sig_groups
        # the minimum time counts from the filter's first TRIAD (which may wait for the gyro
        # bias and for a usable Sun/field geometry), the time cap from the mode entry
        run_s = (self.t_ns - self.est_t0_ns) // NS if self.est_t0_ns is not None else -1
        if self.est_ready and g is not None and "C" in g and run_s >= int(cfg.diodecal_min_s):
            done = (g["C"] < float(cfg.diodecal_sigma_C)
                    and g["alpha_deg"] < float(cfg.diodecal_sigma_ang_deg)
                    and g["eps_deg"] < float(cfg.diodecal_sigma_ang_deg)
                    and g["att_deg"] < float(cfg.diodecal_sigma_att_deg))
            if done and "s" in g:
                # simultaneous (thesis 5.2): T and beta_B need the field to turn in the body
                # frame over a good part of an orbit, and their sigmas must be small too
                done = (ms >= int(cfg.simcal_min_s)
                        and g["s"] < float(cfg.simcal_sigma_s)
                        and g["zeta_deg"] < float(cfg.simcal_sigma_zeta_deg)
                        and g["bmag_uT"] < float(cfg.simcal_sigma_bmag_uT))
        if done:
            self._finish_diodecal("converged: sigma C %.4f, alpha %.2f deg, eps %.2f deg"
                                  % (g["C"], g["alpha_deg"], g["eps_deg"]))
        elif ms >= int(cfg.diodecal_max_s):
            self.event(_EV_TIMEOUT, "DIODE_CAL time cap %d s" % ms)
            self._finish_diodecal("time cap")

    def _finish_diodecal(self, why):
        ss = self.mods["sunsensor"]
        if ss is not None and self.C_est is not None:
            ss.normals(self.alpha_est, self.eps_est, self.normals)
        self.diodecal_done = self.est_ready
        est = self.est
        if self.diodecal_done and est is not None and est.mode == "simultaneous" and self.magcal is not None:
            # thesis 5.2: the filter calibrated the magnetometer too; adopt it if it passes
            p = [est.mag_s[0], est.mag_s[1], est.mag_s[2], est.mag_zeta[0], est.mag_zeta[1],
                 est.mag_zeta[2], est.mag_bias_uT[0], est.mag_bias_uT[1], est.mag_bias_uT[2]]
            if not self._simcal_check(p):
                return
            self._try(lambda: self._apply_mag_params(p), "adopt simultaneous magcal")
            self.event(_EV_MAG_OK, "magnetometer calibrated by the simultaneous filter (|B| residual %.2f uT)"
                       % self.simcal_rms_uT)
        if self.diodecal_done:
            self._save_cal()
        cm = sum(self.C_est[j] for j in range(6)) / 6.0 if self.C_est is not None else 0.0
        self.event(_EV_DIODE, "diodes calibrated (%s): mean C %.3f, sigma att %.2f deg"
                   % (why, cm, self.sigma_att_deg))
        self.set_mode(FINE_DETUMBLE, "diode calibration %s" % why.split(":")[0])

    def _simcal_sample(self):
        # While the simultaneous filter runs: one raw magnetometer sample (coils are off in
        # DIODE_CAL) + the on-board field every magcal_sample_s, for the check at its end.
        mc = self.magcal
        last = self._magcal_last_ns
        if mc is None or mc.full() or not self.ok_mag:
            return
        if last is None or self.t_ns - last >= int(self.cfg.magcal_sample_s) * NS:
            if self._models() and mc.add_sample(self.mag_raw, self.B_eci):
                self._magcal_last_ns = self.t_ns

    def _simcal_check(self, p):
        # Attitude-independent check of the simultaneous filter's magnetometer calibration.
        #
        # The 33-state filter has a weakly observable common rotation (diode normals, T and the
        # attitude trade against each other, held only by their priors): from a poor TRIAD
        # start it can settle, confident, on a wrong solution.  |T^-1 (B~ - beta)| = |B| does
        # not depend on the attitude (Eq. 2.13), so the result's |B| residual on the samples
        # taken during DIODE_CAL tells.  Accept if it is below simcal_check_rms_uT and not much
        # worse than the batch fit of the same samples (1.5x + 0.3 uT).  Otherwise: adopt the
        # batch fit when it converged (else go to MAG_CAL), reset the diode parameters to
        # nominal and calibrate the diodes again with the 24-state filter.  -> True = accepted.
        mc = self.magcal
        cfg = self.cfg
        rms = self._try(lambda: mc.residual_rms_uT(p), "simcal check")
        res = self._try(lambda: mc.solve(apply=False), "simcal batch reference")
        ref = res.residual_rms_uT if (res is not None and res.converged) else None
        self.simcal_rms_uT = rms if rms is not None else -1.0
        self.simcal_ref_rms_uT = ref if ref is not None else -1.0
        ok = rms is not None and rms <= float(cfg.simcal_check_rms_uT)
        if ok and ref is not None:
            ok = rms <= 1.5 * ref + 0.3
        if ok:
            return True
        self.event(_EV_MAG_FAIL, "simultaneous magnetometer calibration rejected: |B| residual %s uT "
                   "(batch fit of the same %d samples: %s uT)"
                   % ("%.2f" % rms if rms is not None else "n/a", mc.n,
                      "%.2f" % ref if ref is not None else "not converged"))
        self.simcal_rejected = True
        self.diodecal_done = False
        if ref is not None:
            self.magcal_done = True
            self.mag_params = [float(res.params[i]) for i in range(9)]
            mc.set_calibration(res.T, res.bias)
            self.event(_EV_MAG_OK, "magnetometer calibrated by the batch fit of the DIODE_CAL samples: "
                       "n=%d rms=%.2f uT" % (res.n_samples, ref))
            self._save_cal()
        if self.C_est is not None:
            ss = self.mods["sunsensor"]
            for j in range(6):
                self.C_est[j] = 1.0
                self.alpha_est[j] = ss.ALPHA_NOMINAL[j]
                self.eps_est[j] = ss.EPS_NOMINAL[j]
            ss.normals(self.alpha_est, self.eps_est, self.normals)
        self.est = None                     # a fresh (24-state) filter, TRIAD from the calibrated field
        self.est_ready = False
        self.est_t0_ns = None
        self.est_kind = None
        gc.collect()
        nxt = DIODE_CAL if self.magcal_done else MAG_CAL
        if nxt == self.mode:                # re-enter DIODE_CAL: new filter kind, clock restarts
            self.event(_EV_MODE, "mode DIODE_CAL -> DIODE_CAL (simultaneous calibration rejected)")
            self.mode_t0_ns = self.t_ns
            self._hold_t0 = None
            self.timeline.append((self.t_ns, nxt))
            self._enter(nxt)
        else:
            self.set_mode(nxt, "simultaneous calibration rejected")
        return False
