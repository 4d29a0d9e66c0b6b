"""Telecommands (adcs/telecommand.py, issue 15 item 5): authentic frames execute through the
components; forged, replayed, reordered, truncated, oversized, wrong-version, wrong-key frames are
rejected and counted by class, in the receiver, in the telemetry beacon and as events; the
anti-replay counter is saved before a command runs and survives a reset; the parser is fuzzed
(hypothesis) and a seeded corpus gives the same outcome, case by case, on CPython and on the
device interpreter; no flight file can evaluate code."""
import ast
import os
import subprocess

from hypothesis import HealthCheck, given, settings, strategies as st

from adcs import telecommand as T
from adcs import telemetry
from tests.firmware import tc_fakes, tccorpus
from tests.firmware.test_app import ScriptedBoard, make
from tests.twin.devinterp import device_exe
from tests.twin.mpy import FIRMWARE_LIB, REPO

HERE = os.path.dirname(os.path.abspath(__file__))
HYPOTHESIS_CASES = 600


class Port:
    """A non-blocking stream like usb_cdc.data: in_waiting + readinto; bytes arrive in pieces."""

    def __init__(self):
        self.data = bytearray()
        self.reads = 0

    def push(self, b):
        self.data += b

    @property
    def in_waiting(self):
        return len(self.data)

    def readinto(self, mv):
        self.reads += 1
        n = min(len(mv), len(self.data))
        mv[0:n] = self.data[:n]
        del self.data[:n]
        return n


def _app(drive, port=None, key=tccorpus.KEY, **cfg):
    (drive / "adcs_tc.key").write_text("%d %s\n" % (tccorpus.SPI, key.hex()))
    b = ScriptedBoard()
    b.tc_port = port
    return make(b, **cfg)


def _f(op, data, seq, key=tccorpus.KEY, spi=tccorpus.SPI):
    return T.encode(op, data, spi, seq, tccorpus.mac(key))


def _events(a, kind):
    eid = telemetry.event_id(kind)
    return [e[2] for e in a.events if e[1] == eid]


def test_set_mode_executes_and_the_counter_persists_across_a_reset(drive):
    a = _app(drive)
    a.tc.feed(_f(T.SET_MODE, b"\x07", 1))
    assert a.mode_name == "SAFE" and a.tc.accepted == 1 and a.tc.last_seq == 1
    assert "telecommand SET_MODE #1 accepted" in _events(a, "TC_ACCEPTED")
    assert T.load_counter(str(drive / "adcs_tc_seq")) == (1, None)
    # a reset: the new application loads the counter and refuses the same frame
    a2 = _app(drive)
    assert a2.tc.last_seq == 1
    a2.tc.feed(_f(T.SET_MODE, b"\x07", 1))
    assert a2.tc.errors["replay"] == 1 and a2.mode_name == "DETUMBLE"
    a2.tc.feed(_f(T.SET_MODE, b"\x02", 2))
    assert a2.mode_name == "MAG_CAL" and a2.tc.last_seq == 2


def test_rejections_are_counted_by_class_and_reach_the_beacon(drive):
    a = _app(drive, beacon_every=1)
    good = _f(T.SET_MODE, b"\x07", 5)
    forged = bytearray(good)
    forged[T.HEADER] = 0x06                         # SAFE -> POINTING, CRC resealed, MAC kept
    forged = tccorpus._reseal(forged)
    flipped = bytearray(good)
    flipped[14] ^= 0x10                             # line noise: the CRC catches it
    big = bytearray(good)
    big[4:6] = (T.MAX_DATA + 1).to_bytes(2, "little")
    ver = tccorpus._reseal(bytes([0xEB, 0x90, 2]) + good[3:])
    streams = [
        (_f(T.SET_MODE, b"\x07", 5, key=tccorpus.OTHER_KEY), "mac"),
        (forged, "mac"),
        (bytes(flipped), "crc"),
        (_f(T.SET_MODE, b"\x07", 5, spi=9), "spi"),
        (bytes(big), "oversize"),
        (ver, "version"),
        (good[:20], "truncated"),
    ]
    for data, kind in streams:
        before = dict(a.tc.errors)
        a.tc.feed(data)
        diff = {k: a.tc.errors[k] - before[k] for k in T.ERRORS if a.tc.errors[k] != before[k]}
        assert diff == {kind: 1}, (kind, diff)
    assert a.tc.accepted == 0 and a.mode_name == "DETUMBLE" and a.tc.last_seq == 0
    a.tc.feed(good + good)                          # then the real one, and its replay
    assert a.tc.accepted == 1 and a.tc.errors["replay"] == 1 and a.mode_name == "SAFE"
    a.tc.feed(_f(T.SET_MODE, b"\x01", 7) + _f(T.SET_MODE, b"\x02", 6))    # reordered: 6 after 7
    assert a.mode_name == "DETUMBLE" and a.tc.errors["replay"] == 2 and a.tc.last_seq == 7
    assert a.tc.rejected == 9 == sum(a.tc.errors.values())
    rej = _events(a, "TC_REJECTED")
    assert any("(mac)" in e for e in rej) and any("(replay)" in e for e in rej)
    a.run(max_cycles=1)
    d = telemetry.decode_beacon(a.last_beacon)
    assert (d["tc_accepted"], d["tc_rejected"], d["tc_seq"]) == (2, 9, 7)


