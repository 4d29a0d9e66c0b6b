# Control: the magnetorquer laws, each returning a dipole m_B (A m^2) into the caller's array:
# detumbling (B-dot or B-cross, adcs.detumble, thesis Eq. 5.1, with the Avanzini-Giulietti gain
# when none is configured), rate damping with the bias-corrected gyro, and pointing of a body
# axis at the Sun (adcs.pointing).
#
#     ctl = Control(cfg, detumble_mod, pointing_mod, health)
#     ctl.detumble(meas, dt_s, out)                 # DETUMBLE's law
#     ctl.damp(omega, B, out)                       # B-cross on a rate (fine detumble, eclipse)
#     ctl.start_pointing(health); ctl.point(env.sun_in_body(q_est), omega, B, out)
#
# CircuitPython + ulab 6.5.3 only.
import math

from ulab import numpy as np

from adcs.linalg import norm3

R2D = 180.0 / math.pi


class Control:
    # Record: ``pointer`` (the pointing law or None), ``pointing_err_deg`` (axis to Sun, last
    # POINTING command; NaN while only damping).
    def __init__(self, cfg, detumble_mod, pointing_mod, health):
        self.cfg = cfg
        self.pointing_mod = pointing_mod
        self.detumbler = None            # B-cross with the bias-corrected gyro (FINE_DETUMBLE)
        self.detumbler_rough = None      # the DETUMBLE law (B-dot by default)
        if detumble_mod:
            self.detumbler = health.call(lambda: self._make_detumbler(detumble_mod), "detumble init")
            if cfg.detumble_law == "bdot":
                self.detumbler_rough = health.call(lambda: self._make_detumbler(detumble_mod, "bdot"),
                                                   "detumble init")
            else:
                self.detumbler_rough = self.detumbler
        self.pointer = None
        self.pointing_err_deg = 0.0
        ax = cfg.pointing_axis
        an = norm3(ax) or 1.0
        self._axis_B = np.array([ax[0] / an, ax[1] / an, ax[2] / an])

    def _make_detumbler(self, mod, law="bcross"):
        # B-cross (thesis Eq. 5.1) or B-dot, with the configured gain, or the
        # Avanzini-Giulietti gain when bcross_gain is 0.
        cfg = self.cfg
        k = float(cfg.bcross_gain)
        return mod.Detumbler(cfg.inertia_kg_m2, float(cfg.dipole_max_Am2), mode=law,
                             gain=k if k > 0.0 else None, altitude_km=float(cfg.orbit_alt_km))

    # -- detumbling ----------------------------------------------------------------------
    def detumble(self, meas, dt_s, out):
        # DETUMBLE: B-dot on successive magnetometer readings (needs no gyro), or B-cross on
        # the raw gyro.
        if meas.ok_mag:
            dr = self.detumbler_rough
            if dr is not None and dr.mode == "bdot":
                dr.command(meas.gyro, meas.mag_body, out, dt_s)
            elif meas.ok_gyro:
                self.damp(meas.gyro, meas.mag_body, out)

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
        pm = self.pointing_mod
        if pm is not None and self.pointer is None:
            self.pointer = health.call(lambda: self._make_pointer(pm), "pointing init")

    def stop_pointing(self):
        self.pointer = None

    def _make_pointer(self, pm):
        cls = getattr(pm, "MagPointing", None)
        if cls is None:
            return None
        cfg = self.cfg
        return cls(cfg.inertia_kg_m2, float(cfg.dipole_max_Am2), omega_n_rad_s=float(cfg.pointing_wn_rad_s))

    def point(self, sun_B, omega, B, out):
        # Point the configured body axis at the Sun direction sun_B (body frame: the on-board
        # Sun model at the estimated attitude, so it also works in eclipse).
        self.pointer.command_direction(omega, B, self._axis_B, sun_B, out)
        self.pointing_err_deg = self.pointer.error_rad * R2D
