# The ADCS application (adcs/app.py), part 1 of 5: mode numbers and event ids, small helpers, and
# the support methods every part uses: the event log, guarded calls, the telemetry beacon and
# status line, and the calibration store (/adcs_cal.json).  adcs.app.ADCS inherits these methods
# (ADCS -> app_modes._Modes -> app_cal._Cal -> app_sense._Sensing -> _Support); the state machine is described
# in adcs/app.py.  Split so that no file's compile peak is large on the device.
import gc
import math

from ulab import numpy as np

from adcs import telemetry as tlm

D2R = math.pi / 180.0
R2D = 180.0 / math.pi
NS = 1000000000

BOOT = 0
DETUMBLE = 1
MAG_CAL = 2
DIODE_CAL = 3
FINE_DETUMBLE = 4
MEKF = 5
POINTING = 6
SAFE = 7
MODE_NAMES = ("BOOT", "DETUMBLE", "MAG_CAL", "DIODE_CAL", "FINE_DETUMBLE", "MEKF", "POINTING", "SAFE")

_EV_MODE = tlm.event_id("MODE_CHANGE")
_EV_CONFIG = tlm.event_id("CONFIG_ERROR")
_EV_MAG_OK = tlm.event_id("MAGCAL_SOLVED")
_EV_MAG_FAIL = tlm.event_id("MAGCAL_FAILED")
_EV_FAULT = tlm.event_id("FAULT")
_EV_MEM = tlm.event_id("MEMORY_ERROR")
_EV_SAFE = tlm.event_id("SAFE")
_EV_DIODE = tlm.event_id("DIODECAL_DONE")
_EV_TIMEOUT = tlm.event_id("TIMEOUT")
_EV_MISSING = tlm.event_id("MODULE_MISSING")
_EV_BOOT = tlm.event_id("BOOT")
_EV_INIT = tlm.event_id("INIT")

_MAX_EVENTS = 64


def _import(name):
    # Import adcs.<name> -> (module or None, error text or None).
    try:
        return __import__("adcs." + name, None, None, ["x"]), None
    except ImportError as e:
        return None, "module adcs.%s not found (%s)" % (name, e)
    except Exception as e:  # noqa: BLE001 - a broken module must not stop the ADCS
        return None, "module adcs.%s failed to import: %s %s" % (name, type(e).__name__, e)


def _norm3(v):
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _finite3(v):
    for i in range(3):
        x = v[i]
        if x != x or x > 1e30 or x < -1e30:
            return False
    return True


