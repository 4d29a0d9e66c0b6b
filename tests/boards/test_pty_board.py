"""The board tools against a CircuitPython board on pseudo-terminals (boards/twin/pty_board.py):
the flight code flies behind a REPL pty and a data pty, with a fake CIRCUITPY drive, on the
CPython twin and on the device interpreter (MicroPython + ulab, the flight code frozen in,
closed-loop over the processor-in-the-loop link: ``pty_board --device frozen``).

adcs monitor decodes the live mission (status lines, events, beacons through the flight's
dictionary), survives a reset mid-stream (the ports vanish and come back: it reconnects and
marks the gap) and line noise (garbage, a cut status line, a cut frame); the REPL keys behave
as CircuitPython's: Ctrl-C -> KeyboardInterrupt + "Press any key", a key -> banner + prompt,
Ctrl-D -> soft reboot and code.py again."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from ground import boardfind, cli, cmd_monitor
from tests.twin.devinterp import device_exe

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
pytestmark = pytest.mark.skipif(not hasattr(os, "openpty") or sys.platform == "win32", reason="needs POSIX ptys")


@pytest.fixture(params=["twin", "device"])
def ptyboard(tmp_path, request):
    root = tmp_path / "board"
    drive = root / "CIRCUITPY"
    shutil.copytree(os.path.join(REPO, "firmware"), drive, ignore=shutil.ignore_patterns("__pycache__"))
    cfg = json.loads((drive / "adcs_config.json").read_text())
    cfg.update(status_every=2, beacon_every=1)          # a line every 2 cycles, a beacon every cycle
    (drive / "adcs_config.json").write_text(json.dumps(cfg))
    if request.param == "device":
        device_exe(frozen=True)                          # built by make device (fails in CI if not)
        interp = ["--device", "frozen"]
    else:
        interp = []
    # the device interpreter flies far faster than the twin: paced, so that the monitor's script
    # (noise, then a reset mid-stream) happens while the mission runs, however loaded the machine
    pace = ["--pace", "0.004"] if request.param == "device" else []
    proc = subprocess.Popen([sys.executable, "-m", "boards.twin.pty_board", "--dir", str(root), "--reset-gap", "0.5"]
                            + interp + ["--", "--duration", "5000"] + pace, cwd=REPO)
    t_end = time.monotonic() + 30
    while not (root / "board.json").exists():
        assert proc.poll() is None and time.monotonic() < t_end, "pty board did not start"
        time.sleep(0.05)
    info = json.loads((root / "board.json").read_text())
    info["kind"] = request.param
    yield info, proc, root
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(15)
    except subprocess.TimeoutExpired:
        proc.kill()


def test_monitor_decodes_a_live_mission_through_reset_and_noise(ptyboard, tmp_path, monkeypatch):
    info, proc, root = ptyboard
    monkeypatch.setenv("ADCS_VOLUME_ROOTS", str(root))
    # the fake drive is found as a board running the frozen image
    b = boardfind.pick_board(need="drive")
    assert (b.as_dict()["firmware"], b.as_dict()["board_id"]) == ("frozen", "pycubed_adcs")
    rec = tmp_path / "live.jsonl"
    args = cli.build_parser().parse_args(["monitor", "--port", info["repl"], "--data-port", info["data"],
                                          "--record", str(rec), "--plain", "--duration", "240"])
    step = {"n": 0, "t_reset": None}

    def script(s):
        c = s.counts
        if step["n"] == 0 and c["status"] >= 3 and c["beacon"] >= 3:
            os.kill(proc.pid, signal.SIGUSR2)             # line noise on both ports
            step["n"] = 1
        elif step["n"] == 1 and c["garbage"] >= 1 and c["bad_frame"] >= 1:
            os.kill(proc.pid, signal.SIGUSR1)             # reset / replug mid-stream
            step["n"] = 2
            step["mark"] = (c["status"], c["beacon"])
        elif step["n"] == 2 and c["gap"] >= 2 and c["status"] >= step["mark"][0] + 3 \
                and c["beacon"] >= step["mark"][1] + 3:
            return True
        return False
    assert cmd_monitor.run(args, until=script) == 0
    assert step["n"] == 2, "the run stopped before the reset was seen through (step %d)" % step["n"]
    recs = [json.loads(x) for x in rec.read_text().splitlines()]
    kinds = [r["kind"] for r in recs]
    # decoded by the flight's dictionary: sequence numbers count up by one within each boot
    beacons = [r["beacon"] for r in recs if r["kind"] == "beacon"]
    assert {b["mode_name"] for b in beacons} <= {"BOOT", "DETUMBLE", "MAG_CAL", "DIODE_CAL"}
    assert all(b["mem_free"] > 0 and len(b["q_est"]) == 4 for b in beacons)
    status = [r for r in recs if r["kind"] == "status"]
    assert status[0]["mode"] == "DETUMBLE" and status[0]["mag_target"] == 186
    events = [r for r in recs if r["kind"] == "event"]
    # the twin's board, or the PIL link board on the device interpreter
    assert events[0]["text"].startswith("ADCS start, board %s" % ("twin" if info["kind"] == "twin" else "link"))
    assert any(e.get("mode_to") == "DETUMBLE" for e in events)
    # the noise, recorded as what it is
    assert "garbage" in kinds and "bad_frame" in kinds and "truncated" in kinds
    # the reset: both ports had a gap that ended in a reconnection, and code.py started again
    ends = [r for r in recs if r["kind"] == "gap" and r["what"] == "end"]
    assert {r["port"] for r in ends} == {"repl", "data"} and all(r["gap_s"] >= 0.4 for r in ends)
    i_gap = kinds.index("gap")
    after = recs[i_gap:]
    # (the supervisor's "code.py output:" comes before the host has reopened the port, as on a board)
    assert any(r["kind"] == "event" and r["text"].startswith("ADCS start") for r in after)
    seqs_after = [r["beacon"]["seq"] for r in after if r["kind"] == "beacon"]
    assert seqs_after[0] <= 3, "the board rebooted: beacon sequence restarts"
    assert any(r["kind"] == "status" and r["t_board"] <= 2 for r in after)
    # and it plots
    assert cli.main(["plot", str(rec), "--out", str(tmp_path / "live.png")]) == 0


def _read_until(ser, marker, timeout=90):
    buf = b""
    t_end = time.monotonic() + timeout
    while marker not in buf:
        assert time.monotonic() < t_end, "no %r in %r" % (marker, buf[-400:])
        buf += ser.read(4096)
    return buf


def test_repl_keys_behave_like_circuitpython(ptyboard):
    import serial
    info, proc, root = ptyboard
    s = serial.Serial(info["repl"], 115200, timeout=0.1)
    _read_until(s, b"EVT mode BOOT -> DETUMBLE")
    s.write(b"\x03")                                          # Ctrl-C
    out = _read_until(s, b"Press any key to enter the REPL. Use CTRL-D to reload.")
    assert b"KeyboardInterrupt" in out and b"Code done running." in out
    s.write(b"\r")
    assert b"Adafruit CircuitPython 10.2.1" in _read_until(s, b">>> ")
    s.write(b"1+1")
    _read_until(s, b"1+1")                                    # echoed
    s.write(b"\x04")                                          # Ctrl-D
    out = _read_until(s, b"EVT ADCS start")
    assert b"soft reboot" in out and b"code.py output:" in out
    s.close()


def test_adcs_repl_is_a_raw_passthrough(ptyboard):
    # adcs repl on a terminal (a pty of ours): what we type reaches the board unchanged, Ctrl-C
    # included, and the board's output comes back; Ctrl-] quits
    info, proc, root = ptyboard
    master, slave = os.openpty()
    p = subprocess.Popen([sys.executable, "-m", "ground.cli", "repl", "--port", info["repl"]], cwd=REPO,
                         stdin=slave, stdout=slave, stderr=slave, start_new_session=True)
    os.close(slave)
    os.set_blocking(master, False)

    def read_until(marker, timeout=90):
        buf = b""
        t_end = time.monotonic() + timeout
        while marker not in buf:
            assert time.monotonic() < t_end and p.poll() is None, "no %r in %r" % (marker, buf[-400:])
            try:
                buf += os.read(master, 4096)
            except (BlockingIOError, OSError):
                time.sleep(0.05)
        return buf
    try:
        read_until(b"EVT mode BOOT -> DETUMBLE")
        os.write(master, b"\x03")
        assert b"KeyboardInterrupt" in read_until(b"Press any key to enter the REPL")
        os.write(master, b"\x1d")                          # Ctrl-]: miniterm's exit key
        assert p.wait(20) == 0
    finally:
        if p.poll() is None:
            p.kill()
        os.close(master)


@pytest.mark.parametrize("ptyboard", ["twin"], indirect=True)   # on the device the data port is the PIL link
def test_adcs_command_over_the_data_pty_is_executed_by_the_flight(ptyboard, tmp_path):
    """A key provisioned to the drive, a soft reboot (the ADCS loads it at start), then `adcs
    command set-mode SAFE --port DATA-PTY`: the flight on the twin board verifies the frame read
    from usb_cdc.data and goes to SAFE; the same frame again is refused as a replay."""
    import serial
    info, proc, root = ptyboard
    key = tmp_path / "ops.key"
    assert cli.main(["command", "keygen", "--key", str(key)]) == 0
    assert cli.main(["command", "provision", "--key", str(key), "--drive", info["drive"]]) == 0
    s = serial.Serial(info["repl"], 115200, timeout=0.1)
    _read_until(s, b"EVT mode BOOT -> DETUMBLE")
    s.write(b"\x03")
    _read_until(s, b"Press any key")
    s.write(b"\x04")                                          # soft reboot: the key is read at start
    _read_until(s, b"telecommand: 1 key(s)")
    frames = tmp_path / "f.bin"
    assert cli.main(["command", "set-mode", "SAFE", "--key", str(key), "--port", info["data"]]) == 0
    out = _read_until(s, b"telecommand SET_MODE #1 accepted")
    assert b"EVT mode DETUMBLE -> SAFE (telecommand)" in out or b"-> SAFE (telecommand)" in out
    # the replay: the counter says #1 is used
    assert cli.main(["command", "set-mode", "SAFE", "--key", str(key), "--out", str(frames), "--seq", "1"]) == 2
    import hashlib
    import hmac
    from boards.twin import shimpath
    shimpath.activate()
    from adcs import telecommand as T
    k = bytes.fromhex(key.read_text().split()[-1])
    replay = T.encode(T.SET_MODE, b"\x07", 1, 1, lambda b: hmac.new(k, b, hashlib.sha256).digest())
    d = serial.Serial(info["data"], 115200, timeout=0.1)
    d.write(replay)
    d.flush()
    _read_until(s, b"telecommand rejected (replay)")
    d.close()
    s.close()
