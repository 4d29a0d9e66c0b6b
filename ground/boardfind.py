"""Finding CircuitPython boards on this computer: serial ports, drives, boot_out.txt.

* Serial ports come from ``adafruit_board_toolkit.circuitpython_serial`` (the finder the Mu
  editor uses; ``serial.tools.list_ports`` underneath on Linux): a CircuitPython board shows
  two CDC interfaces when ``boot.py`` enables the data channel, "CircuitPython CDC control"
  (the REPL) and "CircuitPython CDC2 control"/"... CDC2 data" (``usb_cdc.data``).  Both
  carry the board's USB serial number, which groups them into one board.
* Drives: mounted volumes named CIRCUITPY / PYCUBED (CircuitPython's drive; PyCubed boards
  label it PYCUBED) or holding a CircuitPython ``boot_out.txt``, and UF2 bootloader volumes
  (PYCUBEDBOOT, ...BOOT) holding ``INFO_UF2.TXT``.  Looked for in the mount table
  (``/proc/mounts``), ``/media/*``, ``/run/media/*/``, ``/Volumes`` and Windows drive letters;
  ``ADCS_VOLUME_ROOTS`` (folders separated by ``os.pathsep``) replaces those places (tests,
  a drive mounted somewhere unusual).
* A drive is paired with its ports by the USB serial number (Linux: the drive's
  ``/dev/disk/by-id/usb-..._<serial>-0:0`` link); with one board of each, they are paired.

``find_boards()`` lists everything; ``pick_board(port, drive)`` returns the one board a command
works on, or raises :class:`BoardError` saying there is none or which ones there are.
"""
import glob
import os
import re
import string

BOOT_OUT = "boot_out.txt"
INFO_UF2 = "INFO_UF2.TXT"
DRIVE_NAMES = ("CIRCUITPY", "PYCUBED")
FROZEN_BOARD_IDS = ("pycubed_adcs",)      # boards/pycubed/firmware: the flight code frozen in
PYCUBED_VID_PID = (0x04D8, 0xEC44)          # ../shared/reference/pycubed-hardware.md §1

_BANNER = re.compile(r"CircuitPython (?P<version>\S+) on (?P<date>[0-9-]+); (?P<board_name>.+?) with (?P<mcu>\S+)")


class BoardError(Exception):
    """No board, several boards, or a board in the wrong state: the message says which."""


# ---------------------------------------------------------------- boot_out.txt, INFO_UF2.TXT

def parse_boot_out(text):
    """boot_out.txt -> dict(version, date, board_name, mcu, board_id, uid); missing keys are None.

    CircuitPython 9/10 writes, e.g.::

        Adafruit CircuitPython 10.2.1 on 2026-11-02; PyCubedv05 with samd51j19
        Board ID:pycubed_v05
        UID:4A7F2C0B1E3D5968
        boot.py output:
    """
    out = {"version": None, "date": None, "board_name": None, "mcu": None, "board_id": None, "uid": None}
    m = _BANNER.search(text or "")
    if m:
        out.update(m.groupdict())
    for line in (text or "").splitlines():
        if line.startswith("Board ID:"):
            out["board_id"] = line.split(":", 1)[1].strip() or None
        elif line.startswith("UID:"):
            out["uid"] = line.split(":", 1)[1].strip() or None
    return out


def firmware_kind(info):
    """'frozen' (pycubed_adcs: flight code in flash), 'stock' (another CircuitPython image),
    or None (no boot_out.txt read)."""
    if not info or not info.get("version"):
        return None
    return "frozen" if info.get("board_id") in FROZEN_BOARD_IDS else "stock"


def read_text(path, limit=4000):
    try:
        with open(path, "r", errors="replace") as f:
            return f.read(limit)
    except OSError:
        return None


def parse_info_uf2(text):
    """INFO_UF2.TXT ('UF2 Bootloader v3.15.0 SFHWRO', 'Model: ...', 'Board-ID: ...') -> dict."""
    out = {"bootloader": None, "model": None, "board_id": None}
    for line in (text or "").splitlines():
        line = line.strip()
        if line.startswith("UF2 Bootloader"):
            out["bootloader"] = line
        elif line.startswith("Model:"):
            out["model"] = line.split(":", 1)[1].strip()
        elif line.startswith("Board-ID:"):
            out["board_id"] = line.split(":", 1)[1].strip()
    return out


