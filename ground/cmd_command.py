"""`adcs command ...`: sign telecommands for the ADCS and send them (the ground side of
``firmware/lib/adcs/telecommand.py``: CCSDS SDLS authentication-only frames, HMAC-SHA256
truncated to 128 bits, a monotonic sequence number per key).

    adcs command keygen --key ops.key [--spi 1]          # a new 32-byte key + its counter file
    adcs command provision --key ops.key [--drive D]      # copy it to the drive as /adcs_tc.key
    adcs command set-mode SAFE --key ops.key --port /dev/ttyACM1
    adcs command set-config beacon_every=5 --save --key ops.key --out frames.bin
    adcs command upload-orbit --r-km X,Y,Z --v-km-s X,Y,Z --t-ns N --key ops.key ...
    adcs command upload-cal adcs_cal.json [--only mag|diodes] --key ops.key ...
    adcs command clear-cal mag|diodes|all --key ops.key ...
    adcs command request-tlm --key ops.key ...

Frames go to ``--port`` (a serial port or a pty: the board's USB data port, a radio modem),
``--out FILE`` (appended: a file of frames for a radio scheduler or a test), or, with neither, the
single connected board's data port.  The key file is one line ``SPI HEX`` (the flight's format);
the ground's counter is ``KEY.tcseq`` (JSON {"spi", "seq": last used}), moved and saved BEFORE a
frame leaves, so a number is never used twice; ``--seq N`` sets it forward (never back: the
flight would refuse it as a replay).  Keys are never in the repository (.gitignore: ``*.key``).
Bad input: one line naming it, exit 2, nothing written or sent.
"""
import hashlib
import hmac
import json
import os
import secrets
import struct
import sys

from ground.validate import UsageError

NAME = "command"
HELP = "sign telecommands (HMAC-SHA256, anti-replay counter) and send them; keygen / provision keys"

ACTIONS = ("keygen", "provision", "set-mode", "set-config", "upload-orbit", "upload-cal", "clear-cal", "request-tlm")


def _flight():
    from boards.twin import shimpath

    shimpath.activate()
    from adcs import config, telecommand, telemetry

    return telecommand, config, telemetry


def add_arguments(p):
    sub = p.add_subparsers(dest="action", metavar="ACTION")
    sub.required = True
    common = _common_parser()
    k = sub.add_parser("keygen", help="write a new random key file (and its counter)")
    k.add_argument("--key", required=True, help="key file to create (mode 0600)")
    k.add_argument("--spi", type=int, default=1, help="security parameter index 1..65535 (default 1)")
    k.add_argument("--force", action="store_true", help="overwrite an existing key file")
    pv = sub.add_parser("provision", help="copy a key file to the board's drive as /adcs_tc.key")
    pv.add_argument("--key", required=True, help="key file (adcs command keygen)")
    pv.add_argument("--drive", help="CIRCUITPY drive (default: the single board found)")
    pv.add_argument("--force", action="store_true", help="also into a folder that is not a CIRCUITPY drive")
    s = sub.add_parser("set-mode", parents=[common], help="command a mode (DETUMBLE ... SAFE)")
    s.add_argument("mode", help="mode name or number (DETUMBLE, MAG_CAL, DIODE_CAL, FINE_DETUMBLE, MEKF, "
                                "POINTING, SAFE)")
    s = sub.add_parser("set-config", parents=[common], help="set one flight config key")
    s.add_argument("assignment", help="KEY=VALUE (a key of the flight config, firmware/lib/adcs/config_spec.py)")
    s.add_argument("--save", action="store_true", help="the flight also writes its config file")
    s = sub.add_parser("upload-orbit", parents=[common], help="uplink an orbit state for the on-board propagator")
    s.add_argument("--r-km", required=True, help="position r_N, km: X,Y,Z")
    s.add_argument("--v-km-s", required=True, help="velocity v_N, km/s: X,Y,Z")
    s.add_argument("--t-ns", required=True, type=int, help="epoch of the state, UTC ns since J2000")
    s = sub.add_parser("upload-cal", parents=[common], help="uplink calibrations from a calibration store file")
    s.add_argument("file", help="an adcs_cal.json (adcs calibrate-diodes --out, or a board's store)")
    s.add_argument("--only", choices=("mag", "diodes"), help="send only this calibration")
    s = sub.add_parser("clear-cal", parents=[common], help="forget calibrations on board")
    s.add_argument("which", choices=("mag", "diodes", "all"))
    sub.add_parser("request-tlm", parents=[common], help="ask for a telemetry beacon now")


def _common_parser():
    import argparse

    c = argparse.ArgumentParser(add_help=False)
    c.add_argument("--key", required=True, help="key file (adcs command keygen)")
    c.add_argument("--port", help="serial port or pty to write the frame to (default: the board's data port)")
    c.add_argument("--out", help="append the frame to this file instead")
    c.add_argument("--seq", type=int, help="use this sequence number (must be above the last one used)")
    c.add_argument("--hex", action="store_true", help="also print the frame in hex")
    return c


