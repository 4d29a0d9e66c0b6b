# Compact on-board orbit propagator (CircuitPython + ulab): RK4 with J2.
#
#     from adcs.orbit import Orbit
#     orb = Orbit(dt_s=10)
#     orb.set_state(r_eci_km, v_eci_km_s, t_ns)   # uplinked state vector or a GPS fix (resets)
#     ok = orb.position(t_ns, out)                # out[0:3] = r_ECI (km) at t_ns; propagates from the last state
#     orb.r, orb.v, orb.t_ns                      # current state (float32 arrays, int ns)
#
# Force model (Montenbruck & Gill Eq. 3.33 truncated to J2; thesis-reference
# code "RK4-J2"): a = -mu r / |r|^3 [1 + 1.5 J2 (R/|r|)^2 (1 - 5 z^2/|r|^2)] on x, y,
# and [... (3 - 5 z^2/|r|^2)] on z.  No drag, no third bodies, no higher
# harmonics.  Error growth (ground/benchmarks/bench_env.py, dt 10 s, strict twin):
#     vs float64 J2 (numerical only):      0.03 / 0.14 / 0.57 km at 1 / 6 / 24 h (500 km, 51.6 deg)
#     vs float64 J2-J4 + drag (model):     0.1 / 0.06 / 5.3 km  (500 km, Cd A/m = 0.022 m^2/kg)
#                                          0.16 / 2.3 / 31 km   (400 km, 97 deg)
# so refresh the state (GPS fix or uplink) every few hours when < 1-2 km matters;
# the thesis assumed 20 km position noise.  A step is ~190 ulab calls (~5 ms on
# the SAMD51, estimate), one step per 1 Hz filter cycle.
#
# Precision: the acceleration is computed in float32 arrays (see ``accel``), and
# float32 arrays cannot hold r (7000 km, ulp 0.5 m) and v (ulp 0.5 mm/s)
# over thousands of steps without a random walk that becomes km along-track in a
# day, so the state update is compensated (Kahan summation, the low parts kept in
# ``_rc``/``_vc``): effectively ~48-bit state with float32 arithmetic.  The epoch
# is an int ns; steps are whole ``dt_s`` seconds plus one partial step.
import math

from ulab import numpy as np

MU_KM3_S2 = 398600.4418        # EGM96 / WGS-84 GM (km^3/s^2)
R_EARTH_KM = 6378.137
J2 = 1.08262668e-3
NS_PER_S = 1000000000
_K_J2 = 1.5 * J2 * R_EARTH_KM * R_EARTH_KM


