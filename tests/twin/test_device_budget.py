"""The board's memory budget on the device interpreter (issue 11, item 4), as behaviour: the flight
code frozen into the 32-bit MicroPython 1.25 + ulab 6.5.3 build (``make device``).

* The 33-state simultaneous-filter short mission (boards/twin/recorder.SHORT_MISSIONS, DIODE_CAL
  into POINTING) flies in a 110 KiB heap, the issue's target, equal to the twin cycle by cycle
  (so no update was skipped for want of memory).  The smallest heap it needs is a benchmark figure
  (``adcs bench --only device_heap``), not asserted here.
  It flies, equal to the twin, in heaps a few hundred bytes to 2 KiB smaller too: a run that fits
  only one layout of its blocks has no margin (CI's machine had 96 B less free heap than ours,
  and the albedo's 768 B transient then found no hole at cycle 461; a calibration save's
  1,084 B slot read failed in other layouts).
* The models that run every cycle do not flood the heap: the IGRF's Legendre recursion allocates
  nothing, a whole field_eci call stays under 8 KB (29.7 KB before the recursion moved to float32
  array.array buffers), and a 33-state filter step (predict + update) allocates no block larger
  than the FCt rows: it flies in a heap whose free space is cut into 2 KiB holes; the on-board
  albedo model runs in a heap cut into 512 B holes.
"""
import subprocess

from boards.micropython import interp
from boards.twin import replay_compare as rc
from boards.twin.recorder import record_short_in_subprocess
from tests.twin.devinterp import device_exe

TARGET_HEAP = 110 * 1024       # issue 11: the full mission with the 33-state filter in <= 110 KiB
# the same tape in heaps shifted by sizes that are not multiples of each other: other block layouts
LAYOUT_SHIFTS = (208, 592, 1296, 2080)


