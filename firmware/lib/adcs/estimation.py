# Estimation: owns the square-root MEKF (adcs.mekf, thesis 5 and Algorithm 1), the gyro-bias
# estimate made before its first TRIAD (adcs.gyrobias), and the exported estimate the other
# components read.
#
#     est = Estimation(cfg, mekf_mod, log, health)
#     est.new(kind, mag_params, C, alpha, eps)   # 'diode-cal', 'simultaneous' or 'mekf'
#     exported = est.step(dt_s, meas, env, magcal_done, calibrating)
#     est.q_est, est.bias_est, est.sigma_att_deg, est.sigma_bias_deg_s, est.sig_groups
#
# One MEKF instance is kept across DIODE_CAL -> FINE_DETUMBLE -> MEKF -> POINTING (its set_mode
# keeps the attitude/bias covariance); after SAFE or a MemoryError it is dropped and started
# afresh.  Its arrays (sized for the largest state set the configuration can ask for) are
# allocated once, at start-up while the heap is still unfragmented, and reused by every later
# filter (MEKF.reset): no filter step or restart asks the heap for a large block again.
#
# CircuitPython + ulab 6.5.3 only.
import gc
import math

from ulab import numpy as np

from adcs.events import EV_INIT, NS
from adcs.gyrobias import GyroBias
from adcs.linalg import norm3

D2R = math.pi / 180.0
R2D = 180.0 / math.pi


