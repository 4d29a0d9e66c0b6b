"""The PIL link's frame codec and board (boards/link/), issue 11 item 3: the CRC-16/CCITT-FALSE
check value, round trips of every message, each corruption class (bad CRC, wrong version, length,
type or sequence number, truncated frame, timeout) rejected and counted without an exception, and
the board's reads returning False after a link error; the same checks (tests/device/link_checks.py)
on CPython (the twin's shim) and on the device interpreter."""
import os
import subprocess

import pytest

from boards.micropython import interp
from tests.twin.devinterp import device_exe

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
EXPECTED = {"crc_check_value", "round_trip_sens", "round_trip_req", "round_trip_tlm", "reject_crc_79",
            "reject_version_79", "reject_length_79", "reject_seq_79", "reject_type_79", "reject_truncated_74",
            "reject_truncated_5", "reject_timeout_0", "resync_after_crc", "board_hello", "board_gyro_bits",
            "board_one_sample_per_wait", "board_crc_read_false", "board_seq_read_false", "board_ok_bits", "board_requests", "board_end",
            "board_no_host"}


def _check_lines(lines):
    passed = {ln[5:].strip() for ln in lines if ln.startswith("PASS ")}
    failed = [ln for ln in lines if ln.startswith("FAIL ")]
    assert not failed, "\n".join(failed)
    assert EXPECTED <= passed, "checks not run: %s" % sorted(EXPECTED - passed)
    assert any(ln.startswith("DONE ") for ln in lines)


def test_crc16_ccitt_false_reference_vectors():
    # CRC-16/CCITT-FALSE (Greg Cook's CRC catalogue: width 16, poly 0x1021, init 0xFFFF, check 0x29B1)
    # against Python's binascii.crc_hqx, an independent implementation of the same polynomial
    import binascii

    from boards.link import link_protocol as P

    assert P.crc16(b"123456789") == 0x29B1
    for data in (b"", b"\x00", b"\xff" * 7, bytes(range(256)), b"PyCubed ADCS"):
        assert P.crc16(data) == binascii.crc_hqx(data, 0xFFFF)


def test_link_checks_cpython(capsys):
    from boards.twin import shimpath

    shimpath.activate()
    import importlib.util

    spec = importlib.util.spec_from_file_location("link_checks", os.path.join(HERE, "link_checks.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main()
    _check_lines(capsys.readouterr().out.splitlines())


def test_link_checks_device_interpreter(tmp_path):
    exe = device_exe()
    d = tmp_path
    interp._mpy(os.path.join(REPO, "boards", "link", "link_protocol.py"), str(d / "link_protocol.mpy"))
    interp._mpy(os.path.join(REPO, "boards", "link", "adcs_board.py"), str(d / "link_board.mpy"))
    env = dict(os.environ, MICROPYPATH=str(d))
    p = subprocess.run([exe, "-X", "heapsize=%d" % (64 * 1024), os.path.join(HERE, "link_checks.py")],
                       capture_output=True, text=True, timeout=120, env=env, cwd=str(d))
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    _check_lines(p.stdout.splitlines())


def test_link_board_files_are_circuitpython_code():
    # the flight-side files go onto a real PyCubed: the flight-code lint (tests/twin/flightlint.py)
    from tests.twin import flightlint as fl

    for rel in ("boards/link/adcs_board.py", "boards/link/link_protocol.py"):
        with open(os.path.join(REPO, rel)) as f:
            errs = fl.lint_source(f.read(), rel, local_modules={"link_protocol", "boards"})
        assert errs == [], errs
