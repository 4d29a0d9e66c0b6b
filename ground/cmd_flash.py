"""`adcs flash FIRMWARE.uf2 [--port P] [--drive D]`: put a CircuitPython image on the board.

1. The image is checked first (``ground/uf2.py``: UF2 magic numbers, block numbering, SAMD51
   family id 0x55114460, addresses inside the SAMD51J19 firmware region); a bad file is refused
   (exit 2) before the board is touched.
2. The board goes into its UF2 bootloader: a 1200-baud "touch" on its REPL port (open at
   1200 baud and close; CircuitPython resets into the bootloader), or, with no REPL port or
   ``--no-touch``, you are asked to double-tap the reset button.  A board already in its
   bootloader (PYCUBEDBOOT drive) is used as it is.
3. Wait for the bootloader drive (the volume holding ``INFO_UF2.TXT``), copy the image onto it;
   the bootloader writes it and resets.
4. Wait for CIRCUITPY to come back and read the version in its ``boot_out.txt``: it must be the
   one the image carries in its boot banner (or ``--expect-version``).

Where the image comes from: ``make firmware CP=/path/to/circuitpython`` runs
``boards/pycubed/firmware/build.sh`` (the pycubed_adcs image, flight code frozen in) and leaves
``ports/atmel-samd/build-pycubed_adcs/firmware.uf2`` in that checkout; a stock image is the
``pycubed_v05`` .uf2 from circuitpython.org.
"""
import os
import shutil
import time

from ground import boardfind, uf2

NAME = "flash"
HELP = "flash a CircuitPython .uf2 (1200-baud touch or double-tap, copy to PYCUBEDBOOT, check the version)"


def add_arguments(p):
    p.add_argument("firmware", metavar="FIRMWARE.uf2", help="the image (make firmware CP=... builds pycubed_adcs)")
    p.add_argument("--port", help="the board's REPL serial port (default: the single board found)")
    p.add_argument("--drive", help="the board's CIRCUITPY or PYCUBEDBOOT drive (default: found)")
    p.add_argument("--no-touch", action="store_true", help="do not use the 1200-baud touch: ask for a double-tap")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for each drive (default 60)")
    p.add_argument("--expect-version", help="CircuitPython version boot_out.txt must report (default: the image's)")


def touch_1200(port):
    """Open ``port`` at 1200 baud and close it: CircuitPython then resets into the UF2 bootloader."""
    import serial
    try:
        s = serial.Serial(port, baudrate=1200)
        s.dtr = False
        s.close()
    except (serial.SerialException, OSError):
        pass         # the board may already be resetting (the port vanishes under us)


def wait_volume(kind, timeout, roots=None, poll=0.1, exclude=()):
    """The first Volume of ``kind`` ('uf2boot' / 'circuitpy') to appear, or None after ``timeout`` s."""
    t_end = time.monotonic() + timeout
    while True:
        for v in boardfind.find_volumes(roots):
            if v.kind == kind and v.path not in exclude and (kind != "circuitpy" or v.info.get("version")):
                return v
        if time.monotonic() >= t_end:
            return None
        time.sleep(poll)


def copy_image(src, boot):
    """Copy the image onto the bootloader drive; the bootloader resets once it has every block, which
    can end the copy with an I/O error: that is success if the drive went away."""
    dst = os.path.join(boot.path, "firmware.uf2")
    try:
        shutil.copyfile(src, dst)
    except OSError as e:
        if os.path.isdir(boot.path) and os.path.exists(os.path.join(boot.path, boardfind.INFO_UF2)):
            raise
        return "the board reset during the copy (%s): normal for a UF2 bootloader" % e.__class__.__name__
    return None


def run(args, say=print):
    try:
        info = uf2.check(args.firmware)
    except OSError as e:
        say("adcs flash: cannot read %s: %s" % (args.firmware, e.strerror or e))
        return 2
    except uf2.UF2Error as e:
        say("adcs flash: refusing %s" % e)
        return 2
    expect = args.expect_version or (info["banner"][0] if info["banner"] else None)
    say("image %s: %d blocks, %d bytes at 0x%X..0x%X, SAMD51%s"
        % (args.firmware, info["blocks"], info["payload_bytes"], info["start"], info["end"],
           ", CircuitPython %s (%s)" % (info["banner"][0], info["banner"][2]) if info["banner"] else ""))
    board = None
    try:
        board = boardfind.pick_board(port=args.port, drive=args.drive)
    except boardfind.BoardError as e:
        say("adcs flash: %s" % e)
        if "boards found" in str(e):
            return 2
    boot = board.volume if board is not None and board.state == "bootloader" else None
    old = board.drive if board is not None and board.state != "bootloader" else None
    if boot is None:
        if board is not None and board.repl_port and not args.no_touch:
            say("resetting %s into the UF2 bootloader (1200-baud touch)" % board.repl_port)
            touch_1200(board.repl_port)
        else:
            say("double-tap the board's reset button now (the LED pulses; a PYCUBEDBOOT drive appears)")
        boot = wait_volume("uf2boot", args.timeout)
        if boot is None:
            say("adcs flash: no UF2 bootloader drive (INFO_UF2.TXT) appeared within %.0f s; double-tap reset "
                "and run again (a board with R42 fitted needs it removed, pycubed-hardware.md)" % args.timeout)
            return 1
    say("bootloader drive %s (%s)" % (boot.path, boot.info.get("bootloader") or "UF2"))
    note = copy_image(args.firmware, boot)
    if note:
        say(note)
    say("image copied; waiting for CIRCUITPY")
    t_end = time.monotonic() + args.timeout
    while time.monotonic() < t_end and os.path.isfile(os.path.join(boot.path, boardfind.INFO_UF2)):
        time.sleep(0.1)
    cp = wait_volume("circuitpy", max(0.0, t_end - time.monotonic()))
    if cp is None:
        say("adcs flash: CIRCUITPY did not come back within %.0f s (a fresh board may need its drive "
            "formatted: pycubed/firmware#1)" % args.timeout)
        return 1
    got = cp.info.get("version")
    say("CIRCUITPY at %s: CircuitPython %s, board id %s%s" % (cp.path, got, cp.info.get("board_id"),
                                                           " (was %s)" % old if old and old != cp.path else ""))
    if expect and got != expect:
        say("adcs flash: the board reports CircuitPython %s, the image is %s: the flash did not take" % (got, expect))
        return 1
    say("flashed: CircuitPython %s (%s firmware)" % (got, boardfind.firmware_kind(cp.info)))
    return 0
