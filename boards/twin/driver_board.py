"""The PyCubed's own board module and chip drivers flying the twin: register-level fakes of the
BMX160, the six TSL2561 and the six DRV8830, fed by the truth simulator (desktop side).

    adcs mission --board drivers ...                  # the option (ground/cmd_mission.py)
    run_mission(..., board_wrapper=drivers_wrapper)   # the same from Python

What the flight code talks to is ``boards/pycubed/adcs_board.py``'s ``Board`` with the drivers
the PyCubed runs (``bmx160.py``, ``tsl2561.py``, ``drv8830.py``, ``i2cdev.py``), on the twin
shim's ``busio.I2C`` (locking and the transfer calls checked as CircuitPython does them) at the
thesis 1U's buses and addresses (``pycubed_def.py``).  Behind each address is a fake chip whose
registers hold what the simulator says at that instant, in the chip's own encoding:

* BMX160 (0x68 on I2C1): chip id 0xD8; gyro DATA 0x0C..0x11 as int16 LSBs of the configured
  range, magnetometer DATA 0x04..0x09 as the BMM150's left-justified 13/13/15-bit words, both in
  the chip frame (the body-frame truth sensors rotated by ``DCM_BS``^T, rounded, clipped; a field
  beyond the range reads as the overflow word);
* TSL2561 (README diode order): part id 0x5x; CH0 = signal x ``SUN_COUNTS_AM0``, CH1 = 0.25 CH0
  (the IR share), rounded, at the integration time's clip level when the simulator marks the
  diode saturated;
* DRV8830: the CONTROL register's VSET and IN bits become the coil voltage (datasheet: 4 x 1.285
  V x VSET / 64, IN1 forward, IN2 reverse, coast and brake 0 V); each axis's dipole is the sum of
  its two coils (each half of ``COIL_DIPOLE_MAX_AM2`` at ``COIL_VMAX``), rotated into the body
  frame, and that is the dipole the simulator flies, as is (``sim`` ``CoilSet.drive``: the
  simulator's own per-body-axis DRV8830 model is not applied a second time).  So the flight's
  dipole reaches the simulator through the driver's 64-step quantisation and dead band, once.

Time is the simulator's: the board's ``monotonic_ns`` is the twin's clock and its ``sleep``
steps the simulator (the drivers' start-up waits included).  Position: the PyCubed build has no
GPS, and its ``read_position`` returns False; here the twin's position is passed through (as an
uplinked or GPS fix would give it), because the option is about the sensor and actuator drivers,
so the missions stay comparable with the twin board's.
"""
import importlib.util
import os
import sys

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PYCUBED = os.path.join(REPO, "boards", "pycubed")

TSL_IR_SHARE = 0.25
_TSL_CLIP = (4900, 37000, 65000)            # CH0/CH1 counts at which the driver calls it saturated
_DRV_VOLTS_PER_STEP = 4 * 1.285 / 64.0     # DRV8830 datasheet: V_OUT = 4 x V_REF x VSET / 64


_LAST = None             # the DriverBoard that holds the shim's I2C pins