class Orbit:
    def __init__(self, dt_s=10, max_steps=20000):
        if not isinstance(dt_s, int) or dt_s < 1 or dt_s > 600:
            raise ValueError("Orbit dt_s must be an int number of seconds in 1..600, got %r" % (dt_s,))
        self.dt_ns = dt_s * NS_PER_S
        self.max_steps = max_steps
        self.r = np.zeros(3)
        self.v = np.zeros(3)
        self._rc = np.zeros(3)       # Kahan compensation (minus the low part)
        self._vc = np.zeros(3)
        self._kr = [np.zeros(3) for _ in range(4)]
        self._kv = [np.zeros(3) for _ in range(4)]
        self._rt = np.zeros(3)
        self._vt = np.zeros(3)
        self._y = np.zeros(3)
        self._s = np.zeros(3)
        self._w = np.zeros((1, 3))
        self._negmu = np.array([-398600.0])
        self._negmu -= 0.4418             # float32 -mu, exact to rounding
        self.t_ns = None
        self.steps = 0

    def set_state(self, r_km, v_km_s, t_ns):
        # Reset to an uplinked or GPS state (ECI km, km/s; int UTC ns since J2000).
        if not isinstance(t_ns, int):
            raise TypeError("t_ns must be an int (UTC ns since J2000)")
        rr = math.sqrt(r_km[0] * r_km[0] + r_km[1] * r_km[1] + r_km[2] * r_km[2])
        vv = math.sqrt(v_km_s[0] * v_km_s[0] + v_km_s[1] * v_km_s[1] + v_km_s[2] * v_km_s[2])
        if not (6378.0 < rr < 50000.0):
            raise ValueError("Orbit: |r| = %r km is not an orbit radius in km" % (rr,))
        if not (0.5 < vv < 12.0):
            raise ValueError("Orbit: |v| = %r km/s is not an orbital speed in km/s" % (vv,))
        for i in range(3):
            self.r[i] = r_km[i]
            self.v[i] = v_km_s[i]
            self._rc[i] = 0.0
            self._vc[i] = 0.0
        self.t_ns = t_ns
        self.steps = 0

    def accel(self, r, out):
        # out = two-body + J2 acceleration (km/s^2) at r (km, float ndarray of 3).
        #
        # Evaluated in float32 arrays, not in Python scalars: on the device a scalar has a
        # 22-bit significand and is truncated toward zero after every operation, and on a
        # near-circular orbit that error is almost constant, i.e. a bias in GM that turns
        # into km of along-track drift per day.  mu is built as 398600 + 0.4418 in float32
        # for the same reason (a 30-bit literal would be off by 3e-7).
        w = self._w
        w[0, :] = r
        rr = w * w
        s = np.sum(rr, axis=1)           # |r|^2 as a (1,) float32 array
        inv = 1.0 / s
        q = rr[:, 2] * inv
        q *= 5.0                         # 5 z^2 / r^2
        k = inv * _K_J2                  # 1.5 J2 R^2 / r^2
        f = np.sqrt(inv)
        f *= inv
        f *= self._negmu                 # -mu / r^3
        c = 1.0 - q
        c *= k
        c += 1.0
        c *= f                           # x, y factor
        cz = k * 2.0
        cz *= f
        cz += c                          # z factor: f (1 + k (3 - q))
        out[:] = r * c
        out[2:3] = r[2:3] * cz
        return out

    def _add(self, x, c, inc):
        # Kahan: x += inc with compensation c (all float32 arrays, in place).
        y = self._y
        s = self._s
        y[:] = inc
        y -= c
        s[:] = x
        s += y
        c[:] = s
        c -= x
        c -= y
        x[:] = s

    def step(self, dt_s):
        # One RK4 step of dt_s seconds (float; may be negative).
        kr = self._kr
        kv = self._kv
        rt = self._rt
        vt = self._vt
        h2 = 0.5 * dt_s
        kr[0][:] = self.v
        self.accel(self.r, kv[0])
        for j in (1, 2, 3):
            hj = h2 if j < 3 else dt_s
            rt[:] = kr[j - 1]
            rt *= hj
            rt += self.r
            vt[:] = kv[j - 1]
            vt *= hj
            vt += self.v
            kr[j][:] = vt
            self.accel(rt, kv[j])
        # increment = dt/6 (k1 + 2 k2 + 2 k3 + k4)
        for k, x, c in ((kr, self.r, self._rc), (kv, self.v, self._vc)):
            rt[:] = k[1]
            rt += k[2]
            rt *= 2.0
            rt += k[0]
            rt += k[3]
            rt *= dt_s / 6.0
            self._add(x, c, rt)
        self.steps += 1

    def propagate_to(self, t_ns):
        # Advance (or go back) to t_ns in whole dt_s steps plus one partial step.
        if self.t_ns is None:
            raise ValueError("Orbit: no state yet (call set_state with an uplink or GPS fix)")
        if not isinstance(t_ns, int):
            raise TypeError("t_ns must be an int (UTC ns since J2000)")
        d = t_ns - self.t_ns
        if d == 0:
            return
        sign = 1 if d > 0 else -1
        n = (d * sign) // self.dt_ns
        if n > self.max_steps:
            raise ValueError("Orbit: %d steps needed to reach t_ns (max_steps %d); upload a fresh state"
                             % (n, self.max_steps))
        h = sign * (self.dt_ns // NS_PER_S)
        for _ in range(n):
            self.step(h)
        rest = d - sign * n * self.dt_ns
        if rest:
            self.step(rest / NS_PER_S)
        self.t_ns = t_ns

    def position(self, t_ns, out):
        # out[0:3] = r_ECI (km) at t_ns; returns False (out untouched) without a state.
        if self.t_ns is None:
            return False
        self.propagate_to(t_ns)
        out[0] = self.r[0]
        out[1] = self.r[1]
        out[2] = self.r[2]
        return True
