"""Telecommand authentication cost (adcs/sha256.py, adcs/telecommand.py) on a Cortex-M4F: the
pure-Python SHA-256 (16-bit halves, for CircuitPython without hashlib) and the C hashlib of the
same image (MicroPython's, as CircuitPython's would be with hashlib on), counted under QEMU's
instruction counting on the ports/qemu image (boards/micropython/qemu/README.md; `make
device-qemu`).  Printed: instructions and bytes allocated per SHA-256 compression, per
HMAC-SHA256 of a SET_MODE frame (23 bytes MACed), per whole frame verified and executed
(CRC, MAC, counter, handler) and per rejected frame of each cheap class; the implied time at
120 MHz; then flash (.mpy sizes from the build's mpy-cross), the frozen resident heap of the
modules and a key (the 32-bit interpreter with the code frozen, `make device`: hashlib, no pure
engine, as in the pycubed_adcs image) and the heap of the pure engine from .mpy files (the stock
firmware's case).  The QEMU image freezes the pure engine too (adcs/sha256_soft.py, which the
flight image leaves out: ground/firmware_stage.py --with-fallbacks).

Figures only.  Run: ``adcs bench --only telecommand``.
"""
import os
import subprocess
import tempfile

TITLE = "telecommand authentication: SHA-256 / HMAC / frame cost (Cortex-M4F under QEMU, flash, heap)"
F_CPU_HZ = 120e6
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

DEVICE = r"""
import gc, qclock, micropython, json
from adcs import sha256 as S
from adcs import telecommand as T
from adcs import config

class Log:
    def event(self, eid, text):
        pass

class Tgt:
    def set_mode(self, m, why): pass
    def enter_safe(self, why): pass
    def request(self): pass

def cost(f, n):
    f()
    gc.collect()
    a0 = micropython.mem_total()
    t0 = qclock.ns()
    for i in range(n):
        f()
    t1 = qclock.ns()
    a1 = micropython.mem_total()
    return (t1 - t0) // n, (a1 - a0) // n

res = {}
key = bytes(range(32))
frame = bytes.fromhex(%r)
body = frame[2:2 + 23]
out = bytearray(32)
hp = S.HMAC(key, "pure")
sha = S._shared()
res["compress"] = cost(sha.compress, 5)
res["hmac_pure"] = cost(lambda: hp.digest_into(body, 0, len(body), out), 5)
try:
    hh = S.HMAC(key, "hashlib")
    res["hmac_hashlib"] = cost(lambda: hh.digest_into(body, 0, len(body), out), 5)
except ValueError:
    res["hmac_hashlib"] = None
for eng in ("pure", "hashlib"):
    if eng == "hashlib" and res["hmac_hashlib"] is None:
        continue
    tgt = Tgt()
    tc = T.Telecommand(Log(), None, tgt, tgt, tgt, tgt, config.Config(), key_path="/nokey", seq_path="/ro/seq.json")
    tc.keys = {3: S.HMAC(key, eng)}
    seq = [0]
    def accept():
        tc.last_seq = 0
        tc.feed(frame)
    res["frame_" + eng] = cost(accept, 3)
    res["accepted_" + eng] = tc.accepted
    bad = bytearray(frame)
    bad[-20] ^= 1
    bad[-2:] = T.crc16(bad, 2, len(bad) - 2).to_bytes(2, "little")
    bad = bytes(bad)
    res["forged_" + eng] = cost(lambda: tc.feed(bad), 3)
    noise = bytearray(frame)
    noise[5 + 7] ^= 4
    noise = bytes(noise)
    res["crc_" + eng] = cost(lambda: tc.feed(noise), 3)
    tc.last_seq = 10
    res["replay_" + eng] = cost(lambda: tc.feed(frame), 3)
    res["errors_" + eng] = tc.errors
print("QRESULT " + json.dumps(res))
"""


def _frame():
    import hashlib
    import hmac
    import sys

    sys.path.insert(0, os.path.join(REPO, "firmware", "lib"))
    from boards.twin import shimpath
    shimpath.activate()
    from adcs import telecommand as T

    key = bytes(range(32))
    return T.encode(T.SET_MODE, b"\x07", 3, 1, lambda b: hmac.new(key, b, hashlib.sha256).digest())


def _fmt(x):
    return "%.3f M" % (x / 1e6) if x >= 1e5 else "%d" % x


