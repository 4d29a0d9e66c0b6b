# The mode manager: the ADCS state machine (thesis Fig. 5.1) as one transition table, and the
# one place that decides modes, SAFE entry and re-entry.
#
#     DETUMBLE --detumbled--> MAG_CAL --solved--> DIODE_CAL --diodes done--> FINE_DETUMBLE
#        ^                      | spun up: back       | simultaneous result rejected:  | rate settled
#        |                      v                     v  DIODE_CAL again / MAG_CAL     v
#      SAFE <--- fault_limit faulted cycles / MemoryError (any mode)    MEKF --ready--> POINTING
#        hold over -> DETUMBLE; calibrations already achieved are kept (NEXT_PHASE skips them),
#        and a SAFE that interrupted MEKF or POINTING resumes in MEKF once detumbled, as a reset
#        there does (ModeManager.resume), instead of damping the pointing spin in FINE_DETUMBLE
#
# Each cycle the application (adcs/app.py) runs the current mode's work in stages and asks
# ``check(stage)`` after the estimator (GUARD rows: a spin-up aborts the phase before it
# calibrates or actuates) and after the controller (EXIT rows).  The first row of the current
# mode and stage whose condition returns a reason switches the mode, with that reason in the
# MODE_CHANGE event.  A condition reads the components' records (never writes them); the time
# caps also log a TIMEOUT event.
#
# Fixes against the thesis code (thesis-reference-code.md Sec. 5, 8 #7, #8, #14): the fine
# detumble and the post-calibration MEKF do run; covariance exits use per-quantity 1-sigma values
# in their own units (deg, deg/s, unitless C) from the square-root factor, not the Frobenius norm
# of a mixed-unit block.
#
# CircuitPython only.
import math

from micropython import const

from adcs.events import EV_MODE, EV_SAFE, EV_TIMEOUT, NS

BOOT = const(0)
DETUMBLE = const(1)
MAG_CAL = const(2)
DIODE_CAL = const(3)
FINE_DETUMBLE = const(4)
MEKF = const(5)
POINTING = const(6)
SAFE = const(7)
MODE_NAMES = ("BOOT", "DETUMBLE", "MAG_CAL", "DIODE_CAL", "FINE_DETUMBLE", "MEKF", "POINTING", "SAFE")

GUARD = const(0)              # checked after the estimator, before calibration and control
EXIT = const(1)               # checked at the end of the cycle's work
NEXT_PHASE = const(-1)        # the first phase after DETUMBLE not yet achieved (ModeManager.next_phase)
FINISH_DIODECAL = const(-2)   # the application ends the diode calibration (it may be rejected)

R2D = 180.0 / math.pi
_FIELD_RATE_NOISE_DEG_S = 1.0   # allowance for magnetometer noise in the 1-cycle field-direction rate
_HOLD_GAP_NS = const(5000000000)  # a hold survives missing readings (cond None) for at most 5 s

# outcomes of Calibration.magcal_step (adcs/calibration.py MAGCAL_*)
_SOLVED = const(1)
_GAVE_UP = const(2)
_MISSING = const(3)


def _raw_rate_deg_s(meas):
    g = meas.gyro
    return math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]) * R2D


# -- conditions: (manager) -> reason text, or None ------------------------------------------
def _detumbled(mm):
    # Bias-tolerant exit: the rate with the gyro bias removed, |g - beta^| (beta^ tracked in
    # DETUMBLE from the field-direction rate, adcs.detumble.BiasTracker: every component of the
    # rate, about B too), below tau_1, and the field-direction rate |db^/dt| (a gyro-free lower
    # bound of the rate perpendicular to B; ~1 deg/s of magnetometer noise at 1 Hz allowed) also,
    # held for detumble_hold_s.  No bias estimate yet (the field has not swept the body enough):
    # not detumbled.  The raw gyro alone is never trusted (its bias can reach tau_1).  Before
    # MAG_CAL the field is uncalibrated, and its scale/non-orthogonality errors (thesis Table 5.2,
    # sigma 0.2) enter beta^ in proportion to the rate: the estimate must be below
    # tau_1 / (1 + detumble_rate_err_frac).
    cfg = mm.cfg
    m = mm.meas
    tau1 = float(cfg.detumble_exit_deg_s)
    w = mm.ctl.det_rate_deg_s
    # A cycle whose gyro or magnetometer read failed says nothing either way (None): it neither
    # counts toward the hold nor breaks it, so occasional read errors cannot pin DETUMBLE.
    slow = None
    if m.ok_gyro and m.ok_mag:
        slow = (0.0 <= w < tau1 / (1.0 + float(cfg.detumble_rate_err_frac))
                and m.mag_rate_deg_s < tau1 + _FIELD_RATE_NOISE_DEG_S)
    if mm.held(slow, cfg.detumble_hold_s):
        return "|w~ - b^| = %.2f deg/s, |db/dt| = %.2f deg/s < tau_1" % (w, m.mag_rate_deg_s)
    return None


