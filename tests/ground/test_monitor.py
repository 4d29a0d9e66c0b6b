"""ground.monitor: REPL lines and beacon frames into records, on the flight's own output formats;
nothing the port can carry crashes it; a link reconnects after a disconnect."""
import json
import queue
import random
import re
import time

import pytest
from hypothesis import given, settings, strategies as st

from ground import cli, cmd_plot, monitor

TLM = monitor.load_telemetry()
# lines as firmware/lib/adcs/beacon.py status_line and events.py EventLog print them (twin run)
STATUS = "[0] DETUMBLE t=0s rate=11.53deg/s |B|=25.6uT sun=0 lit=1 sig_att=180.00deg mag=0/186 faults=0 mem=0 free=135104"
STATUS_NAN = "[812] MEKF t=5s rate=nandeg/s |B|=31.0uT sun=1 lit=1 sig_att=nandeg mag=186/186 faults=2 mem=1 free=-1"
EVENT = "[30] EVT mode DETUMBLE -> MAG_CAL (|w~| = 12.04 deg/s, |db/dt| = 1.59 deg/s < tau_1)"


def frames(n, start=0):
    p = TLM.BeaconPacker()
    out = []
    for k in range(n):
        p.values[p.index("cycle")] = start + 10 * k
        p.values[p.index("mode")] = 2
        p.values[p.index("mem_free")] = 80000 - k
        p.values[p.index("sigma_att_deg")] = 1.0 / (k + 1)
        out.append(bytes(p.pack()))
    return out


def test_status_and_event_lines():
    r = monitor.parse_line(STATUS)
    assert r["kind"] == "status" and r["mode"] == "DETUMBLE" and r["rate"] == 11.53 and r["free"] == 135104
    assert (r["mag_n"], r["mag_target"], r["sig_att"], r["t_board"]) == (0, 186, 180.0, 0)
    r = monitor.parse_line(STATUS_NAN)
    assert r["kind"] == "status" and r["rate"] != r["rate"] and r["faults"] == 2 and r["free"] == -1
    e = monitor.parse_line(EVENT)
    assert (e["kind"], e["mode_from"], e["mode_to"], e["t_board"]) == ("event", "DETUMBLE", "MAG_CAL", 30)
    assert monitor.parse_line(STATUS[:40])["kind"] == "truncated"
    assert monitor.parse_line("Adafruit CircuitPython 10.2.1 on 2026-11-02; PyCubedv05 with samd51j19")["what"] == "banner"
    assert monitor.parse_line("KeyboardInterrupt: ")["what"] == "traceback"


def test_the_status_format_matches_the_flight_source():
    # the regex follows the format string in firmware/lib/adcs/beacon.py: fill it the way the flight does
    src = open(monitor.REPO + "/firmware/lib/adcs/beacon.py").read()
    fmt = src[src.index('return ("[%d]') + 9:]
    fmt = re.sub(r'"\s*\n\s*"', "", fmt[:fmt.index('" % (')])
    line = fmt % (12, "POINTING", 40, 0.25, 30.5, 1, 0, 0.5, 186, 186, 0, 0, 70000)
    r = monitor.parse_line(line)
    assert r["kind"] == "status" and r["mode"] == "POINTING" and r["sig_att"] == 0.5, line


def test_line_parser_splits_garbage_and_cut_lines():
    lp = monitor.LineParser(max_line=300)
    data = (STATUS + "\r\n").encode() + b"\xff\xfe\x00junk\r\n" + (EVENT + "\r\n").encode() + STATUS[:50].encode()
    recs = []
    for i in range(0, len(data), 7):              # arrives in odd chunks
        recs += lp.feed(data[i:i + 7])
    recs += lp.flush()
    assert [r["kind"] for r in recs] == ["status", "garbage", "event", "truncated"]
    assert lp.feed(b"x" * 700) and lp.feed(b"\n")[0]["kind"] == "text"


def test_frames_are_found_across_chunks_noise_and_cuts():
    fs = frames(5)
    stream = b"\x00\x01noise" + fs[0] + fs[1][:40] + fs[2] + b"AB" + fs[3] + fs[4][:-3]
    sc = monitor.FrameScanner(TLM)
    recs = []
    for i in range(0, len(stream), 13):
        recs += sc.feed(stream[i:i + 13])
    recs += sc.flush()
    beacons = [r["beacon"]["cycle"] for r in recs if r["kind"] == "beacon"]
    assert beacons == [0, 20, 30]
    bad = [r["why"] for r in recs if r["kind"] == "bad_frame"]
    assert any("truncated frame (40 of" in w for w in bad) and any("cut off" in w for w in bad)
    assert recs[-2]["beacon"]["mode_name"] == "MAG_CAL"


