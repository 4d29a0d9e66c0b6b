"""``adcs_board.Board`` for the desktop twin: the truth simulator (``sim/``)
stepped in lock-step by ``wait_until`` (boards/README.md interface).

* ``read_*`` fill the caller's (ulab) arrays from ``sim.read_sensors()``; the
  sensors are sampled once per simulator instant (cached until time moves);
* ``set_dipole`` stores the command (the coils hold it), ``coils_off`` zeroes it;
* ``wait_until(t_ns)`` steps the simulator to ``t_ns`` (integer ns) with the
  held dipole, in steps of at most ``max_step_s``;
* after ``duration_s`` it raises :class:`MissionComplete`, which the runner
  (boards/twin/mission.py) catches; the flight loop never sees the end;
* ``on_cycle(adcs)``, if set, is called by the ADCS once per cycle (after its
  telemetry record) so the runner can log truth next to the flight estimates.
  The PyCubed board has no such attribute.
"""


class MissionComplete(BaseException):
    """Raised by wait_until once the configured mission duration is reached.

    A BaseException (like KeyboardInterrupt), so the flight loop's
    ``except Exception`` fault isolation lets it through to the runner."""


def _field(obj, name):
    if isinstance(obj, dict):
        return obj[name]
    return getattr(obj, name)


