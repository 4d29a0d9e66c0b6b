# Recording stand-ins for the components a telecommand acts on (adcs/telecommand.py), and a
# runner that feeds one byte stream to a fresh receiver and summarises the outcome.  Plain
# Python that MicroPython runs too: the seeded corpus (tests/firmware/tccorpus.py) goes through
# run_case() on CPython and on the device interpreter, and the two summaries must be equal.
import os

from adcs import config
from adcs import telecommand as T


class Log:
    def __init__(self):
        self.events = []

    def event(self, eid, text):
        self.events.append((eid, text))


class Target:
    # modes, calibration, environment and beacon in one recorder (their telecommand methods)
    def __init__(self):
        self.calls = []

    def set_mode(self, m, why):
        self.calls.append("mode%d" % m)

    def enter_safe(self, why):
        self.calls.append("mode7")

    def upload(self, mag, diodes, t_ns):
        self.calls.append("cal%d%d" % (mag is not None, diodes is not None))

    def clear(self, mag, diodes, t_ns):
        self.calls.append("clear%d%d" % (mag, diodes))

    def set_orbit(self, r, v, t_ns):
        self.calls.append("orbit")

    def request(self):
        self.calls.append("tlm")


def _rm(p):
    try:
        os.remove(p)
    except OSError:
        pass


def run_case(data, key_path, seq_path, cfg_path, chunk=0, engine="pure"):
    # Feed ``data`` (in ``chunk``-byte pieces, 0: at once) to a fresh receiver -> a summary line:
    # accepted, rejected, the error counts in ERRORS order, last sequence number, calls, config
    for suffix in ("", ".a", ".b"):      # the counter record's two slots (adcs/persist.py)
        _rm(seq_path + suffix)
    log = Log()
    tgt = Target()
    cfg = config.Config()
    cfg.source = cfg_path
    tc = T.Telecommand(log, None, tgt, tgt, tgt, tgt, cfg, key_path=key_path, seq_path=seq_path, engine=engine)
    if chunk <= 0:
        tc.feed(data)
    else:
        i = 0
        while i < len(data):
            tc.feed(data[i:i + chunk], 0, False)
            i += chunk
        tc.feed(b"", 0, True)
    errs = ",".join("%d" % tc.errors[k] for k in T.ERRORS)
    assert tc.rejected == sum(tc.errors[k] for k in T.ERRORS)
    return "%d %d %s %d %s be=%d" % (tc.accepted, tc.rejected, errs, tc.last_seq, "/".join(tgt.calls) or "-",
                                    cfg.beacon_every)
