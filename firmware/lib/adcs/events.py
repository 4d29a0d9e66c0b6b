# Events and health: the cycle clock every component reads, the event log (a ring of the last
# 64 events, each printed on the REPL) and the fault counters every component reports through
# (F Prime's time, event and health ports, as small as CircuitPython needs).
#
#     clock = Clock(board.time_ns())
#     log = EventLog(clock, print)
#     health = Health(log)
#     log.event(EV_INIT, "text")               # ring of 64 + REPL line "[t] EVT text"
#     obj = health.call(lambda: Thing(), "thing init")   # None (counted, logged) on any exception
#
# Event ids come from the telemetry dictionary (adcs/telemetry.py EVENTS).
#
# CircuitPython + ulab 6.5.3 only.
import gc

from adcs import telemetry as tlm

NS = 1000000000

EV_BOOT = tlm.event_id("BOOT")
EV_CONFIG = tlm.event_id("CONFIG_ERROR")
EV_MODE = tlm.event_id("MODE_CHANGE")
EV_MAG_OK = tlm.event_id("MAGCAL_SOLVED")
EV_MAG_FAIL = tlm.event_id("MAGCAL_FAILED")
EV_FAULT = tlm.event_id("FAULT")
EV_MEM = tlm.event_id("MEMORY_ERROR")
EV_SAFE = tlm.event_id("SAFE")
EV_DIODE = tlm.event_id("DIODECAL_DONE")
EV_TIMEOUT = tlm.event_id("TIMEOUT")
EV_MISSING = tlm.event_id("MODULE_MISSING")
EV_INIT = tlm.event_id("INIT")
EV_SENSOR = tlm.event_id("SENSOR")

MAX_EVENTS = 64


class Clock:
    # The cycle's time (int UTC ns since J2000, boards/README.md), set once per cycle by the
    # application from board.time_ns() after the coil settle; t_boot_ns is the start.
    def __init__(self, t_ns):
        self.t_ns = t_ns
        self.t_boot_ns = t_ns

    def since_boot_s(self):
        return (self.t_ns - self.t_boot_ns) // NS


class EventLog:
    # ``events``: list of (t_ns, id, text), the last MAX_EVENTS; ``n_events`` counts all;
    # ``last_event`` is the newest id (telemetry channel last_event).
    def __init__(self, clock, printer=None):
        self.clock = clock
        self.events = []
        self.n_events = 0
        self.last_event = 0
        self._print = printer

    def event(self, eid, text):
        self.n_events += 1
        self.last_event = eid
        ev = (self.clock.t_ns, eid, text)
        if len(self.events) >= MAX_EVENTS:
            self.events.pop(0)
        self.events.append(ev)
        if self._print:
            self._print("[%d] EVT %s" % (self.clock.since_boot_s(), text))

    def printing(self):
        return bool(self._print)

    def say(self, line):
        # A plain REPL line (the status line), when printing is on.
        if self._print:
            self._print(line)


class Health:
    # Fault counters: ``faults`` (exceptions caught in a component or a cycle stage) and
    # ``mem_errors`` (MemoryError caught).  Components report here; the application decides
    # what a fault means for the mode (adcs/app.py: fault_limit, SAFE).
    def __init__(self, log):
        self.log = log
        self.faults = 0
        self.mem_errors = 0

    def fault(self, where, e):
        # Count and log an exception caught at ``where``; -> True (the cycle is faulted).
        self.faults += 1
        self.log.event(EV_FAULT, "%s: %s %s" % (where, type(e).__name__, e))
        return True

    def memory(self, where):
        self.mem_errors += 1
        gc.collect()
        self.log.event(EV_MEM, "MemoryError in %s" % where)

    def call(self, fn, what):
        # fn() -> its value, or None after counting and logging any exception (never raises).
        try:
            return fn()
        except MemoryError:
            self.memory(what)
        except Exception as e:  # noqa: BLE001 - never let a module stop the ADCS
            self.fault(what, e)
        return None
