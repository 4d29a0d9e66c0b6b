# Environment: the on-board models that give the cycle's reference vectors (thesis 3.1.3):
# position (the board's fix, else the on-board RK4-J2 propagator from an uplinked state),
# IGRF field B_N, Sun direction, cylindrical eclipse, and the Earth albedo on each diode.
#
#     env = Environment(cfg, igrf_mod, sun_mod, orbit_mod, albedo_mod, quat_mod, log, health)
#     if env.update(meas):        # evaluated at most once per cycle (memo on meas.t_ns)
#         env.B_eci, env.s_eci, env.s_earth, env.lit_model, env.pos
#     alb = env.albedo_at(q, normals)   # per-diode albedo (AM0 units) at attitude q
#     s_B = env.sun_in_body(q)          # s_eci in the body frame at attitude q
#
# The models are evaluated lazily, by the stages that need them in the current mode (the
# propagator steps from its last state and IGRF costs ~1 ms per call, so DETUMBLE never pays
# for them); every later call in the same cycle returns the memo.
#
# CircuitPython + ulab 6.5.3 only.
from ulab import numpy as np

from adcs.events import EV_CONFIG, EV_INIT, EV_SENSOR, EV_TIMEOUT
from adcs.linalg import norm3


ALBEDO_R_GAIN = 0.003          # per call: the low-pass of the albedo quadrature's radius
ALBEDO_R_STEP_KM = 100.0       # largest innovation of one fix (5 sigma of the GPS noise)
ORBIT_RECORD = "/adcs_orbit"    # the last uplinked orbit state (persistent store: .a/.b files)


class Environment:
    # Record: ``pos`` (3, km, r_N used by the models: the board's fix or the propagator's),
    # ``pos_valid``, ``B_eci`` (3, uT),
    # ``s_earth`` (3, Earth->Sun unit, ECI), ``s_eci`` (3, satellite->Sun unit, ECI),
    # ``lit_model`` (geometric: not in the Earth's shadow), ``igrf_extrapolated`` (the date is
