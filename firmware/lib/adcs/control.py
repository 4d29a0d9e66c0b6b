# Control: the magnetorquer laws, each returning a dipole m_B (A m^2) into the caller's array:
# detumbling (adcs.detumble: filtered B-dot, B-cross (thesis Eq. 5.1) or the projection-based law of
# Willis et al. 2024, with the Avanzini-Giulietti gain when none is configured), rate damping with
# the bias-corrected gyro, and pointing of a body axis at the Sun (adcs.pointing).
# In DETUMBLE the gyro bias is tracked from the field-direction rate (adcs.detumble.BiasTracker):
# the gyro laws act on g - beta^ once that estimate exists (filtered B-dot until then), and the
# record ``det_rate_deg_s`` (|g - beta^|, -1 without an estimate) is what the DETUMBLE exit reads.
#
#     ctl = Control(cfg, detumble_mod, pointing_mod, health)
#     ctl.detumble(meas, dt_s, out)                 # DETUMBLE's law
#     ctl.start_fine(); ctl.fine(meas, dt_s, out, env)   # FINE_DETUMBLE's law (fine_law)
#     ctl.damp(omega, B, out)                       # B-cross on a rate (fine_law "bcross", PD hold)
#     ctl.start_pointing(health); ctl.point(env.sun_in_body(q_est), omega, B, out)
#     ctl.hold(omega, B, out)                       # POINTING without a trusted attitude
#
# CircuitPython + ulab 6.5.3 only.
import math

from ulab import numpy as np

from adcs.linalg import norm3

R2D = 180.0 / math.pi