def _detumble_time_cap(mm):
    ms = mm.mode_s()
    if ms >= int(mm.cfg.detumble_max_s):
        mm.log.event(EV_TIMEOUT, "DETUMBLE time cap %d s (|w~| = %.2f deg/s)" % (ms, _raw_rate_deg_s(mm.meas)))
        return "time cap"
    return None


def _spun_up(mm):
    # MAG_CAL needs a slow spin: back to DETUMBLE above 2 tau_1 (gyro and field rate agree).
    m = mm.meas
    raw = _raw_rate_deg_s(m)
    tau1 = float(mm.cfg.detumble_exit_deg_s)
    if mm.cal.magcal is not None and m.ok_gyro and raw > 2.0 * tau1 and m.mag_rate_deg_s > tau1:
        return "rate %.1f deg/s > 2 tau_1 during MAG_CAL" % raw
    return None


def _magcal_solved(mm):
    return "magcal converged" if mm.cal.outcome == _SOLVED else None


def _magcal_gave_up(mm):
    return "magcal gave up, raw magnetometer" if mm.cal.outcome == _GAVE_UP else None


def _magcal_missing(mm):
    return "no magcal module" if mm.cal.outcome == _MISSING else None


def _no_calibrating_filter(mm):
    if mm.est.filter is None and mm.mode_s() >= 10:
        return "no calibrating MEKF"
    return None


def _diodes_converged(mm):
    # The filter ran diodecal_min_s since its first TRIAD and every calibration sigma is below
    # its threshold (the simultaneous filter also: simcal_min_s in the mode and the
    # magnetometer sigmas).
    cfg = mm.cfg
    est = mm.est
    g = est.sig_groups
    if est.filter is None or not est.ready or g is None or "C" not in g:
        return None
    run_s = (mm.clock.t_ns - est.t0_ns) // NS if est.t0_ns is not None else -1
    if run_s < int(cfg.diodecal_min_s):
        return None
    done = (g["C"] < float(cfg.diodecal_sigma_C)
            and g["alpha_deg"] < float(cfg.diodecal_sigma_ang_deg)
            and g["eps_deg"] < float(cfg.diodecal_sigma_ang_deg)
            and g["att_deg"] < float(cfg.diodecal_sigma_att_deg))
    if done and "s" in g:
        # simultaneous (thesis 5.2): T and beta_B need the field to turn in the body frame over
        # a good part of an orbit, and their sigmas must be small too
        done = (mm.mode_s() >= int(cfg.simcal_min_s)
                and g["s"] < float(cfg.simcal_sigma_s)
                and g["zeta_deg"] < float(cfg.simcal_sigma_zeta_deg)
                and g["bmag_uT"] < float(cfg.simcal_sigma_bmag_uT))
    if done:
        return "converged: sigma C %.4f, alpha %.2f deg, eps %.2f deg" % (g["C"], g["alpha_deg"], g["eps_deg"])
    return None


def _diodecal_time_cap(mm):
    ms = mm.mode_s()
    if mm.est.filter is not None and ms >= int(mm.cfg.diodecal_max_s):
        mm.log.event(EV_TIMEOUT, "DIODE_CAL time cap %d s" % ms)
        return "time cap"
    return None


def _rate_settled(mm):
    # |w~ - b^| below tau_2, held for fine_hold_s.
    m = mm.meas
    if mm.held(m.rate_deg_s < float(mm.cfg.fine_exit_deg_s) if m.ok_gyro else None, mm.cfg.fine_hold_s):
        return "|w~ - b^| = %.3f deg/s < tau_2" % m.rate_deg_s
    return None


def _fine_time_cap(mm):
    ms = mm.mode_s()
    if ms >= int(mm.cfg.fine_max_s):
        mm.log.event(EV_TIMEOUT, "FINE_DETUMBLE time cap %d s (%.3f deg/s)" % (ms, mm.meas.rate_deg_s))
        return "time cap"
    return None


