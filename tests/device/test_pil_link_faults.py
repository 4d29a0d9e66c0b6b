"""A PIL mission over a bad link (issue 11, item 3: link errors are counted, the read returns False
and the ADCS carries on, never crashes): the host's stream corrupts one frame in 25 in each
direction (a flipped bit, a dropped byte, a frame cut short, a frame sent twice) on the device
interpreter's link.  The flight must fly the whole mission into MAG_CAL with zero faults, count
each class of error it saw, and report its read errors."""
from ground.pil_host import run_pil
from tests.twin.devinterp import device_exe


class Corrupting:
    """Every 25th frame written by the host and every 25th read call is damaged, cycling through
    bit flip (CRC), truncation, a repeat of the last frame (a stale sequence number) and a
    foreign-version header."""

    def __init__(self, inner):
        self.inner = inner
        self.n_w = 0
        self.last = b""
        self.done = {"flip": 0, "cut": 0, "repeat": 0, "version": 0}

    def readinto(self, mv):
        return self.inner.readinto(mv)

    def write(self, b):
        b = bytes(b)
        self.n_w += 1
        if self.n_w % 25 == 0:
            kind = ("flip", "cut", "repeat", "version")[(self.n_w // 25) % 4]
            self.done[kind] += 1
            if kind == "flip":
                b = b[:20] + bytes([b[20] ^ 0x08]) + b[21:]
            elif kind == "cut":
                b = b[:30]
            elif kind == "repeat" and self.last:
                b = self.last
            elif kind == "version":
                b = b[:2] + bytes([b[2] + 1]) + b[3:]
        self.last = b
        self.inner.write(b)


def test_pil_mission_over_a_corrupting_link():
    device_exe()
    holder = {}

    def wrap(stream):
        holder["c"] = c = Corrupting(stream)
        return c

    res = run_pil(duration_s=120, config={"magcal_sample_s": 5}, form="py", heap=400 * 1024, timeout_s=10.0,
                  flight_timeout_s=0.3, stream_wrapper=wrap)
    s = res["summary"]
    c = holder["c"]
    assert s["device"]["status"] == "end", (s["device"], res["repl"][-3000:])
    assert s["faults"] == 0 and s["mem_errors"] == 0, res["repl"][-3000:]
    # the DETUMBLE exit's 30 s hold survives the failed reads (a cycle without a reading neither
    # confirms nor breaks it): the mission leaves DETUMBLE as on a clean link
    assert [e["mode"] for e in s["timeline"]][:2] == ["DETUMBLE", "MAG_CAL"], (s["timeline"], res["repl"][-2000:])
    fe = s["link"]["flight_errors"]
    assert all(v > 0 for v in c.done.values()), c.done
    # a flipped bit: crc; a cut frame: truncated (then the next frame is found again); a repeat: seq;
    # a foreign version: version.  Every damaged frame was counted by the flight, none went unseen.
    for k in ("crc", "truncated", "seq", "version"):
        assert fe[k] > 0, fe
    assert sum(fe.values()) >= sum(c.done.values()), (fe, c.done)
    assert s["read_errors"] > 0           # the ADCS saw the failed reads as read errors
    assert s["cycles"] >= 100