class Estimation:
    # Record: ``filter`` (the MEKF or None), ``kind`` (its mode when made), ``ready`` (it has
    # been initialised since it was made), ``t0_ns`` (its first TRIAD), ``q_est`` (4),
    # ``bias_est`` (3, rad/s), ``sigma_att_deg``, ``sigma_bias_deg_s``, ``sig_groups`` (dict of
    # MEKF.sigma_groups or None), ``bias_init`` (the magnetometer bias estimate before TRIAD).
    def __init__(self, cfg, mekf_mod, log, health, albedo_on):
        self.cfg = cfg
        self.mod = mekf_mod
        self.log = log
        self.health = health
        self.albedo_on = albedo_on
        self.filter = None
        self._mem_seen = 0                   # the filter's rejected['memory'] already reported
        self._hold_s = 0.0                   # s on a held rate since the outage or last TRIAD
        self._out_s = 0.0                    # s of the current gyro outage (> 0: in one)
        self._flt = None                     # the preallocated filter (see new())
        if mekf_mod is not None:
            kind = "simultaneous" if cfg.diodecal_filter == "simultaneous" else "diode-cal"
            self._flt = health.call(lambda: mekf_mod.MEKF(self.mekf_config(kind),
                                                          mekf_mod.n_states(kind)), "mekf init")
        self.kind = None
        self.ready = False
        self.t0_ns = None
        self.sig_groups = None
        self.q_est = np.array([1.0, 0.0, 0.0, 0.0])
        self.bias_est = np.zeros(3)
        self.sigma_att_deg = 180.0
        self.sigma_bias_deg_s = 100.0
        self.reset_bias_init()

    # -- the filter ----------------------------------------------------------------------
    def new(self, kind, mag_params, C, alpha, eps):
        # Enter estimator kind 'diode-cal', 'simultaneous' or 'mekf'.  An existing filter only
        # switches its state set; otherwise a new one is made with the magnetometer calibration
        # (it corrects the raw magnetometer itself) and the current diode parameters.
        mm = self.mod
        if mm is None:
            return
        flt = self.filter
        if flt is not None:
            if flt.mode != kind:
                flt.set_mode(kind, reset="none")
            self.kind = kind
            return
        self.ready = False
        self.t0_ns = None
        mc = self.mekf_config(kind)
        flt = self._flt
        if flt is not None and self.health.call(lambda: flt.reset(mc) or True, "mekf init") is None:
            flt = None
        if flt is None:                      # not made at start-up (or not reusable): make it now
            gc.collect()
            flt = self.health.call(lambda: mm.MEKF(mc), "mekf init")
            self._flt = flt
        if flt is None:
            self.kind = None
            return
        self.filter = flt
        self._mem_seen = 0
        self._hold_s = self._out_s = 0.0     # (an outage in progress is announced again)
        self.kind = kind
        p = mag_params
        if p is not None:
            flt.set_mag_params((p[0], p[1], p[2]), (p[3], p[4], p[5]), (p[6], p[7], p[8]))
        if C is not None:
            flt.set_diode_params(C, alpha, eps)

    def drop(self, forget_kind=False):
        # Stop the filter (SAFE, MemoryError, a rejected calibration); the next new() starts it
        # afresh in the same buffers.
        self.filter = None
        self.ready = False
        self.t0_ns = None
        if forget_kind:
            self.kind = None

    def mekf_config(self, kind):
        # MEKF config dict (adcs.mekf keys) of estimator ``kind`` from the flight config's
        # sensor noise figures: W from the gyro (one sample held per cycle: sigma dt per step,
        # plus the model-error density) and the bias random walk; V_mag = magnetometer noise (+)
        # reference-field error, per axis, as a fraction of |B|: a position error sigma_r moves
        # a dipole field by ~2.3 |B| sigma_r / r per axis (|grad B| ~ 3 |B| / r, averaged over
        # direction and latitude), (+) the configured residual; V_diode = noise (+) albedo
        # residual.  ((+) = root sum of squares.)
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
                "albedo_rel_err": float(cfg.mekf_albedo_rel_err) if self.albedo_on else 0.0,
                "consider_diode_cal": bool(cfg.mekf_diode_cal_consider)}

    # -- gyro bias before the first TRIAD ---------------------------------------------------
    def reset_bias_init(self):
        self._bi = GyroBias()
        self._bi_t0 = None
        self._bi_done = False
        self.bias_init = None               # the estimate (rad/s), once made

    def seed_bias(self, b):
        # After a reset: the stored gyro bias (rad/s) starts the next filter (as the estimate
        # made before TRIAD would), so the 60 s of bias samples are not needed again.
        self._bi_done = True
        self.bias_init = (float(b[0]), float(b[1]), float(b[2]))

    def _bias_init_step(self, meas, magcal_done):
        # Gyro bias before the first TRIAD from the calibrated field direction (adcs.gyrobias),
        # over bias_init_s seconds (up to 3x that while the field has not turned enough).
        # -> True while collecting (TRIAD waits), else False.
        cfg = self.cfg
        span = int(cfg.bias_init_s)
        if span <= 0 or self._bi_done or not magcal_done:
            return False
        t = meas.t_ns
        if self._bi_t0 is None:
            self._bi_t0 = t
        age = (t - self._bi_t0) // NS
        m = meas.mag_body
        n = norm3(m)
        if meas.ok_mag and meas.ok_gyro and n > 1.0:
            g = meas.gyro
            self._bi.add(m[0] / n, m[1] / n, m[2] / n, g[0], g[1], g[2], t)
        if age < span:
            return True
        b = self._bi.solve()
        if b is not None:
            self._bi_done = True
            self.bias_init = b
            self.log.event(EV_INIT, "gyro bias from the magnetometer (%d s): [%.3f %.3f %.3f] deg/s"
                           % (self._bi.n, b[0] * R2D, b[1] * R2D, b[2] * R2D))
            return False
        if age < 3 * span:
            return True
        self._bi_done = True                 # give up: TRIAD with the prior bias
        self.log.event(EV_INIT, "gyro bias not estimated (the field did not turn in the body frame)")
        return False

    # -- one cycle -------------------------------------------------------------------------
    def lit(self, meas, env, have_sun_model):
        # Sunlit for the estimator: the diode hysteresis flag, and the geometric eclipse model
        # too when configured and available.
        if not meas.in_sun or not meas.sun_valid:
            return False
        if self.cfg.use_eclipse_model and env.pos_valid and have_sun_model:
            return env.lit_model
        return True

    def step(self, dt_s, meas, env, magcal_done):
        # Predict with the gyro, update with the magnetometer and the lit diodes against the
        # on-board references (TRIAD first, once the gyro bias is in).  -> True when the
        # estimate was exported (the filter is initialised).  A MemoryError the filter caught
        # (a skipped predict or update, MEKF.rejected['memory']) is raised here, so that it is
        # never silent: the application counts it, logs it and goes to SAFE.
        r = self._step(dt_s, meas, env, magcal_done)
        flt = self.filter
        if flt is not None and flt.rejected["memory"] != self._mem_seen:
            self._mem_seen = flt.rejected["memory"]
            raise MemoryError("the MEKF skipped a step for want of memory")
        return r

    def _step(self, dt_s, meas, env, magcal_done):
        flt = self.filter
        if flt is None:
            return False
        if not flt.initialized and flt.reinits == 0 and self._bias_init_step(meas, magcal_done):
            return False                     # TRIAD waits for the gyro bias
        models = env.update(meas)
        if flt.initialized and dt_s > 0.0:
            if meas.ok_gyro:
                if self._out_s > 0.0:
                    self.log.event(EV_INIT, "gyro back after %.0f s: estimate held on the last rate" % self._out_s)
                    self._hold_s = self._out_s = 0.0
                flt.predict(meas.gyro, dt_s)
            else:
                self._hold(flt, meas, dt_s)
        if not models:
            if flt.initialized:
                self._export()
                return True
            return False
        lit = 1.0 if self.lit(meas, env, env.sun is not None) else 0.0
        alb = None
        if lit > 0.0 and flt.initialized and env.albedo is not None:
            alb = env.albedo_at(flt.q, flt.normals)
        r = flt.update(meas.mag_raw if meas.ok_mag else None, meas.sun_raw if meas.ok_sun else None,
                       env.B_eci, env.s_eci, lit, alb)
        if r == 2:
            self._hold_s = 0.0                   # a held rate's error counts from the TRIAD
            self.log.event(EV_INIT, "%s initialised by TRIAD (re-inits %d)" % (flt.mode, flt.reinits))
            if flt.reinits == 0:
                self.t0_ns = meas.t_ns           # DIODE_CAL's minimum time counts from here
            b = self.bias_init
            if b is not None and flt.reinits == 0:
                flt.reset_covariance("all", sigma_bias_rad_s=float(self.cfg.bias_init_sigma_deg_s) * D2R)
                for i in range(3):
                    flt.bias_rad_s[i] = b[i]
                self.bias_init = None            # used once
        if flt.initialized:
            self.ready = True
            self._export()
            return True
        return False

    def _hold(self, flt, meas, dt_s):
        # Gyro outage: propagate with the last good reading (a failed read leaves meas.gyro
        # alone; a spinning craft keeps its momentum).  Its error, hold_sigma_rad_s (1 sigma), makes
        # the attitude sigma grow as hold_sigma * t since the outage began (or the last TRIAD):
        # this step adds variance hold_sigma^2 dt (2t - dt), i.e. a rate noise of
        # hold_sigma sqrt((2t - dt) / dt).  Past hold_reinit_rad the attitude is unknown: re-acquire
        # by TRIAD at the next sunlit update (needs_init keeps the filter running until then).
        c = flt.cfg
        hs = float(c["hold_sigma_rad_s"])
        if hs <= 0.0:
            return
        if self._out_s == 0.0:
            self.log.event(EV_INIT, "gyro lost: estimate held on the last rate")
        self._hold_s += dt_s
        self._out_s += dt_s
        t = self._hold_s                     # >= dt_s, so 2t/dt - 1 >= 1
        flt.predict(meas.gyro, dt_s, hs * math.sqrt(2.0 * t / dt_s - 1.0))
        if hs * t > float(c["hold_reinit_rad"]) and not flt.needs_init:
            flt.needs_init = True

    def _export(self):
        flt = self.filter
        self.q_est[:] = flt.q
        self.bias_est[:] = flt.bias_rad_s
        g = flt.sigma_groups()
        self.sigma_att_deg = g["att_deg"]
        self.sigma_bias_deg_s = g["bias_deg_s"]
        self.sig_groups = g