def _ready_to_point(mm):
    cfg = mm.cfg
    est = mm.est
    if (cfg.pointing_enable and mm.have_pointing and not mm.pointing_failed
            and mm.mode_s() >= int(cfg.mekf_min_s)
            and est.ready and est.sigma_att_deg < float(cfg.mekf_sigma_att_deg)
            and est.sigma_bias_deg_s < float(cfg.mekf_sigma_bias_deg_s)):
        return "sigma att %.2f deg, bias %.4f deg/s" % (est.sigma_att_deg, est.sigma_bias_deg_s)
    return None


def _pointing_too_fast(mm):
    # Safety envelope: magnetic pointing can pump energy in; damp first.  After
    # pointing_max_aborts, pointing is off for the rest of the run.
    cfg = mm.cfg
    m = mm.meas
    if m.ok_gyro and m.rate_deg_s > float(cfg.pointing_max_rate_deg_s):
        mm.pointing_aborts += 1
        if mm.pointing_aborts >= int(cfg.pointing_max_aborts):
            mm.pointing_failed = True
        mm.log.event(EV_TIMEOUT, "POINTING rate %.2f deg/s above %.2f (abort %d)"
                     % (m.rate_deg_s, float(cfg.pointing_max_rate_deg_s), mm.pointing_aborts))
        return "rate too high for POINTING"
    return None


def _no_pointer(mm):
    if mm.ctl.pointer is None:
        mm.pointing_failed = True
        return "no pointing controller"
    return None


def _safe_hold_over(mm):
    return "SAFE hold over" if mm.mode_s() >= int(mm.cfg.safe_hold_s) else None


# The transition table: (mode, stage, condition, next mode), checked in this order.  The
# condition is named (a function of this module, called with the manager): with the mode numbers
# as const() the table is one constant and stays in flash when frozen (a tuple of function
# references would be built in RAM at import).
TABLE = (
    (MAG_CAL, GUARD, "_spun_up", DETUMBLE),
    (POINTING, GUARD, "_pointing_too_fast", FINE_DETUMBLE),
    (DETUMBLE, EXIT, "_detumbled", NEXT_PHASE),
    (DETUMBLE, EXIT, "_detumble_time_cap", NEXT_PHASE),
    (MAG_CAL, EXIT, "_magcal_missing", NEXT_PHASE),
    (MAG_CAL, EXIT, "_magcal_solved", NEXT_PHASE),
    (MAG_CAL, EXIT, "_magcal_gave_up", NEXT_PHASE),
    (DIODE_CAL, EXIT, "_no_calibrating_filter", FINE_DETUMBLE),
    (DIODE_CAL, EXIT, "_diodes_converged", FINISH_DIODECAL),
    (DIODE_CAL, EXIT, "_diodecal_time_cap", FINISH_DIODECAL),
    (FINE_DETUMBLE, EXIT, "_rate_settled", MEKF),
    (FINE_DETUMBLE, EXIT, "_fine_time_cap", MEKF),
    (MEKF, EXIT, "_ready_to_point", POINTING),
    (POINTING, EXIT, "_no_pointer", MEKF),
    (SAFE, EXIT, "_safe_hold_over", DETUMBLE),
)


_CONDITIONS = globals()


