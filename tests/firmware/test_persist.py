"""The persistent store (firmware/lib/adcs/persist.py) and the calibration store on top of it
(calstore.py), on CPython: A/B slots, a reset at every byte of a write, corrupt and truncated
copies, the NVM fallback, and a hypothesis fuzz of the loader (any bytes: a record, or None and
a reason, never an exception).  The same checks under the device interpreter:
tests/twin/test_device_persist.py."""
import binascii
import builtins
import os
import struct

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from adcs import calstore, persist

FUZZ_CASES = 3000          # decode fuzz (in memory)
FILE_CASES = 600           # fuzz through slot files on disk


@pytest.fixture
def nvm():
    buf = bytearray(b"\xff" * 8192)
    persist.use_nvm(buf)
    yield buf
    persist.use_nvm(None)


def _name(tmp_path):
    return str(tmp_path / "rec")


def test_round_trip_alternates_slots_and_counts_up(tmp_path, nvm):
    n = _name(tmp_path)
    assert persist.load(n) == (None, "%s: no record" % n)
    for i in range(5):
        assert persist.save(n, b"payload %d" % i, 3) == "drive"
        assert persist.load(n, 3) == (b"payload %d" % i, None)
    a = persist.decode(open(n + ".a", "rb").read())
    b = persist.decode(open(n + ".b", "rb").read())
    assert {a[0], b[0]} == {4, 5} and a[3] is None and b[3] is None     # seq 5 newest, 4 kept
    assert nvm == bytearray(b"\xff" * 8192)                           # NVM untouched: the drive took it


def test_frame_layout_and_crc_are_as_documented():
    rec = persist.encode("/d/x", 7, 42, b"abc")
    assert rec[:2] == b"AR" and rec[2] == persist.FORMAT and rec[3] == 7
    assert struct.unpack_from("<IHB", rec, 4) == (42, 3, 1) and rec[11:12] == b"x" and rec[12:15] == b"abc"
    assert struct.unpack("<I", rec[-4:])[0] == binascii.crc32(rec[:-4])      # IEEE CRC-32 (zlib's)
    assert persist.decode(rec) == (42, 7, b"abc", None)
    assert persist.decode(rec, name="/d/y")[3] == "another record's name"
    assert persist.decode(rec, version=8)[3] == "version 7, not 8"


def test_bitwise_crc_fallback_matches_binascii(monkeypatch):
    for data in (b"", b"123456789", bytes(range(256))):
        monkeypatch.setattr(persist, "crc32", None)
        mine = persist._crc(data)
        monkeypatch.undo()
        assert mine == binascii.crc32(data) & 0xFFFFFFFF
    assert persist._crc(b"123456789") == 0xCBF43926      # the CRC-32 check value


def test_a_reset_at_any_byte_of_a_write_keeps_the_newest_good_copy(tmp_path, nvm):
    # a torn write leaves a prefix of the new copy in the slot it was replacing (FAT truncates
    # on open, then the data comes in): for every cut point the load gives the last good record
    n = _name(tmp_path)
    persist.save(n, b"old one", 1)
    persist.save(n, b"good two", 1)
    target = persist.encode(n, 1, 3, b"new three")
    slot = n + ".a"                                   # seq 1 is in .a, the older: the one replaced
    for cut in range(len(target)):
        with open(slot, "wb") as f:
            f.write(target[:cut])
        data, note = persist.load(n, 1)
        assert data == b"good two", cut
        assert note and "rec.a" in note, cut            # the refused copy is named
    with open(slot, "wb") as f:
        f.write(target)
    assert persist.load(n, 1) == (b"new three", None)


def test_every_bit_flip_is_detected(tmp_path, nvm):
    n = _name(tmp_path)
    persist.save(n, b"older", 1)
    persist.save(n, b"newer", 1)
    good = open(n + ".b", "rb").read()
    for i in range(len(good)):
        for bit in (0, 3, 7):
            bad = bytearray(good)
            bad[i] ^= 1 << bit
            with open(n + ".b", "wb") as f:
                f.write(bad)
            data, note = persist.load(n, 1)
            assert data == b"older" and "rec.b" in note, (i, bit)


def test_both_copies_bad_gives_none_and_reasons(tmp_path, nvm):
    n = _name(tmp_path)
    with open(n + ".a", "wb") as f:
        f.write(b"\x00" * 30)
    with open(n + ".b", "wb") as f:
        f.write(b"AR\x01")
    data, why = persist.load(n)
    assert data is None and "rec.a no record (bad magic)" in why and "rec.b truncated (3 bytes)" in why


