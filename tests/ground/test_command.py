"""`adcs command` (ground/cmd_command.py): keys are generated and provisioned, never in the repo;
a signed set-mode written to a pty is executed by the flight application flying the twin against
the truth simulator (end to end), its replay is refused; frames written to a file are accepted by
the flight's receiver; the ground counter moves before a frame leaves; bad input exits 2 and
writes nothing."""
import fcntl
import json
import os
import shutil
import struct
import subprocess
import termios
import tty

from ground import cli

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


class FdPort:
    """The flight's view of the pty's board end: usb_cdc.data's in_waiting + readinto."""

    def __init__(self, fd):
        self.fd = fd

    @property
    def in_waiting(self):
        buf = fcntl.ioctl(self.fd, termios.FIONREAD, b"\0\0\0\0")
        return struct.unpack("i", buf)[0]

    def readinto(self, mv):
        b = os.read(self.fd, len(mv))
        mv[0:len(b)] = b
        return len(b)


def _adcs(*args):
    return cli.main(list(args))


def test_keygen_provision_and_the_repo_ships_no_key(tmp_path, capsys):
    key = tmp_path / "ops.key"
    assert _adcs("command", "keygen", "--key", str(key), "--spi", "5") == 0
    assert os.stat(key).st_mode & 0o077 == 0
    spi, hx = [ln for ln in key.read_text().splitlines() if not ln.startswith("#")][0].split()
    assert spi == "5" and len(bytes.fromhex(hx)) == 32
    assert json.loads((tmp_path / "ops.key.tcseq").read_text()) == {"spi": 5, "seq": 0}
    assert _adcs("command", "keygen", "--key", str(key)) == 2            # exists: refused
    drive = tmp_path / "somewhere"
    drive.mkdir()
    assert _adcs("command", "provision", "--key", str(key), "--drive", str(drive)) == 2   # not a drive
    (drive / "boot_out.txt").write_text("Adafruit CircuitPython 10.2.1\nBoard ID:pycubed_adcs\n")
    assert _adcs("command", "provision", "--key", str(key), "--drive", str(drive)) == 0
    assert (drive / "adcs_tc.key").read_text() == key.read_text()
    tracked = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True).stdout.split()
    assert not [p for p in tracked if p.endswith(".key") or "adcs_tc" in os.path.basename(p)]
    assert "*.key" in open(os.path.join(REPO, ".gitignore")).read().split()


def test_bad_input_exits_2_and_sends_nothing(tmp_path, capsys):
    key = tmp_path / "k.key"
    _adcs("command", "keygen", "--key", str(key))
    out = tmp_path / "f.bin"
    for args in (["set-mode", "FLYING"], ["set-mode", "0"], ["set-config", "beacon_evry=3"],
                 ["set-config", "cycle_ms=1"], ["upload-orbit", "--r-km", "1,2", "--v-km-s", "0,7,0", "--t-ns", "0"],
                 ["upload-orbit", "--r-km", "100,0,0", "--v-km-s", "0,7,0", "--t-ns", "0"],
                 ["upload-cal", str(tmp_path / "nope.json")], ["request-tlm", "--seq", "0"]):
        assert _adcs("command", *args, "--key", str(key), "--out", str(out)) == 2, args
    assert not out.exists() and json.loads((tmp_path / "k.key.tcseq").read_text())["seq"] == 0
    err = capsys.readouterr().err
    assert "did you mean beacon_every" in err and "allowed DETUMBLE" in err
    assert _adcs("command", "request-tlm", "--key", str(tmp_path / "missing.key"), "--out", str(out)) == 2


def test_frames_in_a_file_are_accepted_by_the_flight_receiver(tmp_path):
    from boards.twin import shimpath
    shimpath.activate()
    from tests.firmware import tc_fakes

    key = tmp_path / "k.key"
    _adcs("command", "keygen", "--key", str(key))
    out = tmp_path / "frames.bin"
    cal = tmp_path / "cal.json"
    cal.write_text(json.dumps({"version": 1, "t_ns": 0, "mag_params": [1, 1, 1, 0, 0, 0, 1, 2, 3],
                               "diode_C": [1] * 6, "diode_alpha": [0.1] * 6, "diode_eps": [0.2] * 6}))
    cmds = [["set-mode", "MEKF"], ["set-config", "beacon_every=3"], ["clear-cal", "all"], ["request-tlm"],
            ["upload-orbit", "--r-km", "6778,0,0", "--v-km-s", "0,7.67,0", "--t-ns", "820497600000000000"],
            ["upload-cal", str(cal)], ["set-mode", "SAFE", "--seq", "100"]]
    for c in cmds:
        assert _adcs("command", *c, "--key", str(key), "--out", str(out)) == 0, c
    line = tc_fakes.run_case(out.read_bytes(), str(key), str(tmp_path / "s.json"), str(tmp_path / "c.json"))
    assert line.split()[:2] == ["7", "0"] and line.split()[3] == "100"
    assert line.split()[4] == "mode5/clear11/tlm/orbit/cal11/mode7" and line.endswith("be=3")
    assert json.loads((tmp_path / "k.key.tcseq").read_text())["seq"] == 100


