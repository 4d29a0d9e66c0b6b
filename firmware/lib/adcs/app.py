"""The ADCS application: state machine and main loop (thesis Fig. 5.1, Sec. 5).

    from adcs.app import ADCS
    ADCS(board, cfg).run()          # never returns on the device

Modes (numbers in telemetry.MODES)::

    DETUMBLE --|w~| < tau_1--> MAG_CAL --solve ok--> DIODE_CAL --sigmas ok--> FINE_DETUMBLE
       ^                          | fail: extend/retry (reason logged)            | |w~ - b^| < tau_2
       |                                                                         v
     SAFE <--- repeated faults / MemoryError (from any mode)            MEKF --sigmas ok--> POINTING

Fixes against the thesis code (thesis-reference-code.md Sec. 5, 8 #7, #8, #14):
the fine detumble and the post-calibration MEKF do run; covariance exits use
per-quantity 1-sigma values in their own units (deg, deg/s, unitless C) from
the square-root factor (sigma_i = norm of column i of S, P = S^T S), not the
Frobenius norm of a mixed-unit block; POINTING runs when pointing.py exists.
Flags decide re-entry after SAFE: calibrations already achieved are kept.

One cycle (period ``cycle_ms``, integer-ns tick arithmetic):
  1. coils off, wait ``settle_ms`` (the coils leak into the magnetometer);
  2. read gyro, magnetometer, diodes, position (board.read_*);
  3. on-board models when the mode needs them: position (board fix, else the
     on-board propagator), IGRF B_N, Sun direction, cylindrical eclipse;
  4. mode logic: estimator / controller -> dipole;
  5. board.set_dipole (held until the next cycle's coils_off);
  6. telemetry record (beacon every ``beacon_every``), status line, hook;
  7. gc.collect() (fixed point), mem_free recorded;
  8. board.wait_until(next tick).
Module exceptions and MemoryError are caught per stage, counted and logged;
``fault_limit`` consecutive faulted cycles (or a MemoryError in the
estimator) drop to SAFE.  The loop itself never stops.

CircuitPython + ulab 6.5.3 only.
"""
import gc
import math
import time

from ulab import numpy as np

from adcs import config as _config
from adcs import telemetry as tlm

D2R = math.pi / 180.0
R2D = 180.0 / math.pi
NS = 1000000000

BOOT = 0
DETUMBLE = 1
MAG_CAL = 2
DIODE_CAL = 3
FINE_DETUMBLE = 4
MEKF = 5
POINTING = 6
SAFE = 7
MODE_NAMES = ("BOOT", "DETUMBLE", "MAG_CAL", "DIODE_CAL", "FINE_DETUMBLE", "MEKF", "POINTING", "SAFE")

_EV_MODE = tlm.event_id("MODE_CHANGE")
_EV_CONFIG = tlm.event_id("CONFIG_ERROR")
_EV_MAG_OK = tlm.event_id("MAGCAL_SOLVED")
_EV_MAG_FAIL = tlm.event_id("MAGCAL_FAILED")
_EV_FAULT = tlm.event_id("FAULT")
_EV_MEM = tlm.event_id("MEMORY_ERROR")
_EV_SAFE = tlm.event_id("SAFE")
_EV_DIODE = tlm.event_id("DIODECAL_DONE")
_EV_TIMEOUT = tlm.event_id("TIMEOUT")
_EV_MISSING = tlm.event_id("MODULE_MISSING")
_EV_BOOT = tlm.event_id("BOOT")
_EV_INIT = tlm.event_id("INIT")

_MAX_EVENTS = 64


def _import(name):
    """Import adcs.<name> -> (module or None, error text or None)."""
    try:
        return __import__("adcs." + name, None, None, ["x"]), None
    except ImportError as e:
        return None, "module adcs.%s not found (%s)" % (name, e)
    except Exception as e:  # noqa: BLE001 - a broken module must not stop the ADCS
        return None, "module adcs.%s failed to import: %s %s" % (name, type(e).__name__, e)


def _norm3(v):
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _finite3(v):
    for i in range(3):
        x = v[i]
        if x != x or x > 1e30 or x < -1e30:
            return False
    return True


