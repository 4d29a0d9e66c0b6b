"""`adcs deploy --drive PATH`: copy the flight software to a mounted
CIRCUITPY drive.

Layout on the drive (what CircuitPython expects)::

    code.py, boot.py, safemode.py <- firmware/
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

Which firmware the board runs is read from its ``boot_out.txt`` (``Board ID:pycubed_adcs`` is the
frozen image): the frozen set is then chosen without ``--frozen``; for a stock image the ``.py``
set is copied with a warning that it does not fit the heap for a mission (build and flash
pycubed_adcs: ``make firmware CP=...``, ``adcs flash``).  ``--frozen`` on a board that reports a
stock image is refused (its code.py stub would find no ``adcs_main``) unless ``--force``.

The drive's own ``adcs_config.json`` is kept (``--config keep``, the default) or replaced
(``--config replace``; ``--overwrite-config`` is the same); the command says which, and whether
they differ.  Order on the drive: the library first, then config and boot.py, ``code.py`` last
(CircuitPython's auto-reload then restarts on a complete set), each through a temporary name and
a rename; every copied file is read back and its SHA-256 compared with the source; the manifest
``adcs_manifest.json`` (commit, firmware form, each file's SHA-256) is removed first and written
last, so a drive without it, or whose files do not match it, had an interrupted deploy.
Without ``--drive`` the single connected board's drive is used (``ground/boardfind.py``).
"""
import hashlib
import json
import os
import shutil
import subprocess

NAME = "deploy"
HELP = "copy firmware/ and boards/pycubed/*.py to a mounted CIRCUITPY drive"

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DRIVE_NAMES = ("CIRCUITPY", "PYCUBED")
SKIP_DIRS = ("__pycache__",)
SKIP_SUFFIXES = (".pyc", ".tmp")


def add_arguments(p):
    p.add_argument("--drive", help="mount point of the CIRCUITPY drive (default: the single board's drive)")
    p.add_argument("--force", action="store_true", help="copy even if PATH does not look like a CIRCUITPY drive")
    p.add_argument("--flight", action="store_true",
                   help="also create /flight (boot.py then gives the code write access; USB becomes read-only)")
    p.add_argument("--overwrite-config", action="store_true", help="replace the drive's adcs_config.json "
                                                                   "(= --config replace)")
    p.add_argument("--config", choices=("keep", "replace"), default=None,
                   help="the drive's own adcs_config.json: keep it (default) or replace it with firmware/'s")
    p.add_argument("--dry-run", action="store_true", help="list what would be copied")
    p.add_argument("--frozen", action="store_true",
                   help="the board runs the pycubed_adcs firmware (flight code frozen in, "
                        "boards/pycubed/firmware/): copy only code.py (its stub), boot.py, the config and "
                        "lib/adcs/igrf14.txt; chosen by itself when boot_out.txt reports pycubed_adcs")
    p.add_argument("--stock", action="store_true",
                   help="copy the .py set even if boot_out.txt reports the frozen image")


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
    """List of (src, dst) pairs, in the order they are written: the library, then the config and
    boot.py, code.py last (auto-reload then restarts on a complete set).  ``frozen``: for the
    pycubed_adcs firmware, whose flight code is frozen in: the drive gets the code.py stub,
    boot.py, the config and the data files only."""
    fw = os.path.join(REPO, "firmware")
    out = []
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
    cfg_src = os.path.join(fw, "adcs_config.json")
    cfg_dst = os.path.join(drive, "adcs_config.json")
    if os.path.isfile(cfg_src) and (overwrite_config or not os.path.exists(cfg_dst)):
        out.append((cfg_src, cfg_dst))
    out.append((os.path.join(fw, "boot.py"), os.path.join(drive, "boot.py")))
    out.append((os.path.join(fw, "safemode.py"), os.path.join(drive, "safemode.py")))
    code = os.path.join(REPO, "boards", "pycubed", "firmware", "code_frozen.py") if frozen else os.path.join(fw, "code.py")
    out.append((code, os.path.join(drive, "code.py")))
    return out


def copy_atomic(src, dst):
    os.makedirs(os.path.dirname(dst), exist_ok=True)
    tmp = dst + ".tmp"
    try:
        shutil.copyfile(src, tmp)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)            # never leave a half-written temporary behind
        raise
    try:
        os.replace(tmp, dst)
    except OSError:           # FAT without replace semantics
        if os.path.exists(dst):
            os.remove(dst)
        os.rename(tmp, dst)