# ---------------------------------------------------------------- volumes

class Volume:
    """A mounted drive of a board: ``kind`` 'circuitpy' or 'uf2boot'."""

    def __init__(self, path, kind, info, device=None, serial=None):
        self.path = path
        self.kind = kind
        self.info = info                 # parse_boot_out or parse_info_uf2
        self.device = device             # /dev/sdb1 (Linux mount table), when known
        self.serial = serial             # USB serial number, when known

    def __repr__(self):
        return "Volume(%r, %s)" % (self.path, self.kind)


def _mounts():
    """[(device, mount point)] from /proc/mounts (Linux), else []."""
    out = []
    try:
        with open("/proc/mounts") as f:
            for line in f:
                parts = line.split()
                if len(parts) >= 2:
                    out.append((parts[0], parts[1].replace("\\040", " ")))
    except OSError:
        pass
    return out


def candidate_dirs(roots=None):
    """[(path, device)] of folders that might be a board's drive."""
    env = os.environ.get("ADCS_VOLUME_ROOTS")
    if roots is None and env:
        roots = [r for r in env.split(os.pathsep) if r]
    if roots is not None:
        out = []
        for r in roots:
            if os.path.isdir(r):
                out += [(os.path.join(r, n), None) for n in sorted(os.listdir(r))]
        return out
    seen = {}
    for dev, mnt in _mounts():
        if dev.startswith("/dev/"):
            seen[mnt] = dev
    for pat in ("/media/*", "/media/*/*", "/run/media/*/*", "/Volumes/*"):
        for p in glob.glob(pat):
            seen.setdefault(p, None)
    if os.name == "nt":
        for letter in string.ascii_uppercase:
            p = letter + ":\\"
            if os.path.isdir(p):
                seen.setdefault(p, None)
    return sorted(seen.items())


def classify(path):
    """-> Volume or None for one folder."""
    if not os.path.isdir(path):
        return None
    info_uf2 = os.path.join(path, INFO_UF2)
    if os.path.isfile(info_uf2):
        return Volume(path, "uf2boot", parse_info_uf2(read_text(info_uf2)))
    bo = read_text(os.path.join(path, BOOT_OUT))
    base = os.path.basename(os.path.normpath(path)).upper()
    if (bo is not None and "CircuitPython" in bo) or base in DRIVE_NAMES:
        return Volume(path, "circuitpy", parse_boot_out(bo))
    return None


def _serial_of_device(device, by_id="/dev/disk/by-id"):
    """USB serial number of a block device from its by-id link usb-<vendor>_<product>_<serial>-0:0."""
    if not device:
        return None
    for link in glob.glob(os.path.join(by_id, "usb-*")):
        try:
            if os.path.realpath(link) != os.path.realpath(device):
                continue
        except OSError:
            continue
        m = re.match(r"usb-.*_([^_]+)-\d+:\d+(-part\d+)?$", os.path.basename(link))
        if m:
            return m.group(1)
    return None


def find_volumes(roots=None):
    out = []
    for path, dev in candidate_dirs(roots):
        v = classify(path)
        if v is not None:
            v.device = dev
            v.serial = _serial_of_device(dev)
            out.append(v)
    return out


# ---------------------------------------------------------------- serial ports

def comports():
    """(repl ports, data ports): serial.tools.list_ports ListPortInfo of CircuitPython boards."""
    from adafruit_board_toolkit import circuitpython_serial as cps
    return list(cps.repl_comports()), list(cps.data_comports())


def _port_key(p):
    if p.serial_number:
        return "sn:" + p.serial_number
    loc = p.location or p.device           # location "1-1.2:1.0": the interface after ':'
    return "loc:" + loc.split(":")[0]


# ---------------------------------------------------------------- boards