def test_end_to_end_set_mode_over_a_pty_flown_on_the_twin(tmp_path):
    """`adcs command set-mode SAFE --port PTY` signs a frame; the flight application, flying the
    twin against the truth simulator with the pty as its data port, executes it between cycles
    (SAFE, the event, the beacon counters) and refuses the same frame sent again."""
    from boards.twin import mission, shimpath
    from adcs import telemetry

    drive = tmp_path / "CIRCUITPY"
    drive.mkdir()
    (drive / "boot_out.txt").write_text("Adafruit CircuitPython 10.2.1\nBoard ID:pycubed_adcs\n")
    key = tmp_path / "ops.key"
    assert _adcs("command", "keygen", "--key", str(key)) == 0
    assert _adcs("command", "provision", "--key", str(key), "--drive", str(drive)) == 0
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    pts = os.ttyname(slave)
    out = tmp_path / "frame.bin"
    assert _adcs("command", "set-mode", "SAFE", "--key", str(key), "--port", pts) == 0
    assert _adcs("command", "set-mode", "SAFE", "--key", str(key), "--out", str(out)) == 0   # #2, kept back
    replay = out.read_bytes()
    sent = {}

    def wrap(board, cfg):
        board.tc_port = FdPort(master)
        real = board.on_cycle

        def on_cycle(adcs):
            if adcs.cycle == 5:
                os.write(slave, replay)            # #2 now, then again: the second is a replay
                os.write(slave, replay)
                sent["at"] = adcs.cycle
            if real is not None:
                real(adcs)
        board.__dict__["_tc_hook"] = on_cycle
        return board

    def provisioned(mission_drive, sim):       # the mission's own drive gets the provisioned key
        shutil.copyfile(str(drive / "adcs_tc.key"), os.path.join(mission_drive, "adcs_tc.key"))

    res = mission.run_mission(duration_s=12, config={"status_every": 0, "beacon_every": 1},
                              out_dir=str(tmp_path / "m"), drive_init=provisioned,
                              board_wrapper=wrap_with_hook(wrap))
    a = res["adcs"]
    os.close(master)
    os.close(slave)
    assert a.mode_name == "SAFE" and a.tc.accepted == 2 and a.tc.errors["replay"] == 1
    accepted = [e for e in a.events if e[1] == telemetry.event_id("TC_ACCEPTED")]
    assert [e[2] for e in accepted] == ["telecommand SET_MODE #1 accepted", "telecommand SET_MODE #2 accepted"]
    assert [m for _, m in a.timeline][:2] == [1, 7]           # DETUMBLE, then SAFE by command
    d = telemetry.decode_beacon(a.last_beacon)
    assert (d["tc_accepted"], d["tc_rejected"], d["tc_seq"]) == (2, 1, 2)
    from adcs import telecommand
    assert telecommand.load_counter(str(tmp_path / "m" / "drive" / "adcs_tc_seq")) == (2, None)


def wrap_with_hook(wrap):
    # run_mission sets board.on_cycle (its recorder) after the wrapper: chain ours in front of it
    class Chained:
        def __init__(self, board, cfg):
            self.__dict__["_b"] = wrap(board, cfg)

        def __getattr__(self, name):
            return getattr(self._b, name)

        def __setattr__(self, name, value):
            if name == "on_cycle":
                hook = self._b.__dict__["_tc_hook"]

                def both(adcs, _rec=value):
                    hook(adcs)
                    _rec(adcs)
                setattr(self._b, "on_cycle", both)
            else:
                setattr(self._b, name, value)
    return lambda board, cfg: Chained(board, cfg)
