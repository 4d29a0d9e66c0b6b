"""adcs boards and ground.boardfind against recorded list_ports rows of a PyCubed and fake drives."""
import json
import os

import pytest

from ground import boardfind, cli
from tests.ground.boardfakes import (PYCUBED_SN, install_ports, make_circuitpy, make_uf2boot, recorded)


@pytest.fixture
def vols(tmp_path, monkeypatch):
    root = tmp_path / "media"
    root.mkdir()
    monkeypatch.setenv("ADCS_VOLUME_ROOTS", str(root))
    return root


def test_ports_of_a_pycubed_are_found_and_grouped(monkeypatch, vols, capsys):
    install_ports(monkeypatch, recorded())
    make_circuitpy(vols, label="PYCUBED")
    (vols / "USBSTICK").mkdir()                        # an unrelated drive is not a board
    boards = boardfind.find_boards()
    assert len(boards) == 1
    b = boards[0]
    assert (b.repl_port, b.data_port) == ("/dev/ttyACM0", "/dev/ttyACM1")    # FTDI and ttyS0 left out
    assert b.serial == PYCUBED_SN
    d = b.as_dict()
    assert (d["vid"], d["pid"]) == ("0x04D8", "0xEC44")
    assert (d["version"], d["board_id"], d["firmware"]) == ("10.2.1", "pycubed_v05", "stock")
    assert d["drive"] == str(vols / "PYCUBED")
    assert cli.main(["boards"]) == 0
    out = capsys.readouterr().out
    assert "1 board" in out and "/dev/ttyACM0" in out and "/dev/ttyACM1" in out and "pycubed_v05" in out
    assert "ttyUSB0" not in out


def test_two_boards_need_a_choice(monkeypatch, vols):
    install_ports(monkeypatch, recorded() + recorded("second_board"))
    boards = boardfind.find_boards()
    assert [(b.repl_port, b.data_port) for b in boards] == [("/dev/ttyACM0", "/dev/ttyACM1"),
                                                           ("/dev/ttyACM2", "/dev/ttyACM3")]
    with pytest.raises(boardfind.BoardError, match="2 boards found.*--port"):
        boardfind.pick_board()
    assert boardfind.pick_board(port="/dev/ttyACM2").serial.startswith("7A3B")


def test_no_board_is_said_clearly(monkeypatch, vols, capsys):
    install_ports(monkeypatch, recorded()[2:])          # only the FTDI adapter and ttyS0
    with pytest.raises(boardfind.BoardError, match="no CircuitPython board found"):
        boardfind.pick_board()
    assert cli.main(["boards"]) == 1
    assert "no CircuitPython board found" in capsys.readouterr().out


def test_bootloader_drive_and_frozen_image(monkeypatch, vols, capsys):
    install_ports(monkeypatch, [])
    make_uf2boot(vols)
    b = boardfind.pick_board()
    assert b.state == "bootloader" and b.as_dict()["bootloader"].startswith("UF2 Bootloader v3.15.0")
    os.rename(vols / "PYCUBEDBOOT", vols / "old")
    import shutil
    shutil.rmtree(vols / "old")
    make_circuitpy(vols, board_id="pycubed_adcs", name="PyCubed ADCS")
    assert cli.main(["boards", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["firmware"], r["board_id"], r["state"]) for r in rows] == [("frozen", "pycubed_adcs", "circuitpython")]


def test_boot_out_parsing():
    info = boardfind.parse_boot_out("Adafruit CircuitPython 9.2.8 on 2025-05-28; PyCubedv05 with samd51j19\r\n"
                                    "Board ID:pycubed_v05\r\nUID:4A7F2C0B1E3D5968\r\n")
    assert info == {"version": "9.2.8", "date": "2025-05-28", "board_name": "PyCubedv05", "mcu": "samd51j19",
                    "board_id": "pycubed_v05", "uid": "4A7F2C0B1E3D5968"}
    assert boardfind.firmware_kind(boardfind.parse_boot_out("garbage")) is None


def test_drive_paired_by_usb_serial_via_by_id_link(tmp_path):
    dev = tmp_path / "sdb1"
    dev.write_text("")
    by_id = tmp_path / "by-id"
    by_id.mkdir()
    os.symlink(dev, by_id / ("usb-maholli_PyCubed_%s-0:0-part1" % PYCUBED_SN))
    assert boardfind._serial_of_device(str(dev), by_id=str(by_id)) == PYCUBED_SN
    assert boardfind._serial_of_device(str(tmp_path / "sdc1"), by_id=str(by_id)) is None
