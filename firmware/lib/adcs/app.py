# The ADCS application: state machine and main loop (thesis Fig. 5.1, Sec. 5).
#
#     from adcs.app import ADCS
#     ADCS(board, cfg).run()          # never returns on the device
#
# Modes (numbers in telemetry.MODES)::
#
#     DETUMBLE --|w~| < tau_1--> MAG_CAL --solve ok--> DIODE_CAL --sigmas ok--> FINE_DETUMBLE
#        ^                          | fail: extend/retry (reason logged)            | |w~ - b^| < tau_2
#        |                                                                         v
#      SAFE <--- repeated faults / MemoryError (from any mode)            MEKF --sigmas ok--> POINTING
#
# Fixes against the thesis code (thesis-reference-code.md Sec. 5, 8 #7, #8, #14):
# the fine detumble and the post-calibration MEKF do run; covariance exits use
# per-quantity 1-sigma values in their own units (deg, deg/s, unitless C) from
# the square-root factor (sigma_i = norm of column i of S, P = S^T S), not the
# Frobenius norm of a mixed-unit block; POINTING runs when pointing.py exists.
# Flags decide re-entry after SAFE: calibrations already achieved are kept.
#
# One cycle (period ``cycle_ms``, integer-ns tick arithmetic):
#   1. coils off, wait ``settle_ms`` (the coils leak into the magnetometer);
#   2. read gyro, magnetometer, diodes, position (board.read_*);
#   3. on-board models when the mode needs them: position (board fix, else the
#      on-board propagator), IGRF B_N, Sun direction, cylindrical eclipse;
#   4. mode logic: estimator / controller -> dipole;
#   5. board.set_dipole (held until the next cycle's coils_off);
#   6. telemetry record (beacon every ``beacon_every``), status line, hook;
#   7. gc.collect() (fixed point), mem_free recorded;
#   8. board.wait_until(next tick).
# Module exceptions and MemoryError are caught per stage, counted and logged;
# ``fault_limit`` consecutive faulted cycles (or a MemoryError in the
# estimator) drop to SAFE.  The loop itself never stops.
#
# Files: this one (ADCS: construction, the main loop and one cycle, mode switching, fault and
# MemoryError handling), adcs/app_modes.py (mode entry and the per-mode logic, estimator adapter,
# pointing), adcs/app_cal.py (MAG_CAL, the DIODE_CAL exit, the simultaneous calibration's
# check), adcs/app_sense.py (arrays, flight modules, sensors, on-board
# models) and adcs/app_support.py (mode numbers, event ids, event log, telemetry, calibration
# store); ADCS inherits their methods.  Split so that no single file's compile peak is large on
# the device.
#
# CircuitPython + ulab 6.5.3 only.
import gc
import time

from adcs import config as _config
from adcs.app_modes import _Modes
from adcs.app_support import (  # noqa: F401 - the mode numbers and MODE_NAMES are this module's API
    BOOT, D2R, DETUMBLE, DIODE_CAL, FINE_DETUMBLE, MAG_CAL, MEKF, MODE_NAMES, NS, POINTING, R2D, SAFE,
    _EV_BOOT, _EV_CONFIG, _EV_FAULT, _EV_MEM, _EV_MODE, _EV_SAFE, _finite3)


class ADCS(_Modes):
    # The flight ADCS.  State the twin reads: ``mode`` (int), ``mode_name``,
    # ``q_est`` (4), ``bias_est`` (3, rad/s), ``omega_est`` (3, rad/s),
    # ``mag_body`` (3, calibrated uT), ``sun_body`` (3) + ``sun_valid``,
    # ``B_eci`` (3, uT), ``s_eci`` (3), ``lit_model``, ``in_sun``, ``dipole``,
    # ``magcal`` (MagCal, ``magcal.result``), ``C_est``/``alpha_est``/``eps_est``
    # (6 each), ``sigma_att_deg``, ``sigma_bias_deg_s``, ``sig_groups`` (dict
    # from MEKF.sigma_groups or None), ``est`` (the MEKF), counters ``cycle``, ``faults``, ``mem_errors``, ``read_errors``,
    # ``slips``, ``events`` (list of (t_ns, id, text)), ``timeline`` (list of
    # (t_ns, mode)).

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

        self._init_arrays()
        self._bias_init_reset()
        self._init_modules()
        self._init_telemetry()
        self._load_cal()
        self.mode = BOOT
        self.mode_t0_ns = self.t_ns
        start = cfg.start_mode
        self.set_mode(MODE_NAMES.index(start) if start in MODE_NAMES else DETUMBLE, "boot")

    # ------------------------------------------------------------------ utilities
    @property
    def mode_name(self):
        return MODE_NAMES[self.mode]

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
        # True once cond has been True continuously for hold_s seconds.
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
        # The loop.  Returns only after max_cycles (tests) or when the board
        # raises a BaseException (the twin's end of mission, Ctrl-C).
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
        # One control cycle starting at tick_ns (the numbered steps at the top of this file).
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
        self.est_t0_ns = None
        self.pointer = None
        gc.collect()
        self.event(_EV_MEM, "MemoryError in %s" % where)
        if self.mode != SAFE:
            self._enter_safe("MemoryError in %s" % where)
        return True

    def _enter_safe(self, why):
        self.event(_EV_SAFE, "entering SAFE: %s" % why)
        self.set_mode(SAFE, why)


