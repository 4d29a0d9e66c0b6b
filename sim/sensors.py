"""Sensor and actuator models of the truth simulator (thesis §3.2), vectorised
over samples (rows). All outputs are in the body frame B (the board rotates its
sensors into B, boards/README.md).

* magnetometer (Eqs. 3.10-3.11, additive noise):  B~ = T B_B + beta_B + eta, uT
* gyroscope (Eq. 3.12):                           w~ = w + beta + eta, rad/s
* sun-sensor diodes (Eqs. 3.13-3.14, corrected):
      I_j = C_j (lit * (AU/d)^2 * max(0, n_j . s_B) + E_a,j / E_AM0) + eta
  the direct term is clipped at zero BEFORE the albedo is added; in eclipse the
  direct term is zero and the albedo of any sunlit Earth still in view remains.
* position (Eq. 3.15):                            r~ = r + eta, km
* coils: m = N I A per axis, I = V/R with V from the DRV8830's 64 VSET steps.
"""
import math

import numpy as np

DRV8830_V_PER_STEP = 4 * 1.285 / 64.0   # ~0.0803 V per VSET count
DRV8830_VSET_MIN = 6                    # 0x06 = 0.48 V, lowest valid setting
DRV8830_VSET_MAX = 63                   # 0x3F = 5.06 V


def mag_T(a, b, c, rho, lam, phi):
    """Thesis Eq. 3.11 (angles in rad)."""
    return np.array([[a, 0.0, 0.0],
                     [b * math.sin(rho), b * math.cos(rho), 0.0],
                     [c * math.sin(lam), c * math.sin(phi) * math.cos(lam), c * math.cos(phi) * math.cos(lam)]])


def diode_normals(alpha, eps):
    """(n,3) unit normals n = [cos e cos a, cos e sin a, sin e] (boards/README.md)."""
    alpha = np.asarray(alpha, float)
    eps = np.asarray(eps, float)
    return np.stack([np.cos(eps) * np.cos(alpha), np.cos(eps) * np.sin(alpha), np.sin(eps)], axis=-1)


NOMINAL_ALPHA = np.array([0.0, math.pi, math.pi / 2, -math.pi / 2, 0.0, math.pi])
NOMINAL_EPS = np.array([-math.pi / 4, math.pi / 4, 0.0, 0.0, math.pi / 4, -math.pi / 4])


# TSL2561 (pycubed-hardware.md §4.2): integration time (ms) -> adafruit_tsl2561 clip threshold (raw counts)
TSL2561_CLIP_COUNTS = {13.7: 4900.0, 101.0: 37000.0, 402.0: 65000.0}


def tsl2561_scale(integration_ms, saturation_402):
    """(lsb, saturation) of the diode reading for a TSL2561 integration time.

    The raw count accumulates over the integration period, so counts per unit
    reading are proportional to it; the reading `saturation_402` is what reaches
    the 402 ms clip (65000 counts). Shorter periods: coarser LSB, higher clip
    (x2.21 at 13.7 ms, x2.27 at 101 ms, matching the driver's ~70 vs ~32 klux)."""
    t = float(integration_ms)
    if t not in TSL2561_CLIP_COUNTS:
        raise ValueError("sensors.sun.integration_ms = %r is not a TSL2561 setting (13.7, 101, 402)" % (t,))
    counts_per_unit = TSL2561_CLIP_COUNTS[402.0] / float(saturation_402) * t / 402.0
    return 1.0 / counts_per_unit, TSL2561_CLIP_COUNTS[t] / counts_per_unit


def quantise(x, lsb, lo, hi):
    """Round to the LSB and clip to the range (device realism)."""
    # (np.minimum(np.maximum(.)): np.clip's numbers without its Python-level dispatch)
    return np.minimum(np.maximum(np.round(np.asarray(x) / lsb) * lsb, lo), hi)


class CoilSet:
    """Three magnetorquer coils (one per body axis), each driven by a DRV8830.

    The commanded dipole is converted to the nearest VSET count (sign = bridge
    direction); counts below VSET_MIN coast (0 A). m = N * (V/R) * A per axis.
    The coils' field at the magnetometer is leak_uT_per_Am2 @ m (3x3).
    """

    def __init__(self, cfg):
        self.n = np.asarray(cfg["turns"], float)
        self.area = np.asarray(cfg["area_m2"], float)
        self.r = np.asarray(cfg["resistance_ohm"], float)
        self.driver = cfg["driver"]
        self.m_per_volt = self.n * self.area / self.r
        vmax = DRV8830_VSET_MAX * DRV8830_V_PER_STEP
        self.m_max = self.m_per_volt * vmax
        leak = np.asarray(cfg["leak_uT_per_Am2"], float)
        self.leak = np.diag(leak) if leak.ndim == 1 else leak
        self.m = np.zeros(3)

    def command(self, m_cmd):
        m_cmd = np.asarray(m_cmd, dtype=float).reshape(3)
        # the same command again (the board repeats it at every integrator step of a cycle, and
        # coils-off is all zeros): the same achieved dipole, from the last two results
        key = m_cmd.tobytes()
        memo = self.__dict__.setdefault("_memo", {})
        hit = memo.get(key)
        if hit is not None:
            self.m = hit.copy()
            return self.m
        m = self._command(m_cmd)
        if len(memo) >= 2:
            memo.clear()
        memo[key] = m.copy()
        return m

    def _command(self, m_cmd):
        if not np.isfinite(m_cmd).all():
            raise ValueError("dipole command must be finite, got %r" % (m_cmd,))
        if self.driver == "ideal":
            m = np.clip(m_cmd, -self.m_max, self.m_max)
        else:
            v = np.abs(m_cmd) / self.m_per_volt
            vset = np.minimum(np.round(v / DRV8830_V_PER_STEP), DRV8830_VSET_MAX)
            vset = np.where(vset < DRV8830_VSET_MIN, 0.0, vset)
            m = np.sign(m_cmd) * vset * DRV8830_V_PER_STEP * self.m_per_volt
        self.m = m
        return m

    def drive(self, m_B):
        """Fly ``m_B`` (A m^2, body) as the coils' dipole, as is: for a board that has already put
        the command through its own driver model (boards/twin/driver_board.py: the DRV8830
        register fakes, two coils per panel axis, the panels 45 deg from the body axes), where
        ``command``'s per-body-axis quantisation would apply the DRV8830 steps a second time, on
        the wrong axes."""
        m = np.asarray(m_B, dtype=float).reshape(3)
        if not np.all(np.isfinite(m)):
            raise ValueError("dipole must be finite, got %r" % (m,))
        self.m = m.copy()
        return self.m

    def leak_field_uT(self):
        return self.leak @ self.m
