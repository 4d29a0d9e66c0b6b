"""Flash cost of the frozen flight code on a Cortex-M4F, measured with a compiler, not estimated.

The staged set (``ground/firmware_stage.py``, exactly what ``boards/pycubed/firmware`` freezes into
the PyCubed image) is frozen with MicroPython v1.25.0's own ``tools/makemanifest.py`` (the core
CircuitPython 10 is built on; ``mpy-cross -march=armv7emsp``), and the resulting
``frozen_content.c`` (bytecode, constant objects, the frozen qstr pool) is compiled with
``arm-none-eabi-gcc`` and the Cortex-M4F flags of the QEMU build (``make device-qemu``,
``boards/micropython/qemu/``).  Printed: the object's text size and its largest parts, per
module.  The CircuitPython image itself cannot be rebuilt on these machines (no CircuitPython
checkout); ``--base-commit C`` freezes the set of another commit the same way, so that the
image measured at that commit (``boards/pycubed/firmware/README.md``) plus the difference is the
image today.

Figures only.  Run: ``adcs bench --only frozen_flash`` (``ADCS_FROZEN_BASE=d1907c8`` compares).
"""
import collections
import os
import re
import shutil
import subprocess
import sys
import tempfile

TITLE = "frozen flight code: flash bytes on a Cortex-M4F (MicroPython 1.25 makemanifest + arm-none-eabi-gcc)"
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
QEMU = os.path.join(REPO, "build", "qemu")
MP = os.path.join(QEMU, "src", "micropython")
BUILD = os.path.join(QEMU, "build-MPS2_AN386")
# the image measured with CircuitPython 10.2.1 for PyCubed (boards/pycubed/firmware/README.md)
IMAGE_COMMIT = "d1907c8"
IMAGE_USED_B = 447256
IMAGE_COMMIT_FROZEN_B = 110691      # this benchmark's figure for that commit's staged set (2026-12-17)
REGION_B = 488 * 1024


def _cflags():
    # The QEMU build's own compile line for frozen_content.c (make -n), so the flags are the port's.
    env_cf = open(os.path.join(QEMU, "options.txt")).read()
    m = re.search(r"copt=(.*?) cflags=(.*)$", env_cf)
    copt, cflags = m.group(1), m.group(2)
    heap = int(re.search(r"heap=(\d+)", env_cf).group(1))
    here = os.path.join(REPO, "boards", "micropython", "qemu")
    cmd = ["make", "-n", "-C", os.path.join(MP, "ports", "qemu"), "BOARD=MPS2_AN386",
           "BOARD_DIR=" + os.path.join(here, "MPS2_AN386"), "BUILD=" + BUILD,
           "MPY_LIB_DIR=" + os.path.join(QEMU, "no-micropython-lib"), "USER_C_MODULES=" + os.path.join(QEMU, "usermods"),
           "FROZEN_MANIFEST=" + os.path.join(QEMU, "manifest.py"), "MICROPY_HEAP_SIZE=%d" % (heap * 1024),
           "COPT=" + copt, "CFLAGS_EXTRA=" + cflags]
    out = subprocess.run(cmd, capture_output=True, text=True).stdout
    for line in out.splitlines():
        if line.startswith("arm-none-eabi-gcc") and "frozen_content.c" in line and " -c " in line:
            return line.split(" || ")[0]
    raise RuntimeError("frozen_flash: no compile line for frozen_content.c in `make -n` of the QEMU port")


def frozen_size(staged_dir, work):
    """Freeze ``staged_dir`` and compile it -> (text bytes, {section: bytes})."""
    b = os.path.join(work, "build")
    os.makedirs(b)
    os.symlink(os.path.join(BUILD, "genhdr"), os.path.join(b, "genhdr"))
    man = os.path.join(work, "manifest.py")
    with open(man, "w") as f:
        f.write("freeze(%r)\n" % staged_dir)
    c = os.path.join(work, "frozen_content.c")
    port = os.path.join(MP, "ports", "qemu")
    subprocess.run([sys.executable, os.path.join(MP, "tools", "makemanifest.py"), "-o", c,
                    "-v", "MPY_DIR=" + MP, "-v", "PORT_DIR=" + port,
                    "-v", "MPY_LIB_DIR=" + os.path.join(QEMU, "no-micropython-lib"),
                    "-b", b, "-f-march=armv7emsp", man], check=True, capture_output=True, text=True, cwd=port)
    obj = os.path.join(work, "frozen_content.o")
    line = _cflags()
    line = re.sub(r"-MD -MF \S+", "", line)
    line = re.sub(r"-o \S+frozen_content\.o \S+frozen_content\.c", "-o %s %s" % (obj, c), line)
    subprocess.run(line, shell=True, check=True, capture_output=True, text=True, cwd=port)
    sizes = collections.Counter()
    out = subprocess.run(["arm-none-eabi-size", "-A", obj], capture_output=True, text=True, check=True).stdout
    for row in out.splitlines():
        p = row.split()
        if len(p) >= 2 and p[0].startswith(".") and p[1].isdigit():
            sizes[p[0]] += int(p[1])
    text = sum(v for k, v in sizes.items() if k.startswith((".text", ".rodata")))
    return text, sizes