def test_save_never_overwrites_the_newest_good_copy(tmp_path, nvm):
    n = _name(tmp_path)
    persist.save(n, b"1", 1)                  # .a seq 1
    with open(n + ".b", "wb") as f:           # .b corrupt
        f.write(b"junk")
    persist.save(n, b"2", 1)                  # must go to .b
    assert persist.decode(open(n + ".a", "rb").read())[2] == b"1"
    assert persist.decode(open(n + ".b", "rb").read())[2] == b"2"
    persist.save(n, b"3", 1)                  # the older is .a now
    assert persist.decode(open(n + ".a", "rb").read())[2] == b"3"


def _refuse_drive_writes(monkeypatch, root, errno=28):
    real = builtins.open

    def fake(path, mode="r", *a, **k):
        if "w" in mode and str(path).startswith(str(root)):
            raise OSError(errno, "No space left on device")
        return real(path, mode, *a, **k)

    monkeypatch.setattr(builtins, "open", fake)


def test_full_or_readonly_drive_falls_back_to_nvm_and_back(tmp_path, nvm, monkeypatch):
    n = _name(tmp_path)
    persist.save(n, b"on drive", 1)
    _refuse_drive_writes(monkeypatch, tmp_path)
    assert persist.save(n, b"in nvm 1", 1) == "nvm"
    assert persist.save(n, b"in nvm 2", 1) == "nvm"
    assert persist.load(n, 1) == (b"in nvm 2", None)
    assert nvm[0] == 0xFF                     # byte 0 is the firmware's boot counter: never written
    other = str(tmp_path / "other")
    assert persist.save(other, b"x", 1) == "nvm"
    assert persist.save(n, b"in nvm 3", 1) == "nvm"     # replaces its own older NVM copy
    assert persist.load(n, 1) == (b"in nvm 3", None) and persist.load(other, 1) == (b"x", None)
    monkeypatch.undo()
    assert persist.save(n, b"drive again", 1) == "drive"   # seq continues past the NVM copies
    assert persist.load(n, 1) == (b"drive again", None)


def test_no_medium_raises_oserror_for_the_caller_to_log(tmp_path, monkeypatch):
    persist.use_nvm(None)
    _refuse_drive_writes(monkeypatch, tmp_path, errno=30)
    with pytest.raises(OSError, match="not saved"):
        persist.save(_name(tmp_path), b"x", 1)
    with pytest.raises(ValueError, match="more than"):
        persist.encode("/n", 1, 1, b"x" * (persist.MAX_PAYLOAD + 1))


def test_a_torn_nvm_page_loses_only_nvm(tmp_path, nvm, monkeypatch):
    # the SAMD51 NVM is one page, all-ones during a write: a brownout there can take every NVM
    # copy (documented); the drive copies are untouched
    n = _name(tmp_path)
    persist.save(n, b"drive copy", 1)
    _refuse_drive_writes(monkeypatch, tmp_path)
    persist.save(n, b"nvm copy", 1)
    nvm[persist.NVM_SLOT + 20:] = b"\xff" * (len(nvm) - persist.NVM_SLOT - 20)
    data, note = persist.load(n, 1)
    assert data == b"drive copy" and "nvm slot 0" in note