# ----------------------------------------------------------------------------- keys and counter
def read_key(path):
    """The key file -> (spi, key bytes); UsageError naming what is wrong."""
    try:
        with open(path) as f:
            lines = [ln.strip() for ln in f if ln.strip() and not ln.strip().startswith("#")]
    except OSError as e:
        raise UsageError("--key %s: cannot read (%s)" % (path, e.strerror or e))
    try:
        spi_s, hx = lines[0].split()
        spi = int(spi_s)
        key = bytes.fromhex(hx)
    except (IndexError, ValueError):
        raise UsageError("--key %s: not a key file (one line 'SPI HEX', adcs command keygen)" % path)
    if not (1 <= spi <= 0xFFFF) or not (16 <= len(key) <= 64):
        raise UsageError("--key %s: SPI %d / key of %d bytes; allowed SPI 1..65535 and 16..64 bytes"
                         % (path, spi, len(key)))
    return spi, key


def counter_path(key_path):
    return key_path + ".tcseq"


def read_counter(key_path, spi):
    p = counter_path(key_path)
    try:
        with open(p) as f:
            d = json.load(f)
    except FileNotFoundError:
        return 0
    except (OSError, ValueError) as e:
        raise UsageError("%s: unreadable ground counter (%s); fix it or give --seq above the flight's tc_seq" % (p, e))
    if d.get("spi") != spi or not isinstance(d.get("seq"), int) or d["seq"] < 0:
        raise UsageError("%s: counter for SPI %r, key has SPI %d" % (p, d.get("spi"), spi))
    return d["seq"]


def write_counter(key_path, spi, seq):
    p = counter_path(key_path)
    tmp = p + ".tmp"
    with open(tmp, "w") as f:
        json.dump({"spi": spi, "seq": seq}, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, p)


