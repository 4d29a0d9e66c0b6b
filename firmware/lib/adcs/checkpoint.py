# What survives a reset besides the calibrations (adcs/calstore.py), and the watchdog.
#
#     ck = Checkpoint(cfg, log)
#     saved = ck.restore()               # at boot: the last state record (State) or None
#     ck.step(adcs, mode_before)         # once per cycle: saves on a mode change, a counter change
#                                        # (at most every COUNTER_S) and every checkpoint_s
#     wd = Watchdog(cfg.watchdog_s, log); wd.feed()   # once per cycle, from the main loop
#
# The state record (adcs/persist.py record cfg.state_path, version 1, struct _FMT, 52 bytes):
# save time t_ns, mode, flags (bit 0: the gyro bias below is an estimate; bit 1: POINTING given
# up), POINTING aborts, the ADCS boot count, the fault counters (faults, MemoryErrors, read
# errors, overruns), watchdog resets and safe-mode boots seen, the gyro bias (rad/s, float32).
# On boot the application restores the counters and asks the mode manager where to resume
# (ModeManager.resume: POINTING re-acquires through MEKF; a calibration phase whose result is
# in the store is not repeated); the MEKF starts from the stored gyro bias (Estimation.seed_bias).
# A reset by the watchdog (a hung bus, a hung computation) resumes in SAFE instead, coils off.
#
# Reset cause: microcontroller.cpu.reset_reason; a boot after safe mode is told by the record
# safemode.py writes (SAFE_RECORD: "REASON count"), see firmware/safemode.py.
#
# CircuitPython only (no ulab).
import struct

from adcs import persist
from adcs.events import EV_CONFIG, EV_FAULT, EV_INIT, NS

VERSION = 1
_FMT = "<qBBBBIIIIIII3f"
SAFE_RECORD = "adcs_safe"         # written by safemode.py (plain text payload), beside cal_path
COUNTER_S = 60                    # a counter change alone saves at most this often
F_BIAS = 1
F_POINTING_FAILED = 2


class State:
    # The decoded state record (attributes as in the field list above).
    def __init__(self, t):
        (self.t_ns, self.mode, self.flags, self.pointing_aborts, _, self.boots, self.faults, self.mem_errors,
         self.read_errors, self.slips, self.wdt_resets, self.safe_boots, bx, by, bz) = t
        self.bias = (bx, by, bz)


def reset_reason():
    # microcontroller.cpu.reset_reason as its name ("WATCHDOG", "SOFTWARE", ...), or None.
    try:
        import microcontroller
        r = microcontroller.cpu.reset_reason
    except (ImportError, AttributeError):
        return None
    s = str(r)
    i = s.rfind(".")
    return s[i + 1:] if i >= 0 else s


def beside(cal_path, name):
    # Record ``name``: as given when it is a path, else in the folder of the calibration record
    # ("/adcs_cal" -> "/adcs_state"; no record when cal_path is '').
    if not cal_path or not name:
        return ""
    if "/" in name:
        return name
    return cal_path[:cal_path.rfind("/") + 1] + name


def _safe_count(path):
    # (count, reason) of the safe-mode boots safemode.py recorded, or (0, None).
    if not path:
        return 0, None
    data, _ = persist.load(path, 1)
    if data is None:
        return 0, None
    try:
        parts = data.decode().split()
        return int(parts[1]), parts[0]
    except Exception:  # noqa: BLE001 - a loader never raises
        return 0, None


