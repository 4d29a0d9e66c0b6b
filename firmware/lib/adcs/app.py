# The ADCS application: wires the components and runs the flight loop (thesis Fig. 5.1, Sec. 5).
#
#     from adcs.app import ADCS
#     ADCS(board, cfg).run()          # never returns on the device
#
# Components (firmware/README.md has the map), each owning its state; what crosses between
# them is a record or a return value:
#
#     Sensing      adcs/sensing.py      board -> Measurement record; the coil duty cycle
#     Environment  adcs/environment.py  position, IGRF B_N, Sun, eclipse, albedo (lazy, once per cycle)
#     Estimation   adcs/estimation.py   the MEKF, gyro bias before TRIAD, the exported estimate
#     Calibration  adcs/calibration.py  batch magnetometer calibration, diode parameters, the store
#     Control      adcs/control.py      detumble, damping and pointing laws -> dipole
#     ModeManager  adcs/modes.py        the transition table; SAFE entry and re-entry
#     EventLog, Health, Clock  adcs/events.py;  Beacon  adcs/beacon.py (telemetry, status line)
#     CoilCheck    adcs/coilcheck.py    each coil axis's torque from the gyro response (a dead driver)
#     DiodeCheck   adcs/diodecheck.py   a diode dark where the estimate puts the Sun on its face
#
# One cycle (period ``cycle_ms``, integer-ns tick arithmetic), in one direction:
#   1. sense: coils off, wait ``settle_ms`` (the coils leak into the magnetometer), read every
#      sensor, calibrated field, diode Sun vector (the on-board albedo at the last estimate
#      removed once the filter runs);
#   2. estimate (modes after MAG_CAL), then the mode's GUARD rows;
#   3. calibrate (MAG_CAL sampling and solve; the simultaneous filter's check samples);
#   4. control -> dipole, then the mode's EXIT rows (a transition cycle commands no dipole);
#   5. actuate: board.set_dipole (held until the next cycle's settle);
#   6. telemeter: beacon every ``beacon_every``, status line; then telecommands (adcs/telecommand.py:
#      a non-blocking read, verified frames executed, so the next cycle flies a commanded mode);
#      the board's on_cycle hook;
#   7. gc.collect() (fixed point, every gc_every cycles), mem_free recorded every mem_free_every;
#   8. board.wait_until(next tick).
# Exceptions and MemoryError are caught per stage, counted and logged; ``fault_limit``
# consecutive faulted cycles, or a MemoryError, drop to SAFE.  The loop itself never stops.
#
# CircuitPython + ulab 6.5.3 only.
import gc
import time

from ulab import numpy as np

from adcs import config as _config
from adcs.beacon import Beacon, flags, status_line
from adcs.calibration import Calibration
from adcs.checkpoint import F_BIAS, F_POINTING_FAILED, Checkpoint, Watchdog
from adcs.control import Control
from adcs.environment import Environment
from adcs.estimation import Estimation
from adcs.coilcheck import CoilCheck
from adcs.diodecheck import DiodeCheck
from adcs.events import EV_BOOT, EV_CONFIG, EV_MISSING, EV_SENSOR, Clock, EventLog, Health
from adcs.modes import (  # noqa: F401 - the mode numbers and MODE_NAMES are this module's API too
    BOOT, DETUMBLE, DIODE_CAL, EXIT, FINE_DETUMBLE, FINISH_DIODECAL, GUARD, MAG_CAL, MEKF, MODE_NAMES,
    POINTING, SAFE, ModeManager)
from adcs.sensing import Sensing
from adcs import telecommand as _tc

_MODULES = ("igrf", "sun", "orbit", "magcal", "sunsensor", "triad", "quat", "detumble", "mekf", "pointing",
            "albedo")


def _import(name):
    # Import adcs.<name> -> (module or None, error text or None).
    try:
        return __import__("adcs." + name, None, None, ["x"]), None
    except ImportError as e:
        return None, "module adcs.%s not found (%s)" % (name, e)
    except Exception as e:  # noqa: BLE001 - a broken module must not stop the ADCS
        return None, "module adcs.%s failed to import: %s %s" % (name, type(e).__name__, e)


def _finite3(v):
    for i in range(3):
        x = v[i]
        if x != x or x > 1e30 or x < -1e30:
            return False
    return True