class Control:
    # Record: ``pointer`` (the pointing law or None), ``pointing_err_deg`` (axis to Sun, last
    # POINTING command; NaN while only damping).
    def __init__(self, cfg, detumble_mod, pointing_mod, health, triad_mod=None, quat_mod=None):
        self.cfg = cfg
        self.pointing_mod = pointing_mod
        self.detumbler = None            # B-cross with the bias-corrected gyro (damp)
        self.detumbler_rough = None      # the DETUMBLE law (also FINE_DETUMBLE's, fine_law "detumble")
        self.detumbler_bdot = None       # DETUMBLE's gyro-free fallback (filtered B-dot)
        self.bias_tracker = None         # DETUMBLE's gyro-bias estimate
        self.predictor = None            # the "dnm" law's field prediction (adcs.detumble.FieldPredictor)
        self.triad_bias = None           # the bias from its TRIADs (adcs.detumble.TriadBias)
        self.det_rate_deg_s = -1.0       # |g - beta^| in DETUMBLE (-1: no bias estimate yet)
        self._w = np.zeros(3)            # g - beta^ (rad/s)
        self._m2 = np.zeros(3)           # scratch dipole
        if detumble_mod:
            self.detumbler = health.call(lambda: self._make_detumbler(detumble_mod), "detumble init")
            law = cfg.detumble_law
            # (the fallback's own dead-band modulator only when it is the law: its output is
            # otherwise discarded, and undelivered demand must not pile up in it)
            self.detumbler_bdot = health.call(lambda: self._make_detumbler(detumble_mod, "bdot", True, law == "bdot"),
                                              "detumble init")
            if law == "bdot":
                self.detumbler_rough = self.detumbler_bdot
            else:
                self.detumbler_rough = health.call(lambda: self._make_detumbler(detumble_mod, law, True, True),
                                                   "detumble init")
            if law == "dnm" and triad_mod is not None and quat_mod is not None:
                self.predictor = health.call(lambda: detumble_mod.FieldPredictor(triad_mod, quat_mod), "detumble init")
                self.triad_bias = health.call(lambda: detumble_mod.TriadBias(quat_mod), "detumble init")
            tr = getattr(detumble_mod, "BiasTracker", None)
            if tr is not None:
                self.bias_tracker = health.call(lambda: tr(float(cfg.detumble_bias_tau_s)), "detumble init")
        self.pointer = None
        self.pointing_err_deg = 0.0
        ax = cfg.pointing_axis
        an = norm3(ax) or 1.0
        self._axis_B = np.array([ax[0] / an, ax[1] / an, ax[2] / an])

    def dipole_limits(self):
        # Per-axis coil limits (A m^2): dipole_max_xyz_Am2 where set, else dipole_max_Am2.
        cfg = self.cfg
        m = float(cfg.dipole_max_Am2)
        xyz = cfg.dipole_max_xyz_Am2
        return [float(xyz[i]) if float(xyz[i]) > 0.0 else m for i in range(3)]

    def _make_detumbler(self, mod, law="bcross", rough=False, dead=False):
        # B-cross (thesis Eq. 5.1), B-dot or projection, with the configured gain (detumble_gain in
        # DETUMBLE, bcross_gain for damping), or the Avanzini-Giulietti gain when it is 0; ``dead``:
        # through the coil dead-band modulator (coil_deadband_Am2; DETUMBLE's law).
        cfg = self.cfg
        k = float(cfg.detumble_gain if rough else cfg.bcross_gain)
        return mod.Detumbler(cfg.inertia_kg_m2, self.dipole_limits(), mode=law,
                             gain=k if k > 0.0 else None, altitude_km=float(cfg.orbit_alt_km),
                             deadband_Am2=float(cfg.coil_deadband_Am2) if dead else 0.0,
                             cycle_s=int(cfg.cycle_ms) / 1000.0)

    # -- detumbling ----------------------------------------------------------------------
    def start_detumble(self):
        # DETUMBLE entry: a fresh bias estimate and fresh field-rate filters.
        self.det_rate_deg_s = -1.0
        for d in (self.bias_tracker, self.detumbler_bdot, self.detumbler_rough, self.predictor, self.triad_bias):
            if d is not None:
                d.reset()

    def detumble(self, meas, dt_s, out, env=None):
        # DETUMBLE: track the gyro bias from the field-direction rate; the configured law on
        # g - beta^ once the estimate exists, else filtered B-dot (needs no gyro).  "dnm" also
        # takes the field prediction from ``env`` (adcs.environment, evaluated here only for it).
        if not meas.ok_mag:
            self.det_rate_deg_s = -1.0
            return
        bt = self.bias_tracker
        tb = self.triad_bias
        have_w = False
        if bt is not None and meas.ok_gyro and bt.add(meas.mag_body, meas.gyro, meas.t_ns):
            be = tb.beta if (tb is not None and tb.valid) else bt.beta
            w = self._w
            g = meas.gyro
            for i in range(3):
                w[i] = g[i] - be[i]
            self.det_rate_deg_s = bt.rate_deg_s
            have_w = True
        else:
            self.det_rate_deg_s = -1.0
        fb = self.detumbler_bdot
        dr = self.detumbler_rough
        if fb is not None:
            # the fallback's filter runs every cycle, so it is warm when needed
            fb.command(None, meas.mag_body, out if (dr is fb or not have_w) else self._m2, dt_s)
        if dr is not None and dr is not fb and have_w:
            ob = None
            p = self.predictor
            if p is not None and env is not None:
                n_fix = p.n_fix
                ob = self._predict(meas, self._w, env)
                if tb is not None:
                    tb.step(meas.t_ns, meas.gyro, p.q if p.n_fix > n_fix else None, bt.beta)
            dr.command(self._w, meas.mag_body, out, dt_s, ob)

    def start_fine(self):
        # FINE_DETUMBLE entry: the DETUMBLE law's dead-band modulator and field prediction afresh.
        for d in (self.detumbler_rough, self.predictor):
            if d is not None:
                d.reset()

    def fine(self, meas, dt_s, out, env=None):
        # FINE_DETUMBLE (thesis 5.1's second detumble, to tau_2): with fine_law "detumble" the
        # DETUMBLE law on the MEKF's bias-corrected rate omega_est (the field prediction of "dnm"
        # carried by it), which, unlike B-cross, also removes the momentum along the field (B-cross
        # at a few deg/s parks the rate along B, and the DRV8830 dead band swallows most of what it
        # then asks); B-cross (Eq. 5.1, damp) with fine_law "bcross" or a gyro-free DETUMBLE law.
        if not (meas.ok_gyro and meas.ok_mag):
            return
        w = meas.omega_est
        dr = self.detumbler_rough
        if self.cfg.fine_law == "bcross" or dr is None or dr is self.detumbler_bdot:
            self.damp(w, meas.mag_body, out)
            return
        ob = None
        if self.predictor is not None and env is not None:
            ob = self._predict(meas, w, env)
        dr.command(w, meas.mag_body, out, dt_s, ob)

    def _predict(self, meas, w, env):
        # The "dnm" law's field prediction (FieldPredictor, carried by the rate w) from this
        # cycle's field, the diode Sun vector when sunlit and the on-board models -> dB_orb/dt or None.
        ok = env.update(meas)
        return self.predictor.update(meas.t_ns, w, meas.mag_body,
                                     meas.sun_body if (meas.in_sun and meas.sun_valid) else None,
                                     env.B_eci if ok else None, env.s_eci)

    def damp(self, omega, B, out):
        # Thesis Eq. 5.1 as a dipole: m = (k/|B|) (w x b^), so that tau = m x B =
        # -k (I - b^ b^T) w; per-axis saturation by scaling.
        det = self.detumbler
        if det is not None:
            det.command(omega, B, out)
            return
        bn = norm3(B)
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
        out[0] = mx
        out[1] = my
        out[2] = mz

    # -- pointing ------------------------------------------------------------------------
    def start_pointing(self, health):
        # POINTING entry: the configured law (made once), restarted from its first stage.
        pm = self.pointing_mod
        if pm is not None and self.pointer is None:
            self.pointer = health.call(lambda: self._make_pointer(pm), "pointing init")
        p = self.pointer
        if p is not None and self.cfg.pointing_law == "spin":
            p.reset()

    def stop_pointing(self):
        self.pointer = None

    def _make_pointer(self, pm):
        cfg = self.cfg
        if cfg.pointing_law == "spin":
            cls = getattr(pm, "SpinPointing", None)
            if cls is None:
                return None
            return cls(cfg.inertia_kg_m2, self.dipole_limits(), spin_axis=self._axis_B,
                       spin_rate_rad_s=float(cfg.pointing_spin_deg_s) / R2D, k_sun=float(cfg.pointing_k_sun),
                       k_nut=float(cfg.pointing_k_nut), k_spin=float(cfg.pointing_k_spin),
                       deadband_Am2=float(cfg.coil_deadband_Am2), products=cfg.inertia_products_kg_m2,
                       cycle_s=int(cfg.cycle_ms) / 1000.0)
        cls = getattr(pm, "MagPointing", None)
        if cls is None:
            return None
        return cls(cfg.inertia_kg_m2, float(cfg.dipole_max_Am2), omega_n_rad_s=float(cfg.pointing_wn_rad_s))

    def point(self, sun_B, omega, B, out):
        # Point the configured body axis at the Sun direction sun_B (body frame: the on-board
        # Sun model at the estimated attitude, so it also works in eclipse).
        p = self.pointer
        if self.cfg.pointing_law == "spin":
            p.command(omega, B, sun_B, out)
        else:
            p.command_direction(omega, B, self._axis_B, sun_B, out)
        self.pointing_err_deg = p.error_rad * R2D

    def hold(self, omega, B, out):
        # POINTING without a trusted attitude (eclipse, sigma above pointing_max_sigma_deg): the
        # spin law keeps the spin and damps nutation (the momentum stays put in inertial space);
        # the PD law damps the rate.
        if self.cfg.pointing_law == "spin":
            self.pointer.command(omega, B, None, out)
        else:
            self.damp(omega, B, out)
        self.pointing_err_deg = float("nan")
