"""adcs.diodecheck: a diode that reads dark where the attitude estimate puts the Sun on its face is
reported after N_CYCLES such cycles, and cleared when it reads the Sun again; cycles where the Sun
is not on the face, and healthy diodes with calibration and attitude errors and albedo, say
nothing.  Diode geometry: the thesis cube faces (+x, -x, +y, -y, +z, -z)."""
import math

import numpy as np

from ulab import numpy as unp

from adcs import diodecheck as D

NORMALS = unp.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])
C = unp.array([1.0, 0.95, 1.05, 1.0, 0.9, 1.1])


class Log:
    def __init__(self):
        self.events = []

    def event(self, eid, text):
        self.events.append(text)


def _reading(s_B, dead=None, rng=None, attitude_err_deg=3.0, c_err=0.15, albedo=0.2):
    """True signals: the Sun a few degrees from where the estimate says, C off by up to 15 %,
    albedo on the faces away from the Sun."""
    rng = rng or np.random.default_rng(0)
    a = math.radians(attitude_err_deg)
    s = np.asarray(s_B, float) + a * rng.standard_normal(3) / math.sqrt(3)
    s /= np.linalg.norm(s)
    n = np.array(NORMALS.tolist())
    c = np.array(C.tolist()) * (1 + c_err * rng.uniform(-1, 1, 6))
    I = c * np.maximum(0.0, n @ s) + albedo * np.maximum(0.0, -(n @ s)) * rng.uniform(0, 1, 6)
    if dead is not None:
        I[dead] = 0.0
    return unp.array(list(I))


def _sun(i):
    # the Sun turning slowly through the +x, +y, +z octant
    t = 0.01 * i
    v = np.array([math.cos(t), math.sin(t) * 0.7, 0.5 + 0.3 * math.sin(2 * t)])
    return unp.array(list(v / np.linalg.norm(v)))


def test_healthy_diodes_say_nothing():
    log = Log()
    dc = D.DiodeCheck(log)
    rng = np.random.default_rng(1)
    for i in range(2000):
        s = _sun(i)
        dc.check(_reading(s, rng=rng), s, C, NORMALS)
    assert log.events == [] and dc.bad == [False] * 6


def test_a_dead_diode_on_the_sunlit_face_is_reported_then_cleared():
    log = Log()
    dc = D.DiodeCheck(log)
    rng = np.random.default_rng(2)
    for i in range(200):
        s = _sun(i)
        dc.check(_reading(s, dead=0 if 20 <= i < 60 else None, rng=rng), s, C, NORMALS)
        if i == 20 + D.N_CYCLES - 2:
            assert log.events == []                      # not before N_CYCLES dark cycles
    assert len(log.events) == 2, log.events
    assert log.events[0].startswith("diode 0 dark in sunlight") and log.events[1].startswith("diode 0 reads the Sun again")
    assert dc.bad == [False] * 6


def test_a_dead_diode_facing_away_from_the_sun_is_not_judged():
    log = Log()
    dc = D.DiodeCheck(log)
    for i in range(150):
        s = _sun(i)
        dc.check(_reading(s, dead=1), s, C, NORMALS)    # -x: never lit (the Sun stays on +x)
    assert log.events == [] and dc.bad == [False] * 6
