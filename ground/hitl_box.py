"""An emulated light box around ``testbed_sim`` (issue #13 item 3): the
physics between the firmware's outputs and the sensors, so the host loop runs
end to end without hardware.

* Light: LED k's output goes as (on-time)^gamma_k (the LED's non-linearity the
  firmware tables undo), reaches the satellite diode facing face i through a
  crosstalk matrix X[i, k] (X = I + leak between faces), and the diode follows
  with a first-order lag tau (its integration and the LED's thermal settling).
* Field: each box magnetometer reads the Helmholtz field of the DAC codes (the
  box's true coil constants), the lab field, the satellite's coil dipole at its
  position, and its own offset; written into the harness with FIELD commands
  (in the sensor's own axes).

``SatelliteStandIn`` is a B-dot controller on the satellite's magnetometer
(which sees the Helmholtz field at the box centre); it stands in for the
PyCubed and its flight code, which this emulation does not run.
"""
from __future__ import annotations

import threading

import numpy as np

from ground.hitl_loop import BoxGeometry, dipole_matrix_uT
from ground.hitl_sim import TestbedSim, sim_seconds


class EmulatedBox:
    def __init__(self, tsim: TestbedSim, geom: BoxGeometry | None = None,
                 uT_per_code=(0.0823, 0.0823, 0.0823), lab_field_uT=(18.0, -4.0, 42.0),
                 lux_full=(1000.0, 950.0, 1050.0, 1000.0, 980.0, 1020.0), gamma=(1.0,) * 6,
                 crosstalk: float = 0.0, tau_s: float = 0.0, sensor_offsets_uT=None, seed: int = 0):
        self.tsim = tsim
        self.geom = geom or BoxGeometry()
        self.uT_per_code = np.asarray(uT_per_code, float)
        self.lab = np.asarray(lab_field_uT, float)
        self.lux_full = np.asarray(lux_full, float)
        self.gamma = np.asarray(gamma, float)
        self.X = np.eye(6) + crosstalk * (np.ones((6, 6)) - np.eye(6))
        self.tau = float(tau_s)
        rng = np.random.default_rng(seed)
        self.offsets = (np.asarray(sensor_offsets_uT, float) if sensor_offsets_uT is not None
                        else rng.normal(0.0, 0.5, (6, 3)))
        self.sat_dipole = np.zeros(3)
        self._diodes = np.zeros(6)
        self._t_last = None
        self._lock = threading.Lock()

    # ------------------------------------------------------------- field
    def helmholtz_uT(self) -> np.ndarray:
        codes = self.tsim.dac_codes()
        c = np.array([codes.get(a, 2048) - 2048 for a in "XYZ"], float)
        en = self.tsim.latest("EN")
        on = bool(en and en["coil_enable"])
        return (c * self.uT_per_code) if on else np.zeros(3)

    def push_fields(self):
        """Write what each magnetometer reads now into the harness."""
        b0 = self.helmholtz_uT() + self.lab
        for k in range(6):
            b = b0 + dipole_matrix_uT(self.geom.sensor_pos_m[k]) @ self.sat_dipole + self.offsets[k]
            self.tsim.set_field(k, self.geom.sensor_to_box[k].T @ b)

    def satellite_field_uT(self) -> np.ndarray:
        """What the satellite's own magnetometer sees at the box centre (its
        own coils' leakage left out)."""
        return self.helmholtz_uT() + self.lab

    # ------------------------------------------------------------- light
    def led_light(self) -> np.ndarray:
        n = self.tsim.leds()
        duty = np.array([a / b for a, b in n]) if n else np.zeros(6)
        return self.lux_full * duty ** self.gamma

    def diodes_lux(self) -> np.ndarray:
        """The six diode readings (lux) now, lag applied in simulated time."""
        with self._lock:
            target = self.X @ self.led_light()
            t = self.tsim.latest("LED")["t"]
            if self._t_last is None or self.tau <= 0:
                self._diodes = target
            else:
                dt = max(0.0, sim_seconds(t - self._t_last))
                a = 1.0 - np.exp(-dt / self.tau)
                self._diodes = self._diodes + a * (target - self._diodes)
            self._t_last = t
            return self._diodes.copy()


class SatelliteStandIn:
    """B-dot on the field the satellite's magnetometer sees in the box:
    m = −k/|B| · d(B/|B|)/dt, saturated to m_max (the flight law of
    firmware/lib/adcs/detumble.py, here in numpy as a stand-in)."""

    def __init__(self, box: EmulatedBox, k: float = 4e-4, m_max: float = 0.05):
        self.box = box
        self.k = k
        self.m_max = m_max
        self._b_prev = None

    def update(self, dt_s: float) -> np.ndarray:
        B = self.box.satellite_field_uT()
        nb = np.linalg.norm(B)
        if nb < 1e-3:
            m = np.zeros(3)
        else:
            b = B / nb
            if self._b_prev is None:
                m = np.zeros(3)
            else:
                m = -self.k / (nb * 1e-6) * (b - self._b_prev) / dt_s
                s = np.max(np.abs(m)) / self.m_max
                if s > 1:
                    m = m / s
            self._b_prev = b
        self.box.sat_dipole = m
        self.box.push_fields()
        return m