class ModeManager:
    # ``mode`` (int), ``mode_t0_ns`` (entry time), ``timeline`` (list of (t_ns, mode)),
    # ``pointing_aborts``, ``pointing_failed``.  ``on_enter(mode)`` is the application's entry
    # action (it sets up the components the new mode uses).
    def __init__(self, cfg, clock, log, meas, est, cal, ctl, have_mekf, have_pointing, on_enter):
        self.cfg = cfg
        self.clock = clock
        self.log = log
        self.meas = meas
        self.est = est
        self.cal = cal
        self.ctl = ctl
        self.have_mekf = have_mekf
        self.have_pointing = have_pointing
        self.on_enter = on_enter
        self.mode = BOOT
        self.mode_t0_ns = clock.t_ns
        self.timeline = []
        self.pointing_aborts = 0
        self.pointing_failed = False
        self.bad_cycles = 0              # consecutive faulted cycles
        self.safe_from = BOOT            # the phase the current SAFE interrupted (BOOT: none)
        self._hold_t0 = None
        self._hold_seen = 0              # clock of the hold's last confirming reading

    @property
    def mode_name(self):
        return MODE_NAMES[self.mode]

    def mode_s(self):
        return (self.clock.t_ns - self.mode_t0_ns) // NS

    def held(self, cond, hold_s):
        # True once cond has been True for hold_s seconds with no False reading between.  cond
        # None (no reading this cycle, e.g. a failed sensor read) keeps a running hold for up to
        # _HOLD_GAP_NS since its last True reading, and never completes it.
        t = self.clock.t_ns
        if cond is None:
            if self._hold_t0 is not None and t - self._hold_seen > _HOLD_GAP_NS:
                self._hold_t0 = None
            return False
        if not cond:
            self._hold_t0 = None
            return False
        if self._hold_t0 is None:
            self._hold_t0 = t
        self._hold_seen = t
        return (t - self._hold_t0) >= int(hold_s) * NS

    def next_phase(self):
        # After DETUMBLE: the first calibration not yet achieved, else FINE_DETUMBLE; MEKF when
        # SAFE interrupted MEKF or POINTING (the resume rule of a reset: the craft was spinning
        # for POINTING on purpose, and FINE_DETUMBLE would take an orbit to damp that spin) and
        # DETUMBLE got the bias-corrected rate below tau_1 (not its time cap).
        cal = self.cal
        if not cal.magcal_done and not cal.magcal_failed and cal.magcal is not None:
            return MAG_CAL
        if not cal.diodecal_done and self.have_mekf:
            return DIODE_CAL
        if (MEKF <= self.safe_from <= POINTING and self.have_mekf
                and 0.0 <= self.ctl.det_rate_deg_s < float(self.cfg.detumble_exit_deg_s)):
            return MEKF
        return FINE_DETUMBLE

    def set_mode(self, new, why):
        old = self.mode
        if new == old:
            return
        self.log.event(EV_MODE, "mode %s -> %s (%s)" % (MODE_NAMES[old], MODE_NAMES[new], why))
        self._switch(new)

    def reenter(self, why):
        # Restart the current mode (its clock and entry action), e.g. DIODE_CAL with a new filter.
        m = MODE_NAMES[self.mode]
        self.log.event(EV_MODE, "mode %s -> %s (%s)" % (m, m, why))
        self._switch(self.mode)

    def _switch(self, new):
        if new != SAFE and new != DETUMBLE:
            self.safe_from = BOOT        # SAFE's way back is over
        self.mode = new
        self.mode_t0_ns = self.clock.t_ns
        self._hold_t0 = None
        self.timeline.append((self.clock.t_ns, new))
        self.on_enter(new)

    def enter_safe(self, why):
        if self.mode != SAFE:
            self.safe_from = self.mode
        self.log.event(EV_SAFE, "entering SAFE: %s" % why)
        self.set_mode(SAFE, why)

    def cycle_done(self, faulted):
        # fault_limit consecutive faulted cycles drop to SAFE.
        if faulted:
            self.bad_cycles += 1
            if self.bad_cycles >= int(self.cfg.fault_limit) and self.mode != SAFE:
                self.enter_safe("%d consecutive faulted cycles" % self.bad_cycles)
        else:
            self.bad_cycles = 0

    def resume(self, saved, aborts, failed, watchdog_reset):
        # At boot after a reset: (mode, reason) to fly from the last state record's mode
        # ``saved`` (None: no record), or None for the configured start mode.  POINTING
        # re-acquires through MEKF (a new filter, TRIAD); a phase whose result is in the store is
        # not repeated, a later phase whose magnetometer calibration is missing goes back to
        # MAG_CAL; a watchdog reset (a hung bus or computation) goes to SAFE, coils off, and
        # SAFE's way back (next_phase) knows the saved phase.
        self.pointing_aborts = aborts
        self.pointing_failed = bool(failed)
        if saved is None or saved <= BOOT or saved > SAFE:
            saved = None
        if watchdog_reset:
            self.safe_from = saved or BOOT
            return SAFE, "watchdog reset"
        if saved is None:
            return None
        if saved == POINTING:
            saved = MEKF
        cal = self.cal
        if (DIODE_CAL <= saved <= MEKF and not cal.magcal_done and not cal.magcal_failed
                and cal.magcal is not None):
            return MAG_CAL, "resumed, no magnetometer calibration in the store"
        if saved == DIODE_CAL and not self.have_mekf:
            saved = FINE_DETUMBLE
        return saved, "resumed after reset"

    def check(self, stage):
        # Evaluate the current mode's rows of ``stage``; -> (next, reason) of the first that
        # fires (next may be NEXT_PHASE resolved, or FINISH_DIODECAL), else None.
        mode = self.mode
        for row in TABLE:
            if row[0] != mode or row[1] != stage:
                continue
            why = _CONDITIONS[row[2]](self)
            if why is not None:
                nxt = row[3]
                if nxt == NEXT_PHASE:
                    nxt = self.next_phase()
                return nxt, why
        return None
