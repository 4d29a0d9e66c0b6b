"""Stage the flight code for freezing into the pycubed_adcs CircuitPython firmware.

    python -m ground.firmware_stage [--with-fallbacks] OUT_DIR   (boards/pycubed/firmware/build.sh runs it)

OUT_DIR receives what CircuitPython's FROZEN_MPY_DIRS compiles into the image:

    adcs/*.py         <- firmware/lib/adcs/ (without igrf14.txt: data stays on the drive,
                         /lib/adcs/igrf14.txt, where adcs.igrf looks when frozen; without
                         sha256_soft.py, the pure-Python SHA-256 for firmware without hashlib,
                         while boards/pycubed/firmware/adcs_frozen.mk turns hashlib on;
                         ``--with-fallbacks`` keeps it, for the QEMU image's benchmarks)
    <driver>.py       <- boards/pycubed/*.py (adcs_board, drivers, board definition)
    adcs_main.py      <- firmware/code.py (the drive keeps boards/pycubed/firmware/code_frozen.py
                         as code.py)

"""
import os
import shutil
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ADCS_DIR = os.path.join(REPO, "firmware", "lib", "adcs")
BOARD_DIR = os.path.join(REPO, "boards", "pycubed")
CODE_PY = os.path.join(REPO, "firmware", "code.py")
DATA_FILES = ("igrf14.txt",)         # read at run time from the drive, not frozen
FROZEN_MK = os.path.join(BOARD_DIR, "firmware", "adcs_frozen.mk")
# modules only a firmware without a feature imports: (module, the image's switch for that feature)
FALLBACKS = (("sha256_soft.py", "CIRCUITPY_HASHLIB = 1"),)


def not_frozen():
    """The fallback modules the image does not need (its adcs_frozen.mk turns their feature on)."""
    with open(FROZEN_MK) as f:
        mk = [ln.split("#")[0].strip() for ln in f]
    return [name for name, switch in FALLBACKS if switch in mk]


def stage(out, fallbacks=False):
    """Fill ``out`` (emptied first) -> sorted list of the staged paths, relative to ``out``.
    ``fallbacks``: also the modules the image does not need (not_frozen())."""
    if os.path.exists(out):
        shutil.rmtree(out)
    os.makedirs(os.path.join(out, "adcs"))
    staged = []
    skip = () if fallbacks else not_frozen()
    for name in sorted(os.listdir(ADCS_DIR)):
        if name in skip:
            continue
        if name.endswith(".py"):
            shutil.copy2(os.path.join(ADCS_DIR, name), os.path.join(out, "adcs", name))
            staged.append("adcs/" + name)
        elif name not in DATA_FILES and os.path.isfile(os.path.join(ADCS_DIR, name)):
            raise SystemExit("firmware_stage: unexpected file firmware/lib/adcs/%s (neither .py nor known data)" % name)
    for name in sorted(os.listdir(BOARD_DIR)):
        if name.endswith(".py"):
            shutil.copy2(os.path.join(BOARD_DIR, name), os.path.join(out, name))
            staged.append(name)
    shutil.copy2(CODE_PY, os.path.join(out, "adcs_main.py"))
    staged.append("adcs_main.py")
    return sorted(staged)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    fallbacks = "--with-fallbacks" in argv
    argv = [a for a in argv if a != "--with-fallbacks"]
    if len(argv) != 1:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    files = stage(argv[0], fallbacks)
    print("staged %d modules in %s" % (len(files), argv[0]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