MANIFEST = "adcs_manifest.json"


def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(65536), b""):
            h.update(chunk)
    return h.hexdigest()


def board_firmware(drive):
    """(kind, boot_out info) from the drive's boot_out.txt: kind 'frozen', 'stock' or None."""
    from ground import boardfind
    info = boardfind.parse_boot_out(boardfind.read_text(os.path.join(drive, "boot_out.txt")))
    return boardfind.firmware_kind(info), info


def choose_form(kind, info, frozen_flag, stock_flag, force):
    """-> (frozen: bool, [messages], error or None) for what the board runs and what was asked."""
    msgs = []
    where = ("boot_out.txt: CircuitPython %s, board id %s" % (info.get("version"), info.get("board_id"))
             if kind else "no readable boot_out.txt")
    if frozen_flag and stock_flag:
        return False, msgs, "--frozen and --stock exclude each other"
    if kind == "frozen":
        if stock_flag:
            msgs.append("warning: %s (flight code frozen in) but --stock: the .py files in /lib are ignored "
                        "by that image, the frozen modules come first" % where)
            return False, msgs, None
        msgs.append("%s: the pycubed_adcs image, deploying its code.py stub and data" % where)
        return True, msgs, None
    if kind == "stock":
        if frozen_flag and not force:
            return True, msgs, ("%s is a stock image: it has no frozen adcs_main, so the --frozen stub would "
                                "fail to import. Flash pycubed_adcs first (make firmware CP=..., adcs flash), "
                                "or --force" % where)
        if frozen_flag:
            msgs.append("warning: %s, --frozen forced" % where)
            return True, msgs, None
        msgs.append("warning: %s is a stock image: the .py flight code is copied, but it does not fit the "
                    "board's heap for a mission (~138 KiB resident of ~153 KiB, boards/pycubed/firmware/README.md). "
                    "For flight: make firmware CP=/path/to/circuitpython, adcs flash FIRMWARE.uf2, then "
                    "adcs deploy again (it picks the frozen set)" % where)
        return False, msgs, None
    msgs.append("%s: copying the %s set as asked" % (where, "frozen" if frozen_flag else ".py"))
    return bool(frozen_flag), msgs, None


def config_action(drive, replace):
    """What happens to the drive's adcs_config.json: a sentence."""
    src = os.path.join(REPO, "firmware", "adcs_config.json")
    dst = os.path.join(drive, "adcs_config.json")
    if not os.path.exists(dst):
        return "adcs_config.json: the drive had none, installed firmware/adcs_config.json"
    same = os.path.isfile(dst) and sha256(src) == sha256(dst)
    if replace:
        return "adcs_config.json: replaced the drive's with firmware/'s" + (" (they were identical)" if same else "")
    if same:
        return "adcs_config.json: the drive's is identical to firmware/'s, kept"
    return ("adcs_config.json: kept the drive's own (it differs from firmware/adcs_config.json; "
            "--config replace to overwrite it)")


def shadowing(drive):
    """Files on the drive that would hide the frozen flight code (/ comes before .frozen)."""
    out = []
    if os.path.isdir(os.path.join(drive, "adcs")):
        out.append("adcs/")
    pc = os.path.join(REPO, "boards", "pycubed")
    for f in sorted(os.listdir(pc)):
        if f.endswith(".py") and os.path.exists(os.path.join(drive, f)):
            out.append(f)
    if os.path.exists(os.path.join(drive, "adcs_main.py")):
        out.append("adcs_main.py")
    return out


def verify(pairs):
    """[(relative dst, why)] of copies whose bytes differ from their source."""
    bad = []
    for src, dst in pairs:
        try:
            if sha256(dst) != sha256(src):
                bad.append((dst, "SHA-256 differs from the source"))
        except OSError as e:
            bad.append((dst, str(e)))
    return bad