class Board:
    name = "twin"

    def __init__(self, sim=None, duration_s=None, scenario="pycubed_1u", seed=1, on_cycle=None,
                 max_step_s=1.0, position_available=True):
        if sim is None:
            from sim import Simulator, load_scenario
            sim = Simulator(load_scenario(scenario), seed=seed)
        self.sim = sim
        self.max_step_s = float(max_step_s)
        self.h_ns = int(round(float(getattr(sim, "dt_s", 1e-3)) * 1e9))   # integrator grid
        self.position_available = position_available
        self.on_cycle = on_cycle
        self._dipole = [0.0, 0.0, 0.0]
        self._exact = False                   # _dipole is a driver chain's output (drive_coils)
        self.dipole_cmd = [0.0, 0.0, 0.0]     # last set_dipole (what the flight asked for)
        self.coils_energised = False
        self._cache_t = None
        self._meas = None
        self.t0_ns = int(self._sensors_now()[0])
        self.t_end_ns = None if duration_s is None else self.t0_ns + int(round(duration_s * 1e9))
        self.n_reads = {"gyro": 0, "mag": 0, "sun": 0, "position": 0}
        self.sun_saturated = 0
        self.steps = 0

    # -- simulator access ---------------------------------------------------------
    def _sim_t_ns(self):
        t = getattr(self.sim, "t_ns", None)
        if t is None:
            return int(self._sensors_now()[0])
        return int(t() if callable(t) else t)

    def _sensors_now(self):
        t = getattr(self.sim, "t_ns", None)
        t = None if t is None else int(t() if callable(t) else t)
        if self._meas is None or t is None or t != self._cache_t:
            m = self.sim.read_sensors()
            tt = int(_field(m, "t_ns"))
            sat = getattr(m, "sun_saturated", None) if not isinstance(m, dict) else m.get("sun_saturated")
            self._meas = (tt, _field(m, "gyro_rad_s"), _field(m, "mag_uT"), _field(m, "sun"),
                          _field(m, "pos_eci_km"), sat)
            self._cache_t = tt if t is None else t
        return self._meas

    # -- the interface ----------------------------------------------------------------
    def time_ns(self):
        return self._sim_t_ns()

    @staticmethod
    def _fill(out, src, n):
        for i in range(n):
            out[i] = float(src[i])

    def read_gyro(self, out):
        self.n_reads["gyro"] += 1
        self._fill(out, self._sensors_now()[1], 3)
        return True

    def read_mag(self, out):
        self.n_reads["mag"] += 1
        self._fill(out, self._sensors_now()[2], 3)
        return True

    def read_sun(self, out):
        """Like the PyCubed board: ``sun_saturated`` bit j set for a diode at
        the sensor's clip level (only with the simulator's realism option)."""
        self.n_reads["sun"] += 1
        m = self._sensors_now()
        self._fill(out, m[3], 6)
        sat = 0
        if m[5] is not None:
            for j in range(6):
                if m[5][j]:
                    sat |= 1 << j
        self.sun_saturated = sat
        return True

    def read_position(self, out):
        self.n_reads["position"] += 1
        if not self.position_available:
            return False
        p = self._sensors_now()[4]
        if p is None:
            return False
        self._fill(out, p, 3)
        return True

    def set_dipole(self, m):
        for i in range(3):
            v = float(m[i])
            self._dipole[i] = v
            self.dipole_cmd[i] = v
        self.coils_energised = any(v != 0.0 for v in self._dipole)
        self._exact = False
        self._apply_dipole()
        return True

    def drive_coils(self, m_B):
        """The coils' dipole as produced by a board's own driver chain (boards/twin/driver_board.py),
        flown as is (sim CoilSet.drive), not quantised again."""
        for i in range(3):
            v = float(m_B[i])
            self._dipole[i] = v
            self.dipole_cmd[i] = v
        self.coils_energised = any(v != 0.0 for v in self._dipole)
        self._exact = self.coils_energised
        sim = self.sim
        if not self.coils_energised and hasattr(sim, "coils_off"):
            sim.coils_off()
        elif hasattr(getattr(sim, "coils", None), "drive"):
            sim.coils.drive(list(self._dipole))
        elif hasattr(sim, "coils"):
            sim.coils.command(list(self._dipole))
        self._meas = None
        return True

    def coils_off(self):
        self._dipole[0] = self._dipole[1] = self._dipole[2] = 0.0
        self.coils_energised = False
        self._exact = False
        self._apply_dipole()
        return True

    def _apply_dipole(self):
        # the simulator models coil leakage into the magnetometer, so it must
        # know the coil state *now*, not only at the next step
        sim = self.sim
        if not self.coils_energised and hasattr(sim, "coils_off"):
            sim.coils_off()
        elif hasattr(sim, "coils"):
            sim.coils.command(list(self._dipole))
        self._meas = None

    def wait_until(self, t_ns):
        t_ns = int(t_ns)
        end = self.t_end_ns
        target = t_ns if end is None or t_ns < end else end
        now = self._sim_t_ns()
        h_ns = self.h_ns
        max_n = max(1, int(self.max_step_s * 1e9) // h_ns)
        while now < target:
            # whole integrator steps; a target between grid points is reached
            # at the next grid point (ceil), as a real sleep would overshoot
            n = (target - now + h_ns - 1) // h_ns
            if n > max_n:
                n = max_n
            if self._exact:
                self.sim.step(n * h_ns / 1e9, list(self._dipole), exact=True)
            else:
                self.sim.step(n * h_ns / 1e9, list(self._dipole))
            self.steps += 1
            now = self._sim_t_ns()
            self._meas = None
            self._sync_clock()
        if end is not None and t_ns >= end:
            raise MissionComplete("mission duration reached at t = %d ns" % now)
        return True

    def _sync_clock(self):
        # the shim's board clock (time since power-on: the watchdog, time.monotonic under
        # patched_time) follows the simulator; an expired watchdog raises TwinReset here, in the
        # sleep, as it would fire on the device
        from boards.twin import shimpath
        c = shimpath.clock
        if c.simulated:
            dt = self._sim_t_ns() - self.t0_ns - c.now_ns()
            if dt > 0:
                c.advance(dt)

    def twin_idle(self, seconds):
        # the board is not running the flight code (booting after a reset): the simulator
        # goes on for ``seconds`` with the coils as they are.  MissionComplete at the end.
        self.wait_until(self._sim_t_ns() + int(seconds * 1e9))

    # -- twin extras (not on the PyCubed) ---------------------------------------------------
    def mem_free(self):
        """Device-heap estimate from the shim's accountant (bytes)."""
        try:
            from boards.twin import heap
            return int(heap.mem_free())
        except Exception:  # noqa: BLE001 - accountant absent or different
            return 0
