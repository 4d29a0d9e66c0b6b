"""Make DST an exact copy of SRC (files added, changed or removed), touching only what differs, so
that the firmware build stays incremental (boards/micropython/qemu/build.sh).

    python3 sync_tree.py SRC DST
"""
import filecmp
import os
import shutil
import sys


def sync(src, dst):
    os.makedirs(dst, exist_ok=True)
    want = set(os.listdir(src))
    for name in sorted(set(os.listdir(dst)) - want):
        p = os.path.join(dst, name)
        shutil.rmtree(p) if os.path.isdir(p) and not os.path.islink(p) else os.remove(p)
    for name in sorted(want):
        s, d = os.path.join(src, name), os.path.join(dst, name)
        if os.path.isdir(s):
            if os.path.exists(d) and not os.path.isdir(d):
                os.remove(d)
            sync(s, d)
        elif not (os.path.isfile(d) and filecmp.cmp(s, d, shallow=False)):
            shutil.copy2(s, d)


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__.strip().splitlines()[-1].strip())
    sync(sys.argv[1], sys.argv[2])
