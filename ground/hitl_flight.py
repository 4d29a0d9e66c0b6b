"""The UNCHANGED flight code (firmware/code.py on the desktop twin's strict
shim) flying inside the emulated light box (issue #13 item 3).

The twin's board (boards/twin/adcs_board.py) drives a simulator object; here
that object is :class:`BoxSim`, which routes everything through the box:

* the satellite's diodes see the box's six LEDs (``EmulatedBox``), each from
  its face direction with the diode's true normal and scale (so the "Sun" is
  the thesis's six face lamps, not a collimated source: a real limit of this
  testbed that the flight's Sun vector shows);
* its magnetometer reads the Helmholtz field the host set (true sensor model
  of the simulator: T, bias);
* its gyro and position come from the truth simulator (uplinked: the box
  cannot turn the satellite, thesis §4.2);
* its coil command becomes the dipole the box magnetometers see; the host
  loop estimates it from them and feeds the estimate into the dynamics.

Time: ``wait_until`` steps the host loop (one box step = ``loop.dt``).
"""
from __future__ import annotations

import numpy as np

from ground.hitl_box import EmulatedBox
from ground.hitl_link import LinkError, ProtocolVersionError
from ground.hitl_loop import FACE_NORMALS, HitlLoop


class HitlStopped(BaseException):
    """The box link is gone for good.  A BaseException, so the flight loop's
    fault isolation (``except Exception``) lets it through to the runner."""


class _Meas:
    def __init__(self, **kw):
        self.__dict__.update(kw)


class BoxSim:
    """A ``sim.Simulator`` look-alike for the twin board, backed by the box."""

    def __init__(self, loop: HitlLoop, box: EmulatedBox):
        self.loop = loop
        self.box = box
        self.sim = loop.sim
        self.dt_s = loop.dt
        self.coils = self
        self.i = 0
        self.flight_dipole = np.zeros(3)

    def __getattr__(self, name):          # truth(), orbit_period_s, ... of the real simulator
        return getattr(self.sim, name)

    @property
    def t_ns(self):
        return self.sim.t_ns

    def read_sensors(self):
        s = self.sim.read_sensors()
        tr = self.sim.truth()
        b_box = self.box.satellite_field_uT()
        mag = np.asarray(tr.mag_T) @ b_box + np.asarray(tr.mag_bias_uT)
        lux = self.box.diodes_lux()
        cosines = np.clip(np.asarray(tr.diode_normals) @ FACE_NORMALS.T, 0, None)    # diode j, LED k
        sun = np.asarray(tr.diode_C) * (cosines @ lux) / self.loop.led_cal.am0_lux
        return _Meas(t_ns=s.t_ns, gyro_rad_s=s.gyro_rad_s, mag_uT=mag, sun=sun, pos_eci_km=s.pos_eci_km,
                     sun_saturated=None)

    # the board's coil interface
    def command(self, m):
        self.flight_dipole = np.asarray(m, float)
        self.box.sat_dipole = self.flight_dipole.copy()
        self.box.push_fields()

    def coils_off(self):
        self.command([0.0, 0.0, 0.0])

    def step(self, dt_s, dipole=None):
        n = max(1, int(round(dt_s / self.loop.dt)))
        k = 0
        while k < n:
            try:
                self.loop.step(self.t0_wall, self.i)
            except ProtocolVersionError:
                raise
            except LinkError as e:
                self.loop.events.append(f"step {self.i}: link error: {e}")
                if not self.loop._reconnect():
                    raise HitlStopped(f"link lost at step {self.i} ({e})") from e
                continue                       # redo the step on the new session
            self.i += 1
            k += 1
            if self.bar is not None:
                self.bar.update(1)

    t0_wall = 0.0
    bar = None


def box_after_actuate(tsim):
    """The HitlLoop hook for the emulated box: once the firmware has set the
    DACs, write the new fields and wait one magnetometer sample."""
    def after(loop, codes):
        for a, c in zip("XYZ", codes):
            code = 2048 + int(c)
            if tsim.dac_codes().get(a) != code:
                tsim.wait_for("DAC", lambda e, a=a, code=code: e["axis"] == a and e["code"] == code)
        loop_box = getattr(loop, "box", None)
        if loop_box is not None:
            loop_box.push_fields()
        tsim.sleep_sim(0.015)
    return after


def run_flight_in_box(loop: HitlLoop, box: EmulatedBox, duration_s: float, config=None, log=None,
                      progress: bool = False):
    """Fly firmware/code.py's ``main`` for duration_s of simulated time with
    its board in the box.  Returns (board, lines of the flight log, status)."""
    from boards.twin import shimpath
    shimpath.activate()
    from adcs import config as fconfig
    from boards.twin.adcs_board import Board, MissionComplete
    from boards.twin.mission import load_code_module

    import time
    bsim = BoxSim(loop, box)
    loop.box = box
    loop.true_dipole = lambda: bsim.flight_dipole.copy()
    loop._open()
    loop.calibrate_offsets()
    bsim.t0_wall = time.monotonic()
    cfg = fconfig.Config(dict({"cal_path": ""}, **(config or {})))
    board = Board(bsim, duration_s=duration_s)
    lines = []
    code = load_code_module()
    status = "completed"
    from tqdm import tqdm
    bsim.bar = tqdm(total=int(round(duration_s / loop.dt)), unit="step", desc="hitl flight", disable=not progress)
    try:
        code.main(board=board, cfg=cfg, log=log if log is not None else lines.append)
    except MissionComplete:
        pass
    except HitlStopped as e:
        status = f"stopped: {e}"
    finally:
        bsim.bar.close()
        if loop.link:
            loop.link.close()
    return board, lines, status
