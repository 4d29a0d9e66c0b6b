# Diode health from the attitude estimate: a diode that reads dark where the estimate puts the Sun
# on its face (a dead photodiode, an open connection, a chip that answers with zeros).
#
# With s_B the on-board Sun direction in the body frame at the estimated attitude and the diode
# calibration (C_j, normal n_j), diode j's direct signal is e_j = C_j max(0, n_j . s_B); Earth
# albedo only adds to it.  A reading I_j < DARK_FRAC e_j while e_j > LIT_MIN counts toward the
# verdict; N_CYCLES such cycles in a row make it "dark in sunlight" (an EV_SENSOR event, ``bad``),
# and N_CYCLES readings above 2 DARK_FRAC e_j clear it.  Cycles where the Sun is not well on the
# face say nothing.  A healthy diode reads >= ~0.85 e_j (C error, attitude error of a few degrees),
# far above DARK_FRAC.
#
#     dc = DiodeCheck(log)
#     dc.check(meas.sun_raw, s_B, C, normals)    # lit, estimate exported, no saturated diode
#
# Plain floats; no heap beyond the object.
from adcs.events import EV_SENSOR

LIT_MIN = 0.4
DARK_FRAC = 0.3
N_CYCLES = 30


class DiodeCheck:
    def __init__(self, log):
        self.log = log
        self.bad = [False] * 6
        self._n = [0] * 6

    def check(self, sun_raw, s_B, C, normals):
        sx, sy, sz = s_B                     # (unpacking allocates no float objects)
        for j in range(6):
            nx, ny, nz = normals[j]
            e = (nx * sx + ny * sy + nz * sz) * (1.0 if C is None else C[j])
            if not (e > LIT_MIN):
                continue
            v = sun_raw[j]
            n = self._n
            if not self.bad[j]:
                n[j] = n[j] + 1 if v < DARK_FRAC * e else 0
                if n[j] >= N_CYCLES:
                    self.bad[j] = True
                    n[j] = 0
                    self.log.event(EV_SENSOR, "diode %d dark in sunlight: reads %.3f where %.3f expected" % (j, v, e))
            else:
                n[j] = n[j] + 1 if v > 2.0 * DARK_FRAC * e else 0
                if n[j] >= N_CYCLES:
                    self.bad[j] = False
                    n[j] = 0
                    self.log.event(EV_SENSOR, "diode %d reads the Sun again (%.3f, %.3f expected)" % (j, v, e))
