"""`adcs deploy --drive PATH`: copy the flight software to a mounted
CIRCUITPY drive.

Layout on the drive (what CircuitPython expects)::

    code.py, boot.py              <- firmware/
    adcs_config.json              <- firmware/ (only if the drive has none, unless --overwrite-config)
    lib/adcs/*                    <- firmware/lib/adcs/ (flight package, incl. igrf14.txt)
    lib/*.py                      <- boards/pycubed/*.py (adcs_board, drivers, board definition)

A path is accepted only if it looks like a CircuitPython drive: its name is
CIRCUITPY or PYCUBED, or it holds CircuitPython's ``boot_out.txt``.  Anything
else is refused unless ``--force``.  Files are written to a temporary name and
renamed, so an unplugged drive never keeps a half-written module.

``--frozen`` is for a board flashed with the pycubed_adcs firmware (flight code frozen in,
boards/pycubed/firmware/README.md): the drive then gets code.py = code_frozen.py, boot.py,
the config and lib/adcs/igrf14.txt, and no .py of the flight code (a copy on the drive
root would shadow the frozen one; copies in /lib are ignored).
"""
import os
import shutil

NAME = "deploy"
HELP = "copy firmware/ and boards/pycubed/*.py to a mounted CIRCUITPY drive"

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DRIVE_NAMES = ("CIRCUITPY", "PYCUBED")
SKIP_DIRS = ("__pycache__",)
SKIP_SUFFIXES = (".pyc", ".tmp")


def add_arguments(p):
    p.add_argument("--drive", required=True, help="mount point of the CIRCUITPY drive")
    p.add_argument("--force", action="store_true", help="copy even if PATH does not look like a CIRCUITPY drive")
    p.add_argument("--flight", action="store_true",
                   help="also create /flight (boot.py then gives the code write access; USB becomes read-only)")
    p.add_argument("--overwrite-config", action="store_true", help="replace the drive's adcs_config.json")
    p.add_argument("--dry-run", action="store_true", help="list what would be copied")
    p.add_argument("--frozen", action="store_true",
                   help="the board runs the pycubed_adcs firmware (flight code frozen in, "
                        "boards/pycubed/firmware/): copy only code.py (its stub), boot.py, the config and "
                        "lib/adcs/igrf14.txt")


def looks_like_circuitpy(path):
    """(ok, reason) for a candidate drive path."""
    if not os.path.isdir(path):
        return False, "%s is not a directory" % path
    base = os.path.basename(os.path.normpath(path))
    if base.upper() in DRIVE_NAMES:
        return True, "drive name %s" % base
    bo = os.path.join(path, "boot_out.txt")
    if os.path.isfile(bo):
        try:
            with open(bo, "r", errors="replace") as f:
                head = f.read(400)
        except OSError:
            head = ""
        if "CircuitPython" in head:
            return True, "boot_out.txt says CircuitPython"
    return False, ("%s does not look like a CIRCUITPY drive (name is not CIRCUITPY/PYCUBED and no "
                   "CircuitPython boot_out.txt); use --force to copy anyway" % path)


def plan(drive, overwrite_config=False, frozen=False):
    """List of (src, dst) pairs. ``frozen``: for the pycubed_adcs firmware, whose flight code is
    frozen in: the drive gets the code.py stub, boot.py, the config and the data files only."""
    fw = os.path.join(REPO, "firmware")
    out = []
    code = os.path.join(REPO, "boards", "pycubed", "firmware", "code_frozen.py") if frozen else os.path.join(fw, "code.py")
    out.append((code, os.path.join(drive, "code.py")))
    out.append((os.path.join(fw, "boot.py"), os.path.join(drive, "boot.py")))
    cfg_src = os.path.join(fw, "adcs_config.json")
    cfg_dst = os.path.join(drive, "adcs_config.json")
    if os.path.isfile(cfg_src) and (overwrite_config or not os.path.exists(cfg_dst)):
        out.append((cfg_src, cfg_dst))
    lib = os.path.join(fw, "lib")
    for root, dirs, files in os.walk(lib):
        dirs[:] = sorted(d for d in dirs if d not in SKIP_DIRS)
        for f in sorted(files):
            if f.endswith(SKIP_SUFFIXES) or (frozen and f.endswith(".py")):
                continue
            src = os.path.join(root, f)
            out.append((src, os.path.join(drive, "lib", os.path.relpath(src, lib))))
    pc = os.path.join(REPO, "boards", "pycubed")
    for f in ([] if frozen else sorted(os.listdir(pc))):
        if f.endswith(".py") and f != "__init__.py":
            out.append((os.path.join(pc, f), os.path.join(drive, "lib", f)))
    return out


def copy_atomic(src, dst):
    os.makedirs(os.path.dirname(dst), exist_ok=True)
    tmp = dst + ".tmp"
    shutil.copyfile(src, tmp)
    try:
        os.replace(tmp, dst)
    except OSError:           # FAT without replace semantics
        if os.path.exists(dst):
            os.remove(dst)
        os.rename(tmp, dst)


def run(args):
    from ground.validate import UsageError

    drive = args.drive
    if not drive:
        raise UsageError("--drive PATH is required (e.g. /media/$USER/CIRCUITPY)")
    if not os.path.isdir(drive):
        raise UsageError("--drive %s: is not a folder (the mounted CIRCUITPY drive)" % drive)
    ok, why = looks_like_circuitpy(drive)
    if not ok and not args.force:
        raise UsageError("--drive %s: refusing: %s" % (drive, why))
    pairs = plan(drive, args.overwrite_config, getattr(args, "frozen", False))
    total = sum(os.path.getsize(s) for s, _ in pairs)
    free = shutil.disk_usage(drive).free
    if total > free:
        print("adcs deploy: %d bytes to copy but only %d free on %s" % (total, free, drive))
        return 1
    for src, dst in pairs:
        rel = os.path.relpath(dst, drive)
        if args.dry_run:
            print("would copy %s -> %s" % (os.path.relpath(src, REPO), rel))
        else:
            copy_atomic(src, dst)
    if args.flight and not args.dry_run:
        with open(os.path.join(drive, "flight"), "w") as f:
            f.write("flight mode: boot.py remounts / writable for the code\n")
    print("%s %d files (%d bytes) to %s (%s)" % ("would copy" if args.dry_run else "copied", len(pairs), total,
                                               drive, why if ok else "forced"))
    return 0