def _load_pycubed():
    """boards/pycubed/adcs_board.py as module ``pycubed_adcs_board`` (its drivers importable)."""
    if PYCUBED not in sys.path:
        sys.path.append(PYCUBED)             # last: nothing else is shadowed by the driver names
    name = "pycubed_adcs_board"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, os.path.join(PYCUBED, "adcs_board.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    sys.modules[name] = mod
    return mod


def _i16(v):
    return -32768 if v < -32768 else (32767 if v > 32767 else v)


def _put16(regs, reg, value):
    value &= 0xFFFF
    regs[reg] = value & 0xFF
    regs[reg + 1] = value >> 8


def _mat_t_vec(dcm, v):
    # dcm^T v for nested 3x3 tuples
    return [dcm[0][i] * v[0] + dcm[1][i] * v[1] + dcm[2][i] * v[2] for i in range(3)]


def _mat_vec(dcm, v):
    return [dcm[i][0] * v[0] + dcm[i][1] * v[1] + dcm[i][2] * v[2] for i in range(3)]


def make_chips(busio, source, D):
    """The fake chip classes on the shim's ``busio.RegisterDevice``; ``source`` gives the
    simulator's values (DriverBoard), ``D`` is pycubed_def."""

    class BMX160(busio.RegisterDevice):
        def __init__(self):
            super().__init__(D.IMU_ADDRESS, size=256)
            self.regs[0x00] = 0xD8
            self.reads = 0

        def on_read(self, reg):
            if reg == 0x0C:                     # gyro burst
                self.reads += 1
                w = _mat_t_vec(D.DCM_BS_GYRO, source.gyro())
                for i in range(3):
                    _put16(self.regs, 0x0C + 2 * i, _i16(int(round(w[i] / D.GYRO_LSB_RAD_S))))
            elif reg == 0x04:                   # magnetometer burst (BMM150 words)
                self.reads += 1
                b = _mat_t_vec(D.DCM_BS_MAG, source.mag())
                for i, (lsb, bits, shift) in enumerate(((D.MAG_XY_LSB_UT, 13, 3), (D.MAG_XY_LSB_UT, 13, 3),
                                                        (D.MAG_Z_LSB_UT, 15, 1))):
                    lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
                    n = int(round(b[i] / lsb))
                    n = lo if n <= lo or n > hi else n        # out of range: the overflow word
                    _put16(self.regs, 0x04 + 2 * i, n << shift)
            return None

        def on_write(self, reg, value):
            if reg != 0x00:                     # chip id is read-only
                self.regs[reg] = value

    class TSL2561(busio.RegisterDevice):
        def __init__(self, address, j):
            super().__init__(address, size=256)
            self.j = j
            self.regs[0x8A] = 0x50              # ID, read as COMMAND | 0x0A
            self.reads = 0

        def on_read(self, reg):
            if reg == 0xAC:                     # COMMAND | WORD | CHAN0_LOW: CH0, CH1
                self.reads += 1
                sig, sat = source.sun(self.j)
                clip = _TSL_CLIP[D.SUN_INTEGRATION]
                ch0 = clip if sat else min(65535, max(0, int(round(sig * D.SUN_COUNTS_AM0[self.j]))))
                ch1 = min(65535, int(round(TSL_IR_SHARE * ch0)))
                _put16(self.regs, 0xAC, ch0)
                _put16(self.regs, 0xAE, ch1)
            return None

    class DRV8830(busio.RegisterDevice):
        def __init__(self, address, k):
            super().__init__(address, size=2)
            self.k = k
            self.writes = 0

        def volts(self):
            c = self.regs[0]
            mode = c & 0x03
            sign = 1.0 if mode == 0b01 else (-1.0 if mode == 0b10 else 0.0)
            return sign * _DRV_VOLTS_PER_STEP * (c >> 2)

        def on_write(self, reg, value):
            if reg == 0x01:                     # FAULT: writing CLEAR (bit 7) clears it
                self.regs[1] = 0
                return
            self.regs[0] = value
            self.writes += 1
            source.coils_changed()

    return BMX160, TSL2561, DRV8830


class DriverBoard:
    """The PyCubed ``Board`` (its drivers on fake chips) in front of the twin board ``twin``
    (boards/twin/adcs_board.Board, which steps the simulator and samples the truth sensors)."""

    def __init__(self, twin):
        import board
        import busio

        global _LAST
        if _LAST is not None:                   # a previous mission's board in this process
            _LAST.close()
        D = _load_pycubed_def()
        self.twin = twin
        self.D = D
        busio.detach_all()
        BMX160, TSL2561, DRV8830 = make_chips(busio, self, D)
        pins = {"i2c1": (board.SCL, board.SDA), "i2c2": (board.SCL2, board.SDA2)}
        self.imu = busio.attach_i2c(*pins["i2c1"], BMX160())
        self.sun_chips = [busio.attach_i2c(*pins[bus], TSL2561(addr, j)) for j, (bus, addr) in enumerate(D.SUN_SENSORS)]
        self.coil_chips = [busio.attach_i2c(*pins[c[0]], DRV8830(c[1], k)) for k, c in enumerate(D.COILS)]
        self._g = [0.0] * 3
        self._m = [0.0] * 3
        self._s = [0.0] * 6
        self._ready = False
        self.pycubed = None
        self.dipole_B = [0.0, 0.0, 0.0]      # what the coils produce (the simulator flies this)
        self.on_cycle = None
        t0 = int(twin.time_ns())
        mod = _load_pycubed()
        self.pycubed = mod.Board(sleep=self._sleep, monotonic_ns=twin.time_ns, epoch_ns=t0)
        # the drivers' start-up waits stepped the simulator: set the board clock as an uplink does
        self.pycubed.set_time_ns(twin.time_ns())
        self._ready = True
        self.coils_changed()
        dead = [k for k, ok in self.pycubed.hardware.items() if not ok]
        if dead:
            raise RuntimeError("drivers board: %s did not come up on the fakes (%s)"
                               % (", ".join(dead), self.pycubed.errors))
        self.name = "pycubed"
        _LAST = self

    def close(self):
        """Coils off, both I2C buses released and the fake chips detached."""
        import busio
        global _LAST
        if self.pycubed is not None:
            self.pycubed.deinit()
            self.pycubed = None
        busio.detach_all()
        if _LAST is self:
            _LAST = None

    # -- what the chips read (the simulator, through the twin board, now) ------------------
    def gyro(self):
        self.twin.read_gyro(self._g)
        return self._g

    def mag(self):
        self.twin.read_mag(self._m)
        return self._m

    def sun(self, j):
        self.twin.read_sun(self._s)             # sampled once per simulator instant
        return self._s[j], bool(self.twin.sun_saturated & (1 << j))

    def coils_changed(self):
        if not self._ready:
            return
        D = self.D
        m_P = [0.0, 0.0, 0.0]
        for k, chip in enumerate(self.coil_chips):
            _bus, _addr, axis, _face, wiring = D.COILS[k]
            m_P[axis] += wiring * chip.volts() / D.COIL_VMAX * (0.5 * D.COIL_DIPOLE_MAX_AM2[axis])
        m_B = _mat_vec(D.DCM_BP, m_P)
        self.dipole_B[:] = m_B
        if any(abs(v) > 0.0 for v in m_B):
            self.twin.drive_coils(m_B)          # already through the DRV8830 steps: not again
        else:
            self.twin.coils_off()

    def _sleep(self, s):
        if s > 0:
            self.twin.wait_until(int(self.twin.time_ns()) + int(round(s * 1e9)))

    # -- the board interface: the PyCubed board's ---------------------------------------
    def time_ns(self):
        return self.pycubed.time_ns()

    def read_gyro(self, out):
        return self.pycubed.read_gyro(out)

    def read_mag(self, out):
        return self.pycubed.read_mag(out)

    def read_sun(self, out):
        return self.pycubed.read_sun(out)

    @property
    def sun_saturated(self):
        return self.pycubed.sun_saturated

    def read_position(self, out):
        return self.twin.read_position(out)          # no GPS on the PyCubed: see the module text

    def set_dipole(self, m):
        return self.pycubed.set_dipole(m)

    def coils_off(self):
        return self.pycubed.coils_off()

    def wait_until(self, t_ns):
        return self.pycubed.wait_until(t_ns)

    # -- twin extras ----------------------------------------------------------------------
    def finish(self):
        """Called by run_mission at the end: the buses are released for whoever comes next."""
        self.close()

    def mem_free(self):
        return self.twin.mem_free()

    @property
    def dipole_cmd(self):
        return self.twin.dipole_cmd

    def chip_counts(self):
        """Transfers the fakes answered: {'imu': reads, 'sun': reads, 'coil': writes}."""
        return {"imu": self.imu.reads, "sun": sum(c.reads for c in self.sun_chips),
                "coil": sum(c.writes for c in self.coil_chips)}


def _load_pycubed_def():
    if PYCUBED not in sys.path:
        sys.path.append(PYCUBED)
    import pycubed_def
    return pycubed_def


def drivers_wrapper(board, cfg):
    """run_mission's ``board_wrapper`` for ``--board drivers``."""
    return DriverBoard(board)