def test_a_frame_cut_anywhere_and_followed_by_another_is_truncated_and_the_next_one_runs(drive):
    a = _app(drive)
    seq = 1
    cut_frame = _f(T.SET_MODE, b"\x07", 10 ** 6)    # never completes: its number is never used
    for k in range(2, len(cut_frame)):                 # cut anywhere after its sync pair
        before = a.tc.errors["truncated"]
        nxt = _f(T.REQUEST_TLM, b"", seq)
        a.tc.feed(cut_frame[:k] + nxt)
        assert a.tc.errors["truncated"] == before + 1, k
        assert a.tc.accepted == seq and a.tc.last_seq == seq, k
        seq += 1
    assert sum(a.tc.errors.values()) == a.tc.errors["truncated"] == len(cut_frame) - 2


def test_the_port_is_read_without_blocking_and_a_stale_partial_frame_times_out(drive):
    port = Port()
    a = _app(drive, port=port, cycle_ms=100, settle_ms=10)
    fr = _f(T.SET_MODE, b"\x07", 1)
    port.push(fr[:10])
    a.run(max_cycles=1)
    assert a.tc.accepted == 0 and a.tc.rejected == 0          # waiting for the rest
    port.push(fr[10:])
    a.run(max_cycles=1)
    assert a.tc.accepted == 1                                  # executed between cycles
    a.run(max_cycles=1)
    assert a.mode_name == "SAFE"
    port.push(_f(T.SET_MODE, b"\x01", 2)[:15])                 # and never the rest
    a.run(max_cycles=T.TIMEOUT_POLLS + 1)
    assert a.tc.errors["truncated"] == 1 and a.tc.n == 0
    port.push(b"\x00" * 1000)                                  # more than the buffer: read in pieces
    a.run(max_cycles=4)
    assert a.tc.garbage >= 1000 - 2 * T.MAX_FRAME and port.in_waiting == 0
    forged = [_f(T.SET_MODE, b"\x01", 100 + i, key=tccorpus.OTHER_KEY) for i in range(10)]
    port.push(b"".join(forged) + _f(T.SET_MODE, b"\x01", 3))   # a flood: MACS_PER_POLL per cycle
    a.run(max_cycles=1)
    assert a.tc.errors["mac"] == T.MACS_PER_POLL and a.mode_name == "SAFE"
    a.run(max_cycles=3)
    assert a.tc.errors["mac"] == 10 and a.tc.accepted == 2 and a.tc.errors["truncated"] == 1


