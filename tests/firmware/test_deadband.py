"""adcs.deadband (the coil dead-band sigma-delta modulator) on the strict twin, against
independent float64 references (numpy sums, scipy rotations)."""
import math

import numpy as onp
import pytest
from scipy.spatial.transform import Rotation

from adcs.deadband import Deadband

DB = 0.0068                       # the PyCubed coils' DRV8830 VSET 6 (A m^2)
MMAX = [0.07, 0.07, 0.07]


def test_zero_dead_band_passes_the_demand_through():
    mod = Deadband(0.0, MMAX)
    out = [9.0, 9.0, 9.0]
    mod.apply([1e-3, -2e-3, 3e-3], 0.5, None, out)
    assert out == [5e-4, -1e-3, 1.5e-3]


def test_a_steady_demand_below_the_dead_band_is_delivered_on_average_and_never_inside_it():
    for leak in (1.0, 0.95):
        mod = Deadband(DB, MMAX, leak=leak)
        demand = [2.0e-3, -1.0e-3, 5.0e-3]
        got = onp.zeros(3)
        out = [0.0, 0.0, 0.0]
        n = 600
        for _ in range(n):
            mod.apply(demand, 1.0, None, out)
            for i in range(3):
                assert out[i] == 0.0 or abs(out[i]) >= DB          # nothing inside the dead band
            got += out
        mean = got / n
        if leak == 1.0:                   # lossless: the average is the demand to DB / n
            assert onp.allclose(mean, demand, atol=DB / n * 1.01)
        else:                             # the leak forgets some of it, by design
            assert onp.all(onp.abs(mean) > 0.6 * onp.abs(demand)) and onp.all(onp.abs(mean) <= onp.abs(demand) + 1e-12)
            assert onp.all(onp.sign(mean) == onp.sign(demand))


def test_demand_is_carried_in_inertial_space_on_a_spinning_body():
    # A demand fixed in inertial space (x_N), a body spinning at 6 deg/s about z: delivered over
    # many cycles, the dipole resolved in inertial axes points along x_N.  Without the rate (a
    # per-axis integrator) it arrives rotated about the spin axis.
    w = onp.radians([0.0, 0.0, 6.0])
    want = onp.array([3.0e-3, 0.0, 0.0])
    errs = {}
    for use_rate in (True, False):
        mod = Deadband(DB, MMAX, leak=0.95)
        tot = onp.zeros(3)
        out = [0.0, 0.0, 0.0]
        for k in range(1200):
            R = Rotation.from_rotvec(w * k)                  # body -> inertial at cycle k
            m_b = R.inv().apply(want)
            mod.apply([float(x) for x in m_b], 1.0, [float(x) for x in w] if use_rate else None, out)
            tot += R.apply(onp.array(out))
        ang = math.degrees(math.atan2(math.hypot(tot[1], tot[2]), tot[0]))
        errs[use_rate] = ang
        if use_rate:
            assert ang < 5.0 and onp.linalg.norm(tot / 1200) > 0.6 * onp.linalg.norm(want)
    assert errs[False] > 2.0 * errs[True]


def test_saturation_and_reset():
    mod = Deadband(DB, [0.01, 0.01, 0.01], leak=1.0)
    out = [0.0, 0.0, 0.0]
    mod.apply([0.05, 0.0, 0.0], 1.0, None, out)
    assert out[0] == 0.01                    # clipped to the axis limit, the rest carried
    mod.reset()
    mod.apply([1e-3, 0.0, 0.0], 1.0, None, out)
    assert out[0] == 0.0                     # nothing carried after a reset


@pytest.mark.parametrize("args", [(-1e-3, MMAX), (0.08, MMAX), (DB, MMAX, 1.5), (DB, MMAX, 0.95, 0.0)])
def test_bad_parameters_raise(args):
    with pytest.raises(ValueError, match="Deadband"):
        Deadband(*args)