class Checkpoint:
    def __init__(self, cfg, log):
        self.log = log
        self.path = beside(cfg.cal_path, cfg.state_path)
        self.safe_path = beside(cfg.cal_path, SAFE_RECORD)
        self.every_ns = int(cfg.checkpoint_s) * NS
        self.last_ns = None            # last save (cycle time)
        self._sig = None               # the counters at the last save
        self.boots = 1
        self.wdt_resets = 0
        self.safe_boots = 0
        self.reason = reset_reason()
        self.saves = 0
        self.failed = 0
        self.nvm_used = False

    def restore(self):
        # -> State of the last record (and the boot count etc. carried on), or None.  Logs the
        # reset cause, a refused copy, a safe-mode recovery.  Never raises.
        if self.reason is not None:
            self.log.event(EV_INIT, "reset cause %s" % self.reason)
        st = None
        if self.path:
            data, note = persist.load(self.path, VERSION)
            if note is not None and data is None and note.endswith(": no record"):
                note = None                # first boot
            if note is not None:
                self.log.event(EV_CONFIG, "state store: %s" % note)
            if data is not None:
                try:
                    st = State(struct.unpack(_FMT, data))
                except Exception as e:  # noqa: BLE001
                    self.log.event(EV_CONFIG, "state record refused (%s)" % e)
        if st is not None:
            self.boots = st.boots + 1
            self.wdt_resets = st.wdt_resets
            self.safe_boots = st.safe_boots
        if self.reason == "WATCHDOG":
            self.wdt_resets += 1
        n, why = _safe_count(self.safe_path)
        if n > self.safe_boots:
            self.log.event(EV_FAULT, "recovered from safe mode (%s), safe-mode boots %d" % (why, n))
            self.safe_boots = n
        return st

    def step(self, adcs, mode_before):
        # Save when the mode changed, the counters changed (at most every COUNTER_S) or every
        # checkpoint_s.  A failed save is counted and logged once per boot.
        if not self.path:
            return
        t = adcs.clock.t_ns
        sig = adcs.faults + adcs.mem_errors + adcs.read_errors + adcs.slips
        last = self.last_ns
        due = last is None or adcs.mode != mode_before or t - last >= self.every_ns
        if not due and sig != self._sig and t - last >= COUNTER_S * NS:
            due = True
        if due:
            self.save(adcs, t)
            self._sig = sig

    def save(self, adcs, t):
        self.last_ns = t
        flags = F_BIAS if adcs.est.ready else 0
        mm = adcs.modes
        if mm.pointing_failed:
            flags |= F_POINTING_FAILED
        b = adcs.bias_est
        try:
            data = struct.pack(_FMT, t, adcs.mode, flags, min(mm.pointing_aborts, 255), 0, self.boots,
                               adcs.faults, adcs.mem_errors, adcs.read_errors, adcs.slips, self.wdt_resets,
                               self.safe_boots, b[0], b[1], b[2])
            where = persist.save(self.path, data, VERSION)
            self.saves += 1
            if where != "drive" and not self.nvm_used:
                self.nvm_used = True            # logged once per boot
                self.log.event(EV_FAULT, "state store: the drive refused the write, saved in NVM")
        except Exception as e:  # noqa: BLE001 - no writable medium: logged, the ADCS goes on
            self.failed += 1
            if self.failed == 1:
                self.log.event(EV_FAULT, "state not saved (%s): %s" % (self.path, e))


class Watchdog:
    # The SAMD51 watchdog (microcontroller.watchdog, WatchDogMode.RESET: RAISE is not
    # implemented on atmel-samd).  The chip counts a 1.024 kHz clock and rounds the period up
    # to a power of two of its cycles (ceil(log2(timeout * 1024)), at most 16 s), so 8 s is
    # exact and 10 s becomes 16 s.  Not on this port (the desktop twin's board without it, a
    # unix interpreter) or timeout 0: feed() does nothing.
    def __init__(self, timeout_s, log):
        self.wd = None
        if not timeout_s:
            return
        try:
            import microcontroller
            from watchdog import WatchDogMode
        except ImportError:
            return
        try:
            w = microcontroller.watchdog
            w.timeout = float(timeout_s)
            w.mode = WatchDogMode.RESET
            w.feed()
            self.wd = w
            log.event(EV_INIT, "watchdog %d s, RESET mode" % timeout_s)
        except Exception as e:  # noqa: BLE001 - a watchdog that cannot start must not stop the ADCS
            log.event(EV_FAULT, "watchdog not started: %s %s" % (type(e).__name__, e))

    def feed(self):
        if self.wd is not None:
            self.wd.feed()
