"""Orbit truth (thesis §3.1.1): brahe's numerical propagator with spherical-
harmonic gravity (EGM2008, default 20x20), Harris-Priester drag, solar radiation
pressure with a conical Earth shadow, and Sun/Moon point-mass third bodies
(brahe's analytic Sun/Moon ephemerides for the perturbing accelerations: the
JPL kernels would need a download). Offline: static EOP provider.

The adaptive integrator (DP54) reports the state on a fixed output grid
(orbit.forces.max_step_s, default 10 s); in between, cubic Hermite
interpolation on (r, v) adds < 1 mm in LEO (tests/sim/test_orbit.py checks it
against direct propagation).
"""
import math

import brahe as bh
import numpy as np

from .environment import ensure_offline_eop

_GRAV_MODELS = {"EGM2008_120": "EGM2008_120", "GGM05S": "GGM05S", "JGM3": "JGM3"}


def force_model(cfg):
    """brahe ForceModelConfig from the scenario's [orbit.forces] table."""
    deg = int(cfg["gravity_degree"])
    order = int(cfg["gravity_order"])
    if deg == 0:
        grav = bh.GravityConfiguration.point_mass()
    else:
        mt = getattr(bh.GravityModelType, _GRAV_MODELS[cfg["gravity_model"]])
        grav = bh.GravityConfiguration(degree=deg, order=order, model_type=mt)
    kw = {"gravity": grav}
    if cfg["drag"]:
        kw["drag"] = bh.DragConfiguration(model=bh.AtmosphericModel.HARRIS_PRIESTER,
                                          area=bh.ParameterSource.parameter_index(1),
                                          cd=bh.ParameterSource.parameter_index(2))
    if cfg["srp"]:
        kw["srp"] = bh.SolarRadiationPressureConfiguration(area=bh.ParameterSource.parameter_index(3),
                                                           cr=bh.ParameterSource.parameter_index(4),
                                                           eclipse_model=bh.EclipseModel.CONICAL)
    if cfg["third_body"]:
        src = bh.EphemerisSource.LowPrecision
        kw["third_body"] = [bh.ThirdBodyConfiguration(bh.ThirdBody.SUN, ephemeris_source=src),
                            bh.ThirdBodyConfiguration(bh.ThirdBody.MOON, ephemeris_source=src)]
    if cfg["drag"] or cfg["srp"]:
        kw["mass"] = bh.ParameterSource.parameter_index(0)
    return bh.ForceModelConfig(**kw)


def initial_state(orbit_cfg, tb):
    """GCRF state (6,) in m, m/s at the epoch from the resolved [orbit] table."""
    kind = orbit_cfg["kind"]
    if kind == "tle":
        from sgp4.api import Satrec, jday

        sat = Satrec.twoline2rv(orbit_cfg["tle_line1"], orbit_cfg["tle_line2"])
        d = tb.epoch_utc
        jd, fr = jday(d.year, d.month, d.day, d.hour, d.minute, d.second + d.microsecond * 1e-6)
        err, r, v = sat.sgp4(jd, fr)
        if err != 0:
            raise ValueError("orbit.tle: SGP4 error code %d at the epoch" % err)
        teme = np.array(list(r) + list(v)) * 1e3
        return np.asarray(bh.state_teme_to_gcrf(tb.epoch_bh, teme), dtype=float)
    oe = np.array([orbit_cfg["a_km"] * 1e3, orbit_cfg["e"], orbit_cfg["i_deg"], orbit_cfg["raan_deg"],
                   orbit_cfg["argp_deg"], orbit_cfg["M_deg"]])
    return np.asarray(bh.state_koe_to_eci(oe, bh.AngleFormat.DEGREES), dtype=float)


