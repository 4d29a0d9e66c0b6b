# Square-root MEKF (adcs/mekf.py), part 2 of 3: the measurement update.  TRIAD (re)initialisation,
# the batch of magnetometer and lit-diode rows linearised at the prior state (Eq. 5.22), the
# per-block chi-square gates (with noise inflation up to gate_hard and the worst-diode drop), and
# the square-root Joseph update (Eq. 5.28, Algorithm 1 lines 7-15) with its multiplicative
# attitude / additive parameter commit.  adcs.mekf.MEKF inherits these methods; see adcs/mekf.py.
import math

from ulab import numpy as np
from ulab.scipy import linalg as spla

from adcs import quat
from adcs import sqrkf
from adcs import sunsensor
from adcs import triad as _triad
from adcs.mekf_config import _DEG
from adcs.mekf_models import _Models, _finite, _finite_vec

# update() return values
UPD_NONE = 0       # nothing applied (no usable data, not initialised, or all rejected)
UPD_OK = 1         # at least one measurement block applied
UPD_INIT = 2       # attitude (re)initialised by TRIAD in this call

# 99.99 % chi-square quantiles, 1..9 degrees of freedom
_CHI2 = (15.137, 18.421, 21.108, 23.513, 25.745, 27.856, 29.878, 31.828, 33.720)


def _cos_angle(u, v):
    # cos of the angle between two 3-vectors (None if either is zero)
    uu = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
    vv = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    if not (uu > 0.0 and vv > 0.0):
        return None
    c = (u[0] * v[0] + u[1] * v[1] + u[2] * v[2]) / math.sqrt(uu * vv)
    return max(-1.0, min(1.0, c))


def _chi2_limit(m):
    if m <= len(_CHI2):
        return _CHI2[m - 1]
    return m + 6.0 * math.sqrt(2.0 * m)