def test_other_dictionary_version_is_not_decoded():
    f = bytearray(frames(1)[0])
    f[2] = TLM.DICT_VERSION + 1
    recs = monitor.FrameScanner(TLM).feed(bytes(f) + b"\x00" * 10)
    assert all(r["kind"] == "bad_frame" for r in recs) and "dictionary v%d" % (TLM.DICT_VERSION + 1) in recs[0]["why"]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.binary(max_size=80), max_size=20), st.integers(0, 2 ** 32 - 1))
def test_nothing_on_the_wire_crashes_the_monitor(chunks, seed):
    rnd = random.Random(seed)
    fs = frames(2)
    chunks = list(chunks)
    chunks.insert(rnd.randrange(len(chunks) + 1), fs[0])
    chunks.insert(rnd.randrange(len(chunks) + 1), (STATUS + "\n").encode())
    s = monitor.Session()
    for c in chunks:
        s.handle("repl", "data", c, 0.0)
        s.handle("data", "data", c, 0.0)
    s.handle("repl", "disconnect", "gone", 1.0)
    s.handle("data", "disconnect", "gone", 1.0)
    s.handle("repl", "connect", "/dev/x", 2.0)
    assert s.counts["gap"] == 3 and s.counts["beacon"] >= 0


class FlakyPort:
    """A serial port that delivers ``chunks`` and then fails as an unplugged USB CDC does."""

    def __init__(self, chunks):
        self.chunks = list(chunks)
        self.port = "/dev/ttyFAKE"

    @property
    def in_waiting(self):
        return 0

    def read(self, n):
        import serial
        if not self.chunks:
            raise serial.SerialException("device reports readiness to read but returned no data")
        time.sleep(0.01)
        return self.chunks.pop(0)

    def write(self, b):
        return len(b)

    def flush(self):
        pass

    def close(self):
        pass


def test_link_reconnects_and_the_gap_is_recorded(tmp_path):
    opened = []

    def opener(port):
        opened.append(port)
        if len(opened) == 2:
            raise OSError(2, "No such file or directory")       # still unplugged
        if len(opened) == 1:
            return FlakyPort([(STATUS + "\r\n").encode(), b"[5] DETUMBLE t=5s ra"])
        return FlakyPort([b"Adafruit CircuitPython 10.2.1 on 2026-11-02; x with samd51j19\r\n", (STATUS + "\r\n").encode()])
    q = queue.Queue()
    rec = tmp_path / "run.jsonl"
    s = monitor.Session(str(rec))
    link = monitor.Link("repl", "/dev/ttyFAKE", q, retry=0.05, opener=opener).start()
    monitor.run_links([link], s, until=lambda s: s.counts["status"] >= 2 and len(opened) >= 3, poll=0.02)
    link.stop()
    s.close()
    kinds = [json.loads(x)["kind"] for x in rec.read_text().splitlines()]
    i = kinds.index("gap")
    assert kinds[:i] == ["connect", "status", "truncated"]          # the line cut by the unplug
    assert kinds[i + 1] == "gap" and "board" in kinds[i + 2:] and "status" in kinds[i + 2:]
    gaps = [json.loads(x) for x in rec.read_text().splitlines() if '"gap"' in x]
    assert gaps[0]["what"] == "start" and gaps[1]["what"] == "end" and gaps[1]["gap_s"] > 0


def test_plot_draws_a_record(tmp_path):
    rec = tmp_path / "run.jsonl"
    s = monitor.Session(str(rec))
    t = 100.0
    for k, f in enumerate(frames(6)):
        s.handle("data", "data", f, t + k)
        s.handle("repl", "data", (STATUS.replace("[0]", "[%d]" % k) + "\n").encode(), t + k + 0.5)
    s.handle("repl", "disconnect", "unplugged", t + 7)
    s.handle("repl", "connect", "/dev/x", t + 9)
    s.close()
    series, gaps, _ = cmd_plot.series(monitor.read_record(str(rec))[0])
    assert len(series["free"][0]) == 12 and gaps == [(pytest.approx(7.0), pytest.approx(9.0))]
    assert cli.main(["plot", str(rec), "--out", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").stat().st_size > 10000
    (tmp_path / "empty.jsonl").write_text("not json\n")
    assert cli.main(["plot", str(tmp_path / "empty.jsonl")]) == 2