def test_commands_act_through_the_components(drive):
    from adcs import calstore, persist
    a = _app(drive, beacon_every=10, cal_path="/adcs_cal")
    seq = iter(range(1, 100))
    key = b"beacon_every"
    a.tc.feed(_f(T.SET_CONFIG, bytes([1, len(key)]) + key + b"\x00" + (0).to_bytes(4, "little"), next(seq)))
    assert a.cfg.beacon_every == 0 and '"beacon_every": 0' in (drive / "adcs_config.json").read_text()
    key = b"settle_ms"                                          # breaks settle_ms < cycle_ms: refused
    a.tc.feed(_f(T.SET_CONFIG, bytes([0, len(key)]) + key + b"\x00" + (5000).to_bytes(4, "little"), next(seq)))
    assert a.cfg.settle_ms == 100 and a.tc.errors["arg"] == 1
    a.tc.feed(_f(T.UPLOAD_ORBIT, T.struct.pack("<3f3fq", 6778.0, 0, 0, 0, 7.67, 0, a.clock.t_ns), next(seq)))
    assert a.env.orbit is not None and persist.load(str(drive / "adcs_orbit"), 1)[0] is not None
    mp = [1.01, 0.99, 1.0, 0.01, -0.02, 0.0, 3.0, -2.0, 1.5]
    a.tc.feed(_f(T.UPLOAD_CAL, b"\x01" + T.struct.pack("<9f", *mp), next(seq)))
    assert a.cal.magcal_done and abs(a.cal.mag_params[6] - 3.0) < 1e-6
    assert calstore.load(str(drive / "adcs_cal"))[0]["mag_params"] is not None
    a.tc.feed(_f(T.CLEAR_CAL, b"\x01", next(seq)))
    assert not a.cal.magcal_done and calstore.load(str(drive / "adcs_cal"))[0]["mag_params"] is None
    a.run(max_cycles=1)
    assert a.last_beacon is None
    a.tc.feed(_f(T.REQUEST_TLM, b"", next(seq)))
    a.run(max_cycles=1)
    assert telemetry.decode_beacon(a.last_beacon)["tc_accepted"] == 5
    a.tc.feed(_f(T.SET_MODE, b"\x09", next(seq)) + _f(0x42, b"", next(seq)) + _f(T.SET_MODE, b"", next(seq)))
    assert (a.tc.errors["arg"], a.tc.errors["opcode"], a.tc.errors["length"]) == (2, 1, 1)
    assert a.tc.last_seq == 9                         # authenticated: their numbers are used up


def test_without_a_key_every_frame_is_refused_and_a_bad_key_file_is_reported(drive):
    b = ScriptedBoard()
    b.tc_port = None
    a = make(b)
    a.tc.feed(_f(T.SET_MODE, b"\x07", 1))
    assert a.tc.errors["spi"] == 1 and a.mode_name == "DETUMBLE"
    (drive / "adcs_tc.key").write_bytes(b"1 abc\n\xff\xfe\n70000 " + b"00" * 32 + b"\n2 " + b"11" * 32 + b"\n")
    a = make(b)
    assert sorted(a.tc.keys) == [2] and len(_events(a, "TC_REJECTED")) == 3


def test_a_corrupt_counter_record_is_reported_and_never_crashes(drive):
    from adcs import persist
    p = str(drive / "adcs_tc_seq")
    for body in (b"", b"\xff\x00", b'{"seq": 5, "crc": 1}', b"[" * 3000):
        for tag in "ab":
            with open(p + "." + tag, "wb") as f:
                f.write(body)
        n, why = T.load_counter(p)
        assert n == 0 and why, body
    # a good record of the wrong size is refused too
    import os
    for tag in "ab":
        os.remove(p + "." + tag)
    persist.save(p, b"\x01\x02", T.COUNTER_VERSION)
    assert T.load_counter(p)[0] == 0 and T.load_counter(p)[1]
    T.save_counter(p, 4000000000)
    assert T.load_counter(p) == (4000000000, None)
    # a save torn in the slot it was replacing: the older copy stands (its command never ran)
    T.save_counter(p, 4000000001)
    newest = max("ab", key=lambda t: persist.decode(open(p + "." + t, "rb").read())[0])
    with open(p + "." + newest, "r+b") as f:
        f.truncate(7)
    n, why = T.load_counter(p)
    assert n == 4000000000 and why