class _Support:
    def event(self, eid, text):
        # Log an event: kept in a ring of the last 64, printed on the REPL.
        self.n_events += 1
        self.last_event = eid
        ev = (self.t_ns, eid, text)
        if len(self.events) >= _MAX_EVENTS:
            self.events.pop(0)
        self.events.append(ev)
        if self._print:
            self._print("[%d] EVT %s" % ((self.t_ns - self.t_boot_ns) // NS, text))

    def _try(self, fn, what):
        try:
            return fn()
        except MemoryError:
            self.mem_errors += 1
            gc.collect()
            self.event(_EV_MEM, "MemoryError in %s" % what)
        except Exception as e:  # noqa: BLE001 - never let a module stop the ADCS
            self.faults += 1
            self.event(_EV_FAULT, "%s: %s %s" % (what, type(e).__name__, e))
        return None

    def _orbit_from_file(self, orbit_mod, path="/adcs_orbit.json"):
        # On-board propagator from an uplinked state {r_km, v_km_s, t_ns};
        # None when no such file exists (then only board fixes are used).
        try:
            import json
            with open(path, "r") as f:
                d = json.load(f)
        except (OSError, ValueError):
            return None
        o = orbit_mod.Orbit(dt_s=10)
        o.set_state(d["r_km"], d["v_km_s"], int(d["t_ns"]))
        self.event(_EV_INIT, "orbit state loaded from %s" % path)
        return o

    def _make_detumbler(self, mod, law="bcross"):
        # B-cross (thesis Eq. 5.1) or B-dot, with the configured gain, or the
        # Avanzini-Giulietti gain when bcross_gain is 0.
        cfg = self.cfg
        k = float(cfg.bcross_gain)
        return mod.Detumbler(cfg.inertia_kg_m2, float(cfg.dipole_max_Am2), mode=law,
                             gain=k if k > 0.0 else None, altitude_km=float(cfg.orbit_alt_km))

    def _apply_mag_params(self, p):
        # Make [a, b, c, rho, lam, phi, x0, y0, z0] the active magnetometer
        # calibration (T of Eq. 3.11, bias in uT).
        a, b, c, rho, lam, phi = p[0], p[1], p[2], p[3], p[4], p[5]
        cl = math.cos(lam)
        T = np.array([[a, 0.0, 0.0], [b * math.sin(rho), b * math.cos(rho), 0.0],
                      [c * math.sin(lam), c * math.sin(phi) * cl, c * math.cos(phi) * cl]])  # Eq. 3.11
        self.magcal.set_calibration(T, (p[6], p[7], p[8]))
        self.mag_params = [float(x) for x in p]
        self.magcal_done = True

    # -- calibration store ----------------------------------------------------------
    def _save_cal(self):
        # Write the finished calibrations to cal_path (temp file + rename,
        # as config.save).  A read-only drive (development boot) is logged, not
        # fatal.
        path = self.cfg.cal_path
        if not path:
            return
        d = {"version": 1, "t_ns": self.t_ns}
        if self.magcal_done and self.mag_params is not None:
            d["mag_params"] = self.mag_params
        if self.diodecal_done and self.C_est is not None:
            d["diode_C"] = [float(self.C_est[j]) for j in range(6)]
            d["diode_alpha"] = [float(self.alpha_est[j]) for j in range(6)]
            d["diode_eps"] = [float(self.eps_est[j]) for j in range(6)]
        try:
            import json
            import os
            tmp = path + ".tmp"
            with open(tmp, "w") as f:
                f.write(json.dumps(d))
            try:
                os.rename(tmp, path)
            except OSError:
                try:
                    os.remove(path)
                except OSError:
                    pass
                os.rename(tmp, path)
            self.event(_EV_INIT, "calibration saved to %s" % path)
        except Exception as e:  # noqa: BLE001 - read-only drive etc.
            self.event(_EV_FAULT, "calibration not saved (%s): %s" % (path, e))

    def _load_cal(self):
        # Restore calibrations from cal_path (flags set, phases skipped).
        path = self.cfg.cal_path
        if not path:
            return
        try:
            import json
            with open(path, "r") as f:
                d = json.load(f)
        except OSError:
            return
        except Exception as e:  # noqa: BLE001 - malformed store: ignore it, recalibrate
            self.event(_EV_CONFIG, "calibration store %s unreadable (%s); recalibrating" % (path, e))
            return
        try:
            p = d.get("mag_params")
            if p is not None and len(p) == 9 and self.magcal is not None:
                self._apply_mag_params(p)
            C = d.get("diode_C")
            if C is not None and self.C_est is not None and len(C) == 6:
                for j in range(6):
                    self.C_est[j] = C[j]
                    self.alpha_est[j] = d["diode_alpha"][j]
                    self.eps_est[j] = d["diode_eps"][j]
                self.mods["sunsensor"].normals(self.alpha_est, self.eps_est, self.normals)
                self.diodecal_done = True
            self.event(_EV_INIT, "calibration restored from %s (mag %s, diodes %s)"
                       % (path, self.magcal_done, self.diodecal_done))
        except Exception as e:  # noqa: BLE001
            self.magcal_done = self.diodecal_done = False
            self.mag_params = None
            self.event(_EV_CONFIG, "calibration store %s invalid (%s); recalibrating" % (path, e))

    # ------------------------------------------------------------------ telemetry
    def flags(self):
        f = 0
        if self.in_sun:
            f |= 1
        if self.lit_model:
            f |= 2
        if self.magcal_done:
            f |= 4
        if self.diodecal_done:
            f |= 8
        if self.pos_valid:
            f |= 16
        if self.ok_gyro:
            f |= 32
        if self.ok_mag:
            f |= 64
        if self.ok_sun:
            f |= 128
        if self._coils_on:
            f |= 256
        return f

    def _telemetry(self):
        cfg = self.cfg
        n = self.cycle
        be = int(cfg.beacon_every)
        if be > 0 and n % be == 0:
            v = self.beacon.values
            ti = self._ti
            v[ti["t_s"]] = self.t_ns // NS
            v[ti["cycle"]] = n
            v[ti["mode"]] = self.mode
            v[ti["mode_time_s"]] = self._mode_s()
            v[ti["flags"]] = self.flags()
            i = ti["dipole_Am2"]
            for k in range(3):
                v[i + k] = float(self.dipole[k])
            v[ti["rate_deg_s"]] = self.rate_deg_s
            i = ti["q_est"]
            for k in range(4):
                v[i + k] = float(self.q_est[k])
            i = ti["bias_est_rad_s"]
            for k in range(3):
                v[i + k] = float(self.bias_est[k])
            v[ti["sigma_att_deg"]] = self.sigma_att_deg
            v[ti["sigma_bias_deg_s"]] = self.sigma_bias_deg_s
            i = ti["mag_body_uT"]
            for k in range(3):
                v[i + k] = float(self.mag_body[k])
            i = ti["sun_body"]
            for k in range(3):
                v[i + k] = float(self.sun_body[k])
            v[ti["magcal_tries"]] = self.magcal_tries
            v[ti["magcal_samples"]] = self.magcal.n if self.magcal is not None else 0
            i = ti["magcal_bias_uT"]
            for k in range(3):
                v[i + k] = float(self.magcal.bias[k]) if self.magcal is not None else 0.0
            v[ti["diode_C_mean"]] = (sum(self.C_est[j] for j in range(6)) / 6.0) if self.C_est is not None else 0.0
            v[ti["faults"]] = self.faults
            v[ti["mem_errors"]] = self.mem_errors
            v[ti["read_errors"]] = self.read_errors
            v[ti["mem_free"]] = self.mem_free
            v[ti["cycle_ms"]] = self.cycle_ms
            v[ti["slips"]] = self.slips
            v[ti["last_event"]] = self.last_event
            self.last_beacon = self.beacon.pack()
        se = int(cfg.status_every)
        if se > 0 and n % se == 0 and self._print:
            self._print(self.status_line())

    def status_line(self):
        # One line for the USB REPL.
        return ("[%d] %s t=%ds rate=%.2fdeg/s |B|=%.1fuT sun=%d lit=%d sig_att=%.2fdeg "
                "mag=%d/%d faults=%d mem=%d free=%d" % (
                    (self.t_ns - self.t_boot_ns) // NS, self.mode_name, self._mode_s(), self.rate_deg_s,
                    _norm3(self.mag_body), 1 if self.in_sun else 0, 1 if self.lit_model else 0,
                    self.sigma_att_deg, self.magcal.n if self.magcal is not None else 0, self.magcal_target,
                    self.faults, self.mem_errors, self.mem_free))

    def _init_telemetry(self):
        # ADCS.__init__, part: beacon packer, channel indices, mem_free, board hooks
        board = self.board
        # --- telemetry -----------------------------------------------------------
        self.beacon = tlm.BeaconPacker()
        self.last_beacon = None
        bi = self.beacon.index
        self._ti = {}
        for name in ("t_s", "cycle", "mode", "mode_time_s", "flags", "dipole_Am2", "rate_deg_s", "q_est",
                     "bias_est_rad_s", "sigma_att_deg", "sigma_bias_deg_s", "mag_body_uT", "sun_body",
                     "magcal_tries", "magcal_samples", "magcal_bias_uT", "diode_C_mean", "faults",
                     "mem_errors", "read_errors", "mem_free", "cycle_ms", "slips", "last_event"):
            self._ti[name] = bi(name)
        mf = getattr(board, "mem_free", None)
        if mf is None:
            mf = getattr(gc, "mem_free", None)
        self._mem_free_fn = mf
        if mf is not None:
            gc.collect()
            self.mem_free = mf()
        self._hook = getattr(board, "on_cycle", None)
        self._feed = getattr(board, "feed_watchdog", None)   # optional: a board-level watchdog