class Board:
    """One connected board: its ports and drive, as far as they are found."""

    def __init__(self, serial=None, repl=None, data=None, volume=None):
        self.serial = serial
        self.repl = repl          # ListPortInfo
        self.data = data
        self.volume = volume      # Volume

    @property
    def repl_port(self):
        return self.repl.device if self.repl is not None else None

    @property
    def data_port(self):
        return self.data.device if self.data is not None else None

    @property
    def drive(self):
        return self.volume.path if self.volume is not None else None

    @property
    def info(self):
        return self.volume.info if self.volume is not None and self.volume.kind == "circuitpy" else {}

    @property
    def state(self):
        if self.volume is not None and self.volume.kind == "uf2boot":
            return "bootloader"
        return "circuitpython"

    def as_dict(self):
        p = self.repl or self.data
        info = self.info
        return {
            "serial_number": self.serial, "state": self.state,
            "repl_port": self.repl_port, "data_port": self.data_port,
            "drive": self.drive, "drive_kind": self.volume.kind if self.volume else None,
            "vid": ("0x%04X" % p.vid) if p is not None and p.vid is not None else None,
            "pid": ("0x%04X" % p.pid) if p is not None and p.pid is not None else None,
            "product": p.product if p is not None else None,
            "manufacturer": p.manufacturer if p is not None else None,
            "version": info.get("version"), "board_id": info.get("board_id"),
            "board_name": info.get("board_name"), "uid": info.get("uid"),
            "firmware": firmware_kind(info),
            "bootloader": self.volume.info.get("bootloader") if self.state == "bootloader" else None,
        }

    def describe(self):
        d = self.as_dict()
        what = d["drive"] or d["repl_port"] or d["data_port"] or "?"
        return "%s (serial %s)" % (what, d["serial_number"] or "unknown")


def find_boards(roots=None):
    """All boards: ports grouped by USB serial number, drives paired by serial number (or, with
    one port group and one drive, with each other)."""
    repl, data = comports()
    groups = {}
    order = []
    for kind, ports in (("repl", repl), ("data", data)):
        for p in ports:
            k = _port_key(p)
            if k not in groups:
                groups[k] = Board(serial=p.serial_number)
                order.append(k)
            setattr(groups[k], kind, p)
    boards = [groups[k] for k in order]
    vols = find_volumes(roots)
    loose = []
    for v in vols:
        match = [b for b in boards if v.serial and b.serial == v.serial and b.volume is None]
        if match:
            match[0].volume = v
        else:
            loose.append(v)
    unpaired = [b for b in boards if b.volume is None]
    if len(loose) == 1 and len(unpaired) == 1 and loose[0].serial is None:
        unpaired[0].volume = loose.pop()
    boards += [Board(serial=v.serial, volume=v) for v in loose]
    return boards


def _norm(p):
    return os.path.normcase(os.path.realpath(p)) if p else p


def pick_board(port=None, drive=None, roots=None, need=None):
    """The single board a command acts on.

    ``port`` / ``drive``: what the user gave (a port or drive not in the list is still taken:
    a board whose USB descriptors we do not recognise).  ``need``: 'repl', 'drive' or None,
    what the command cannot do without.  Raises BoardError with the reason."""
    if port or drive:
        boards = find_boards(roots)
        for b in boards:
            if (port and port in (b.repl_port, b.data_port)) or (drive and b.drive and _norm(drive) == _norm(b.drive)):
                if drive and b.volume is None:
                    b.volume = classify(drive)
                return b
        vol = classify(drive) if drive else None
        if drive and vol is None and not os.path.isdir(drive):
            raise BoardError("--drive %s: no such folder" % drive)
        b = Board(volume=vol)
        if port:
            from serial.tools.list_ports_common import ListPortInfo
            b.repl = ListPortInfo(port, skip_link_detection=True)
        return b
    boards = find_boards(roots)
    if need == "repl":
        boards = [b for b in boards if b.repl_port]
    elif need == "drive":
        boards = [b for b in boards if b.volume is not None]
    if not boards:
        what = {"repl": "with a REPL serial port", "drive": "with a mounted drive"}.get(need, "")
        raise BoardError("no CircuitPython board found %s(serial ports with a 'CircuitPython CDC' interface; "
                         "drives CIRCUITPY/PYCUBED/PYCUBEDBOOT%s). Plug one in, or give %s"
                         % (what + " " if what else "",
                            " under " + os.environ["ADCS_VOLUME_ROOTS"] if os.environ.get("ADCS_VOLUME_ROOTS") else "",
                            "--drive PATH" if need == "drive" else "--port PORT"))
    if len(boards) > 1:
        raise BoardError("%d boards found: %s; choose one with --port PORT or --drive PATH"
                         % (len(boards), "; ".join(b.describe() for b in boards)))
    return boards[0]