_SETTINGS = settings(max_examples=HYPOTHESIS_CASES, deadline=None, derandomize=True,
                     suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
_FRAMES = [_f(T.SET_MODE, bytes([m]), s) for s, m in ((1, 7), (2, 1), (3, 2))]


@_SETTINGS
@given(pieces=st.lists(st.one_of(st.binary(max_size=80), st.sampled_from(_FRAMES)), max_size=8),
       flips=st.lists(st.tuples(st.integers(0, 10 ** 6), st.integers(0, 255)), max_size=3),
       chunk=st.integers(0, 40))
def test_fuzz_the_parser(tmp_path, pieces, flips, chunk):
    """Any byte stream: never raises, counts add up, and a command runs only when its authentic
    frame is in the stream, in increasing sequence order."""
    key_path = str(tmp_path / "k.key")
    if not os.path.exists(key_path):
        with open(key_path, "w") as f:
            f.write(tccorpus.key_file_text())
    data = bytearray(b"".join(pieces))
    for i, v in flips:
        if data:
            data[i % len(data)] = v
    line = tc_fakes.run_case(bytes(data), key_path, str(tmp_path / "s.json"), str(tmp_path / "c.json"), chunk)
    acc = int(line.split()[0])
    present = [fr for fr in _FRAMES if bytes(fr) in bytes(data)]
    assert acc <= len(present)
    last = int(line.split()[3])
    assert last == 0 or any(T.struct.unpack_from("<I", fr, 8)[0] == last for fr in present)


def _corpus_files(tmp_path):
    cdir = tmp_path / "corpus"
    cdir.mkdir()
    names = []
    for name, data in tccorpus.corpus():
        (cdir / name).write_bytes(data)
        names.append(name)
    (tmp_path / "k.key").write_text(tccorpus.key_file_text())
    return cdir, names


def test_seeded_corpus_same_outcome_on_cpython_and_the_device_interpreter(tmp_path):
    """400 streams (tests/firmware/tccorpus.py), each through a fresh receiver, whole and in
    7-byte pieces, on CPython and on the 32-bit MicroPython: zero crashes, identical summaries;
    and every attack class of the corpus was rejected at least once."""
    cdir, names = _corpus_files(tmp_path)
    k, s, c = str(tmp_path / "k.key"), str(tmp_path / "s.json"), str(tmp_path / "c.json")
    cpy = []
    for n in names:
        data = (cdir / n).read_bytes()
        cpy.append("%s %s | %s" % (n, tc_fakes.run_case(data, k, s, c), tc_fakes.run_case(data, k, s, c, 7)))
    probe = r"""
import os
import tc_fakes
K, S, C, D = %r, %r, %r, %r
names = sorted(os.listdir(D))
crashed = 0
for n in names:
    with open(D + "/" + n, "rb") as f:
        data = f.read()
    try:
        print("CASE %%s %%s | %%s" %% (n, tc_fakes.run_case(data, K, S, C), tc_fakes.run_case(data, K, S, C, 7)))
    except Exception as e:
        crashed += 1
        print("CRASH", n, type(e).__name__, e)
print("TOTAL", len(names), crashed)
""" % (k, s + ".dev", c + ".dev", str(cdir))
    r = subprocess.run([device_exe(), "-X", "heapsize=512k", "-c", probe], capture_output=True, text=True,
                       timeout=900, env=dict(os.environ, MICROPYPATH=FIRMWARE_LIB + ":" + HERE))
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.splitlines()
    assert lines[-1] == "TOTAL %d 0" % len(names), "\n".join(x for x in lines if x.startswith("CRASH"))[:3000]
    dev = [x[5:] for x in lines if x.startswith("CASE ")]
    assert dev == cpy
    # the outcome does not depend on how the bytes were cut into pieces
    assert all(line.split(" ", 1)[1].split(" | ")[0] == line.split(" | ")[1] for line in cpy)
    total = {}
    for line in cpy:
        errs = line.split(" | ")[0].split()[3].split(",")
        for kind, v in zip(T.ERRORS, errs):
            total[kind] = total.get(kind, 0) + int(v)
    for kind in ("version", "oversize", "truncated", "crc", "spi", "mac", "replay", "arg"):
        assert total[kind] > 0, kind
    assert sum(int(x.split()[1]) for x in cpy) > 100          # and many commands were accepted


def test_no_flight_file_can_evaluate_code():
    """No eval/exec/compile anywhere the board runs (firmware/, boards/pycubed/, boards/link/):
    telecommands are fixed handlers on fixed layouts."""
    bad = []
    for top in ("firmware", os.path.join("boards", "pycubed"), os.path.join("boards", "link")):
        for dirpath, _dirs, files in os.walk(os.path.join(REPO, top)):
            for fn in files:
                if fn.endswith(".py"):
                    p = os.path.join(dirpath, fn)
                    tree = ast.parse(open(p).read())
                    for node in ast.walk(tree):
                        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                                and node.func.id in ("eval", "exec", "compile")):
                            bad.append("%s:%d %s" % (os.path.relpath(p, REPO), node.lineno, node.func.id))
    assert bad == []


def test_the_frame_crc_is_crc16_ccitt_false():
    """telemetry.crc16 (telecommand FECF, beacon trailer) against binascii.crc_hqx, an independent
    implementation of the polynomial, and the catalogue check value 0x29B1."""
    import binascii

    assert telemetry.crc16(b"123456789") == 0x29B1
    for data in (b"", b"\x00", b"\xff" * 7, bytes(range(256)), b"PyCubed ADCS"):
        assert telemetry.crc16(data) == binascii.crc_hqx(data, 0xFFFF)