def write_manifest(drive, pairs, frozen, kind):
    try:
        commit = subprocess.run(["git", "-C", REPO, "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, timeout=10).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    man = {"tool": "adcs deploy", "commit": commit, "form": "frozen" if frozen else "py", "board_firmware": kind,
           "files": {os.path.relpath(d, drive).replace(os.sep, "/"): sha256(d) for _, d in pairs}}
    tmp = os.path.join(drive, MANIFEST + ".tmp")
    with open(tmp, "w") as f:
        json.dump(man, f, indent=1, sort_keys=True)
    os.replace(tmp, os.path.join(drive, MANIFEST))
    return man


def check_manifest(drive):
    """-> [problems] of a deployed drive against its manifest ([] = complete and intact)."""
    p = os.path.join(drive, MANIFEST)
    if not os.path.isfile(p):
        return ["no %s: the last deploy did not finish (or none was made)" % MANIFEST]
    with open(p) as f:
        man = json.load(f)
    bad = []
    for rel, h in sorted(man["files"].items()):
        f = os.path.join(drive, rel)
        if not os.path.isfile(f):
            bad.append("%s missing" % rel)
        elif rel != "adcs_config.json" and sha256(f) != h:
            bad.append("%s changed since the deploy" % rel)
    return bad


def _resolve_drive(args):
    """(drive, error): --drive, or the single connected board's drive."""
    if args.drive:
        return args.drive, None
    from ground import boardfind
    try:
        b = boardfind.pick_board(need="drive")
    except boardfind.BoardError as e:
        return None, "%s (e.g. --drive /media/$USER/CIRCUITPY)" % e
    if b.state == "bootloader":
        return None, "the board is in its UF2 bootloader (%s): flash it first (adcs flash) or reset it" % b.drive
    return b.drive, None


def run(args):
    from ground.validate import UsageError

    drive, err = _resolve_drive(args)
    if err:
        raise UsageError(err)
    if not os.path.isdir(drive):
        raise UsageError("--drive %s: is not a folder (the mounted CIRCUITPY drive)" % drive)
    ok, why = looks_like_circuitpy(drive)
    if not ok and not args.force:
        raise UsageError("--drive %s: refusing: %s" % (drive, why))
    kind, info = board_firmware(drive)
    frozen, msgs, err = choose_form(kind, info, getattr(args, "frozen", False), getattr(args, "stock", False),
                                    args.force)
    for m in msgs:
        print(m)
    if err:
        raise UsageError(err)
    replace = args.overwrite_config or getattr(args, "config", None) == "replace"
    cfg_note = config_action(drive, replace)
    pairs = plan(drive, replace, frozen)
    total = sum(os.path.getsize(s) for s, _ in pairs)
    free = shutil.disk_usage(drive).free
    if total > free:
        print("adcs deploy: %d bytes to copy but only %d free on %s" % (total, free, drive))
        return 1
    if frozen:
        sh = shadowing(drive)
        if sh:
            print("warning: %s on the drive would hide the frozen flight code (/ comes before the frozen "
                  "modules on sys.path): delete %s" % (", ".join(sh), "them" if len(sh) > 1 else "it"))
    if args.dry_run:
        for src, dst in pairs:
            print("would copy %s -> %s" % (os.path.relpath(src, REPO), os.path.relpath(dst, drive)))
        print(cfg_note.replace("replaced", "would replace").replace("installed", "would install"))
        print("would copy %d files (%d bytes) to %s (%s)" % (len(pairs), total, drive, why if ok else "forced"))
        return 0
    try:
        if os.path.exists(os.path.join(drive, MANIFEST)):
            os.remove(os.path.join(drive, MANIFEST))        # from here until the end the drive is "in deploy"
        for src, dst in pairs:
            copy_atomic(src, dst)
        if args.flight:
            with open(os.path.join(drive, "flight"), "w") as f:
                f.write("flight mode: boot.py remounts / writable for the code\n")
    except OSError as e:
        ro = getattr(e, "errno", None) in (13, 30)
        print("adcs deploy: writing to %s failed: %s%s" % (drive, e, (
            "; the drive is read-only to the computer: the board is in flight mode (/flight exists and boot.py "
            "gave the code write access). Remove it from the REPL: import os, storage; "
            "storage.remount('/', readonly=False); os.remove('/flight'); then reset") if ro else ""))
        print("adcs deploy: the drive has no %s now: deploy again" % MANIFEST)
        return 1
    bad = verify(pairs)
    if bad:
        for dst, w in bad:
            print("adcs deploy: verify failed: %s: %s" % (os.path.relpath(dst, drive), w))
        print("adcs deploy: %d of %d files did not verify; no manifest written: deploy again" % (len(bad), len(pairs)))
        return 1
    write_manifest(drive, pairs, frozen, kind)
    print(cfg_note)
    print("copied %d files (%d bytes) to %s (%s; %s set), verified (SHA-256), %s written"
          % (len(pairs), total, drive, why if ok else "forced", "frozen" if frozen else ".py", MANIFEST))
    return 0