def test_33_state_mission_flies_in_the_110_kib_target_heap(tmp_path):
    device_exe(frozen=True)
    tape, twin_out = str(tmp_path / "mission.tape"), str(tmp_path / "twin.out")
    s = record_short_in_subprocess("33-state", tape, twin_out)
    assert not s["config_errors"] and s["faults"] == 0, s
    assert "POINTING" in [p["mode"] for p in s["timeline"]], s["timeline"]
    dev_out = str(tmp_path / "device.out")
    r = interp.replay(tape, dev_out, form="frozen", heap=TARGET_HEAP)
    assert r.ok, "replay in %d KiB ended %s:\n%s" % (TARGET_HEAP // 1024, r.status, r.stdout[-2000:])
    dev = rc.read(dev_out)
    twin = rc.read(twin_out)
    diff = rc.compare(twin, dev)
    assert diff is None, "in a %d KiB heap: %s" % (TARGET_HEAP // 1024, diff)
    assert int(dev.mem_errors[-1]) == 0
    for shift in LAYOUT_SHIFTS:
        r = interp.replay(tape, dev_out, form="frozen", heap=TARGET_HEAP - shift)
        assert r.ok, "replay in %d B (110 KiB - %d) ended %s:\n%s" % (
            TARGET_HEAP - shift, shift, r.status, r.stdout[-2000:])
        diff = rc.compare(twin, rc.read(dev_out))
        assert diff is None, "in %d B (110 KiB - %d): %s" % (TARGET_HEAP - shift, shift, diff)


PROBE = r"""
import gc, micropython
from ulab import numpy as np
from adcs.igrf import IGRF
from adcs.mekf import MEKF
mt = micropython.mem_total
m = IGRF(10, path=%(igrf)r)
r = np.array([6000.0, 2000.0, 1500.0])
out = np.zeros(3)
t = 820000000 * 1000000000
m.field_eci(r, t, out)
leg = m._legendre
gc.collect()
b = mt()
leg(0.3, 0.95)
print("LEGENDRE", mt() - b)
b = mt()
m.field_eci(r, t, out)
print("FIELD", mt() - b)
# a 33-state filter, then the free heap cut into 2 KiB holes between live 2 KiB blocks
f = MEKF({"mode": "simultaneous"})
B = np.array([20.0, -5.0, 30.0])
s_N = np.array([0.6, 0.0, 0.8])
g = np.array([0.01, -0.02, 0.015])
f.set_attitude(np.array([0.9, 0.1, -0.3, 0.2]))
hm, Hm, hs, Hs, rows = f.measurement_model(B, s_N, 1.0, None)
mag = hm + 0.2
sun = np.zeros(6)
for i in range(len(rows)):
    sun[rows[i]] = hs[i] + 0.005
hm = Hm = hs = Hs = None
for k in range(4):
    f.predict(g, 1.0)
    f.update(mag, sun, B, s_N, 1.0, None)
gc.collect()
blocks = []
try:
    while True:
        blocks.append(bytearray(2000))
except MemoryError:
    pass
for i in range(0, len(blocks), 2):
    blocks[i] = None            # every other 2 KB block freed: holes of ~2 KiB between live ones
gc.collect()
print("HOLES", len(blocks) // 2)
n0 = f.n_update
ok = 0
for k in range(6):
    f.predict(g, 1.0)
    ok += f.update(mag, sun, B, s_N, 1.0, None) == 1
print("STEPS", f.n, ok, f.n_update - n0, f.rejected["memory"])
"""


def test_models_and_filter_steps_allocate_small(tmp_path):
    exe = device_exe(frozen=True)
    code = PROBE % {"igrf": interp.FIRMWARE + "/lib/adcs/igrf14.txt"}
    p = subprocess.run([exe, "-X", "heapsize=160k", "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    got = {ln.split()[0]: ln.split()[1:] for ln in p.stdout.splitlines() if ln[:1].isupper()}
    assert int(got["LEGENDRE"][0]) == 0, p.stdout
    assert int(got["FIELD"][0]) < 8000, p.stdout
    n, ok, applied, mem = (int(x) for x in got["STEPS"])
    assert int(got["HOLES"][0]) > 10, p.stdout
    assert n == 33 and mem == 0 and ok == 6 and applied == 6, p.stdout


ALBEDO_PROBE = r"""
import gc
from ulab import numpy as np
from adcs.albedo import Albedo
a = Albedo()
normals = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])
nadir = np.array([0.3, -0.5, -0.812404])
sun = np.array([0.6, 0.0, 0.8])
out = np.zeros(6)
a.diode_albedo(normals, nadir, sun, 6921.0, out)
ref = [out[i] for i in range(6)]
gc.collect()
blocks = [None] * 400
n = 0
try:
    while n < 400:
        blocks[n] = bytearray(500)
        n += 1
except MemoryError:
    pass
for i in range(0, n, 2):
    blocks[i] = None            # every other block freed: holes of ~512 B between live ones
gc.collect()
print("HOLES", n // 2, gc.mem_free())
ok = 0
for k in range(20):
    try:
        a.diode_albedo(normals, nadir, sun, 6921.0, out)
        ok += [out[i] for i in range(6)] == ref
    except MemoryError:
        pass
blocks = None
print("ALBEDO", ok, sum(ref))
"""


def test_albedo_model_runs_in_a_heap_of_512_byte_holes():
    # Before the row-by-row form, its (6, 32) cosine transient (768 B) failed 20 of 20 calls here.
    exe = device_exe(frozen=True)
    p = subprocess.run([exe, "-X", "heapsize=160k", "-c", ALBEDO_PROBE], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    got = {ln.split()[0]: ln.split()[1:] for ln in p.stdout.splitlines() if ln[:1].isupper()}
    assert int(got["HOLES"][0]) > 50 and int(got["HOLES"][1]) > 40000, p.stdout
    assert int(got["ALBEDO"][0]) == 20 and float(got["ALBEDO"][1]) > 0.0, p.stdout