class _Update(_Models):
    def init_triad(self, mag_uT, sun, B_eci_uT, s_eci_unit, albedo=None):
        # (Re)initialise the attitude by TRIAD: primary = diode Sun vector,
        # secondary = corrected magnetometer; references = on-board Sun and IGRF.
        #
        # First initialisation: covariance reset ``'all'``; a re-initialisation
        # resets only the attitude block (calibration and bias kept). ``albedo``
        # (per-diode, AM0 units) is subtracted from the currents before the Sun
        # fit; pass None unless it was evaluated with a usable prior attitude.
        # Returns True on success (False: no usable Sun vector or degenerate).
        try:
            if not (_finite_vec(mag_uT, 3) and _finite_vec(sun, self.N)
                    and _finite_vec(B_eci_uT, 3) and _finite_vec(s_eci_unit, 3)):
                return False
            sb = self.sun_body(sun, albedo, self._tmp3)
            if sb is None:
                return False
            bb = self.correct_mag(mag_uT, self._tmp3b)
            # geometry gates (mekf_config: triad_min_sep_deg, triad_max_mismatch_deg)
            cb = _cos_angle(sb, bb)
            cr = _cos_angle(s_eci_unit, B_eci_uT)
            lim = math.cos(float(self.cfg["triad_min_sep_deg"]) * _DEG)
            if (cb is None or cr is None or abs(cb) > lim or abs(cr) > lim
                    or abs(math.acos(cb) - math.acos(cr)) > float(self.cfg["triad_max_mismatch_deg"]) * _DEG):
                self.rejected["triad_geometry"] += 1
                return False
            qn = _triad.triad(sb, bb, s_eci_unit, B_eci_uT, self._qc)
            if qn is None or not _finite_vec(qn, 4):
                return False
        except (ValueError, ZeroDivisionError):
            return False
        try:
            if self.initialized:
                self.reset_covariance("attitude")
                self.reinits += 1
            else:
                self.reset_covariance("all")
        except MemoryError:
            self.rejected["memory"] += 1
            return False
        for i in range(4):
            self.q[i] = qn[i]
        self.initialized = True
        self.needs_init = False
        self._gated_run = 0
        return True

    # ------------------------------------------------------------------ update
    def update(self, mag_uT, sun, B_eci_uT, s_eci_unit, lit_fraction, albedo=None):
        # Measurement update (Algorithm 1 lines 7-15). Returns UPD_NONE/UPD_OK/UPD_INIT.
        #
        # ``mag_uT``: RAW magnetometer reading in B (uT) or None. In 'mekf' and
        # 'diode-cal' modes it is corrected with the stored calibration
        # (``set_mag_params``); in 'simultaneous' mode the raw reading is
        # modelled as ``T(s, zeta) Q(q)^T B_N + beta_B``.
        # ``sun``: the N diode signals (AM0 units) or None. ``B_eci_uT``: on-board
        # IGRF field in the inertial frame. ``s_eci_unit``: unit satellite->Sun
        # vector, inertial. ``lit_fraction``: geometric illumination in [0, 1]
        # (0 = umbra; diode rows are skipped below ``lit_min``, and the direct
        # term is scaled by it otherwise). ``albedo``: per-diode albedo
        # irradiance in AM0 units (N) evaluated at the current attitude
        # estimate, or None; it is treated as known (no Jacobian with respect
        # to the attitude).
        #
        # Not initialised (or ``needs_init``): tries TRIAD (needs sunlight) and
        # returns UPD_INIT on success.
        self.last_rows = 0
        mag_ok = False
        sun_ok = False
        try:
            if B_eci_uT is None or len(B_eci_uT) != 3 or not _finite_vec(B_eci_uT, 3):
                self.rejected["nonfinite_input"] += 1
                return UPD_NONE
            if mag_uT is not None:
                if len(mag_uT) == 3 and _finite_vec(mag_uT, 3):
                    mag_ok = True
                else:
                    self.rejected["nonfinite_input"] += 1
            lit = 0.0
            if sun is not None:
                lit = float(lit_fraction)
                if (len(sun) == self.N and _finite_vec(sun, self.N) and s_eci_unit is not None
                        and len(s_eci_unit) == 3 and _finite_vec(s_eci_unit, 3) and _finite(lit)
                        and (albedo is None or (len(albedo) == self.N and _finite_vec(albedo, self.N)))):
                    sun_ok = True
                else:
                    self.rejected["nonfinite_input"] += 1
            if sun_ok and lit < float(self.cfg["lit_min"]):
                sun_ok = False
                self.n_eclipse += 1
            if lit > 1.0:
                lit = 1.0
        except (TypeError, ValueError):
            self.rejected["nonfinite_input"] += 1
            return UPD_NONE
        if not self.initialized or self.needs_init:
            # (albedo is attitude-dependent: not used for the TRIAD of an unknown attitude)
            if mag_ok and sun_ok and self.init_triad(mag_uT, sun, B_eci_uT, s_eci_unit, None):
                return UPD_INIT
            if not self.initialized:
                return UPD_NONE
        applied = False
        gated = False
        try:
            r = self._batch(mag_ok, mag_uT, B_eci_uT, sun_ok, sun, s_eci_unit, lit, albedo)
            if r == 1:
                applied = True
            elif r == 2:
                gated = True
        except (ValueError, ZeroDivisionError):
            self.rejected["linalg"] += 1
        except MemoryError:
            self.rejected["memory"] += 1
        if applied:
            self._gated_run = 0
            self.n_update += 1
        elif gated:
            self._gated_run += 1
            lim = int(self.cfg["reinit_after"])
            if lim > 0 and self._gated_run >= lim:
                self.needs_init = True
        return UPD_OK if applied else UPD_NONE

    def _batch(self, mag_ok, mag_uT, B_eci_uT, sun_ok, sun, s_eci_unit, lit, albedo):
        # Stack the magnetometer rows (0..2) and the lit diode rows (then on), all
        # linearised at the prior state, normalise them, chi-square gate each block
        # on its own normalised innovation, and apply the accepted rows in ONE
        # square-root update. Returns 1 applied, 2 all gated, 0 nothing usable.
        n = self.n
        D = self.D
        H = self._H
        mm = 0
        if mag_ok:
            Bn = self._mag_rows(mag_uT, B_eci_uT)
            if Bn > 1.0:                 # < 1 uT: no usable field
                sig = float(self.cfg["sigma_mag_uT"])
                fr = float(self.cfg["sigma_mag_frac"]) * Bn
                if fr > 0.0:
                    sig = math.sqrt(sig * sig + fr * fr)
                for r in range(3):
                    self._scale[r] = Bn
                    self._sig[r] = sig
                mm = 3
            else:
                self.rejected["nonfinite_input"] += 1
        ms = 0
        if sun_ok:
            ms = self._sun_rows(sun, s_eci_unit, lit, albedo, mm)   # (sets their _sig)
            for r in range(mm, mm + ms):
                self._scale[r] = 1.0
        m = mm + ms
        if m == 0:
            return 0
        z = self._z
        sv = self._sv
        Dn = D[0:n]
        for r in range(m):
            k = 1.0 / self._scale[r]
            z[r] = (self._y[r] - self._h[r]) * k
            sv[r] = self._sig[r] * k
            H[r, :] *= Dn
            H[r, :] *= k
        if not _finite_vec(z, m):
            self.rejected["nonfinite_result"] += 1
            return 0
        # per-block gates (thesis has none; an absurd innovation must not enter)
        a = 0
        b = m
        gated = False
        if mm:
            chi2 = self._block_chi2(0, mm)
            self.last_chi2_mag = chi2
            if self._gate(chi2, 0, mm, "gate_mag", "mag", True):
                a = mm
                gated = True
        if ms:
            chi2 = self._block_chi2(mm, ms)
            if ms >= 3 and not (mm and a) and self._over(chi2, ms) > float(self.cfg["gate_hard"]):
                # one bad diode (stuck, shadowed, glint) must not veto the others:
                # drop the row with the largest standardised innovation, gate again
                # (only when the magnetometer block, if any, agreed with the state)
                ms = self._drop_worst_row(mm, ms)
                chi2 = self._block_chi2(mm, ms)
                self.rejected["diode_row_dropped"] += 1
            self.last_chi2_sun = chi2
            b = mm + ms
            # (no inflation for the diodes when the magnetometer block was rejected)
            if self._gate(chi2, mm, ms, "gate_sun", "sun", not (mm and a)):
                b = mm
                gated = True
        if b <= a:
            return 2 if gated else 0
        return self._apply(a, b)

    def _over(self, chi2, m):
        # chi2 / L (L = the gate); 0 when gating is off
        if not self.cfg["gate"]:
            return 0.0
        return chi2 / (float(self.cfg["gate_scale"]) * _chi2_limit(m))

    def _gate(self, chi2, r0, m, reason, block, may_inflate):
        # True = reject the block. Between the gate L and gate_hard L the block is
        # kept with its noise inflated by sqrt(chi2 / L) (so its chi2 drops to <= L):
        # an overconfident filter (model errors not in V) keeps using good data,
        # while garbage (far beyond the gate) is rejected.
        if not _finite(chi2):
            self.rejected["nonfinite_result"] += 1
            return True
        r = self._over(chi2, m)
        if r <= 1.0:
            return False
        if may_inflate and r <= float(self.cfg["gate_hard"]):
            k = math.sqrt(r)
            for i in range(r0, r0 + m):
                self._sv[i] *= k
            self.inflated[block] += 1
            return False
        self.rejected[reason] += 1
        return True

    def _drop_worst_row(self, r0, m):
        # Remove, among rows r0..r0+m-1, the one with the largest |z_r| / sqrt(S_rr)
        # (S_rr = |F H_r^T|^2 + sv_r^2); the last row moves into its slot. Returns m - 1.
        F = self.F
        H = self._H
        z = self._z
        sv = self._sv
        worst = r0
        wv = -1.0
        for r in range(r0, r0 + m):
            c = np.dot(F, H[r, :])
            srr = np.dot(c, c) + sv[r] * sv[r]
            v = z[r] * z[r] / srr
            if v > wv:
                wv = v
                worst = r
        last = r0 + m - 1
        if worst != last:
            H[worst, :] = H[last, :]
            z[worst] = z[last]
            sv[worst] = sv[last]
        return m - 1

    def _block_chi2(self, r0, m):
        # Normalised innovation squared z^T S^-1 z of rows r0..r0+m-1, S = H P H^T + V,
        # from the whitened innovation factor G = qr_r([F H~^T; I]) (G^T G = S~ >= I):
        # chi2 = |G^-T z~|^2 (whitened: H~ = H / sqrt V, z~ = z / sqrt V).
        n = self.n
        M = np.zeros((n + m, m))
        zt = np.zeros(m)
        M[0:n, :] = np.dot(self.F, self._H[r0:r0 + m, :].transpose())
        for i in range(m):
            k = 1.0 / self._sv[r0 + i]
            M[0:n, i] *= k
            M[n + i, i] = 1.0
            zt[i] = self._z[r0 + i] * k
        G = sqrkf.qr_r(M, overwrite=True)
        M = None
        w = spla.solve_triangular(G.transpose().copy(), zt, lower=True)
        return np.dot(w, w)

    def _apply(self, a, b):
        # Square-root update with rows a..b-1 (Algorithm 1 lines 8-15, square-root
        # Joseph form Eq. 5.28, by adcs.sqrkf.SqrtKF.update) in normalised units. The
        # new factor goes to the spare buffer and is committed only if finite.
        n = self.n
        D = self.D
        m = b - a
        H = self._H
        z = self._z
        sv = self._sv
        if a > 0:                       # move the accepted rows to the top ...
            for i in range(m):
                H[i, :] = H[a + i, :]
                z[i] = z[a + i]
                sv[i] = sv[a + i]
        for i in range(m, H.shape[0]):  # ... and pad with null rows (H = 0, z = 0: no effect),
            H[i, :] = 0.0               # so SqrtKF always sees one batch size (one workspace)
            z[i] = 0.0
            sv[i] = 1.0
        kf = self._kf
        dx, Fn = kf.update(self.F, H, sv, z, dx=self._dx, out=self._Fb)
        if not _finite_vec(dx, n) or not _finite(np.sum(Fn)):
            self.rejected["nonfinite_result"] += 1
            return 0
        # physical correction
        p = self._tmp3b
        for i in range(3):
            p[i] = dx[i] * D[i]
        if not (p[0] * p[0] + p[1] * p[1] + p[2] * p[2] < 1.0):   # > 57 deg in one step
            self.rejected["absurd_step"] += 1
            return 2
        dq = quat.exp_rv(p, self._dq)
        qc = quat.qmul(self.q, dq, self._qc)
        quat.normalize(qc)
        if n > 6:
            for j in range(self.N):
                if not (self.C[j] + dx[self.i_C + j] * D[self.i_C + j] > 0.05):
                    self.rejected["absurd_step"] += 1
                    return 2
            if n > self.i_s:
                for i in range(3):
                    if not (self.mag_s[i] + dx[self.i_s + i] * D[self.i_s + i] > 0.05):
                        self.rejected["absurd_step"] += 1
                        return 2
        # commit (Algorithm 1 line 15): multiplicative attitude, additive rest
        self._Fb = self.F
        self.F = Fn
        for i in range(4):
            self.q[i] = qc[i]
        for i in range(3):
            self.bias_rad_s[i] = self.bias_rad_s[i] + dx[3 + i] * D[3 + i]
        if n > 6:
            for j in range(self.N):
                i = self.i_C + j
                self.C[j] = self.C[j] + dx[i] * D[i]
                i = self.i_alpha + j
                self.alpha[j] = self.alpha[j] + dx[i] * D[i]
                i = self.i_eps + j
                self.eps[j] = self.eps[j] + dx[i] * D[i]
            sunsensor.normals(self.alpha, self.eps, self.normals)
            if n > self.i_s:
                for i in range(3):
                    k = self.i_s + i
                    self.mag_s[i] = self.mag_s[i] + dx[k] * D[k]
                    k = self.i_zeta + i
                    self.mag_zeta[i] = self.mag_zeta[i] + dx[k] * D[k]
                    k = self.i_bmag + i
                    self.mag_bias_uT[i] = self.mag_bias_uT[i] + dx[k] * D[k]
        self.last_rows = m
        return 1