def keygen(path, spi, force):
    if not (1 <= spi <= 0xFFFF):
        raise UsageError("--spi %d: allowed 1..65535" % spi)
    if os.path.exists(path) and not force:
        raise UsageError("--key %s exists; give --force to replace it (the old key then stops working "
                         "once the board has the new one)" % path)
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(d):
        raise UsageError("--key %s: no folder %s" % (path, d))
    key = secrets.token_bytes(32)
    fd = os.open(path + ".tmp", os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write("# ADCS telecommand key (HMAC-SHA256): SPI HEX. Keep secret; never commit.\n")
        f.write("%d %s\n" % (spi, key.hex()))
    os.replace(path + ".tmp", path)
    write_counter(path, spi, 0)
    print("adcs command: key SPI %d written to %s (counter %s); adcs command provision --key %s"
          % (spi, path, counter_path(path), path))
    return 0


def provision(args):
    from ground import cmd_deploy

    spi, _key = read_key(args.key)
    drive, err = cmd_deploy._resolve_drive(args)
    if err:
        raise UsageError(err)
    if not os.path.isdir(drive):
        raise UsageError("--drive %s: no such folder" % drive)
    ok, why = cmd_deploy.looks_like_circuitpy(drive)
    if not ok and not args.force:
        raise UsageError(why)
    dst = os.path.join(drive, "adcs_tc.key")
    cmd_deploy.copy_atomic(args.key, dst)
    print("adcs command: key SPI %d provisioned to %s" % (spi, dst))
    return 0


# ----------------------------------------------------------------------------- command data
def _floats(opt, text, n):
    try:
        v = [float(x) for x in text.replace(",", " ").split()]
    except ValueError:
        raise UsageError("%s %r: want %d numbers X,Y,Z" % (opt, text, n))
    if len(v) != n or any(x != x or abs(x) == float("inf") for x in v):
        raise UsageError("%s %r: want %d finite numbers" % (opt, text, n))
    return v


def build(args, T, config, tlm):
    """-> (opcode, data bytes) for the action; UsageError for bad input."""
    a = args.action
    if a == "set-mode":
        m = args.mode.strip().upper()
        names = dict((s, n) for n, s in tlm.MODES)
        if m.isdigit():
            n = int(m)
        elif m in names:
            n = names[m]
        else:
            raise UsageError("set-mode %r: allowed %s" % (args.mode, ", ".join(s for n, s in tlm.MODES if n)))
        if not (1 <= n <= 7):
            raise UsageError("set-mode %s: allowed 1..7 (%s)" % (args.mode, ", ".join(s for n, s in tlm.MODES if n)))
        return T.SET_MODE, bytes([n])
    if a == "set-config":
        from ground import validate

        if "=" not in args.assignment:
            raise UsageError("set-config %r: want KEY=VALUE" % args.assignment)
        key, text = args.assignment.split("=", 1)
        key = key.strip()
        if config.spec(key) is None:
            raise UsageError("set-config: unknown flight config key %r%s (firmware/lib/adcs/config_spec.py)"
                             % (key, validate.near(key, [r[0] for r in config.KEYS])))
        try:
            v = config.validate(key, validate.parse_value(text.strip()))
        except ValueError as e:
            raise UsageError("set-config %s: %s" % (args.assignment, e))
        typ = config.spec(key)[1]
        kb = key.encode()
        head = bytes([1 if args.save else 0, len(kb)]) + kb
        if typ is bool:
            data = head + bytes([2, 1 if v else 0])
        elif typ is int:
            if not (-2 ** 31 <= v < 2 ** 31):
                raise UsageError("set-config %s: integer outside i32" % key)
            data = head + bytes([0]) + struct.pack("<i", v)
        elif typ is float:
            data = head + bytes([1]) + struct.pack("<f", v)
        elif typ is list:
            data = head + bytes([4]) + struct.pack("<3f", *v)
        else:
            sb = v.encode()
            data = head + bytes([3, len(sb)]) + sb
        if len(data) > T.OPCODES[T.SET_CONFIG][2]:
            raise UsageError("set-config %s: %d data bytes > %d" % (key, len(data), T.OPCODES[T.SET_CONFIG][2]))
        return T.SET_CONFIG, data
    if a == "upload-orbit":
        r = _floats("--r-km", args.r_km, 3)
        v = _floats("--v-km-s", args.v_km_s, 3)
        rn = sum(x * x for x in r) ** 0.5
        if not (6378.0 < rn < 50000.0):
            raise UsageError("--r-km: |r| = %.1f km, allowed 6378..50000" % rn)
        if not (sum(x * x for x in v) ** 0.5 < 20.0):
            raise UsageError("--v-km-s: |v| above 20 km/s")
        return T.UPLOAD_ORBIT, struct.pack("<3f3fq", *(r + v + [args.t_ns]))
    if a == "upload-cal":
        try:
            with open(args.file) as f:
                d = json.load(f)
        except (OSError, ValueError) as e:
            raise UsageError("upload-cal %s: cannot read a calibration store (%s)" % (args.file, e))
        which = 0
        data = b""
        mp = d.get("mag_params") if args.only in (None, "mag") else None
        if mp is not None:
            if len(mp) != 9:
                raise UsageError("upload-cal %s: mag_params has %d values, want 9" % (args.file, len(mp)))
            which |= T.CAL_MAG
            data += struct.pack("<9f", *mp)
        if args.only in (None, "diodes") and d.get("diode_C") is not None:
            vals = list(d["diode_C"]) + list(d.get("diode_alpha", [])) + list(d.get("diode_eps", []))
            if len(vals) != 18:
                raise UsageError("upload-cal %s: diode_C/alpha/eps must have 6 values each" % args.file)
            which |= T.CAL_DIODES
            data += struct.pack("<18f", *vals)
        if which == 0:
            raise UsageError("upload-cal %s: no %s calibration in the file" % (args.file, args.only or "mag or diode"))
        return T.UPLOAD_CAL, bytes([which]) + data
    if a == "clear-cal":
        which = {"mag": T.CAL_MAG, "diodes": T.CAL_DIODES, "all": T.CAL_MAG | T.CAL_DIODES}[args.which]
        return T.CLEAR_CAL, bytes([which])
    return T.REQUEST_TLM, b""


def _send(args, frame):
    if args.out:
        with open(args.out, "ab") as f:
            f.write(frame)
        return args.out
    import serial

    port = args.port
    if not port:
        from ground import boardfind
        try:
            port = boardfind.pick_board().data_port
        except boardfind.BoardError as e:
            raise UsageError("%s (or --port PORT / --out FILE)" % e)
        if not port:
            raise UsageError("the board shows no data port (boot.py enables usb_cdc.data); give --port or --out")
    try:
        ser = serial.serial_for_url(port, 115200, write_timeout=2)
    except (serial.SerialException, OSError) as e:
        raise RuntimeError("cannot open %s: %s" % (port, e))
    try:
        ser.write(frame)
        ser.flush()
    finally:
        ser.close()
    return port


def run(args):
    if args.action == "keygen":
        return keygen(args.key, args.spi, args.force)
    if args.action == "provision":
        return provision(args)
    if args.port and args.out:
        raise UsageError("--port and --out: give one")
    T, config, tlm = _flight()
    op, data = build(args, T, config, tlm)
    spi, key = read_key(args.key)
    last = read_counter(args.key, spi)
    if args.seq is not None:
        if args.seq <= last or args.seq > T.SEQ_MAX:
            raise UsageError("--seq %d: must be above the last number used, %d, and at most %d" % (args.seq, last, T.SEQ_MAX))
        seq = args.seq
    else:
        seq = last + 1
        if seq > T.SEQ_MAX:
            raise UsageError("the counter of SPI %d is used up: make a new key (adcs command keygen --spi N)" % spi)
    frame = T.encode(op, data, spi, seq, lambda body: hmac.new(key, body, hashlib.sha256).digest())
    write_counter(args.key, spi, seq)           # before the frame leaves: never reused
    try:
        where = _send(args, frame)
    except RuntimeError as e:
        print("adcs command: %s (sequence number %d used up)" % (e, seq), file=sys.stderr)
        return 1
    print("adcs command: %s #%d, SPI %d, %d bytes -> %s" % (T.OPCODES[op][0], seq, spi, len(frame), where))
    if args.hex:
        print(frame.hex())
    return 0
