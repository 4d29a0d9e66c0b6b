"""The Cortex-M4F build (MicroPython ports/qemu MPS2-AN386 + ulab, flight code frozen) runs the
flight code under QEMU instruction counting, and its counts measure work.

Needs build/qemu/firmware.elf: `make test` builds it first (`make device-qemu`), so in CI this
never skips; run by hand without the build it fails with that instruction.  Figures are in
`adcs bench --only cycles`; nothing here is a timing threshold.
"""
import os

import pytest

from boards.micropython.qemu import host


@pytest.fixture(scope="module", autouse=True)
def _built():
    if not os.path.isfile(host.ELF):
        pytest.fail("%s missing: build it with `make device-qemu` (make test does)" % host.ELF)


def test_clock_counts_instructions_exactly():
    # a machine-code loop of exactly 2 instructions per iteration, at 4 lengths: the clock must
    # give a slope of 2 (it would be 2/40 or 80 with a wrong timer rate or icount shift)
    v = host.call("validate")
    spin = v["spin"]
    (n0, c0), (n1, c1) = spin[0], spin[-1]
    slope = (c1 - c0) / float(n1 - n0)
    assert abs(slope - 2.0) < 1e-4, spin
    for n, c in spin:
        assert abs(c - 2 * n) <= 2000, (n, c)          # fixed call + clock-read overhead only
    # an empty Python loop costs the same per iteration at 1e3, 1e4 and 1e5 iterations
    per = [c / float(n) for n, c in v["loop"]]
    assert per[0] > 20 and max(per) / min(per) < 1.01, v["loop"]


def test_flight_cycle_runs_and_count_scales_with_work():
    # one flight cycle with the 6-state MEKF and with the 33-state simultaneous filter: both run
    # in the intended mode without faults, count positive instructions, and the 33-state
    # cycle costs clearly more than the 6-state one
    small = host.call("cycle", "MEKF", n=3, n_wrapped=1)
    big = host.call("cycle", "DIODE_CAL_33", n=3, n_wrapped=1)
    for r, mode, n in ((small, "MEKF", 6), (big, "DIODE_CAL", 33)):
        assert set(r["modes"]) == {mode}, r["modes"]
        assert r["n_states"] == n
        assert r["faults"] == 0 and r["mem_errors"] == 0 and r["rejected"] == 0, r["events"]
        assert all(c > 0 for c in r["cycles"]), r["cycles"]
        # the breakdown saw the estimator's predict and update inside the cycle
        assert any(p.endswith("estimator: predict") for p in r["parts"]), sorted(r["parts"])
        assert any(p.endswith("estimator: update") for p in r["parts"]), sorted(r["parts"])
    ms = sorted(small["cycles"])[1]
    mb = sorted(big["cycles"])[1]
    assert mb > 1.25 * ms, (small["cycles"], big["cycles"])   # 6.4 M vs 3.5 M (bench)


# Bytes the flight allocates per cycle (micropython.mem_total around ADCS.step, the synthetic
# board's own share taken out), a ratchet like the frozen-import one: measured + ~8 %.  Garbage is
# what forces automatic collections (~0.6 M instructions each) and cuts up the heap; the
# allocation-free IGRF recursion and reads by unpacking took the 33-state cycle from 180 to 134 KiB.
ALLOC_RATCHET_KIB = {"DETUMBLE": 15, "DIODE_CAL_33": 145}   # measured 12.3-13.7 and 134.2


def test_cycle_allocation_within_its_ratchet():
    for name, kib in ALLOC_RATCHET_KIB.items():
        r = host.call("cycle", name, n=3, n_wrapped=1)
        assert r["faults"] == 0 and r["mem_errors"] == 0, r["events"]
        got = max(r["alloc_bytes"]) / 1024.0
        assert 0 < got <= kib, "%s cycle allocates %.1f KiB > %d" % (name, got, kib)


def test_counts_are_deterministic():
    # the emulator is deterministic: the same cycle on a fresh boot counts the same instructions
    a = host.call("cycle", "DETUMBLE", n=2, n_wrapped=1)
    b = host.call("cycle", "DETUMBLE", n=2, n_wrapped=1)
    assert a["cycles"] == b["cycles"] and a["init_instr"] == b["init_instr"]
    assert set(a["modes"]) == {"DETUMBLE"}


def test_device_error_names_the_failure():
    with pytest.raises(host.DeviceError, match="ZeroDivisionError"):
        host.run("1 / 0\n")