class ADCS:
    """The flight ADCS.  State the twin reads: ``mode`` (int), ``mode_name``,
    ``q_est`` (4), ``bias_est`` (3, rad/s), ``omega_est`` (3, rad/s),
    ``mag_body`` (3, calibrated uT), ``sun_body`` (3) + ``sun_valid``,
    ``B_eci`` (3, uT), ``s_eci`` (3), ``lit_model``, ``in_sun``, ``dipole``,
    ``magcal`` (MagCal, ``magcal.result``), ``C_est``/``alpha_est``/``eps_est``
    (6 each), ``sigma_att_deg``, ``sigma_bias_deg_s``, ``sig_groups`` (dict
    from MEKF.sigma_groups or None), ``est`` (the MEKF), counters ``cycle``, ``faults``, ``mem_errors``, ``read_errors``,
    ``slips``, ``events`` (list of (t_ns, id, text)), ``timeline`` (list of
    (t_ns, mode))."""

    def __init__(self, board, cfg=None, log=None):
        self.board = board
        if cfg is None:
            cfg = _config.load()
        self.cfg = cfg
        self._print = log if log is not None else print
        self.events = []
        self.n_events = 0
        self.last_event = 0
        self.timeline = []
        self.cycle = 0
        self.faults = 0
        self.mem_errors = 0
        self.read_errors = 0
        self.slips = 0
        self._bad_cycles = 0
        self.mem_free = 0
        self.cycle_ms = 0
        self.t_ns = board.time_ns()
        self.t_boot_ns = self.t_ns
        self.period_ns = int(cfg.cycle_ms) * 1000000
        self.settle_ns = int(cfg.settle_ms) * 1000000
        self.event(_EV_BOOT, "ADCS start, board %s, config %s" % (getattr(board, "name", "?"), cfg.source))
        for msg in cfg.errors:
            self.event(_EV_CONFIG, msg)

        # --- sensor and model arrays (preallocated) -------------------------
        self.gyro = np.zeros(3)          # raw gyro, body, rad/s
        self.mag_raw = np.zeros(3)       # raw magnetometer, body, uT
        self.mag_body = np.zeros(3)      # calibrated magnetometer, uT
        self.sun_raw = np.zeros(6)       # diode signals
        self.pos = np.zeros(3)           # r_N, km
        self.B_eci = np.zeros(3)         # predicted field, ECI, uT
        self.s_earth = np.zeros(3)       # Earth->Sun unit, ECI
        self.s_eci = np.zeros(3)         # satellite->Sun unit, ECI
        self.sun_body = np.zeros(3)      # diode Sun vector, body
        self.omega_est = np.zeros(3)     # gyro - bias, rad/s
        self.q_est = np.array([1.0, 0.0, 0.0, 0.0])
        self.bias_est = np.zeros(3)
        self.dipole = np.zeros(3)
        self.ok_gyro = self.ok_mag = self.ok_sun = self.ok_pos = False
        self.pos_valid = False
        self.models_t_ns = None
        self.lit_model = True
        self.in_sun = False
        self.sun_valid = False
        self.sun_albedo_removed = False  # sun_body had the on-board albedo removed ...
        self.sun_albedo = np.zeros(6)    # ... this one (AM0 units per diode)
        self.rate_deg_s = 0.0
        self.mag_rate_deg_s = 360.0      # |d b^/dt| of the calibrated field direction (bias-free rate bound)
        self._bhat_prev = None
        self._t_prev_mag = None
        self.sigma_att_deg = 180.0
        self.sigma_bias_deg_s = 100.0
        self._coils_on = False

        # --- modules ---------------------------------------------------------
        self.mods = {}
        for name in ("igrf", "sun", "orbit", "magcal", "sunsensor", "triad", "quat",
                     "detumble", "mekf", "pointing", "albedo"):
            m, err = _import(name)
            self.mods[name] = m
            if err is not None and name != "albedo":
                self.event(_EV_MISSING, err)
        m = self.mods
        self.igrf = self._try(lambda: m["igrf"].IGRF(int(cfg.igrf_degree)), "igrf init") if m["igrf"] else None
        self.orbit = None
        if m["orbit"]:
            self.orbit = self._try(lambda: self._orbit_from_file(m["orbit"]), "orbit init")
        self.magcal = None
        if m["magcal"]:
            n_max = int(cfg.magcal_samples) + int(cfg.magcal_extend_samples) * (int(cfg.magcal_max_tries) - 1)
            if n_max > 600:
                n_max = 600
            self.magcal = self._try(lambda: m["magcal"].MagCal(n_max=n_max), "magcal init")
        self.magcal_target = int(cfg.magcal_samples)
        self.magcal_tries = 0
        self.magcal_done = False
        self.magcal_failed = False
        self.mag_params = None           # [a, b, c, rho, lam, phi, x0, y0, z0] of the active calibration
        self._magcal_last_ns = None
        ss = m["sunsensor"]
        if ss:
            self.C_est = np.ones(6)
            self.alpha_est = ss.nominal_alpha()
            self.eps_est = ss.nominal_eps()
            self.normals = ss.normals(self.alpha_est, self.eps_est)
        else:
            self.C_est = self.alpha_est = self.eps_est = self.normals = None
        self.diodecal_done = False
        self.detumbler = None            # B-cross with the bias-corrected gyro (FINE_DETUMBLE)
        self.detumbler_rough = None      # the DETUMBLE law (B-dot by default)
        if m["detumble"]:
            self.detumbler = self._try(lambda: self._make_detumbler(m["detumble"]), "detumble init")
            if cfg.detumble_law == "bdot":
                self.detumbler_rough = self._try(lambda: self._make_detumbler(m["detumble"], "bdot"),
                                                 "detumble init")
            else:
                self.detumbler_rough = self.detumbler
        self.est = None                  # MEKF instance (created on entry to DIODE_CAL / MEKF)
        self.est_kind = None
        self.simcal_rejected = False     # the simultaneous filter's result failed its check: diode-cal path
        self.simcal_rms_uT = -1.0        # |B| residual of its magnetometer calibration (-1: not checked)
        self.simcal_ref_rms_uT = -1.0    # ... and of the batch fit of the same samples
        self.est_ready = False
        self.sig_groups = None
        self.pointer = None
        self.pointing_err_deg = 0.0
        self.pointing_failed = False
        self.pointing_aborts = 0
        self._sun_B = np.zeros(3)
        self._nadir_N = np.zeros(3)
        self._nadir_B = np.zeros(3)
        self._alb = np.zeros(6)
        ax = cfg.pointing_axis
        an = _norm3(ax) or 1.0
        self._axis_B = np.array([ax[0] / an, ax[1] / an, ax[2] / an])
        self.albedo = None
        if cfg.use_albedo and m["albedo"] is not None:
            self.albedo = self._try(lambda: m["albedo"].Albedo(), "albedo init")
        self._hold_t0 = None

        # --- telemetry -----------------------------------------------------------
        self.beacon = tlm.BeaconPacker()
        self.last_beacon = None
        bi = self.beacon.index
        self._ti = {}
        for name in ("t_s", "cycle", "mode", "mode_time_s", "flags", "dipole_Am2", "rate_deg_s", "q_est",
                     "bias_est_rad_s", "sigma_att_deg", "sigma_bias_deg_s", "mag_body_uT", "sun_body",
                     "magcal_tries", "magcal_samples", "magcal_bias_uT", "diode_C_mean", "faults",
                     "mem_errors", "read_errors", "mem_free", "cycle_ms", "slips", "last_event"):
            self._ti[name] = bi(name)
        mf = getattr(board, "mem_free", None)
        if mf is None:
            mf = getattr(gc, "mem_free", None)
        self._mem_free_fn = mf
        if mf is not None:
            gc.collect()
            self.mem_free = mf()
        self._hook = getattr(board, "on_cycle", None)
        self._feed = getattr(board, "feed_watchdog", None)   # optional: a board-level watchdog

        self._load_cal()
        self.mode = BOOT
        self.mode_t0_ns = self.t_ns
        start = cfg.start_mode
        self.set_mode(MODE_NAMES.index(start) if start in MODE_NAMES else DETUMBLE, "boot")

    # ------------------------------------------------------------------ utilities
    @property
    def mode_name(self):
        return MODE_NAMES[self.mode]

    def event(self, eid, text):
        """Log an event: kept in a ring of the last 64, printed on the REPL."""
        self.n_events += 1
        self.last_event = eid
        ev = (self.t_ns, eid, text)
        if len(self.events) >= _MAX_EVENTS:
            self.events.pop(0)
        self.events.append(ev)
        if self._print:
            self._print("[%d] EVT %s" % ((self.t_ns - self.t_boot_ns) // NS, text))

    def _try(self, fn, what):
        try:
            return fn()
        except MemoryError:
            self.mem_errors += 1
            gc.collect()
            self.event(_EV_MEM, "MemoryError in %s" % what)
        except Exception as e:  # noqa: BLE001 - never let a module stop the ADCS
            self.faults += 1
            self.event(_EV_FAULT, "%s: %s %s" % (what, type(e).__name__, e))
        return None

    def _orbit_from_file(self, orbit_mod, path="/adcs_orbit.json"):
        """On-board propagator from an uplinked state {r_km, v_km_s, t_ns};
        None when no such file exists (then only board fixes are used)."""
        try:
            import json
            with open(path, "r") as f:
                d = json.load(f)
        except (OSError, ValueError):
            return None
        o = orbit_mod.Orbit(dt_s=10)
        o.set_state(d["r_km"], d["v_km_s"], int(d["t_ns"]))
        self.event(_EV_INIT, "orbit state loaded from %s" % path)
        return o

    def _make_detumbler(self, mod, law="bcross"):
        """B-cross (thesis Eq. 5.1) or B-dot, with the configured gain, or the
        Avanzini-Giulietti gain when bcross_gain is 0."""
        cfg = self.cfg
        k = float(cfg.bcross_gain)
        return mod.Detumbler(cfg.inertia_kg_m2, float(cfg.dipole_max_Am2), mode=law,
                             gain=k if k > 0.0 else None, altitude_km=float(cfg.orbit_alt_km))

    def set_mode(self, new, why):
        old = self.mode
        if new == old:
            return
        self.event(_EV_MODE, "mode %s -> %s (%s)" % (MODE_NAMES[old], MODE_NAMES[new], why))
        self.mode = new
        self.mode_t0_ns = self.t_ns
        self._hold_t0 = None
        self.timeline.append((self.t_ns, new))
        self._enter(new)

    def _mode_s(self):
        return (self.t_ns - self.mode_t0_ns) // NS

    def _held(self, cond, hold_s):
        """True once cond has been True continuously for hold_s seconds."""
        if not cond:
            self._hold_t0 = None
            return False
        if self._hold_t0 is None:
            self._hold_t0 = self.t_ns
        return (self.t_ns - self._hold_t0) >= int(hold_s) * NS

    def _next_after_detumble(self):
        if not self.magcal_done and not self.magcal_failed and self.magcal is not None:
            return MAG_CAL
        if not self.diodecal_done and self.mods["mekf"] is not None:
            return DIODE_CAL
        return FINE_DETUMBLE

    # ------------------------------------------------------------------ main loop
    def run(self, max_cycles=None):
        """The loop.  Returns only after max_cycles (tests) or when the board
        raises a BaseException (the twin's end of mission, Ctrl-C)."""
        tick = self.board.time_ns()
        n = 0
        while max_cycles is None or n < max_cycles:
            self.step(tick)
            n += 1
            tick += self.period_ns
            now = self.board.time_ns()
            if now > tick:
                # overran: count the slip and skip whole periods (no catch-up burst)
                self.slips += 1
                tick += ((now - tick) // self.period_ns + 1) * self.period_ns
            try:
                self.board.wait_until(tick)
            except Exception as e:  # noqa: BLE001 - keep pacing with a plain sleep
                self._on_fault("wait_until", e)
                time.sleep(self.period_ns / 1e9)
            feed = self._feed
            if feed is not None:
                feed()

    def step(self, tick_ns):
        """One control cycle starting at tick_ns (see module docstring)."""
        b = self.board
        c0 = time.monotonic_ns()
        faulted = False
        # 1. duty cycle: coils off -> settle -> measure
        # (the settle wait is kept even with the coils already off, so every
        # measurement sits at the same phase of the cycle and dt stays uniform)
        try:
            if self._coils_on:
                b.coils_off()
                self._coils_on = False
            if self.settle_ns > 0:
                b.wait_until(tick_ns + self.settle_ns)
        except Exception as e:  # noqa: BLE001
            faulted = self._on_fault("coils_off/settle", e)
        t = b.time_ns()
        dt_s = (t - self.t_ns) / 1e9 if self.cycle > 0 else 0.0
        self.t_ns = t
        # 2. sensors
        try:
            self._read()
        except MemoryError:
            faulted = self._on_memory_error("read")
        except Exception as e:  # noqa: BLE001
            faulted = self._on_fault("read", e)
        # 3-4. models and mode logic
        self.dipole[0] = self.dipole[1] = self.dipole[2] = 0.0
        mode_before = self.mode
        try:
            self._mode_step(dt_s)
        except MemoryError:
            faulted = self._on_memory_error("mode %s" % self.mode_name)
            self.dipole[0] = self.dipole[1] = self.dipole[2] = 0.0
        except Exception as e:  # noqa: BLE001
            faulted = self._on_fault("mode %s" % self.mode_name, e)
            self.dipole[0] = self.dipole[1] = self.dipole[2] = 0.0
        # 5. actuate (not on a transition cycle: the new mode decides from the next one)
        if self.mode != mode_before or not _finite3(self.dipole):
            self.dipole[0] = self.dipole[1] = self.dipole[2] = 0.0
        if self.dipole[0] != 0.0 or self.dipole[1] != 0.0 or self.dipole[2] != 0.0:
            self._coils_on = True        # set first: a half-done write must still be switched off
            try:
                b.set_dipole(self.dipole)
            except Exception as e:  # noqa: BLE001
                faulted = self._on_fault("set_dipole", e)
        # 6. telemetry, status, hook
        try:
            self._telemetry()
        except Exception as e:  # noqa: BLE001
            faulted = self._on_fault("telemetry", e)
        if faulted:
            self._bad_cycles += 1
            if self._bad_cycles >= int(self.cfg.fault_limit) and self.mode != SAFE:
                self._enter_safe("%d consecutive faulted cycles" % self._bad_cycles)
        else:
            self._bad_cycles = 0
        self.cycle += 1
        if self._hook is not None:
            self._hook(self)
        # 7. garbage collection at a fixed point of the cycle
        gc.collect()
        if self._mem_free_fn is not None:
            self.mem_free = self._mem_free_fn()
        self.cycle_ms = (time.monotonic_ns() - c0) // 1000000

    def _on_fault(self, where, e):
        self.faults += 1
        self.event(_EV_FAULT, "%s: %s %s" % (where, type(e).__name__, e))
        return True

    def _on_memory_error(self, where):
        self.mem_errors += 1
        # free the big consumer first, then collect, then degrade
        self.est = None
        self.est_ready = False
        self.pointer = None
        gc.collect()
        self.event(_EV_MEM, "MemoryError in %s" % where)
        if self.mode != SAFE:
            self._enter_safe("MemoryError in %s" % where)
        return True

    def _enter_safe(self, why):
        self.event(_EV_SAFE, "entering SAFE: %s" % why)
        self.set_mode(SAFE, why)

    # ------------------------------------------------------------------ sensors, models
    def _read(self):
        b = self.board
        self.ok_gyro = b.read_gyro(self.gyro)
        self.ok_mag = b.read_mag(self.mag_raw)
        self.ok_sun = b.read_sun(self.sun_raw)
        self.ok_pos = b.read_position(self.pos)
        if not self.ok_gyro:
            self.read_errors += 1
        if not self.ok_mag:
            self.read_errors += 1
        if not self.ok_sun:
            self.read_errors += 1
        if self.ok_mag:
            if self.magcal is not None and self.magcal.calibrated:
                self.magcal.correct(self.mag_raw, self.mag_body)
            else:
                for i in range(3):
                    self.mag_body[i] = self.mag_raw[i]
            self._mag_rate()
        g = self.gyro
        bb = self.bias_est
        for i in range(3):
            self.omega_est[i] = g[i] - bb[i]
        self.rate_deg_s = _norm3(self.omega_est) * R2D
        self._sun_from_diodes()

    def _mag_rate(self):
        """Angular rate of the field direction in the body frame, |b^_k - b^_k-1| / dt
        (deg/s).  It sees the rotation perpendicular to B without the gyro bias,
        so the rough detumble can end even when |bias| exceeds tau_1 (the
        thesis's raw-gyro test alone would then never pass)."""
        m = self.mag_body
        n = _norm3(m)
        if not (n > 1.0):
            return
        bx, by, bz = m[0] / n, m[1] / n, m[2] / n
        p = self._bhat_prev
        tp = self._t_prev_mag
        self._bhat_prev = (bx, by, bz)
        self._t_prev_mag = self.t_ns
        if p is None or tp is None or self.t_ns <= tp:
            return
        dx, dy, dz = bx - p[0], by - p[1], bz - p[2]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        ang = 2.0 * math.asin(d / 2.0) if d < 2.0 else math.pi
        self.mag_rate_deg_s = ang / ((self.t_ns - tp) / 1e9) * R2D

    def _sun_from_diodes(self):
        """Diode Sun vector and the thesis hysteresis flag on |I / C|."""
        ss = self.mods["sunsensor"]
        if ss is None or not self.ok_sun:
            self.sun_valid = False
            self.in_sun = False
            return
        C = self.C_est
        acc = 0.0
        for j in range(6):
            v = self.sun_raw[j] / C[j]
            acc += v * v
        mag = math.sqrt(acc)
        if self.in_sun:
            self.in_sun = mag > float(self.cfg.sun_off)
        else:
            self.in_sun = mag > float(self.cfg.sun_on)
        # Earth albedo removed (I~_j / C_j - a_j, sunsensor.sun_vector) once the
        # attitude is known: a_j from the on-board model at the last estimate.
        # Before that (TRIAD), and without the model, the raw least squares.
        alb = None
        est = self.est
        if self.albedo is not None and est is not None and est.initialized and self._models():
            alb = self._albedo_now()
            sa = self.sun_albedo
            for j in range(6):
                sa[j] = alb[j]              # kept for telemetry/the record: _alb is reused
        self.sun_albedo_removed = alb is not None
        r = ss.sun_vector(self.sun_raw, C, self.normals, albedo=alb, out=self.sun_body)
        self.sun_valid = r is not None
        if not self.sun_valid:
            self.sun_body[0] = self.sun_body[1] = self.sun_body[2] = 0.0

    def _position(self):
        if self.ok_pos:
            self.pos_valid = True
            return True
        if self.orbit is not None:
            self.pos_valid = bool(self.orbit.position(self.t_ns, self.pos))
            return self.pos_valid
        self.pos_valid = False
        return False

    def _models(self):
        """IGRF field and Sun direction at the current time/position (once per t)."""
        if self.models_t_ns == self.t_ns:
            return self.pos_valid
        self.models_t_ns = self.t_ns
        if not self._position():
            return False
        if self.igrf is not None:
            self.igrf.field_eci(self.pos, self.t_ns, self.B_eci)
        sm = self.mods["sun"]
        if sm is not None:
            sm.sun_eci(self.t_ns, self.s_earth)
            sm.sun_from_sat(self.pos, self.t_ns, self.s_eci)
            self.lit_model = bool(sm.in_sunlight(self.pos, self.s_earth))
        return True

    def _lit(self):
        """Sunlit for the estimator: the diode hysteresis flag, and the
        geometric eclipse model too when configured and available."""
        if not self.in_sun or not self.sun_valid:
            return False
        if self.cfg.use_eclipse_model and self.pos_valid and self.mods["sun"] is not None:
            return self.lit_model
        return True

    # ------------------------------------------------------------------ controllers
    def _bcross(self, omega, B):
        """Thesis Eq. 5.1 as a dipole: m = (k/|B|) (w x b^), so that
        tau = m x B = -k (I - b^ b^T) w; per-axis saturation by scaling."""
        det = self.detumbler
        if det is not None:
            det.command(omega, B, self.dipole)
            return
        bn = _norm3(B)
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
        self.dipole[0] = mx
        self.dipole[1] = my
        self.dipole[2] = mz

    # ------------------------------------------------------------------ modes
    def _enter(self, mode):
        cfg = self.cfg
        if mode == MAG_CAL:
            self._magcal_last_ns = None
        elif mode == DIODE_CAL:
            kind = "diode-cal" if self.simcal_rejected else cfg.diodecal_filter
            self._est_new(kind)                     # 'diode-cal' or 'simultaneous' (thesis 5.2)
            if kind == "simultaneous" and self.magcal is not None:
                self.magcal.reset()                 # samples for the attitude-independent check
                self._magcal_last_ns = None
        elif mode in (FINE_DETUMBLE, MEKF):
            self._est_new("mekf")
        elif mode == POINTING:
            pm = self.mods["pointing"]
            if pm is not None and self.pointer is None:
                self.pointer = self._try(lambda: self._make_pointer(pm), "pointing init")
        elif mode == SAFE:
            self.est = None
            self.est_ready = False
            self.pointer = None
            gc.collect()
        _ = cfg

    def _mode_step(self, dt_s):
        mode = self.mode
        cfg = self.cfg
        ms = self._mode_s()
        if mode == DETUMBLE:
            raw = _norm3(self.gyro) * R2D
            if self.ok_mag:
                dr = self.detumbler_rough
                if dr is not None and dr.mode == "bdot":
                    dr.command(self.gyro, self.mag_body, self.dipole, dt_s)
                elif self.ok_gyro:
                    self._bcross(self.gyro, self.mag_body)
            tau1 = float(cfg.detumble_exit_deg_s)
            slow = (self.ok_gyro and raw < tau1) or (cfg.detumble_law == "bdot" and self.mag_rate_deg_s < tau1)
            if self._held(slow, cfg.detumble_hold_s):
                self.set_mode(self._next_after_detumble(), "|w~| = %.2f deg/s, |db/dt| = %.2f deg/s < tau_1"
                              % (raw, self.mag_rate_deg_s))
            elif ms >= int(cfg.detumble_max_s):
                self.event(_EV_TIMEOUT, "DETUMBLE time cap %d s (|w~| = %.2f deg/s)" % (ms, raw))
                self.set_mode(self._next_after_detumble(), "time cap")
        elif mode == MAG_CAL:
            self._magcal_step()
        elif mode == DIODE_CAL:
            self._estimate(dt_s, True)
            if self.est_kind == "simultaneous":
                self._simcal_sample()
            self._diodecal_exit(ms)
        elif mode == FINE_DETUMBLE:
            self._estimate(dt_s, False)
            if self.ok_gyro and self.ok_mag:
                self._bcross(self.omega_est, self.mag_body)
            if self._held(self.ok_gyro and self.rate_deg_s < float(cfg.fine_exit_deg_s), cfg.fine_hold_s):
                self.set_mode(MEKF, "|w~ - b^| = %.3f deg/s < tau_2" % self.rate_deg_s)
            elif ms >= int(cfg.fine_max_s):
                self.event(_EV_TIMEOUT, "FINE_DETUMBLE time cap %d s (%.3f deg/s)" % (ms, self.rate_deg_s))
                self.set_mode(MEKF, "time cap")
        elif mode == MEKF:
            self._estimate(dt_s, False)
            if (cfg.pointing_enable and self.mods["pointing"] is not None and not self.pointing_failed
                    and ms >= int(cfg.mekf_min_s)
                    and self.est_ready and self.sigma_att_deg < float(cfg.mekf_sigma_att_deg)
                    and self.sigma_bias_deg_s < float(cfg.mekf_sigma_bias_deg_s)):
                self.set_mode(POINTING, "sigma att %.2f deg, bias %.4f deg/s"
                              % (self.sigma_att_deg, self.sigma_bias_deg_s))
        elif mode == POINTING:
            self._estimate(dt_s, False)
            if self.ok_gyro and self.rate_deg_s > float(cfg.pointing_max_rate_deg_s):
                # safety envelope: magnetic pointing can pump energy in; damp first
                self.pointing_aborts += 1
                if self.pointing_aborts >= int(cfg.pointing_max_aborts):
                    self.pointing_failed = True
                self.event(_EV_TIMEOUT, "POINTING rate %.2f deg/s above %.2f (abort %d)"
                           % (self.rate_deg_s, float(cfg.pointing_max_rate_deg_s), self.pointing_aborts))
                self.set_mode(FINE_DETUMBLE, "rate too high for POINTING")
                return
            if self.pointer is not None and self.est_ready:
                if self.sigma_att_deg <= float(cfg.pointing_max_sigma_deg):
                    self._point()
                elif self.ok_gyro and self.ok_mag:
                    # attitude too uncertain to point (eclipse): damp the rate instead
                    self._bcross(self.omega_est, self.mag_body)
                    self.pointing_err_deg = float("nan")
            elif self.pointer is None:
                self.pointing_failed = True
                self.set_mode(MEKF, "no pointing controller")
        elif mode == SAFE:
            if ms >= int(cfg.safe_hold_s):
                self.set_mode(DETUMBLE, "SAFE hold over")

    # -- MAG_CAL ---------------------------------------------------------------------
    def _magcal_step(self):
        cfg = self.cfg
        mc = self.magcal
        if mc is None:
            self.magcal_failed = True
            self.set_mode(self._next_after_detumble(), "no magcal module")
            return
        raw = _norm3(self.gyro) * R2D
        tau1 = float(cfg.detumble_exit_deg_s)
        if self.ok_gyro and raw > 2.0 * tau1 and self.mag_rate_deg_s > tau1:
            self.set_mode(DETUMBLE, "rate %.1f deg/s > 2 tau_1 during MAG_CAL" % raw)
            return
        last = self._magcal_last_ns
        if last is None or self.t_ns - last >= int(cfg.magcal_sample_s) * NS:
            if self.ok_mag and self._models():
                if mc.add_sample(self.mag_raw, self.B_eci):
                    self._magcal_last_ns = self.t_ns
        if mc.n >= self.magcal_target or mc.full():
            res = mc.solve()
            self.magcal_tries += 1
            if res.converged:
                self.magcal_done = True
                self.mag_params = [float(res.params[i]) for i in range(9)]
                self._save_cal()
                b = res.bias
                self.event(_EV_MAG_OK, "magnetometer calibrated: n=%d rms=%.2f uT bias=[%.1f %.1f %.1f] uT"
                           % (res.n_samples, res.residual_rms_uT, b[0], b[1], b[2]))
                self.set_mode(self._next_after_detumble(), "magcal converged")
                return
            self.event(_EV_MAG_FAIL, "magnetometer calibration failed: %s (try %d, n=%d)"
                       % (res.reason, self.magcal_tries, res.n_samples))
            if self.magcal_tries >= int(cfg.magcal_max_tries):
                self.magcal_failed = True
                self.set_mode(self._next_after_detumble(), "magcal gave up, raw magnetometer")
                return
            ext = int(cfg.magcal_extend_samples)
            if ext > 0 and not mc.full():
                self.magcal_target = min(mc.n + ext, mc.n_max)
            else:
                mc.reset()
                self.magcal_target = int(cfg.magcal_samples)

    # -- estimator adapter (adcs.mekf) ---------------------------------------------------------
    def _est_new(self, kind):
        """Enter estimator kind 'diode-cal' or 'mekf'.  One MEKF instance is
        kept across DIODE_CAL -> FINE_DETUMBLE -> MEKF (set_mode keeps the
        attitude/bias covariance); after SAFE it is rebuilt."""
        mm = self.mods["mekf"]
        if mm is None:
            return
        est = self.est
        if est is not None:
            if est.mode != kind:
                est.set_mode(kind, reset="none")
            self.est_kind = kind
            return
        self.est_ready = False
        gc.collect()
        mc = self.mekf_config(kind)
        est = self._try(lambda: mm.MEKF(mc), "mekf init")
        if est is None:
            self.est_kind = None
            return
        self.est = est
        self.est_kind = kind
        self._est_load_calibration()

    def mekf_config(self, kind):
        """MEKF config dict (adcs.mekf keys) of estimator ``kind`` from the flight
        config's sensor noise figures: W from the gyro (one sample held per cycle:
        sigma dt per step, plus the model-error density) and the bias random walk;
        V_mag = magnetometer noise (+) reference-field error, per axis, as a
        fraction of |B|: a position error sigma_r moves a dipole field by
        ~2.3 |B| sigma_r / r per axis (|grad B| ~ 3 |B| / r, averaged over
        direction and latitude), (+) the configured residual; V_diode = noise
        (+) albedo residual.  ((+) = root sum of squares.)"""
        cfg = self.cfg
        r_km = 6378.137 + float(cfg.orbit_alt_km)
        fp = 2.3 * float(cfg.mekf_pos_sigma_km) / r_km
        fr = float(cfg.mekf_mag_ref_frac)
        dn = float(cfg.mekf_diode_noise)
        dr = float(cfg.mekf_diode_resid)
        # the simultaneous filter starts from a TRIAD on the uncalibrated magnetometer
        s0 = cfg.simcal_sigma0_att_deg if kind == "simultaneous" else cfg.mekf_sigma0_att_deg
        return {"mode": kind, "sigma0_att_rad": float(s0) * D2R,
                "q_att_rad_rts": float(cfg.mekf_att_noise_rad_rts),
                "gyro_noise_rad_s": float(cfg.mekf_gyro_noise_rad_s),
                "q_bias_rad_s_rts": float(cfg.mekf_gyro_walk_rad_s_rts),
                "sigma_mag_uT": float(cfg.mekf_mag_noise_uT),
                "sigma_mag_frac": math.sqrt(fp * fp + fr * fr),
                "sigma_diode": math.sqrt(dn * dn + dr * dr),
                "consider_diode_cal": bool(cfg.mekf_diode_cal_consider)}

    def _est_load_calibration(self):
        """Hand the magnetometer calibration and the current diode parameters
        to the MEKF (it corrects the raw magnetometer itself)."""
        est = self.est
        p = self.mag_params
        if p is not None:
            est.set_mag_params((p[0], p[1], p[2]), (p[3], p[4], p[5]), (p[6], p[7], p[8]))
        if self.C_est is not None:
            est.set_diode_params(self.C_est, self.alpha_est, self.eps_est)

    def _estimate(self, dt_s, calibrating):
        est = self.est
        if est is None:
            return
        models = self._models()
        if est.initialized and self.ok_gyro and dt_s > 0.0:
            est.predict(self.gyro, dt_s)
        if not models:
            if est.initialized:
                self._est_export(calibrating)
            return
        lit = 1.0 if self._lit() else 0.0
        alb = None
        if lit > 0.0 and est.initialized and self.albedo is not None:
            alb = self._albedo_now()
        r = est.update(self.mag_raw if self.ok_mag else None, self.sun_raw if self.ok_sun else None,
                       self.B_eci, self.s_eci, lit, alb)
        if r == 2:
            self.event(_EV_INIT, "%s initialised by TRIAD (re-inits %d)" % (est.mode, est.reinits))
        if est.initialized:
            self.est_ready = True
            self._est_export(calibrating)

    def _albedo_now(self):
        """Per-diode albedo (AM0 units) at the current attitude estimate."""
        qm = self.mods["quat"]
        q = self.est.q
        n = self._nadir_N
        rn = _norm3(self.pos)
        for i in range(3):
            n[i] = -self.pos[i] / rn
        qm.rotate_inv(q, n, self._nadir_B)
        qm.rotate_inv(q, self.s_earth, self._sun_B)
        self.albedo.diode_albedo(self.est.normals, self._nadir_B, self._sun_B, rn, self._alb)
        return self._alb

    def _est_export(self, calibrating):
        est = self.est
        q = est.q
        for i in range(4):
            self.q_est[i] = q[i]
        for i in range(3):
            self.bias_est[i] = est.bias_rad_s[i]
        g = est.sigma_groups()
        self.sigma_att_deg = g["att_deg"]
        self.sigma_bias_deg_s = g["bias_deg_s"]
        self.sig_groups = g
        if calibrating and self.C_est is not None:
            for j in range(6):
                self.C_est[j] = est.C[j]
                self.alpha_est[j] = est.alpha[j]
                self.eps_est[j] = est.eps[j]
            # the diode Sun vector uses the parameters being estimated (C and normals together)
            self.normals[:, :] = est.normals

    def _diodecal_exit(self, ms):
        cfg = self.cfg
        if self.est is None:
            if ms >= 10:
                self.set_mode(FINE_DETUMBLE, "no calibrating MEKF")
            return
        done = False
        g = self.sig_groups
        if self.est_ready and g is not None and "C" in g and ms >= int(cfg.diodecal_min_s):
            done = (g["C"] < float(cfg.diodecal_sigma_C)
                    and g["alpha_deg"] < float(cfg.diodecal_sigma_ang_deg)
                    and g["eps_deg"] < float(cfg.diodecal_sigma_ang_deg)
                    and g["att_deg"] < float(cfg.diodecal_sigma_att_deg))
            if done and "s" in g:
                # simultaneous (thesis 5.2): T and beta_B need the field to turn in the body
                # frame over a good part of an orbit, and their sigmas must be small too
                done = (ms >= int(cfg.simcal_min_s)
                        and g["s"] < float(cfg.simcal_sigma_s)
                        and g["zeta_deg"] < float(cfg.simcal_sigma_zeta_deg)
                        and g["bmag_uT"] < float(cfg.simcal_sigma_bmag_uT))
        if done:
            self._finish_diodecal("converged: sigma C %.4f, alpha %.2f deg, eps %.2f deg"
                                  % (g["C"], g["alpha_deg"], g["eps_deg"]))
        elif ms >= int(cfg.diodecal_max_s):
            self.event(_EV_TIMEOUT, "DIODE_CAL time cap %d s" % ms)
            self._finish_diodecal("time cap")

    def _finish_diodecal(self, why):
        ss = self.mods["sunsensor"]
        if ss is not None and self.C_est is not None:
            ss.normals(self.alpha_est, self.eps_est, self.normals)
        self.diodecal_done = self.est_ready
        est = self.est
        if self.diodecal_done and est is not None and est.mode == "simultaneous" and self.magcal is not None:
            # thesis 5.2: the filter calibrated the magnetometer too; adopt it if it passes
            p = [est.mag_s[0], est.mag_s[1], est.mag_s[2], est.mag_zeta[0], est.mag_zeta[1],
                 est.mag_zeta[2], est.mag_bias_uT[0], est.mag_bias_uT[1], est.mag_bias_uT[2]]
            if not self._simcal_check(p):
                return
            self._try(lambda: self._apply_mag_params(p), "adopt simultaneous magcal")
            self.event(_EV_MAG_OK, "magnetometer calibrated by the simultaneous filter (|B| residual %.2f uT)"
                       % self.simcal_rms_uT)
        if self.diodecal_done:
            self._save_cal()
        cm = sum(self.C_est[j] for j in range(6)) / 6.0 if self.C_est is not None else 0.0
        self.event(_EV_DIODE, "diodes calibrated (%s): mean C %.3f, sigma att %.2f deg"
                   % (why, cm, self.sigma_att_deg))
        self.set_mode(FINE_DETUMBLE, "diode calibration %s" % why.split(":")[0])

    def _simcal_sample(self):
        """While the simultaneous filter runs: one raw magnetometer sample (coils are off in
        DIODE_CAL) + the on-board field every magcal_sample_s, for the check at its end."""
        mc = self.magcal
        last = self._magcal_last_ns
        if mc is None or mc.full() or not self.ok_mag:
            return
        if last is None or self.t_ns - last >= int(self.cfg.magcal_sample_s) * NS:
            if self._models() and mc.add_sample(self.mag_raw, self.B_eci):
                self._magcal_last_ns = self.t_ns

    def _simcal_check(self, p):
        """Attitude-independent check of the simultaneous filter's magnetometer calibration.

        The 33-state filter has a weakly observable common rotation (diode normals, T and the
        attitude trade against each other, held only by their priors): from a poor TRIAD
        start it can settle, confident, on a wrong solution.  |T^-1 (B~ - beta)| = |B| does
        not depend on the attitude (Eq. 2.13), so the result's |B| residual on the samples
        taken during DIODE_CAL tells.  Accept if it is below simcal_check_rms_uT and not much
        worse than the batch fit of the same samples (1.5x + 0.3 uT).  Otherwise: adopt the
        batch fit when it converged (else go to MAG_CAL), reset the diode parameters to
        nominal and calibrate the diodes again with the 24-state filter.  -> True = accepted."""
        mc = self.magcal
        cfg = self.cfg
        rms = self._try(lambda: mc.residual_rms_uT(p), "simcal check")
        res = self._try(lambda: mc.solve(apply=False), "simcal batch reference")
        ref = res.residual_rms_uT if (res is not None and res.converged) else None
        self.simcal_rms_uT = rms if rms is not None else -1.0
        self.simcal_ref_rms_uT = ref if ref is not None else -1.0
        ok = rms is not None and rms <= float(cfg.simcal_check_rms_uT)
        if ok and ref is not None:
            ok = rms <= 1.5 * ref + 0.3
        if ok:
            return True
        self.event(_EV_MAG_FAIL, "simultaneous magnetometer calibration rejected: |B| residual %s uT "
                   "(batch fit of the same %d samples: %s uT)"
                   % ("%.2f" % rms if rms is not None else "n/a", mc.n,
                      "%.2f" % ref if ref is not None else "not converged"))
        self.simcal_rejected = True
        self.diodecal_done = False
        if ref is not None:
            self.magcal_done = True
            self.mag_params = [float(res.params[i]) for i in range(9)]
            mc.set_calibration(res.T, res.bias)
            self.event(_EV_MAG_OK, "magnetometer calibrated by the batch fit of the DIODE_CAL samples: "
                       "n=%d rms=%.2f uT" % (res.n_samples, ref))
            self._save_cal()
        if self.C_est is not None:
            ss = self.mods["sunsensor"]
            for j in range(6):
                self.C_est[j] = 1.0
                self.alpha_est[j] = ss.ALPHA_NOMINAL[j]
                self.eps_est[j] = ss.EPS_NOMINAL[j]
            ss.normals(self.alpha_est, self.eps_est, self.normals)
        self.est = None                     # a fresh (24-state) filter, TRIAD from the calibrated field
        self.est_ready = False
        self.est_kind = None
        gc.collect()
        nxt = DIODE_CAL if self.magcal_done else MAG_CAL
        if nxt == self.mode:                # re-enter DIODE_CAL: new filter kind, clock restarts
            self.event(_EV_MODE, "mode DIODE_CAL -> DIODE_CAL (simultaneous calibration rejected)")
            self.mode_t0_ns = self.t_ns
            self._hold_t0 = None
            self.timeline.append((self.t_ns, nxt))
            self._enter(nxt)
        else:
            self.set_mode(nxt, "simultaneous calibration rejected")
        return False

    def _apply_mag_params(self, p):
        """Make [a, b, c, rho, lam, phi, x0, y0, z0] the active magnetometer
        calibration (T of Eq. 3.11, bias in uT)."""
        a, b, c, rho, lam, phi = p[0], p[1], p[2], p[3], p[4], p[5]
        cl = math.cos(lam)
        T = np.array([[a, 0.0, 0.0], [b * math.sin(rho), b * math.cos(rho), 0.0],
                      [c * math.sin(lam), c * math.sin(phi) * cl, c * math.cos(phi) * cl]])  # Eq. 3.11
        self.magcal.set_calibration(T, (p[6], p[7], p[8]))
        self.mag_params = [float(x) for x in p]
        self.magcal_done = True

    # -- calibration store ----------------------------------------------------------
    def _save_cal(self):
        """Write the finished calibrations to cal_path (temp file + rename,
        as config.save).  A read-only drive (development boot) is logged, not
        fatal."""
        path = self.cfg.cal_path
        if not path:
            return
        d = {"version": 1, "t_ns": self.t_ns}
        if self.magcal_done and self.mag_params is not None:
            d["mag_params"] = self.mag_params
        if self.diodecal_done and self.C_est is not None:
            d["diode_C"] = [float(self.C_est[j]) for j in range(6)]
            d["diode_alpha"] = [float(self.alpha_est[j]) for j in range(6)]
            d["diode_eps"] = [float(self.eps_est[j]) for j in range(6)]
        try:
            import json
            import os
            tmp = path + ".tmp"
            with open(tmp, "w") as f:
                f.write(json.dumps(d))
            try:
                os.rename(tmp, path)
            except OSError:
                try:
                    os.remove(path)
                except OSError:
                    pass
                os.rename(tmp, path)
            self.event(_EV_INIT, "calibration saved to %s" % path)
        except Exception as e:  # noqa: BLE001 - read-only drive etc.
            self.event(_EV_FAULT, "calibration not saved (%s): %s" % (path, e))

    def _load_cal(self):
        """Restore calibrations from cal_path (flags set, phases skipped)."""
        path = self.cfg.cal_path
        if not path:
            return
        try:
            import json
            with open(path, "r") as f:
                d = json.load(f)
        except OSError:
            return
        except Exception as e:  # noqa: BLE001 - malformed store: ignore it, recalibrate
            self.event(_EV_CONFIG, "calibration store %s unreadable (%s); recalibrating" % (path, e))
            return
        try:
            p = d.get("mag_params")
            if p is not None and len(p) == 9 and self.magcal is not None:
                self._apply_mag_params(p)
            C = d.get("diode_C")
            if C is not None and self.C_est is not None and len(C) == 6:
                for j in range(6):
                    self.C_est[j] = C[j]
                    self.alpha_est[j] = d["diode_alpha"][j]
                    self.eps_est[j] = d["diode_eps"][j]
                self.mods["sunsensor"].normals(self.alpha_est, self.eps_est, self.normals)
                self.diodecal_done = True
            self.event(_EV_INIT, "calibration restored from %s (mag %s, diodes %s)"
                       % (path, self.magcal_done, self.diodecal_done))
        except Exception as e:  # noqa: BLE001
            self.magcal_done = self.diodecal_done = False
            self.mag_params = None
            self.event(_EV_CONFIG, "calibration store %s invalid (%s); recalibrating" % (path, e))

    # -- POINTING ----------------------------------------------------------------
    def _make_pointer(self, pm):
        cls = getattr(pm, "MagPointing", None)
        if cls is None:
            return None
        cfg = self.cfg
        return cls(cfg.inertia_kg_m2, float(cfg.dipole_max_Am2), omega_n_rad_s=float(cfg.pointing_wn_rad_s))

    def _point(self):
        """Point the configured body axis at the Sun (estimated attitude and the
        on-board Sun model, so it also works in eclipse)."""
        qm = self.mods["quat"]
        qm.rotate_inv(self.q_est, self.s_eci, self._sun_B)
        self.pointer.command_direction(self.omega_est, self.mag_body, self._axis_B, self._sun_B, self.dipole)
        self.pointing_err_deg = self.pointer.error_rad * R2D

    # ------------------------------------------------------------------ telemetry
    def flags(self):
        f = 0
        if self.in_sun:
            f |= 1
        if self.lit_model:
            f |= 2
        if self.magcal_done:
            f |= 4
        if self.diodecal_done:
            f |= 8
        if self.pos_valid:
            f |= 16
        if self.ok_gyro:
            f |= 32
        if self.ok_mag:
            f |= 64
        if self.ok_sun:
            f |= 128
        if self._coils_on:
            f |= 256
        return f

    def _telemetry(self):
        cfg = self.cfg
        n = self.cycle
        be = int(cfg.beacon_every)
        if be > 0 and n % be == 0:
            v = self.beacon.values
            ti = self._ti
            v[ti["t_s"]] = self.t_ns // NS
            v[ti["cycle"]] = n
            v[ti["mode"]] = self.mode
            v[ti["mode_time_s"]] = self._mode_s()
            v[ti["flags"]] = self.flags()
            i = ti["dipole_Am2"]
            for k in range(3):
                v[i + k] = float(self.dipole[k])
            v[ti["rate_deg_s"]] = self.rate_deg_s
            i = ti["q_est"]
            for k in range(4):
                v[i + k] = float(self.q_est[k])
            i = ti["bias_est_rad_s"]
            for k in range(3):
                v[i + k] = float(self.bias_est[k])
            v[ti["sigma_att_deg"]] = self.sigma_att_deg
            v[ti["sigma_bias_deg_s"]] = self.sigma_bias_deg_s
            i = ti["mag_body_uT"]
            for k in range(3):
                v[i + k] = float(self.mag_body[k])
            i = ti["sun_body"]
            for k in range(3):
                v[i + k] = float(self.sun_body[k])
            v[ti["magcal_tries"]] = self.magcal_tries
            v[ti["magcal_samples"]] = self.magcal.n if self.magcal is not None else 0
            i = ti["magcal_bias_uT"]
            for k in range(3):
                v[i + k] = float(self.magcal.bias[k]) if self.magcal is not None else 0.0
            v[ti["diode_C_mean"]] = (sum(self.C_est[j] for j in range(6)) / 6.0) if self.C_est is not None else 0.0
            v[ti["faults"]] = self.faults
            v[ti["mem_errors"]] = self.mem_errors
            v[ti["read_errors"]] = self.read_errors
            v[ti["mem_free"]] = self.mem_free
            v[ti["cycle_ms"]] = self.cycle_ms
            v[ti["slips"]] = self.slips
            v[ti["last_event"]] = self.last_event
            self.last_beacon = self.beacon.pack()
        se = int(cfg.status_every)
        if se > 0 and n % se == 0 and self._print:
            self._print(self.status_line())

    def status_line(self):
        """One line for the USB REPL."""
        return ("[%d] %s t=%ds rate=%.2fdeg/s |B|=%.1fuT sun=%d lit=%d sig_att=%.2fdeg "
                "mag=%d/%d faults=%d mem=%d free=%d" % (
                    (self.t_ns - self.t_boot_ns) // NS, self.mode_name, self._mode_s(), self.rate_deg_s,
                    _norm3(self.mag_body), 1 if self.in_sun else 0, 1 if self.lit_model else 0,
                    self.sigma_att_deg, self.magcal.n if self.magcal is not None else 0, self.magcal_target,
                    self.faults, self.mem_errors, self.mem_free))