def _per_module(sizes, adcs_mods, top_mods):
    # Sections of mpy-tool's output are named <kind>_<module path with _>_<object>, e.g.
    # .rodata.fun_data_adcs_mekf_models_jacobian: longest module name first.
    names = sorted([("adcs_" + n, "adcs/" + n) for n in adcs_mods] + [(n, n) for n in top_mods],
                   key=lambda x: -len(x[0]))
    per = collections.Counter()
    for sec, v in sizes.items():
        body = sec.split(".", 2)[-1]
        for k in ("const_obj_table_data_", "const_qstr_table_data_", "fun_data_", "raw_code_", "proto_fun_",
                  "frozen_module_", "children_", "const_obj_", "const_table_data_"):
            if body.startswith(k):
                body = body[len(k):]
                break
        for key, label in names:
            if body == key or body.startswith(key + "_"):
                per[label] += v
                break
        else:
            per["(strings, qstr pool, tables)"] += v
    return per


def _stage_at(commit, out):
    # the staged set of another commit, by its own firmware_stage.py (git worktree-free: archive)
    tree = os.path.join(out, "tree")
    os.makedirs(tree)
    arc = subprocess.run(["git", "-C", REPO, "archive", commit, "firmware", "boards/pycubed", "ground/firmware_stage.py",
                          "ground/__init__.py"], capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", tree], input=arc, check=True)
    dst = os.path.join(out, "staged")
    subprocess.run([sys.executable, "-c", "import sys; sys.path.insert(0, %r); from ground import firmware_stage as F; "
                    "F.stage(%r)" % (tree, dst)], check=True, cwd=tree)
    return dst


def run(args):
    if not os.path.exists(os.path.join(BUILD, "genhdr")) or shutil.which("arm-none-eabi-gcc") is None:
        print("  frozen_flash: needs the QEMU build (make device-qemu) and arm-none-eabi-gcc")
        return
    from ground import firmware_stage

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        here = os.path.join(tmp, "head")
        os.makedirs(here)
        staged = os.path.join(here, "staged")
        firmware_stage.stage(staged)
        text, sizes = frozen_size(staged, here)
        rows.append(("HEAD", text, sizes, staged))
        base = os.environ.get("ADCS_FROZEN_BASE", IMAGE_COMMIT)
        try:
            bdir = os.path.join(tmp, "base")
            os.makedirs(bdir)
            bst = _stage_at(base, bdir)
            btext, bsizes = frozen_size(bst, bdir)
            rows.append((base, btext, bsizes, bst))
        except (subprocess.CalledProcessError, OSError) as e:
            print("  (base commit %s not measured: %s)" % (base, e))
        for name, text, sizes, st in rows:
            print("  %-8s frozen flight code: %7d B of flash (text + rodata of frozen_content.o)" % (name, text))
        head = rows[0]
        mods = sorted(os.path.splitext(f)[0] for f in os.listdir(os.path.join(head[3], "adcs")) if f.endswith(".py"))
    per = _per_module(head[2], mods, ["adcs_board", "bmx160", "drv8830", "tsl2561", "pycubed_def", "i2cdev",
                                      "adcs_main"])
    print("  largest parts at HEAD:")
    for n, v in per.most_common(12):
        print("    %-32s %7d B" % (n, v))
    if len(rows) > 1 and rows[1][0] == IMAGE_COMMIT:
        d = head[1] - rows[1][1]
        used = IMAGE_USED_B + d
        print("  image: %d B measured at %s + %+d B = %d B of the %d B region (%d B free)"
              % (IMAGE_USED_B, IMAGE_COMMIT, d, used, REGION_B, REGION_B - used))
