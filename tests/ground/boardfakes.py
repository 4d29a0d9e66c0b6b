"""Stand-ins for a plugged-in board: recorded serial.tools.list_ports rows and drive folders."""
import json
import os

from serial.tools.list_ports_common import ListPortInfo

FIXTURE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "fixtures", "list_ports_pycubed.json")
PYCUBED_SN = "D3F1A27E53304A4E39202020FF0A1B2C"


def recorded(key="ports"):
    with open(FIXTURE) as f:
        rows = json.load(f)[key]
    out = []
    for r in rows:
        p = ListPortInfo(r["device"], skip_link_detection=True)
        for k, v in r.items():
            setattr(p, k, v)
        out.append(p)
    return out


def install_ports(monkeypatch, ports):
    """serial.tools.list_ports.comports() returns ``ports`` (what adafruit_board_toolkit calls on Linux)."""
    import serial.tools.list_ports
    monkeypatch.setattr(serial.tools.list_ports, "comports", lambda *a, **k: list(ports))


def boot_out(version="10.2.1", board_id="pycubed_v05", name="PyCubedv05", uid="4A7F2C0B1E3D5968"):
    return ("Adafruit CircuitPython %s on 2026-11-02; %s with samd51j19\nBoard ID:%s\nUID:%s\n"
            "boot.py output:\n" % (version, name, board_id, uid))


def make_circuitpy(root, label="CIRCUITPY", **kw):
    d = os.path.join(str(root), label)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, "boot_out.txt"), "w") as f:
        f.write(boot_out(**kw))
    return d


def make_uf2boot(root, label="PYCUBEDBOOT"):
    d = os.path.join(str(root), label)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, "INFO_UF2.TXT"), "w") as f:
        f.write("UF2 Bootloader v3.15.0 SFHWRO\nModel: PyCubed\nBoard-ID: SAMD51J19A-PyCubed-v05\n")
    with open(os.path.join(d, "CURRENT.UF2"), "wb") as f:
        f.write(b"")
    return d