# ---------------------------------------------------------------- fuzz: any bytes, no exception
_SET = settings(max_examples=FUZZ_CASES, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
_SET_FILES = settings(_SET, max_examples=FILE_CASES)


def _check(res):
    seq, ver, data, why = res
    if why is None:
        assert isinstance(data, bytes) and 0 <= seq < 2 ** 32 and 0 <= ver < 256
    else:
        assert data is None and seq == -1 and isinstance(why, str) and why


@_SET
@given(st.binary(max_size=1200))
def test_fuzz_decode_random_bytes(buf):
    _check(persist.decode(buf))
    _check(persist.decode(bytearray(buf), name="/adcs_cal", version=1))


@settings(_SET, max_examples=1500)
@given(payload=st.binary(max_size=200), seq=st.integers(0, 2 ** 32 - 1),
       edits=st.lists(st.tuples(st.integers(0, 10 ** 6), st.integers(0, 255)), max_size=4),
       cut=st.integers(0, 400))
def test_fuzz_decode_mutated_records(payload, seq, edits, cut):
    rec = bytearray(persist.encode("/adcs_state", 1, seq, payload))
    for i, b in edits:
        rec[i % len(rec)] = b
    rec = rec[:cut] if cut < len(rec) else rec
    res = persist.decode(bytes(rec), "/adcs_state", 1)
    _check(res)
    if res[3] is None:        # accepted: the bytes are a well-formed record of what it returned
        enc = persist.encode("/adcs_state", res[1], res[0], res[2])
        assert bytes(rec[:len(enc)]) == enc


@_SET_FILES
@given(a=st.binary(max_size=300), b=st.binary(max_size=300))
def test_fuzz_load_and_calstore_from_arbitrary_slot_files(tmp_path, a, b):
    n = str(tmp_path / "fz")
    persist.use_nvm(None)
    for tag, body in (("a", a), ("b", b)):
        with open(n + "." + tag, "wb") as f:
            f.write(body)
    data, note = persist.load(n, 1)
    assert data is None and isinstance(note, str) or isinstance(data, bytes)
    d, note = calstore.load(n)
    assert (d is None and isinstance(note, str)) or isinstance(d, dict)


@_SET_FILES
@given(payload=st.binary(max_size=300) | st.text(max_size=200).map(str.encode))
def test_fuzz_calstore_payloads_with_a_good_crc(tmp_path, payload):
    # a well-framed record whose JSON is anything: a checked dict or None with a reason
    n = str(tmp_path / "cal")
    persist.use_nvm(None)
    with open(n + ".a", "wb") as f:
        f.write(persist.encode(n, calstore.VERSION, 1, payload))
    if os.path.exists(n + ".b"):
        os.remove(n + ".b")
    d, note = calstore.load(n)
    if d is None:
        assert isinstance(note, str) and note
    else:
        for k in ("mag_params", "diode_C", "diode_alpha", "diode_eps"):
            assert d[k] is None or all(isinstance(x, float) for x in d[k])


def test_calstore_round_trip_and_bad_content(tmp_path, nvm):
    n = str(tmp_path / "adcs_cal")
    d = calstore.record(5, [1.0] * 9, [1.0] * 6, [0.1] * 6, [0.2] * 6)
    assert calstore.save(n, d) == "drive"
    got, note = calstore.load(n)
    assert note is None and got["mag_params"] == [1.0] * 9 and got["diode_eps"] == [0.2] * 6
    assert got["magcal_failed"] is False
    calstore.save(n, calstore.record(6, None, None, magcal_failed=True))
    got, _ = calstore.load(n)
    assert got["mag_params"] is None and got["diode_C"] is None and got["magcal_failed"] is True
    for bad in (b"[1, 2]", b'{"mag_params": [1, 2]}', b'{"mag_params": [1e999, 1, 1, 1, 1, 1, 1, 1, 1]}',
                b'{"diode_C": [1, 1, 1, 1, 1, 1]}', b'{"mag_params": ["a", 1, 1, 1, 1, 1, 1, 1, 1]}', b"\xff"):
        persist.save(n, bad, calstore.VERSION)
        got, note = calstore.load(n)
        assert got is None and "bad calibration record" in note, bad


def test_calstore_mirrors_so_a_copy_corrupted_at_rest_loses_no_calibration(tmp_path, nvm):
    # The fault campaign's corrupt_cal: the diode calibration is saved over a record holding only
    # the magnetometer's, then one byte of the newest copy flips at rest.  Mirrored, the other
    # slot holds the same record: the diode calibration is still there (not the older record).
    n = str(tmp_path / "adcs_cal")
    calstore.save(n, calstore.record(1, [1.0] * 9))
    calstore.save(n, calstore.record(2, [1.0] * 9, [0.9] * 6, [0.1] * 6, [0.2] * 6))
    a, b = (open(n + "." + t, "rb").read() for t in "ab")
    assert persist.decode(a)[2] == persist.decode(b)[2]        # both slots: the same payload
    for tag in "ab":
        buf = bytearray(open(n + "." + tag, "rb").read())
        for k in range(len(buf)):
            c = bytearray(buf)
            c[k] ^= 0x10
            with open(n + "." + tag, "wb") as f:
                f.write(c)
            got, note = calstore.load(n)
            assert got is not None and got["diode_C"] == [0.9] * 6 and got["t_ns"] == 2, (tag, k)
            assert note is not None and ("%s.%s" % (n, tag)) in note, note     # the refusal is named
        with open(n + "." + tag, "wb") as f:
            f.write(buf)
    # a cleared calibration cannot come back from the other slot
    calstore.save(n, calstore.record(3, None))
    with open(n + ".a", "r+b") as f:
        f.seek(20)
        x = f.read(1)
        f.seek(20)
        f.write(bytes([x[0] ^ 0xFF]))
    got, _ = calstore.load(n)
    assert got["diode_C"] is None and got["mag_params"] is None


def test_calstore_mirror_copy_failing_alone_is_not_an_error(tmp_path, nvm, monkeypatch):
    n = str(tmp_path / "adcs_cal")
    real = persist.save
    calls = []

    def save(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise OSError("second copy refused")
        return real(*a, **k)
    monkeypatch.setattr(persist, "save", save)
    assert calstore.save(n, calstore.record(1, [1.0] * 9)) == "drive"
    got, _ = calstore.load(n)
    assert got["mag_params"] == [1.0] * 9