# outside the IGRF table: the field is extrapolated, an event is logged on each entry and the
# telemetry flags carry it).  Models: ``igrf``, ``orbit``,
    # ``sun`` (module), ``albedo`` (adcs.albedo.Albedo or None when off).
    def __init__(self, cfg, igrf_mod, sun_mod, orbit_mod, albedo_mod, quat_mod, log, health):
        self.log = log
        self.sun = sun_mod
        self.quat = quat_mod
        self.igrf = health.call(lambda: igrf_mod.IGRF(int(cfg.igrf_degree)), "igrf init") if igrf_mod else None
        if self.igrf is not None and self.igrf.load_error:
            log.event(EV_CONFIG, self.igrf.load_error)
        self.igrf_extrapolated = False   # B_N comes from IGRF's secular variation beyond its table
        self.orbit = None
        self._orbit_mod = orbit_mod
        if orbit_mod:
            self.orbit = health.call(lambda: self._orbit_from_file(orbit_mod), "orbit init")
        self.albedo = None
        self._albedo_mod = albedo_mod if cfg.use_albedo else None
        self._albedo_zonal = bool(cfg.albedo_zonal)
        self.pos = None                  # meas.pos when the board has a fix, else the propagator's
        self._pos_prop = np.zeros(3) if self.orbit is not None else None
        self.pos_valid = False
        self._had_fix = False            # the board has given a position fix since start-up
        self._fix_lost = False           # ... and has none now (logged once per loss)
        self.B_eci = np.zeros(3)
        self.s_earth = np.zeros(3)
        self.s_eci = np.zeros(3)
        self.lit_model = True
        self._t_ns = None
        self._nadir_N = np.zeros(3)
        self._nadir_B = np.zeros(3)
        self._sun_B = np.zeros(3)
        self._pole_N = np.array([0.0, 0.0, 1.0])   # Earth's spin axis (ECI z; the CIP is < 0.2 deg off)
        self._pole_B = np.zeros(3)
        self._alb = np.zeros(6)
        self._r_alb = -1.0               # the albedo quadrature's orbit radius, low-passed (km)

    def init_albedo(self, health):
        # The on-board albedo model (made after the other flight objects, as it is the largest
        # optional one).
        am = self._albedo_mod
        if am is not None:
            zonal = self._albedo_zonal
            self.albedo = health.call(lambda: am.Albedo(zonal=zonal), "albedo init")

    def _orbit_from_file(self, orbit_mod, path="/adcs_orbit.json"):
        # On-board propagator from an uplinked state {r_km, v_km_s, t_ns}: the last one uplinked
        # by telecommand (record ORBIT_RECORD of the persistent store), else the ground's file
        # ``path``; None when there is neither (then only board fixes are used).
        import json
        from adcs import persist
        raw, _note = persist.load(ORBIT_RECORD, 1)
        try:
            if raw is not None:
                d = json.loads(raw)
                path = ORBIT_RECORD
            else:
                with open(path, "r") as f:
                    d = json.load(f)
        except (OSError, ValueError):
            return None
        o = orbit_mod.Orbit(dt_s=10)
        o.set_state(d["r_km"], d["v_km_s"], int(d["t_ns"]))
        self.log.event(EV_INIT, "orbit state loaded from %s" % path)
        return o

    def set_orbit(self, r_km, v_km_s, t_ns, path=None):
        # An uplinked orbit state (adcs/telecommand.py UPLOAD_ORBIT) becomes the propagator's and
        # is stored (record ``path``, default ORBIT_RECORD, of the persistent store) for the next
        # boot.  -> None, or the reason.
        path = path or ORBIT_RECORD
        if self._orbit_mod is None:
            return "no orbit module"
        if self.orbit is None:
            self.orbit = self._orbit_mod.Orbit(dt_s=10)
            self._pos_prop = np.zeros(3)
        self.orbit.set_state(r_km, v_km_s, int(t_ns))
        self._t_ns = None
        try:
            import json
            from adcs import persist
            persist.save(path, json.dumps({"r_km": [float(x) for x in r_km], "v_km_s": [float(x) for x in v_km_s],
                                           "t_ns": int(t_ns)}).encode(), 1)
        except Exception as e:  # noqa: BLE001 - flown now, not kept over a reset
            self.log.event(EV_CONFIG, "orbit state not saved to %s (%s)" % (path, e))
        self.log.event(EV_INIT, "orbit state uplinked")
        return None

    def _position(self, meas):
        if meas.ok_pos:
            if self._fix_lost:
                self._fix_lost = False
                self.log.event(EV_SENSOR, "position fix regained")
            self._had_fix = True
            self.pos = meas.pos
            self.pos_valid = True
            return True
        if self._had_fix and not self._fix_lost:
            # a board that had a fix (GPS) lost it: said once, until it comes back
            self._fix_lost = True
            self.log.event(EV_SENSOR, "position fix lost: %s" % (
                "flying the on-board orbit" if self.orbit is not None else "no position (no orbit uplinked)"))
        if self.orbit is not None:
            self.pos = self._pos_prop
            self.pos_valid = bool(self.orbit.position(meas.t_ns, self.pos))
            return self.pos_valid
        self.pos_valid = False
        return False

    def update(self, meas):
        # IGRF field and Sun direction at the reading's time and position (once per cycle).
        # -> True when a position is known (the references are then valid).
        t = meas.t_ns
        if self._t_ns == t:
            return self.pos_valid
        self._t_ns = t
        if not self._position(meas):
            return False
        if self.igrf is not None:
            self.igrf.field_eci(self.pos, t, self.B_eci)
            if self.igrf.extrapolated != self.igrf_extrapolated:
                self.igrf_extrapolated = self.igrf.extrapolated
                if self.igrf_extrapolated:
                    self.log.event(EV_TIMEOUT, "IGRF extrapolated %.1f years outside its coefficient table"
                                   % self.igrf.years_outside)
        sm = self.sun
        if sm is not None:
            sm.sun_eci(t, self.s_earth)
            sm.sun_from_sat(self.pos, t, self.s_eci)
            self.lit_model = bool(sm.in_sunlight(self.pos, self.s_earth))
        return True

    def sun_in_body(self, q):
        # The satellite->Sun unit vector s_eci in the body frame at attitude q (valid after
        # update() returned True).  -> a reused array.
        return self.quat.rotate_inv(q, self.s_eci, self._sun_B)

    def _albedo_radius(self, rn):
        # The albedo quadrature depends on the orbit radius only, which moves a few km per orbit;
        # the fix's radius carries the GPS noise (20 km per axis in the thesis scenario), so the
        # quadrature (192 element writes, rebuilt when its radius moves by > rebuild_km) follows
        # a first-order low-pass of it: r_f += ALBEDO_R_GAIN * clip(r - r_f, +-ALBEDO_R_STEP_KM).
        # Per call (about one a cycle) the gain 0.003 leaves ~1.4 km of the 20 km noise and lags
        # a radius change by ~110 s (< 0.5 km in a near-circular orbit); the albedo changes by
        # ~0.06 % per km of radius.  The clip keeps one wild fix from moving it by > 0.3 km.
        rf = self._r_alb
        if rf < 0.0:
            rf = rn
        else:
            d = rn - rf
            if d > ALBEDO_R_STEP_KM:
                d = ALBEDO_R_STEP_KM
            elif d < -ALBEDO_R_STEP_KM:
                d = -ALBEDO_R_STEP_KM
            rf += ALBEDO_R_GAIN * d
        self._r_alb = rf
        return rf

    def albedo_at(self, q, normals):
        # Per-diode albedo (AM0 units) at attitude q (body -> inertial) for diode normals (N x 3,
        # body).  Valid after update() returned True.  -> a reused array.
        qm = self.quat
        n = self._nadir_N
        px, py, pz = self.pos
        rn = norm3(self.pos)
        n[0:3] = (-px / rn, -py / rn, -pz / rn)
        qm.rotate_inv(q, n, self._nadir_B)
        qm.rotate_inv(q, self.s_earth, self._sun_B)
        pole = None
        if self.albedo.zonal:
            pole = qm.rotate_inv(q, self._pole_N, self._pole_B)
        self.albedo.diode_albedo(normals, self._nadir_B, self._sun_B, self._albedo_radius(rn), self._alb, pole)
        return self._alb