# The ground's view of the ADCS (read only; ADCS.__getattr__): (name, component, attribute).
_VIEW = (
    ("mode", "modes", "mode"),
    ("mode_name", "modes", "mode_name"),
    ("timeline", "modes", "timeline"),
    ("q_est", "est", "q_est"),
    ("bias_est", "est", "bias_est"),
    ("sigma_att_deg", "est", "sigma_att_deg"),
    ("magcal", "cal", "magcal"),
    ("mag_params", "cal", "mag_params"),
    ("C_est", "cal", "C_est"),
    ("alpha_est", "cal", "alpha_est"),
    ("eps_est", "cal", "eps_est"),
    ("events", "log", "events"),
    ("t_boot_ns", "clock", "t_boot_ns"),
    ("faults", "health", "faults"),
    ("mem_errors", "health", "mem_errors"),
    ("read_errors", "sense", "read_errors"),
    ("last_beacon", "beacon", "last"),
    ("tc_accepted", "tc", "accepted"),
    ("tc_rejected", "tc", "rejected"),
    ("tc_seq", "tc", "last_seq"),
)


class ADCS:
    # The flight ADCS.  Components: ``sense`` (its record ``meas``), ``env``, ``est``, ``cal``,
    # ``ctl``, ``modes``, ``log``, ``health``, ``beacon``, ``clock``.  The ground's view (read
    # only): ``mode``, ``mode_name``, ``q_est``, ``bias_est``, ``dipole``, ``sigma_att_deg``,
    # ``mag_params``, ``C_est``/``alpha_est``/``eps_est``, ``magcal``, ``events``, ``timeline``,
    # ``t_boot_ns``, counters ``cycle``, ``faults``, ``mem_errors``, ``read_errors``, ``slips``,
    # ``mem_free``, ``cycle_ms``, ``last_beacon``.

    def __init__(self, board, cfg=None, log=None):
        self.board = board
        if cfg is None:
            cfg = _config.load()
        self.cfg = cfg
        self.clock = clock = Clock(board.time_ns())
        self.log = EventLog(clock, log if log is not None else print)
        self.health = Health(self.log)
        self.cycle = 0
        self.slips = 0
        self.mem_free = 0
        self.cycle_ms = 0
        self.period_ns = int(cfg.cycle_ms) * 1000000
        self.log.event(EV_BOOT, "ADCS start, board %s, config %s" % (getattr(board, "name", "?"), cfg.source))
        for msg in cfg.errors:
            self.log.event(EV_CONFIG, msg)
        self.dipole = np.zeros(3)        # the cycle's command, A m^2 (body)
        self.sense = Sensing(board, cfg)
        self.meas = self.sense.m
        self._sun_clip = 0                # the diodes' saturation mask last logged
        self.coilcheck = CoilCheck(cfg, self.log)
        self.diodecheck = DiodeCheck(self.log)
        mods = {}
        for name in _MODULES:
            m, err = _import(name)
            mods[name] = m
            if err is not None and name != "albedo":
                self.log.event(EV_MISSING, err)
        self.mods = mods
        h = self.health
        self.env = Environment(cfg, mods["igrf"], mods["sun"], mods["orbit"], mods["albedo"], mods["quat"],
                               self.log, h)
        self.cal = Calibration(cfg, mods["magcal"], mods["sunsensor"], self.log, h)
        self.ctl = Control(cfg, mods["detumble"], mods["pointing"], h, mods["triad"], mods["quat"])
        self.env.init_albedo(h)
        self.est = Estimation(cfg, mods["mekf"], self.log, h, self.env.albedo is not None)
        self.beacon = Beacon(cfg, self.log)
        mf = getattr(board, "mem_free", None)
        self._mem_free_every = 1                 # a board's own estimate: cheap, every cycle
        if mf is None:
            mf = getattr(gc, "mem_free", None)
            self._mem_free_every = int(cfg.mem_free_every)
        self._mem_free_fn = mf
        self._gc_every = int(cfg.gc_every)
        if mf is not None:
            gc.collect()
            self.mem_free = mf()
        self._hook = getattr(board, "on_cycle", None)
        self._feed = getattr(board, "feed_watchdog", None)   # optional: a board-level watchdog
        self.cal.load()
        self.ckpt = Checkpoint(cfg, self.log)    # mode, counters, gyro bias across resets
        self.modes = ModeManager(cfg, clock, self.log, self.meas, self.est, self.cal, self.ctl,
                                 mods["mekf"] is not None, mods["pointing"] is not None, self._enter)
        self._boot(self.ckpt.restore())
        self.wdt = Watchdog(cfg.watchdog_s, self.log)    # fed once per cycle by run()
        # telecommands from the board's tc_port (None: none) or the USB data port
        port = getattr(board, "tc_port", _tc.DATA_PORT)
        self.tc = h.call(lambda: _tc.Telecommand(self.log, port, self.modes, self.cal, self.env, self.beacon,
                                                 cfg), "telecommand init")

    def _boot(self, st):
        # Resume from the last state record (adcs/checkpoint.py): the counters carry on, the mode
        # manager says where to fly (ModeManager.resume), the MEKF starts from the stored gyro
        # bias.  Without a record: the configured start mode.
        saved = None
        if st is not None:
            self.health.faults = st.faults
            self.health.mem_errors = st.mem_errors
            self.sense.read_errors = st.read_errors
            self.slips = st.slips
            saved = st.mode
        r = self.modes.resume(saved, st.pointing_aborts if st else 0, st.flags & F_POINTING_FAILED if st else 0,
                              self.ckpt.reason == "WATCHDOG")
        if r is None:
            start = self.cfg.start_mode
            r = (MODE_NAMES.index(start) if start in MODE_NAMES else DETUMBLE, "boot")
        self.modes.set_mode(r[0], r[1])
        if st is not None and st.flags & F_BIAS and _finite3(st.bias):
            self.est.seed_bias(st.bias)

    # ------------------------------------------------------------------ the ground's view
    def __getattr__(self, name):
        # Read-only names the ground reads off the ADCS (_VIEW: name -> component attribute).
        # One lookup instead of a property per name: 20 properties cost ~0.9 KiB of device RAM
        # even frozen; this table is a constant and stays in flash.  Only called for names the
        # instance does not have itself.  An absent component (``tc`` without a key) reads 0.
        for row in _VIEW:
            if row[0] == name:
                c = getattr(self, row[1])
                return 0 if c is None else getattr(c, row[2])
        raise AttributeError(name)

    def flags(self):
        return flags(self.meas, self.env, self.cal, self.sense.coils_on)

    def status_line(self):
        return status_line(self.clock, self.modes, self.meas, self.env, self.est, self.cal, self.health,
                           self.mem_free)

    # ------------------------------------------------------------------ mode entry
    def _enter(self, mode):
        # The entry action of each mode: set up the components it uses.
        if mode == DETUMBLE:
            self.ctl.start_detumble()
        elif mode == MAG_CAL:
            self.cal.start_sampling()
        elif mode == DIODE_CAL:
            kind = "diode-cal" if self.cal.simcal_rejected else self.cfg.diodecal_filter
            self._est_new(kind)                     # 'diode-cal' or 'simultaneous' (thesis 5.2)
            self.est.reset_bias_init()
            if kind == "simultaneous":
                self.cal.start_simcal_sampling()    # samples for the attitude-independent check
        elif mode in (FINE_DETUMBLE, MEKF):
            self._est_new("mekf")
            if mode == FINE_DETUMBLE:
                self.ctl.start_fine()
        elif mode == POINTING:
            self.ctl.start_pointing(self.health)
        elif mode == SAFE:
            self.est.drop()
            self.ctl.stop_pointing()
            gc.collect()

    def _est_new(self, kind):
        cal = self.cal
        self.est.new(kind, cal.mag_params, cal.C_est, cal.alpha_est, cal.eps_est)

    # ------------------------------------------------------------------ main loop
    def run(self, max_cycles=None):
        # The loop.  Returns only after max_cycles (tests) or when the board raises a
        # BaseException (the twin's end of mission, Ctrl-C).
        tick = self.board.time_ns()
        n = 0
        while max_cycles is None or n < max_cycles:
            try:
                self.step(tick)
            except MemoryError:
                # a full heap where a stage has no guard of its own (reading an array item
                # allocates on the device): the cycle ends there, counted, SAFE (the next
                # cycle's settle switches the coils off)
                d = self.dipole
                d[0] = d[1] = d[2] = 0.0
                self._on_memory_error("cycle")
                self.cycle += 1
            n += 1
            tick += self.period_ns
            now = self.board.time_ns()
            if now > tick:
                # overran: count the slip and skip whole periods (no catch-up burst)
                self.slips += 1
                tick += ((now - tick) // self.period_ns + 1) * self.period_ns
            elif tick - now > 2 * self.period_ns:
                # the board clock stepped back (time set by uplink/GPS): resynchronise rather
                # than sleep through the step (the watchdog would reset the board)
                self.slips += 1
                tick = now + self.period_ns
            try:
                self.board.wait_until(tick)
            except Exception as e:  # noqa: BLE001 - keep pacing with a plain sleep
                self.health.fault("wait_until", e)
                time.sleep(self.period_ns / 1e9)
            self.wdt.feed()
            feed = self._feed
            if feed is not None:
                feed()

    def step(self, tick_ns):
        # One control cycle starting at tick_ns (the numbered steps at the top of this file).
        c0 = time.monotonic_ns()
        mode0 = self.modes.mode
        faulted = False
        h = self.health
        dip = self.dipole
        # 1. sense: coils off -> settle -> read
        try:
            self.sense.settle(tick_ns)
        except Exception as e:  # noqa: BLE001
            faulted = h.fault("coils_off/settle", e)
        t = self.board.time_ns()
        dt_s = (t - self.clock.t_ns) / 1e9 if self.cycle > 0 else 0.0
        self.clock.t_ns = t
        try:
            self._sense(t)
        except MemoryError:
            faulted = self._on_memory_error("read")
        except Exception as e:  # noqa: BLE001
            faulted = h.fault("read", e)
        try:
            self.coilcheck.sample(self.meas, dip, dt_s)     # dip: still the last cycle's command
        except Exception as e:  # noqa: BLE001
            faulted = h.fault("coilcheck", e)
        # 2-4. estimate, calibrate, control, with the mode table's checks
        dip[0] = dip[1] = dip[2] = 0.0
        mode_before = self.modes.mode
        try:
            self._mode_step(dt_s)
        except MemoryError:
            faulted = self._on_memory_error("mode %s" % self.mode_name)
            dip[0] = dip[1] = dip[2] = 0.0
        except Exception as e:  # noqa: BLE001
            faulted = h.fault("mode %s" % self.mode_name, e)
            dip[0] = dip[1] = dip[2] = 0.0
        # 5. actuate (not on a transition cycle: the new mode decides from the next one)
        if self.modes.mode != mode_before or not _finite3(dip):
            dip[0] = dip[1] = dip[2] = 0.0
        if dip[0] != 0.0 or dip[1] != 0.0 or dip[2] != 0.0:
            try:
                self.sense.actuate(dip)
            except Exception as e:  # noqa: BLE001
                faulted = h.fault("set_dipole", e)
        # 6. telemetry, status, hook
        try:
            self.beacon.update(self.cycle, self.clock, self.modes, self.meas, self.env, self.est, self.cal, h,
                               self, dip, self.sense.coils_on)
        except Exception as e:  # noqa: BLE001
            faulted = h.fault("telemetry", e)
        self.modes.cycle_done(faulted)
        if self.tc is not None:
            self.tc.poll(self.clock.t_ns)        # never raises
        try:
            self.ckpt.step(self, mode0)          # the state record (adcs/checkpoint.py)
        except Exception as e:  # noqa: BLE001
            h.fault("checkpoint", e)
        self.cycle += 1
        if self._hook is not None:
            self._hook(self)
        # 7. garbage collection at a fixed point of the cycle (every gc_every cycles); the free
        # heap after it every mem_free_every cycles (gc.mem_free() walks the allocation table)
        c = self.cycle
        if c % self._gc_every == 0:
            gc.collect()
        if self._mem_free_fn is not None and c % self._mem_free_every == 0:
            self.mem_free = self._mem_free_fn()
        self.cycle_ms = (time.monotonic_ns() - c0) // 1000000

    def _sense(self, t):
        # Stage 1: the measurement record, then the diode Sun vector with the calibration in use
        # and, once the filter runs, the on-board albedo at its last estimate removed.
        cal = self.cal
        env = self.env
        m = self.sense.read(t, cal.magcal, self.est.bias_est)
        if m.ok_sun and m.sun_clip != self._sun_clip:
            self.log.event(EV_SENSOR, ("diodes saturated (mask 0x%02x): no Sun vector" % m.sun_clip) if m.sun_clip
                           else "diodes out of saturation")
            self._sun_clip = m.sun_clip
        ss = self.mods["sunsensor"]
        if not self.sense.sun_flag(ss is not None, cal.C_est):
            return
        alb = None
        flt = self.est.filter
        if env.albedo is not None and flt is not None and flt.initialized and env.update(m):
            alb = env.albedo_at(flt.q, flt.normals)
        self.sense.sun_vector(ss, cal.C_est, cal.normals, alb)

    def _mode_step(self, dt_s):
        # Stages 2-4 of the current mode.
        modes = self.modes
        mode = modes.mode
        m = self.meas
        est = self.est
        cal = self.cal
        ctl = self.ctl
        dip = self.dipole
        # 2. estimate
        if mode == DIODE_CAL or mode == FINE_DETUMBLE or mode == MEKF or mode == POINTING:
            exported = est.step(dt_s, m, self.env, cal.magcal_done)
            if exported and mode == DIODE_CAL:
                cal.take_diodes(est.filter)
            env = self.env
            if exported and env.pos_valid and env.lit_model and m.ok_sun and not m.sun_clip and cal.normals is not None:
                self.diodecheck.check(m.sun_raw, env.sun_in_body(est.q_est), cal.C_est, cal.normals)
        if self._switch(modes.check(GUARD)):
            return
        # 3. calibrate
        if mode == MAG_CAL:
            cal.magcal_step(m, self.env)
        elif mode == DIODE_CAL and est.kind == "simultaneous":
            cal.simcal_sample(m, self.env)
        # 4. control
        if mode == DETUMBLE:
            ctl.detumble(m, dt_s, dip, self.env)
        elif mode == FINE_DETUMBLE:
            ctl.fine(m, dt_s, dip, self.env)
        elif mode == POINTING and ctl.pointer is not None and est.ready:
            if not (m.ok_gyro and m.ok_mag):
                # no fresh rate or field this cycle: coils off.  On the estimate's held rate the
                # spin law steered open loop (a 300 s gyro outage at 2.9 deg/s in stage 1 spun the
                # craft up to 17 deg/s, past the rate guard)
                pass
            elif est.sigma_att_deg <= float(self.cfg.pointing_max_sigma_deg):
                ctl.point(self.env.sun_in_body(est.q_est), m.omega_est, m.mag_body, dip)
            else:
                # attitude too uncertain to point (eclipse): hold the spin / damp the rate
                ctl.hold(m.omega_est, m.mag_body, dip)
        self._switch(modes.check(EXIT))

    def _switch(self, decision):
        # Carry out a decision of the mode table (None: stay).  -> True if the mode changed.
        if decision is None:
            return False
        nxt, why = decision
        if nxt == FINISH_DIODECAL:
            self._finish_diodecal(why)
        else:
            self.modes.set_mode(nxt, why)
        return True

    def _finish_diodecal(self, why):
        # End of DIODE_CAL: the calibration decides whether the result stands; a rejected
        # simultaneous result means a new (24-state) filter, TRIAD from the calibrated field,
        # in DIODE_CAL again (or MAG_CAL when no magnetometer calibration exists).
        est = self.est
        cal = self.cal
        if cal.finish_diodecal(est.filter, est.ready, est.sigma_att_deg, why, self.clock.t_ns, self.health):
            self.modes.set_mode(FINE_DETUMBLE, "diode calibration %s" % why.split(":")[0])
            return
        est.drop(forget_kind=True)
        gc.collect()
        if cal.magcal_done and self.modes.mode == DIODE_CAL:
            self.modes.reenter("simultaneous calibration rejected")
        else:
            self.modes.set_mode(DIODE_CAL if cal.magcal_done else MAG_CAL, "simultaneous calibration rejected")

    def _on_memory_error(self, where):
        # Free the big consumers first, then count, collect and log (Health.memory), then
        # degrade to SAFE.
        self.est.drop()
        self.ctl.stop_pointing()
        self.health.memory(where)
        if self.modes.mode != SAFE:
            self.modes.enter_safe("MemoryError in %s" % where)
        return True
