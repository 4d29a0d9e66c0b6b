"""The truth simulator: `Simulator(sc, seed)` (thesis chapter 3, with the
defects listed in thesis-reference-code.md §8 fixed).

Time handling: the integrator advances an integer step counter; sim.t_ns is
the epoch's UTC ns since J2000 plus elapsed SI nanoseconds. Slowly varying
quantities (orbit state, IGRF field, Sun vector, air density) are computed at
equally spaced knots (sim.knot_s, default 1 s) chunk by chunk and interpolated
(cubic Lagrange) inside the attitude integrator and for the sensors; the
interpolation error is checked in tests/sim (< 1e-4 uT, < 1 mm).

Random streams: one numpy SeedSequence(seed) is split into independent streams
for the orbit draw, the sensor/spacecraft parameters, the initial attitude, the
gyro-bias walk, and the noise of each sensor, so that e.g. reading the sensors
more often never changes the orbit or the bias walk.
"""
import math
import os
import sys
import time as _time

import numpy as np

from . import _kernel as K
from . import environment as env
from . import sensors as S
from .orbit import OrbitTruth, initial_state, period_s
from .scenario import load_scenario

R_EARTH_KM = 6378.1363
AM0 = 1366.9   # W/m^2, the normalisation of the albedo model (EarthAlbedo/toolbox value)


class Record:
    """Plain attribute container (sensor sample or truth snapshot)."""

    def __init__(self, **kw):
        self.__dict__.update(kw)

    def __repr__(self):
        return "Record(%s)" % ", ".join(sorted(self.__dict__))


def quat_to_dcm(q):
    """Q(q) (3,3), body -> inertial, scalar first."""
    s, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - s * z), 2 * (x * z + s * y)],
                     [2 * (x * y + s * z), 1 - 2 * (x * x + z * z), 2 * (y * z - s * x)],
                     [2 * (x * z - s * y), 2 * (y * z + s * x), 1 - 2 * (x * x + y * y)]])


def rot_n2b_rows(q, v):
    """Q(q_i)^T v_i for rows (n,4), (n,3) -> (n,3), elementwise (same bits for any n)."""
    out = np.empty((q.shape[0], 3))
    K.rot_n2b_many(np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(v, dtype=float), out)
    return out


def _load_albedo(sc):
    """The albedo model of sim/albedo.py, or None (zero albedo) when it is unavailable."""
    if not sc["sensors"]["sun"]["albedo"]:
        return None
    try:
        from .albedo import AlbedoModel
    except ImportError as exc:
        print("sim: sim/albedo.py is not available (%s); diode albedo set to zero" % exc, file=sys.stderr)
        return None
    path = sc["sensors"]["sun"]["albedo_grid"] or None
    return AlbedoModel.load(path)


_ALBEDO_CACHE = {}