class OrbitTruth:
    """Numerically propagated orbit, evaluated at arbitrary times >= -back_s."""

    def __init__(self, tb, x0, forces, params, back_s=30.0):
        ensure_offline_eop()
        self.tb = tb
        self.x0 = np.asarray(x0, dtype=float)
        fm = force_model(forces)
        cfg = (bh.NumericalPropagationConfig.default()
               .with_max_step(float(forces["max_step_s"]))
               .with_abs_tol(float(forces["abs_tol"])).with_rel_tol(float(forces["rel_tol"])))
        p = np.array([params["mass_kg"], params["drag_area_m2"], params["cd"], params["srp_area_m2"],
                      params["cr"]], dtype=float)
        self.seg = float(forces["max_step_s"])
        self._needs_params = bool(forces["drag"] or forces["srp"])
        self._p = p if self._needs_params else None
        self._fm, self._cfg = fm, cfg
        self.prop = bh.NumericalOrbitPropagator(tb.epoch_bh, self.x0, cfg, fm, self._p)
        self.prop.set_trajectory_mode(bh.TrajectoryMode.DISABLED)
        # one state before the epoch so that interpolation stencils can start at t = 0
        back = bh.NumericalOrbitPropagator(tb.epoch_bh, self.x0, cfg, fm, self._p)
        back.set_trajectory_mode(bh.TrajectoryMode.DISABLED)
        back.propagate_to(tb.epoch_bh - float(back_s))
        xb = np.asarray(back.current_state(), dtype=float)
        self._t = [-float(back_s), 0.0]
        self._x = [xb, self.x0.copy()]
        self._ta = np.array(self._t)
        self._xa = np.array(self._x)
        self._dirty = False

    @property
    def t_last(self):
        return self._t[-1]

    def extend_to(self, t_end):
        """Propagate until the recorded samples cover t_end (seconds since epoch)."""
        grew = False
        while self._t[-1] < t_end:
            # fixed output grid k * seg (independent of who asks for what, so runs
            # are reproducible); brahe's adaptive integrator steps inside it
            k = int(round(self._t[-1] / self.seg)) + 1
            self.prop.propagate_to(self.tb.epoch_bh + k * self.seg)
            t = self.prop.current_epoch() - self.tb.epoch_bh
            self._t.append(float(t))
            self._x.append(np.asarray(self.prop.current_state(), dtype=float))
            grew = True
        if grew:
            self._ta = np.array(self._t)
            self._xa = np.array(self._x)

    def forget_before(self, t):
        """Drop samples older than t (keeps memory bounded on long runs)."""
        i = int(np.searchsorted(self._ta, t)) - 2
        if i > 0:
            del self._t[:i]
            del self._x[:i]
            self._ta = np.array(self._t)
            self._xa = np.array(self._x)

    def state(self, ts):
        """GCRF (n,6) at seconds-since-epoch ts (cubic Hermite between integrator steps)."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        self.extend_to(float(ts.max()))
        ta, xa = self._ta, self._xa
        if ts.min() < ta[0]:
            raise ValueError("orbit: time %.3f s is before the retained history (%.3f s)" % (ts.min(), ta[0]))
        i = np.searchsorted(ta, ts, side="right") - 1
        i = np.clip(i, 0, len(ta) - 2)
        t0, t1 = ta[i], ta[i + 1]
        h = (t1 - t0)[:, None]
        s = ((ts - t0) / (t1 - t0))[:, None]
        r0, v0 = xa[i, :3], xa[i, 3:]
        r1, v1 = xa[i + 1, :3], xa[i + 1, 3:]
        s2, s3 = s * s, s * s * s
        h00 = 2 * s3 - 3 * s2 + 1
        h10 = s3 - 2 * s2 + s
        h01 = -2 * s3 + 3 * s2
        h11 = s3 - s2
        r = h00 * r0 + h10 * h * v0 + h01 * r1 + h11 * h * v1
        d00 = (6 * s2 - 6 * s) / h
        d10 = 3 * s2 - 4 * s + 1
        d01 = (-6 * s2 + 6 * s) / h
        d11 = 3 * s2 - 2 * s
        v = d00 * r0 + d10 * v0 + d01 * r1 + d11 * v1
        return np.hstack([r, v])


def period_s(a_m, gm=bh.GM_EARTH):
    return 2.0 * math.pi * math.sqrt(a_m ** 3 / gm)
