# The coil driver's dead band as a vector sigma-delta modulator, shared by the DETUMBLE laws
# (adcs.detumble) and Sun pointing (adcs.pointing).
#
# The DRV8830 drives nothing below its dead band (VSET < 6, ~0.0068 A m^2 for the PyCubed coils):
# a law whose dipole falls below it coasts (B-cross and B-dot at the Avanzini-Giulietti gain near
# 1 deg/s; the projection law while h lies near B).  With deadband_Am2 > 0 each axis is a
# first-order sigma-delta modulator, so that the dipole averaged over a few cycles is the
# commanded one (a steady 2e-3 A m^2 becomes one 6.8e-3 pulse every ~3 cycles) instead of
# nothing.  The body turns under the undelivered dipole, so the accumulator is a vector carried
# in inertial space: each cycle it is rotated by -omega cycle_s in body axes (Rodrigues) before the
# new demand is added (when the rate is known), and it leaks by ``leak`` per cycle (stale demand is
# forgotten in ~1 / (1 - leak) cycles; demand below (1 - leak) x dead band is never delivered,
# so leak is close to 1).  Without the rotation a per-axis integrator delays a demand fixed in
# inertial space by up to a quarter turn, i.e. the torque arrives rotated about the spin axis.
#
#     mod = Deadband(deadband_Am2, m_max_Am2, leak=0.95, cycle_s=1.0)
#     mod.apply(m, s, omega, out)    # out[i] = what axis i drives for the demand m[i] * s (A m^2);
#                                    # omega: body rate (rad/s, 3) or None; out may be m
#     mod.reset()
#
# CircuitPython only (no ulab); allocation-free.
import math


class Deadband:
    def __init__(self, deadband_Am2, m_max_Am2, leak=0.95, cycle_s=1.0):
        mm = [float(m_max_Am2[i]) for i in range(3)]
        if not (0.0 <= deadband_Am2 < min(mm)) or not (0.0 <= leak <= 1.0) or not (0.0 < cycle_s <= 60.0):
            raise ValueError("Deadband: need 0 <= deadband_Am2 < m_max, 0 <= leak <= 1, 0 < cycle_s <= 60")
        self.db = float(deadband_Am2)
        self.m_max = mm
        self.leak = float(leak)
        self.dt = float(cycle_s)
        self._acc = [0.0, 0.0, 0.0]       # sigma-delta accumulators (A m^2)

    def reset(self):
        acc = self._acc
        acc[0] = acc[1] = acc[2] = 0.0

    def apply(self, m, s, omega, out):
        db = self.db
        mm = self.m_max
        acc = self._acc
        if db > 0.0:
            # carry the undelivered dipole in inertial space: rotate it by -omega dt in body axes
            # (Rodrigues), then leak
            lk = self.leak
            wn = 0.0
            if omega is not None:
                w0, w1, w2 = omega[0], omega[1], omega[2]
                wn = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
            phi = wn * self.dt
            if phi > 1e-9:
                kx, ky, kz = -w0 / wn, -w1 / wn, -w2 / wn
                cp, sp = math.cos(phi), math.sin(phi)
                v0, v1_, v2 = acc[0], acc[1], acc[2]
                kv = (kx * v0 + ky * v1_ + kz * v2) * (1.0 - cp)
                acc[0] = lk * (v0 * cp + (ky * v2 - kz * v1_) * sp + kx * kv)
                acc[1] = lk * (v1_ * cp + (kz * v0 - kx * v2) * sp + ky * kv)
                acc[2] = lk * (v2 * cp + (kx * v1_ - ky * v0) * sp + kz * kv)
            else:
                for i in range(3):
                    acc[i] *= lk
        for i in range(3):
            v = m[i] * s
            if db > 0.0:
                # sigma-delta across the dead band: fire once the accumulated demand reaches it
                v += acc[i]
                if abs(v) >= db:
                    o = max(-mm[i], min(mm[i], v))
                    acc[i] = v - o
                else:
                    o = 0.0
                    acc[i] = v
                v = o
            out[i] = v