class Simulator:
    """See sim/README.md. sc: a scenario dict from load_scenario (or a path/name)."""

    def __init__(self, sc, seed=0, albedo_model="auto"):
        if not isinstance(sc, dict) or "_source" not in sc:
            sc = load_scenario(sc)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError("seed must be a non-negative int, got %r" % (seed,))
        self.sc = sc
        self.seed = int(seed)
        ss = np.random.SeedSequence(self.seed)
        (r_orbit, r_par, r_att, r_walk, r_gyro, r_mag, r_sun, r_pos) = [np.random.default_rng(c) for c in ss.spawn(8)]
        self._rng_walk, self._rng_gyro, self._rng_mag = r_walk, r_gyro, r_mag
        self._rng_sun, self._rng_pos = r_sun, r_pos

        self.tb = env.TimeBase(env.parse_utc(sc["epoch"]["utc"]))
        self.epoch_t_ns = self.tb.epoch_t_ns
        self.dt_s = float(sc["attitude"]["dt_s"])
        self._h_ns = int(round(self.dt_s * 1e9))
        self._k = 0   # integrator step counter

        # ---- orbit
        self.orbit_elements = self._draw_orbit(sc["orbit"], r_orbit)
        x0 = initial_state(self.orbit_elements, self.tb)
        self.x0 = x0
        scp = sc["spacecraft"]
        params = {"mass_kg": scp["mass_kg"], "drag_area_m2": scp["drag_area_m2"], "cd": scp["cd"],
                  "srp_area_m2": scp["srp_area_m2"], "cr": scp["cr"]}
        self.orbit = OrbitTruth(self.tb, x0, sc["orbit"]["forces"], params,
                                back_s=max(30.0, 3 * sc["sim"]["knot_s"]))
        rn = np.linalg.norm(x0[:3])
        vn2 = float(x0[3:] @ x0[3:])
        a = 1.0 / (2.0 / rn - vn2 / 3.986004415e14)
        self.orbit_period_s = period_s(a)

        # ---- spacecraft and true sensor parameters
        self.J = np.array(scp["inertia_kg_m2"], dtype=float)
        self.Jinv = np.linalg.inv(self.J)
        self.faces = self._faces(scp)
        self.m_residual = np.array(scp["residual_dipole_Am2"]) + scp["residual_dipole_sigma_Am2"] * r_par.standard_normal(3)
        sm = sc["sensors"]["magnetometer"]
        abc = 1.0 + sm["scale_sigma"] * r_par.standard_normal(3)
        ang = math.radians(sm["angle_sigma_deg"]) * r_par.standard_normal(3)
        self.mag_params = np.array([abc[0], abc[1], abc[2], ang[0], ang[1], ang[2]])
        self.mag_T = S.mag_T(*self.mag_params)
        self.mag_bias_uT = sm["bias_sigma_uT"] * r_par.standard_normal(3)
        ss_ = sc["sensors"]["sun"]
        self.diode_C = 1.0 + ss_["C_sigma"] * r_par.standard_normal(6)
        sa = math.radians(ss_["angle_sigma_deg"])
        self.diode_alpha = S.NOMINAL_ALPHA + sa * r_par.standard_normal(6)
        self.diode_eps = S.NOMINAL_EPS + sa * r_par.standard_normal(6)
        self.diode_normals = S.diode_normals(self.diode_alpha, self.diode_eps)
        self.coils = S.CoilSet(sc["actuators"]["coils"])

        # ---- attitude initial state
        att = sc["attitude"]
        if att["initial"] == "fixed":
            q = np.array(att["q0"], float)
            w = np.array(att["omega0_rad_s"], float)
        else:
            q = r_att.standard_normal(4)
            q /= np.linalg.norm(q)
            if att["initial"] == "detumbled":   # reference code: one magnitude, random sign per axis
                w = abs(0.05 + 0.02 * r_att.standard_normal()) * np.sign(r_att.standard_normal(3))
            elif att["initial"] == "dispersed":  # |w| uniform in [min, max] about a uniform random axis
                ax = r_att.standard_normal(3)
                ax /= np.linalg.norm(ax)
                w = math.radians(r_att.uniform(att["omega0_min_deg_s"], att["omega0_max_deg_s"])) * ax
            else:                               # tumbling: per axis N(0.35, 0.15), random sign
                w = np.abs(0.35 + 0.15 * r_att.standard_normal(3)) * np.sign(r_att.standard_normal(3))
        if q[0] < 0:
            q = -q
        self._q = q.copy()
        self._w = w.copy()
        sg = sc["sensors"]["gyro"]
        self._beta = sg["bias0_sigma_rad_s"] * r_att.standard_normal(3)
        self._walk_sigma = float(sg["bias_walk_rad_s_sqrt_s"])

        tq = att["torques"]
        self._flags = ((K.TQ_GG if tq["gravity_gradient"] else 0) | (K.TQ_AERO if tq["aero"] else 0)
                       | (K.TQ_SRP if tq["srp"] else 0) | K.TQ_DIPOLE)
        self._use_res = bool(tq["residual_dipole"])
        self._use_ctrl = bool(tq["control"])

        # ---- knots
        self.knot_s = float(sc["sim"]["knot_s"])
        self.chunk_s = float(sc["sim"]["chunk_s"])
        self._steps_per_chunk = int(round(self.chunk_s / self.dt_s))
        self._chunk = -1
        self._knots = None
        self._c2i = None
        self._truth_cache = None      # (step count, truth rows) of _current_truth

        # ---- sensors
        self._rates = {"gyro": sg["rate_hz"], "mag": sm["rate_hz"], "sun": ss_["rate_hz"],
                       "pos": sc["sensors"]["position"]["rate_hz"]}
        self._held = {}
        self._held_k = {k: None for k in self._rates}
        self._mag_consts = None
        self.realism = bool(sc["sensors"]["realism"])
        # diode LSB and clip level (realism); a TSL2561 integration time fixes both
        # and the update rate (one new reading per integration period)
        self._sun_lsb, self._sun_sat = float(ss_["lsb"]), float(ss_["saturation"])
        t_int = float(ss_["integration_ms"])
        if self.realism and t_int > 0.0:
            self._sun_lsb, self._sun_sat = S.tsl2561_scale(t_int, ss_["saturation"])
            self._rates["sun"] = 1000.0 / t_int
        if albedo_model == "auto":
            key = (sc["sensors"]["sun"]["albedo"], sc["sensors"]["sun"]["albedo_grid"])
            if key not in _ALBEDO_CACHE:
                _ALBEDO_CACHE[key] = _load_albedo(sc)
            albedo_model = _ALBEDO_CACHE[key]
            cs = float(sc["sensors"]["sun"]["albedo_cloud_sigma"])
            if albedo_model is not None and cs > 0.0:
                from .albedo import AlbedoModel, cloud_perturbed
                rng = np.random.default_rng(ss.spawn(1)[0])     # a 9th stream: the 8 above unchanged
                refl = cloud_perturbed(albedo_model.refl, cs, float(sc["sensors"]["sun"]["albedo_cloud_scale_deg"]), rng)
                albedo_model = AlbedoModel(refl, source=albedo_model.source + " + clouds sigma %g" % cs,
                                           margin_rad=albedo_model.margin_rad)
        self.albedo_model = albedo_model
        self._albedo_last = np.zeros(6)
        self._ensure_chunk(0)

    # ------------------------------------------------------------------ setup
    @staticmethod
    def _draw_orbit(o, rng):
        """Keplerian elements dict. 'sampled' follows the reference code's priors
        (thesis-reference-code.md §3.2) but the eccentricity is redrawn until >= 0."""
        if o["kind"] != "sampled":
            out = dict(o)
            return out
        z = rng.standard_normal(6)
        e = o["e_mean"] + o["e_sigma"] * z[0]
        while e < 0.0:
            e = o["e_mean"] + o["e_sigma"] * rng.standard_normal()
        alt = o["alt_km_mean"] + o["alt_km_sigma"] * z[1]
        inc = min(180.0, max(0.0, o["i_deg_mean"] + o["i_deg_sigma"] * z[2]))
        out = dict(o)
        out.update(kind="keplerian", a_km=(R_EARTH_KM + alt) / (1.0 + e), e=e, i_deg=inc,
                   raan_deg=(o["raan_deg_mean"] + o["raan_deg_sigma"] * z[3]) % 360.0,
                   argp_deg=(o["argp_deg_mean"] + o["argp_deg_sigma"] * z[4]) % 360.0,
                   M_deg=(o["M_deg_mean"] + o["M_deg_sigma"] * z[5]) % 360.0)
        return out

    @staticmethod
    def _faces(scp):
        """Six box faces: [area, normal(3), centre of pressure relative to the CoM(3)]."""
        L = np.array(scp["dims_m"], float)
        com = np.array(scp["com_offset_m"], float)
        rows = []
        for ax in range(3):
            o1, o2 = [i for i in range(3) if i != ax]
            area = L[o1] * L[o2]
            for sgn in (1.0, -1.0):
                n = np.zeros(3)
                n[ax] = sgn
                rows.append([area, *n, *(n * L[ax] / 2.0 - com)])
        return np.array(rows)

    def _ensure_chunk(self, c):
        if c == self._chunk:
            return
        h = self.knot_s
        nk = int(round(self.chunk_s / h)) + 4
        t0 = c * self.chunk_s - h
        tk = t0 + h * np.arange(nk)
        x = self.orbit.state(tk)
        r, v = x[:, :3], x[:, 3:]
        sun = env.sun_eci_m(self.tb, tk, v, coarse=True)
        c2i = _c2i(self.tb, c * self.chunk_s + 0.5 * self.chunk_s)
        R = env.gcrf_to_itrf(self.tb, tk, c2i)
        r_ecef = np.einsum("nij,nj->ni", R, r)
        B_ecef = env.igrf_ecef_uT(self.tb, tk, r_ecef)
        B_eci = np.einsum("nji,nj->ni", R, B_ecef)
        rho = env.density_hp(r, sun)
        kn = np.empty((nk, K.N_KNOT_COLS))
        kn[:, K.K_R:K.K_R + 3] = r
        kn[:, K.K_V:K.K_V + 3] = v
        kn[:, K.K_B:K.K_B + 3] = B_eci
        kn[:, K.K_S:K.K_S + 3] = sun
        kn[:, K.K_RHO] = rho
        self._knots, self._kt0, self._chunk, self._c2i = kn, t0, c, c2i
        self.orbit.forget_before(t0 - 2 * self.sc["orbit"]["forces"]["max_step_s"])

    # --------------------------------------------------------------- stepping
    @property
    def t_ns(self):
        return self.epoch_t_ns + self._k * self._h_ns

    @property
    def t_s(self):
        """Seconds since the scenario epoch."""
        return self._k * self._h_ns * 1e-9

    def _dipole_total(self, m_act):
        m = np.zeros(3)
        if self._use_ctrl:
            m = m + m_act
        if self._use_res:
            m = m + self.m_residual
        return m

    def _advance(self, nsteps, m_tot, record=False):
        """Integrate nsteps (crossing chunks as needed). Returns recorded arrays or None."""
        recs = []
        left = nsteps
        while left > 0:
            c = self._k // self._steps_per_chunk
            self._ensure_chunk(c)
            n = min(left, (c + 1) * self._steps_per_chunk - self._k)
            walk = self._rng_walk.standard_normal((n, 3))
            if record:
                rq, rw, rb, rt = np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
            else:
                rq = rw = rb = rt = _EMPTY
            t0 = self._k * self._h_ns * 1e-9
            K.propagate_attitude(t0, self.dt_s, n, self._q, self._w, self._beta, self.J, self.Jinv,
                                 self._knots, self._kt0, self.knot_s, m_tot, self.faces,
                                 float(self.sc["spacecraft"]["cd"]), float(self.sc["spacecraft"]["specular"]),
                                 self._flags, walk, self._walk_sigma, rq, rw, rb, rt)
            if record:
                recs.append((self._k + 1 + np.arange(n), rq, rw, rb, rt))
            self._k += n
            left -= n
        return recs

    def warm_kernels(self):
        """Load the compiled attitude integrator (numba's cache) with the argument types a step
        passes, integrating zero steps, and the albedo model's kernels on one cell: nothing
        changes (no random draw, no state).  The twin's
        mission runner calls it before it freezes the desktop's objects out of the garbage
        collector's scans."""
        sp = self.sc["spacecraft"]
        K.propagate_attitude(0.0, self.dt_s, 0, self._q.copy(), self._w.copy(), self._beta.copy(), self.J,
                             self.Jinv, self._knots, self._kt0, self.knot_s, self._dipole_total(np.zeros(3)),
                             self.faces, float(sp["cd"]), float(sp["specular"]), self._flags, np.empty((0, 3)),
                             self._walk_sigma, _EMPTY, _EMPTY, _EMPTY, _EMPTY)
        if self.albedo_model is not None:
            from sim import _albedo_kernel

            _albedo_kernel.warm()               # the albedo model's per-cell kernels

    def step(self, dt_s, dipole_Am2=(0.0, 0.0, 0.0), exact=False):
        """Advance dt_s (a multiple of attitude.dt_s) holding the commanded dipole (body, A m^2).

        The dipole goes through the coil/driver model (saturation, DRV8830 steps), or with
        ``exact`` is flown as given (a board that models its own driver chain, CoilSet.drive);
        the achieved dipole is returned."""
        n = self._nsteps(dt_s)
        m_act = self.coils.drive(dipole_Am2) if exact else self.coils.command(dipole_Am2)
        self._advance(n, self._dipole_total(m_act))
        return m_act.copy()

    def _nsteps(self, dt_s):
        n = int(round(float(dt_s) / self.dt_s))
        if n < 0 or abs(n * self.dt_s - float(dt_s)) > 1e-9 * max(1.0, abs(float(dt_s))):
            raise ValueError("step: dt_s = %r must be a non-negative multiple of attitude.dt_s = %g"
                             % (dt_s, self.dt_s))
        return n

    def coils_off(self):
        self.coils.command(np.zeros(3))

    # ------------------------------------------------------------ environment
    def _env_at(self, ts):
        """Interpolated knot rows at seconds ts (all inside the current chunk)."""
        ts = np.atleast_1d(np.asarray(ts, float))
        out = np.empty((len(ts), K.N_KNOT_COLS))
        K.interp_many(self._knots, self._kt0, self.knot_s, ts, out)
        return out

    def _truth_rows(self, ts, q, w, beta):
        """Vectorised truth for rows (n,): dict of arrays."""
        e = self._env_at(ts)
        r, v, B, s = e[:, 0:3], e[:, 3:6], e[:, 6:9], e[:, 9:12]
        lit = np.empty(len(ts))
        K.lit_many(r, s, lit)
        d = s - r
        dn = np.sqrt(np.sum(d * d, axis=1))
        sun_eci = d / dn[:, None]
        R = env.gcrf_to_itrf(self.tb, ts, self._c2i)
        r_ecef = np.einsum("nij,nj->ni", R, r)
        v_ecef = np.einsum("nij,nj->ni", R, v)
        v_ecef[:, 0] += K.OMEGA_EARTH * r_ecef[:, 1]      # - omega_E x r_ecef
        v_ecef[:, 1] -= K.OMEGA_EARTH * r_ecef[:, 0]
        return {"t_s": ts, "q": q, "omega_rad_s": w, "gyro_bias_rad_s": beta,
                "r_eci_km": r * 1e-3, "v_eci_km_s": v * 1e-3, "r_ecef_km": r_ecef * 1e-3,
                "v_ecef_km_s": v_ecef * 1e-3, "B_eci_uT": B, "B_body_uT": rot_n2b_rows(q, B),
                "sun_eci": sun_eci, "sun_body": rot_n2b_rows(q, sun_eci), "sun_dist_m": dn,
                "lit_fraction": lit, "rho_kg_m3": e[:, 12], "sun_earth_eci_m": s, "R_i2e": R}

    def _albedo_rows(self, tr, idx):
        """Albedo E_a/E_AM0 (len(idx), 6) at truth rows idx (diode sample instants)."""
        out = np.zeros((len(idx), 6))
        if self.albedo_model is None:
            return out
        fast = getattr(self.albedo_model, "_diode_irradiance", None)
        for j, i in enumerate(idx):
            R = tr["R_i2e"][i]
            Q = quat_to_dcm(tr["q"][i])
            n_ecef = (R @ Q @ self.diode_normals.T).T
            r_ecef = tr["r_ecef_km"][i] * 1e3
            s_ecef = R @ tr["sun_earth_eci_m"][i]
            if fast is not None:
                out[j] = fast(r_ecef, s_ecef, n_ecef, False)      # its own vectors: unchecked
            else:
                out[j] = self.albedo_model.diode_irradiance(r_ecef, s_ecef, n_ecef)
        return out

    # ---------------------------------------------------------------- sensors
    def _sample_sensors(self, tr, coil_leak_uT, kinds_idx):
        """Sensor values for truth rows. kinds_idx: {kind: row indices of new samples}.
        Noise is drawn per new sample, in order, from each sensor's own stream."""
        sc = self.sc["sensors"]
        out = {}
        if "gyro" in kinds_idx:
            i = kinds_idx["gyro"]
            g = tr["omega_rad_s"][i] + tr["gyro_bias_rad_s"][i] + sc["gyro"]["noise_rad_s"] * self._rng_gyro.standard_normal((len(i), 3))
            if self.realism:
                lsb = math.radians(sc["gyro"]["range_deg_s"]) / 32768.0
                rng_ = math.radians(sc["gyro"]["range_deg_s"])
                g = S.quantise(g, lsb, -rng_, rng_ - lsb)
            out["gyro"] = g
        if "mag" in kinds_idx:
            i = kinds_idx["mag"]
            Bb = tr["B_body_uT"][i]
            m = Bb @ self.mag_T.T + self.mag_bias_uT + coil_leak_uT[i] + sc["magnetometer"]["noise_uT"] * self._rng_mag.standard_normal((len(i), 3))
            if self.realism:
                k = self._mag_consts
                if k is None:           # the scenario's constants as arrays, made once
                    lim = np.array([sc["magnetometer"]["range_uT"]] * 2 + [sc["magnetometer"]["range_z_uT"]])
                    k = self._mag_consts = (np.asarray(sc["magnetometer"]["driver_gain"]), -lim, lim)
                m = m * k[0]
                m = S.quantise(m, sc["magnetometer"]["lsb_uT"], k[1], k[2])
            out["mag"] = m
        if "sun" in kinds_idx:
            i = kinds_idx["sun"]
            sb = tr["sun_body"][i]
            direct = np.maximum(0.0, sb @ self.diode_normals.T)   # clipped BEFORE albedo
            scale = tr["lit_fraction"][i]
            if sc["sun"]["sun_distance_scaling"]:
                scale = scale * (K.AU / tr["sun_dist_m"][i]) ** 2
            alb = self._albedo_rows(tr, i)
            I = self.diode_C * (direct * scale[:, None] + alb) + sc["sun"]["noise"] * self._rng_sun.standard_normal((len(i), 6))
            sat = np.zeros(I.shape, dtype=bool)
            if self.realism:
                sat = I >= self._sun_sat
                I = S.quantise(I, self._sun_lsb, 0.0, self._sun_sat)
            out["sun"] = I
            out["sun_saturated"] = sat
            out["albedo"] = alb
        if "pos" in kinds_idx:
            i = kinds_idx["pos"]
            out["pos"] = tr["r_eci_km"][i] + sc["position"]["noise_km"] * self._rng_pos.standard_normal((len(i), 3))
        return out

    def _sample_index(self, kind, k_steps):
        """Sample number of each sensor at integrator step counts k_steps."""
        t_ns = np.asarray(k_steps, dtype=np.int64) * self._h_ns
        period_ns = int(round(1e9 / self._rates[kind]))
        return t_ns // period_ns

    def _sample_index_now(self, kind):
        """_sample_index at the current step, in Python ints (the same integer arithmetic)."""
        return (self._k * int(self._h_ns)) // int(round(1e9 / self._rates[kind]))

    def _current_truth(self):
        """Truth rows at the current instant.  The state only changes when the integrator steps
        (_advance moves the step counter), so the rows are computed once per step count and
        shared by read_sensors() and truth() (callers only read them)."""
        c = self._truth_cache
        if c is not None and c[0] == self._k:
            return c[1]
        ts = np.array([self.t_s])
        tr = self._truth_rows(ts, self._q[None, :].copy(), self._w[None, :].copy(), self._beta[None, :].copy())
        self._truth_cache = (self._k, tr)
        return tr

    def read_sensors(self):
        """What the board sees now. Each sensor takes a new sample when its sample
        period (1/rate_hz) has rolled over since its last one; otherwise the held
        sample is returned. mag_uT includes the leakage of the energised coils."""
        tr = self._current_truth()
        kinds = {}
        for kind in self._rates:
            si = self._sample_index_now(kind)
            if si != self._held_k[kind]:
                kinds[kind] = np.array([0])
                self._held_k[kind] = si
        if kinds:
            leak = self.coils.leak_field_uT()[None, :]
            new = self._sample_sensors(tr, leak, kinds)
            for k_, v in new.items():
                self._held[k_] = v[0]
            if "albedo" in new:
                self._albedo_last = new["albedo"][0]
        h = self._held
        return Record(t_ns=self.t_ns, gyro_rad_s=h["gyro"].copy(), mag_uT=h["mag"].copy(), sun=h["sun"].copy(),
                      sun_saturated=h["sun_saturated"].copy(), pos_eci_km=h["pos"].copy())

    def truth_state(self):
        """The dynamic truth now, for a caller that copies what it keeps (a recorder): the same
        values as truth()'s fields of the same names, as read-only views valid until the next
        step (t_ns, q, omega_rad_s, gyro_bias_rad_s, B_body_uT, sun_body, lit_fraction, albedo,
        dipole_Am2), without truth()'s copies of every field and parameter."""
        tr = self._current_truth()
        return Record(t_ns=self.t_ns, q=tr["q"][0], omega_rad_s=tr["omega_rad_s"][0],
                      gyro_bias_rad_s=tr["gyro_bias_rad_s"][0], B_body_uT=tr["B_body_uT"][0],
                      sun_body=tr["sun_body"][0], lit_fraction=float(tr["lit_fraction"][0]),
                      albedo=self._albedo_last, dipole_Am2=self.coils.m)

    def truth(self):
        tr = self._current_truth()
        one = {k: (v[0].copy() if isinstance(v, np.ndarray) else v) for k, v in tr.items()}
        return Record(t_ns=self.t_ns, q=one["q"], omega_rad_s=one["omega_rad_s"],
                      gyro_bias_rad_s=one["gyro_bias_rad_s"], B_body_uT=one["B_body_uT"],
                      B_eci_uT=one["B_eci_uT"], sun_body=one["sun_body"], sun_eci=one["sun_eci"],
                      lit_fraction=float(one["lit_fraction"]), r_eci_km=one["r_eci_km"],
                      v_eci_km_s=one["v_eci_km_s"], r_ecef_km=one["r_ecef_km"], v_ecef_km_s=one["v_ecef_km_s"],
                      albedo=self._albedo_last.copy(), dipole_Am2=self.coils.m.copy(),
                      mag_T=self.mag_T.copy(), mag_bias_uT=self.mag_bias_uT.copy(),
                      mag_params=self.mag_params.copy(), diode_C=self.diode_C.copy(),
                      diode_alpha=self.diode_alpha.copy(), diode_eps=self.diode_eps.copy(),
                      diode_normals=self.diode_normals.copy(), residual_dipole_Am2=self.m_residual.copy(),
                      inertia_kg_m2=self.J.copy(), rho_kg_m3=float(one["rho_kg_m3"]))

    # -------------------------------------------------------------- batch mode
    def run(self, duration_s, log_path=None, log_every_s=None, progress=False):
        """Batch mode with the coils off: integrate duration_s and log truth and
        every sensor at each log instant (default every integrator step).

        Sensors follow the same sample-and-hold rule and noise streams as
        read_sensors(), so run() logs exactly what read_sensors() called at the
        log instants would return. Returns the log as a dict of arrays (and
        writes it as NPZ to log_path if given)."""
        self.coils_off()
        n_total = self._nsteps(duration_s)
        every = self._nsteps(log_every_s) if log_every_s is not None else 1
        if every < 1:
            raise ValueError("log_every_s must be at least attitude.dt_s")
        m_tot = self._dipole_total(self.coils.m)
        cols = {}
        done = 0
        t_wall = _time.perf_counter()
        # log the initial state too
        self._log_rows(cols, np.array([self._k]), self._q[None].copy(), self._w[None].copy(), self._beta[None].copy())
        while done < n_total:
            c = self._k // self._steps_per_chunk
            n = min(n_total - done, (c + 1) * self._steps_per_chunk - self._k)
            recs = self._advance(n, m_tot, record=True)
            ks, rq, rw, rb, _rt = recs[0]
            sel = np.nonzero(ks % every == 0)[0]
            if len(sel):
                self._log_rows(cols, ks[sel], rq[sel], rw[sel], rb[sel])
            done += n
            if progress and c % 50 == 0:
                print("  %.0f / %.0f s simulated" % (done * self.dt_s, n_total * self.dt_s), file=sys.stderr)
        log = {k: np.concatenate(v) for k, v in cols.items()}
        log["wall_s"] = np.array(_time.perf_counter() - t_wall)
        self._log_meta(log)
        if log_path:
            save_log(log_path, log)
        return log

    def _log_rows(self, cols, ks, q, w, beta):
        ts = ks * self._h_ns * 1e-9
        # the rows of one call always lie inside the current chunk
        tr = self._truth_rows(ts, q, w, beta)
        kinds = {}
        for kind in self._rates:
            si = self._sample_index(kind, ks)
            prev = self._held_k[kind]
            new = np.ones(len(ks), dtype=bool)
            new[1:] = si[1:] != si[:-1]
            if prev is not None:
                new[0] = si[0] != prev
            kinds[kind] = np.nonzero(new)[0]
            self._held_k[kind] = int(si[-1])
        leak = np.zeros((len(ks), 3))   # coils off in batch mode
        vals = self._sample_sensors(tr, leak, kinds)
        filled = {}
        for name, kind in (("gyro", "gyro"), ("mag", "mag"), ("sun", "sun"), ("sun_saturated", "sun"),
                           ("albedo", "sun"), ("pos", "pos")):
            idx = kinds[kind]
            arr = vals[name]
            held = self._held.get(name)
            full = np.empty((len(ks),) + arr.shape[1:], dtype=arr.dtype)
            # forward fill: row r takes the last new sample at or before r
            pos = np.searchsorted(idx, np.arange(len(ks)), side="right") - 1
            have = pos >= 0
            full[have] = arr[pos[have]]
            if not np.all(have):
                full[~have] = held
            filled[name] = full
            if len(idx):
                self._held[name] = arr[-1].copy()
        self._albedo_last = self._held["albedo"].copy()
        row = {
            "t_s": ts, "t_ns": self.epoch_t_ns + ks.astype(np.int64) * self._h_ns,
            "r_eci_m": tr["r_eci_km"] * 1e3, "v_eci_m_s": tr["v_eci_km_s"] * 1e3,
            "r_ecef_m": tr["r_ecef_km"] * 1e3, "v_ecef_m_s": tr["v_ecef_km_s"] * 1e3,
            "q_body_to_eci": tr["q"], "omega_body_rad_s": tr["omega_rad_s"],
            "gyro_bias_rad_s": tr["gyro_bias_rad_s"], "B_body_T": tr["B_body_uT"] * 1e-6,
            "B_eci_T": tr["B_eci_uT"] * 1e-6, "sun_body": tr["sun_body"], "sun_eci": tr["sun_eci"],
            "lit_fraction": tr["lit_fraction"], "eclipse_fraction": 1.0 - tr["lit_fraction"],
            "albedo": filled["albedo"], "rho_kg_m3": tr["rho_kg_m3"],
            "gyro_meas_rad_s": filled["gyro"], "mag_meas_T": filled["mag"] * 1e-6,
            "sun_meas": filled["sun"], "sun_saturated": filled["sun_saturated"],
            "pos_meas_eci_m": filled["pos"] * 1e3,
        }
        for k, v in row.items():
            cols.setdefault(k, []).append(v)

    def _log_meta(self, log):
        log["epoch_t_ns"] = np.array(self.epoch_t_ns, dtype=np.int64)
        log["epoch_utc"] = np.array(self.sc["epoch"]["utc"])
        log["seed"] = np.array(self.seed)
        log["scenario"] = np.array(self.sc["meta"]["name"])
        log["quaternion_convention"] = np.array("scalar-first [qs,qx,qy,qz], body->GCRF: v_eci = Q(q) v_body")
        log["frames"] = np.array("ECI = GCRF; ECEF = ITRF via ERFA IAU2006/2000A, UT1=UTC, no polar motion")
        log["mag_T"] = self.mag_T
        log["mag_params"] = self.mag_params
        log["mag_bias_T"] = self.mag_bias_uT * 1e-6
        log["diode_C"] = self.diode_C
        log["diode_alpha_rad"] = self.diode_alpha
        log["diode_eps_rad"] = self.diode_eps
        log["inertia_kg_m2"] = self.J
        log["residual_dipole_Am2"] = self.m_residual
        log["orbit_period_s"] = np.array(self.orbit_period_s)
        log["orbit_elements"] = np.array([self.orbit_elements.get(k, np.nan) for k in
                                          ("a_km", "e", "i_deg", "raan_deg", "argp_deg", "M_deg")], dtype=float)


_EMPTY = np.empty((0, 4))


def _c2i(tb, t):
    import erfa

    return erfa.c2i06a(*tb.tt(t))


def save_log(path, log):
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    np.savez_compressed(path, **log)
