"""The hardware-in-the-loop host loop (issue #13 item 2, thesis §4.2): the
truth simulator (``sim/``) steps in real time (or a stated time scale); each
step its body-frame Sun vector and Earth albedo become six LED levels through
an LED→lux calibration, its body-frame field becomes three Helmholtz coil codes
through a coil calibration, and the dipole the satellite's own coils make is
estimated from the six box magnetometers and fed back into the dynamics.

Frames: the satellite sits in the box with its body axes along the box's, so
box frame = body frame; the Helmholtz axes are the box axes; LED k lights the
box from face k (+X −X +Y −Y +Z −Z), i.e. from direction ``FACE_NORMALS[k]``.

Dipole estimate: each magnetometer k at ``r_k`` reads a uniform field ``c``
(Helmholtz + lab, the same at all six: the coils' uniform region holds the box)
plus the satellite's dipole field ``G(r_k) m``, with
``G(r) = µ0/4π (3 r̂ r̂ᵀ − I)/|r|³``; six sensors × three axes give 18 linear
equations in the six unknowns (c, m), solved by least squares.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import numpy as np

from ground import hitl_protocol as P
from ground.hitl_link import LinkError, ProtocolVersionError, TestbedLink

AM0_W_M2 = 1366.9
MU0_4PI = 1e-7
FACE_NORMALS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


def dipole_matrix_uT(r_m) -> np.ndarray:
    """3×3 matrix G with B = G m (µT per A·m²) for a point dipole at the origin seen at r."""
    r = np.asarray(r_m, float)
    d = np.linalg.norm(r)
    u = r / d
    return MU0_4PI * (3.0 * np.outer(u, u) - np.eye(3)) / d ** 3 * 1e6


@dataclass
class BoxGeometry:
    """Where the six box magnetometers are (box frame, metres) and how each is
    turned (``sensor_to_box[k]`` maps sensor k's axes into the box's)."""
    sensor_pos_m: np.ndarray = field(default_factory=lambda: FACE_NORMALS * 0.065)
    sensor_to_box: np.ndarray = field(default_factory=lambda: np.repeat(np.eye(3)[None], 6, axis=0))

    def design_matrix(self) -> np.ndarray:
        A = np.zeros((18, 6))
        for k in range(6):
            A[3 * k:3 * k + 3, 0:3] = np.eye(3)
            A[3 * k:3 * k + 3, 3:6] = dipole_matrix_uT(self.sensor_pos_m[k])
        return A


def estimate_dipole(b_box_uT, geom: BoxGeometry, valid=None):
    """(m A·m², uniform field µT, rms residual µT) from six readings in the box frame."""
    A = geom.design_matrix()
    y = np.asarray(b_box_uT, float).reshape(18)
    rows = np.ones(18, bool) if valid is None else np.repeat(np.asarray(valid, bool), 3)
    if rows.sum() < 9:
        raise ValueError(f"need at least three magnetometers for a dipole estimate, have {rows.sum() // 3}")
    x, *_ = np.linalg.lstsq(A[rows], y[rows], rcond=None)
    res = y[rows] - A[rows] @ x
    return x[3:], x[:3], float(np.sqrt(np.mean(res ** 2)))


@dataclass
class LedCalibration:
    """LED k at full level gives ``lux_full[k]`` on the satellite diode facing
    it; ``am0_lux`` is the lux that stands for AM0 at normal incidence (the
    diode reading 1.0).  ``tables`` (optional, 6 × 17) are uploaded to the
    firmware: they linearise each LED (level → PWM on-time)."""
    lux_full: np.ndarray = field(default_factory=lambda: np.full(6, 1000.0))
    am0_lux: float = 1000.0
    tables: list | None = None

    @classmethod
    def load(cls, path):
        with open(path) as f:
            d = json.load(f)
        lux = np.asarray(d["lux_full"], float)
        if lux.shape != (6,) or np.any(lux <= 0):
            raise ValueError(f"{path}: lux_full must be six positive numbers, got {d['lux_full']}")
        tables = d.get("tables")
        if tables is not None:
            if len(tables) != 6 or any(len(t) != P.LUT_POINTS for t in tables):
                raise ValueError(f"{path}: tables must be 6 lists of {P.LUT_POINTS} on-times")
        return cls(lux, float(d.get("am0_lux", lux.min())), tables)

    def levels(self, irradiance_am0) -> np.ndarray:
        frac = np.clip(np.asarray(irradiance_am0) * self.am0_lux / self.lux_full, 0.0, 1.0)
        return np.round(frac * 65535).astype(int)


@dataclass
class CoilCalibration:
    """Field at the box centre per DAC code, per axis (µT/code), and the lab
    field there with the coils at zero (µT, box frame)."""
    uT_per_code: np.ndarray = field(default_factory=lambda: np.full(3, 0.0823))
    lab_field_uT: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def codes(self, b_target_uT):
        c = np.round((np.asarray(b_target_uT) - self.lab_field_uT) / self.uT_per_code).astype(int)
        sat = (c < P.COIL_CODE_MIN) | (c > P.COIL_CODE_MAX)
        return np.clip(c, P.COIL_CODE_MIN, P.COIL_CODE_MAX), sat

    def field(self, codes) -> np.ndarray:
        return np.asarray(codes) * self.uT_per_code + self.lab_field_uT


def light_field(tr) -> np.ndarray:
    """Six face irradiances (AM0 units) that stand for the simulated light:
    the Sun split over the faces it shines on (as the thesis did), and the
    Earth albedo as one source at nadir of strength fitted to the simulator's
    per-diode albedo (least squares of albedo_j ≈ A max(0, n_j · nadir))."""
    s = np.asarray(tr.sun_body, float)
    lit = float(tr.lit_fraction)
    out = lit * np.clip(FACE_NORMALS @ s, 0, None)
    alb = np.asarray(tr.albedo, float)
    if np.any(alb > 0):
        q = np.asarray(tr.q, float)
        from sim.simulator import quat_to_dcm
        nadir_b = -(quat_to_dcm(q).T @ np.asarray(tr.r_eci_km, float))
        nadir_b /= np.linalg.norm(nadir_b)
        w = np.clip(np.asarray(tr.diode_normals) @ nadir_b, 0, None)
        a = float(alb @ w / (w @ w)) if w @ w > 0 else 0.0
        out = out + a * np.clip(FACE_NORMALS @ nadir_b, 0, None)
    return out


class HitlLoop:
    """One HITL run.  ``sim`` is a ``sim.Simulator``; ``link`` a connected
    ``TestbedLink`` (or a factory ``connect()`` returning one, used again to
    reconnect after a disconnect)."""

    def __init__(self, connect, sim, led_cal: LedCalibration, coil_cal: CoilCalibration,
                 geom: BoxGeometry | None = None, dt_s: float = 0.2, time_scale: float = 1.0,
                 link_timeout_ms: int = 1000, reconnects: int = 3, dipole_limit_Am2: float = 0.5,
                 settle_s: float = 0.03, after_actuate=None, field_mode: str = "reproduce"):
        self.connect = connect
        self.sim = sim
        self.led_cal = led_cal
        self.coil_cal = coil_cal
        self.geom = geom or BoxGeometry()
        self.dt = float(dt_s)
        self.time_scale = float(time_scale)
        self.link_timeout_ms = link_timeout_ms
        self.reconnects = reconnects
        self.dipole_limit = dipole_limit_Am2
        if field_mode not in ("reproduce", "cancel"):
            raise ValueError(f"field_mode {field_mode!r}: 'reproduce' or 'cancel'")
        self.field_mode = field_mode        # coils make the body field, or null the lab field
        self.settle_s = settle_s            # coils settle + one 80 Hz magnetometer sample
        self.after_actuate = after_actuate  # emulation hook(loop, codes) between coils and reading
        self.link: TestbedLink | None = None
        self.info = None
        self.offsets_uT = np.zeros((6, 3))
        self.log = {k: [] for k in ("t_s", "wall_s", "jitter_s", "sun_body", "lit", "albedo", "led_target_am0",
                                    "led_levels", "B_body_uT", "coil_codes", "coil_saturated", "mag_uT",
                                    "mag_valid", "dipole_est_Am2", "uniform_uT", "fit_rms_uT", "dipole_true_Am2",
                                    "omega_rad_s", "q")}
        self.events: list[str] = []

    # ------------------------------------------------------------ session
    def _open(self):
        self.link = self.connect()
        self.info = self.link.hello(link_timeout_ms=self.link_timeout_ms)   # ProtocolVersionError propagates
        if self.info.mag_present != 0x3F:
            self.events.append(f"magnetometers present 0x{self.info.mag_present:02X} (not all six)")
        if self.led_cal.tables is not None:
            for k, t in enumerate(self.led_cal.tables):
                self.link.set_lut(k, t)
        self.link.start_heartbeat(0.1)

    def _readings_uT(self, rep) -> tuple[np.ndarray, np.ndarray]:
        lsb = self.info.mag_lsb_per_gauss
        b = np.zeros((6, 3))
        valid = np.array([(rep.valid >> k) & 1 for k in range(6)], bool)
        for k in range(6):
            b[k] = self.geom.sensor_to_box[k] @ np.asarray(rep.field_uT(k, lsb))
        return b, valid

    def calibrate_offsets(self, n: int = 5):
        """With the satellite's coils off and the Helmholtz coils at zero: each
        sensor's reading minus their mean (offsets and the lab field's
        non-uniformity), and the lab field (the mean) for the coil calibration."""
        self.link.set_coils([0, 0, 0])
        reps = [self._readings_uT(self.link.read_mags()) for _ in range(n)]
        b = np.mean([r[0] for r in reps], axis=0)
        self.coil_cal.lab_field_uT = b.mean(axis=0)
        self.offsets_uT = b - b.mean(axis=0)

    # --------------------------------------------------------------- step
    def step(self, t_wall0: float, i: int):
        tr = self.sim.truth()
        target = light_field(tr)
        levels = self.led_cal.levels(target)
        codes, sat = self.coil_cal.codes(tr.B_body_uT if self.field_mode == "reproduce" else np.zeros(3))
        self.link.set_leds(levels)
        self.link.set_coils(codes)
        if self.after_actuate:
            self.after_actuate(self, codes)
        elif self.settle_s > 0:
            time.sleep(self.settle_s)
        rep = self.link.read_mags()
        b, valid = self._readings_uT(rep)
        b = b - self.offsets_uT
        m, c, rms = estimate_dipole(b, self.geom, valid)
        n = np.linalg.norm(m)
        m_cmd = m if n <= self.dipole_limit else m * (self.dipole_limit / n)
        self.sim.step(self.dt, m_cmd)
        L = self.log
        now = time.monotonic() - t_wall0
        L["t_s"].append(i * self.dt)
        L["wall_s"].append(now)
        L["jitter_s"].append(now - i * self.dt / self.time_scale if self.time_scale > 0 else np.nan)
        L["sun_body"].append(tr.sun_body)
        L["lit"].append(tr.lit_fraction)
        L["albedo"].append(tr.albedo)
        L["led_target_am0"].append(target)
        L["led_levels"].append(levels)
        L["B_body_uT"].append(tr.B_body_uT)
        L["coil_codes"].append(codes)
        L["coil_saturated"].append(sat)
        L["mag_uT"].append(b)
        L["mag_valid"].append(valid)
        L["dipole_est_Am2"].append(m)
        L["uniform_uT"].append(c)
        L["fit_rms_uT"].append(rms)
        L["dipole_true_Am2"].append(getattr(self, "true_dipole", lambda: np.full(3, np.nan))())
        L["omega_rad_s"].append(tr.omega_rad_s)
        L["q"].append(tr.q)

    def run(self, duration_s: float, progress: bool = True, before_step=None) -> dict:
        """Run for duration_s of simulated time.  Returns a summary; the log is
        in ``self.log`` (``save`` writes it) whatever happened."""
        from tqdm import tqdm
        steps = int(round(duration_s / self.dt))
        status = "completed"
        self._open()
        self.calibrate_offsets()
        t0 = time.monotonic()
        bar = tqdm(total=steps, unit="step", disable=not progress, desc="hitl")
        i = 0
        try:
            while i < steps:
                if self.time_scale > 0:         # else as fast as the link allows
                    wait = t0 + i * self.dt / self.time_scale - time.monotonic()
                    if wait > 0:
                        time.sleep(wait)
                if before_step:
                    before_step(self, i)
                try:
                    self.step(t0, i)
                except LinkError as e:
                    if isinstance(e, ProtocolVersionError):
                        raise
                    self.events.append(f"step {i}: link error: {e}")
                    if not self._reconnect():
                        status = f"stopped: link lost at step {i} ({e})"
                        break
                    continue                    # redo this step on the new session
                i += 1
                bar.update(1)
        finally:
            bar.close()
            if self.link:
                self.link.close()
        j = np.asarray(self.log["jitter_s"], float)
        j = j[np.isfinite(j)]
        return {"status": status, "steps": i, "events": self.events,
                "jitter_p95_s": float(np.percentile(np.abs(j), 95)) if j.size else None}

    def _reconnect(self) -> bool:
        if self.link:
            self.link.close(stop=False)
            self.link = None
        for attempt in range(self.reconnects):
            time.sleep(0.5 * (attempt + 1))
            try:
                self._open()
                self.events.append(f"reconnected (attempt {attempt + 1})")
                return True
            except ProtocolVersionError:
                raise
            except (LinkError, OSError) as e:
                self.events.append(f"reconnect attempt {attempt + 1} failed: {e}")
                if self.link:
                    self.link.close(stop=False)
                    self.link = None
        return False

    def save(self, path: str, summary: dict | None = None):
        arrays = {k: np.asarray(v) for k, v in self.log.items()}
        meta = {"dt_s": self.dt, "time_scale": self.time_scale, "summary": summary or {},
                "firmware": self.info.__dict__ if self.info else None,
                "led_lux_full": self.led_cal.lux_full.tolist(), "am0_lux": self.led_cal.am0_lux,
                "coil_uT_per_code": self.coil_cal.uT_per_code.tolist(),
                "lab_field_uT": self.coil_cal.lab_field_uT.tolist()}
        np.savez_compressed(path, meta=json.dumps(meta, default=str), **arrays)
