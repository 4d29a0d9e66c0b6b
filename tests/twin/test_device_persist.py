"""The persistent store (adcs/persist.py, adcs/calstore.py) on the device interpreter
(build/micropython/micropython: 32-bit MicroPython 1.25, CircuitPython's core), from the .py
files and frozen: torn writes at every byte, truncated copies, bit flips, both copies bad, the
NVM fallback (a bytearray standing for microcontroller.nvm, which the unix port lacks), a
seeded corpus of random slot files; the loader never raises and always returns the newest good
copy.  Runs in CI (make test builds the interpreter first)."""
import os
import random
import subprocess

import pytest

from boards.micropython import interp
from tests.twin.devinterp import device_exe

SCRIPT = r"""
import os
from adcs import calstore, persist
D = %(dir)r
n = D + "/rec"
def wr(p, b):
    f = open(p, "wb")
    f.write(b)
    f.close()
def rd(p):
    f = open(p, "rb")
    b = f.read()
    f.close()
    return b
persist.use_nvm(bytearray(b"\xff" * 8192))
assert persist.load(n)[0] is None
persist.save(n, b"old one", 1)
persist.save(n, b"good two", 1)
assert persist.load(n, 1) == (b"good two", None)
new = persist.encode(n, 1, 3, b"new three")
torn = 0
for cut in range(len(new)):
    wr(n + ".a", new[:cut])
    d, note = persist.load(n, 1)
    assert d == b"good two", cut
    assert "rec.a" in note
    torn += 1
wr(n + ".a", new)
assert persist.load(n, 1) == (b"new three", None)
good = rd(n + ".a")
flips = 0
for i in range(len(good)):
    b = bytearray(good)
    b[i] ^= 0x10
    wr(n + ".a", b)
    d, note = persist.load(n, 1)
    assert d == b"good two", i
    flips += 1
wr(n + ".a", b"")
wr(n + ".b", b"AR\x01")
d, why = persist.load(n, 1)
assert d is None and "empty" in why and "truncated" in why, why
# NVM fallback: the drive refuses (a directory where the slot file would be)
m = D + "/nv"
persist.save(m, b"drive", 1)
os.mkdir(m + ".b")
assert persist.save(m, b"nvm", 1) == "nvm"
assert persist.load(m, 1) == (b"nvm", None)
# calibration store
c = D + "/adcs_cal"
calstore.save(c, calstore.record(1, [1.0] * 9, [1.0] * 6, [0.5] * 6, [0.25] * 6))
r, note = calstore.load(c)
assert note is None and r["diode_eps"] == [0.25] * 6 and r["mag_params"] == [1.0] * 9
persist.save(c, b'{"mag_params": [1, 2]}', 1)
r, note = calstore.load(c)
assert r is None and "bad calibration record" in note
# the corpus: random slot contents, never an exception
k = 0
bad = 0
for line in rd(%(corpus)r).split(b"\n"):
    if not line:
        continue
    a, b = line.split(b" ")
    import binascii
    wr(D + "/fz.a", binascii.unhexlify(a))
    wr(D + "/fz.b", binascii.unhexlify(b))
    try:
        d, note = persist.load(D + "/fz", 1)
        e, note2 = calstore.load(D + "/fz")
        if not ((d is None and note) or isinstance(d, bytes)):
            bad += 1
        k += 1
    except Exception as ex:
        print("CRASH", type(ex).__name__, ex)
        bad += 1
print("OK", torn, flips, k, bad)
"""


def _corpus(n, seed=15):
    # random bytes, and real records with bytes flipped / cut, as hex pairs (one per line)
    rng = random.Random(seed)
    import sys
    sys.path.insert(0, os.path.join(interp.REPO, "firmware", "lib"))
    from adcs import persist
    lines = []
    for i in range(n):
        pair = []
        for _ in range(2):
            if rng.random() < 0.5:
                b = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 80)))
            else:
                b = bytearray(persist.encode("/fz", rng.choice((1, 1, 2)), rng.randrange(2 ** 32),
                                             bytes(rng.randrange(256) for _ in range(rng.randrange(0, 40)))))
                for _ in range(rng.randrange(0, 3)):
                    b[rng.randrange(len(b))] = rng.randrange(256)
                b = bytes(b[:rng.randrange(len(b) + 1)]) if rng.random() < 0.3 else bytes(b)
            pair.append(b.hex() or "")
        lines.append("%s %s" % tuple(pair))
    return "\n".join(lines) + "\n"


CORPUS = 300


@pytest.mark.parametrize("frozen", [False, True])
def test_store_on_the_device_interpreter(tmp_path, frozen):
    exe = device_exe(frozen=frozen)
    corpus = tmp_path / "corpus.txt"
    corpus.write_text(_corpus(CORPUS))
    work = tmp_path / "d"
    work.mkdir()
    env = dict(os.environ)
    if frozen:
        env["MICROPYPATH"] = ".frozen:" + os.path.join(interp.REPO, "boards", "twin", "mpy_ulab")
    else:
        env["MICROPYPATH"] = os.path.join(interp.REPO, "firmware", "lib")
    code = SCRIPT % {"dir": str(work), "corpus": str(corpus)}
    p = subprocess.run([exe, "-X", "heapsize=256k", "-c", code], capture_output=True, text=True, timeout=300,
                       env=env)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    last = p.stdout.strip().splitlines()[-1].split()
    assert last[0] == "OK" and int(last[1]) == int(last[2]) == 27, p.stdout[-500:]   # every byte of a 27-byte copy
    assert int(last[3]) == CORPUS and int(last[4]) == 0, p.stdout[-2000:]