def run(args):
    from boards.micropython.qemu import host

    fr = _frame()
    if not os.path.isfile(host.ELF):
        print("   not run: %s is missing; build it with `make device-qemu`" % host.ELF)
    else:
        import json
        out = host.run(DEVICE % fr.hex(), timeout=900)
        line = [ln for ln in out.splitlines() if ln.startswith("QRESULT ")][0]
        r = json.loads(line[8:])
        print("   %-52s %14s %10s %12s" % ("", "instructions", "@120 MHz", "alloc bytes"))
        rows = [("SHA-256 compression, pure Python (one 64-byte block)", r["compress"]),
                ("HMAC-SHA256 of a SET_MODE frame (23 B), pure Python", r["hmac_pure"]),
                ("HMAC-SHA256 of the same, C hashlib", r["hmac_hashlib"])]
        for eng in ("pure", "hashlib"):
            if "frame_" + eng in r:
                rows += [("SET_MODE frame verified + executed (%s)" % eng, r["frame_" + eng]),
                         ("forged frame (MAC) rejected (%s)" % eng, r["forged_" + eng]),
                         ("noisy frame (CRC) rejected (%s)" % eng, r["crc_" + eng]),
                         ("replayed frame rejected (%s)" % eng, r["replay_" + eng])]
        for name, v in rows:
            if v is None:
                print("   %-52s %14s" % (name, "n/a (no hashlib)"))
            else:
                print("   %-52s %14s %8.2f ms %12d" % (name, _fmt(v[0]), v[0] / F_CPU_HZ * 1e3, v[1]))
        print("   (frame rows include the counter save, which fails fast here: the image has no writable drive)")
    # flash: .mpy sizes; heap: frozen resident
    from boards.micropython import interp
    cross = interp.mpy_cross()
    if cross:
        with tempfile.TemporaryDirectory() as d:
            for name in ("sha256", "sha256_soft", "telecommand"):
                dst = os.path.join(d, name + ".mpy")
                subprocess.run([cross, "-o", dst, os.path.join(REPO, "firmware", "lib", "adcs", name + ".py")],
                               check=True)
                print("   flash: adcs/%s.mpy %d bytes" % (name, os.path.getsize(dst)))
    free = "import gc\ndef free():\n    gc.collect()\n    gc.collect()\n    return gc.mem_free()\n"
    exe = interp.exe(frozen=True)
    if exe:
        # the frozen image has hashlib and no pure engine (ground/firmware_stage.py leaves
        # adcs/sha256_soft.py out): its keys are hashlib keys
        code = (free + "f0 = free()\nimport adcs.config, adcs.events, adcs.telemetry, adcs.calstore\nf1 = free()\n"
                "import adcs.telecommand\nf2 = free()\nimport adcs.sha256\nf3 = free()\n"
                "h = adcs.sha256.HMAC(bytes(32))\nf4 = free()\nh2 = adcs.sha256.HMAC(bytes(32))\n"
                "f5 = free()\nprint(f1 - f2, f2 - f3, f3 - f4, f4 - f5, h.engine)\n")
        p = subprocess.run([exe, "-X", "heapsize=256k", "-c", code], capture_output=True, text=True, timeout=60)
        a, b, c, e, eng = p.stdout.split()
        print("   heap (frozen, 32-bit): adcs.telecommand %s B resident; adcs.sha256 %s B (imported only with a key "
              "file); first key %s B, each further key %s B (%s engine); the receiver's buffer %d B"
              % (a, b, c, e, eng, 2 * 230))
    exe = interp.exe()
    if exe and cross:
        # the stock firmware (no hashlib): the drive's .mpy files and the pure engine
        with tempfile.TemporaryDirectory() as d:
            os.makedirs(os.path.join(d, "adcs"))
            for name in ("__init__", "sha256", "sha256_soft"):
                subprocess.run([cross, "-o", os.path.join(d, "adcs", name + ".mpy"),
                                os.path.join(REPO, "firmware", "lib", "adcs", name + ".py")], check=True)
            code = (free + "f0 = free()\nimport adcs.sha256\nf1 = free()\nh = adcs.sha256.HMAC(bytes(32), 'pure')\n"
                    "f2 = free()\nh2 = adcs.sha256.HMAC(bytes(32), 'pure')\nf3 = free()\nprint(f0 - f1, f1 - f2, f2 - f3)\n")
            p = subprocess.run([exe, "-X", "heapsize=256k", "-c", code], capture_output=True, text=True, timeout=60,
                               env=dict(os.environ, MICROPYPATH=d))
            a, b, c = (int(x) for x in p.stdout.split())
            print("   heap (.mpy on the drive, no hashlib, 32-bit): adcs.sha256 %d B; first key %d B (adcs.sha256_soft "
                  "and the shared pure engine + its states), each further key %d B" % (a, b, c))
