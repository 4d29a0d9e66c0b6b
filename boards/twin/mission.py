"""Software-in-the-loop mission on the desktop twin.

    from boards.twin.mission import run_mission
    res = run_mission("pycubed_1u", seed=1, duration_s=3 * 5580, out_dir="out/mission")

1. activates the strict shim (boards/twin/shimpath.activate),
2. builds the truth simulator (sim/) and the twin board (boards/twin/adcs_board.py),
3. runs the UNCHANGED flight entry: ``main(board, cfg)`` of firmware/code.py,
   which builds ``adcs.app.ADCS`` and runs its loop until the board raises
   ``MissionComplete``,
4. records truth and flight estimates every cycle (numpy, desktop side) via
   the board's ``on_cycle`` hook,
5. computes the errors with desktop code independent of the flight modules
   (its own quaternion algebra and least-squares Sun vector),
6. returns a result dict and, with ``out_dir``, writes ``mission.npz`` and
   ``summary.json``.

Desktop Python (numpy); never imported by flight code.
"""
import gc
import importlib.util
import json
import math
import os
import time

import numpy as np

from boards.twin import shimpath

REPO = shimpath.REPO
CODE_PY = os.path.join(REPO, "firmware", "code.py")

# ---------------------------------------------------------------- desktop math (independent of firmware/)


def q_err_deg(q_est, q_true):
    """Rotation angle (deg) between quaternion arrays (..., 4), sign-invariant:
    2 acos |<q_est, q_true>|."""
    q_est = np.asarray(q_est, float)
    q_true = np.asarray(q_true, float)
    qe = q_est / np.linalg.norm(q_est, axis=-1, keepdims=True)
    qt = q_true / np.linalg.norm(q_true, axis=-1, keepdims=True)
    d = np.clip(np.abs(np.sum(qe * qt, axis=-1)), 0.0, 1.0)
    return np.degrees(2.0 * np.arccos(d))


def vec_angle_deg(a, b):
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    na = np.linalg.norm(a, axis=-1)
    nb = np.linalg.norm(b, axis=-1)
    c = np.sum(a * b, axis=-1) / np.maximum(na * nb, 1e-300)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def diode_normals(alpha, eps):
    alpha = np.asarray(alpha, float)
    eps = np.asarray(eps, float)
    return np.stack([np.cos(eps) * np.cos(alpha), np.cos(eps) * np.sin(alpha), np.sin(eps)], axis=-1)


NOMINAL_ALPHA = np.array([0.0, np.pi, np.pi / 2, -np.pi / 2, 0.0, np.pi])
NOMINAL_EPS = np.array([-np.pi / 4, np.pi / 4, 0.0, 0.0, np.pi / 4, -np.pi / 4])


def ls_sun_vectors(I, C, N, threshold=0.05):
    """Least-squares unit Sun vectors (rows) from diode currents I (n, 6) with
    scale factors C (6) and normals N (6, 3): lit diodes I/C > threshold, s =
    (N^T N)^-1 N^T (I/C), normalised; NaN rows where fewer than 3 are lit or the
    system is singular (the thesis metric's estimator, thesis-reference-code 4.2).
    Rows with the same set of lit diodes are solved together (one lstsq, many right-hand
    sides: the same numbers as row by row, ls_sun_vectors_rowwise, checked in
    tests/twin/test_speed_paths.py); a group whose solve fails goes row by row."""
    I = np.asarray(I, float)
    out = np.full((len(I), 3), np.nan)
    v = I / np.asarray(C, float)[None, :]
    lit = v > threshold
    key = lit.astype(np.int64) @ (np.int64(1) << np.arange(lit.shape[1], dtype=np.int64))
    enough = lit.sum(axis=1) >= 3
    for pattern in np.unique(key[enough]):
        rows = np.nonzero(key == pattern)[0]
        m = lit[rows[0]]
        try:
            S = np.linalg.lstsq(N[m], v[rows][:, m].T, rcond=None)[0].T
        except np.linalg.LinAlgError:
            out[rows] = ls_sun_vectors_rowwise(I[rows], C, N, threshold)
            continue
        n = np.linalg.norm(S, axis=1)
        ok = n > 1e-9
        out[rows[ok]] = S[ok] / n[ok][:, None]
    return out


def ls_sun_vectors_rowwise(I, C, N, threshold=0.05):
    """ls_sun_vectors one row at a time (the reference form)."""
    I = np.asarray(I, float)
    out = np.full((len(I), 3), np.nan)
    v = I / np.asarray(C, float)[None, :]
    for k in range(len(I)):
        m = v[k] > threshold
        if m.sum() < 3:
            continue
        A = N[m]
        try:
            s = np.linalg.lstsq(A, v[k][m], rcond=None)[0]
        except np.linalg.LinAlgError:
            continue
        n = np.linalg.norm(s)
        if n > 1e-9:
            out[k] = s / n
    return out


def mag_T(a, b, c, rho, lam, phi):
    """Thesis Eq. 3.11, desktop copy."""
    return np.array([[a, 0.0, 0.0],
                     [b * math.sin(rho), b * math.cos(rho), 0.0],
                     [c * math.sin(lam), c * math.sin(phi) * math.cos(lam), c * math.cos(phi) * math.cos(lam)]])


# ---------------------------------------------------------------- recorder

FIELDS = {
    # name: (shape per row, source)
    "t_s": (), "mode": (), "rate_deg_s": (), "sigma_att_deg": (), "sigma_bias_deg_s": (), "mem_free": (),
    "est_ready": (), "in_sun": (), "sun_valid": (), "lit_true": (), "magcal_n": (),
    "q_est": (4,), "q_true": (4,), "bias_est": (3,), "bias_true": (3,), "omega_true": (3,), "gyro": (3,),
    "mag_raw": (3,), "mag_body": (3,), "B_body_true": (3,), "sun_raw": (6,), "sun_body_est": (3,),
    "sun_body_true": (3,), "dipole_cmd": (3,), "dipole_true": (3,), "C_est": (6,), "alpha_est": (6,),
    "eps_est": (6,), "albedo_true": (6,), "pointing_err_deg": (),
    # the on-board albedo model at the estimated attitude when the flight removed it from the
    # diode Sun vector (NaN otherwise), and the flight's satellite->Sun unit vector model, ECI
    "albedo_est": (6,), "sun_eci_model": (3,),
    # MEKF 1-sigma per state in physical units (NaN-padded to the 33-state order: att 3, bias 3,
    # C 6, alpha 6, eps 6, s 3, zeta 3, beta_B 3), and the simultaneous filter's magnetometer
    # estimates (NaN when not estimated); read desktop-side from est.F/est.D (no device heap)
    "sigma": (33,), "mag_s_est": (3,), "mag_zeta_est": (3,), "mag_bias_est": (3,),
    # the fault counters as the flight keeps them (they carry on across resets: adcs/checkpoint.py)
    # and the MEKF's gated measurements (sum of MEKF.rejected) of the filter running
    "faults": (), "mem_errors": (), "read_errors": (), "slips": (), "mekf_rejected": (),
}


class FlightCollector:
    """What the flight's ``gc.collect()`` walks on the twin (issue 16 item 2).

    The flight loop collects every cycle, as on the device.  CPython's full collection walks every
    tracked container: the desktop's ~120,000 (numpy, scipy, numba: 20-80 ms) and the flight's own
    ~1,000 (its modules, functions, instances: 0.2-0.3 ms, ~8 % of a SIL run).  So the runner moves
    everything that exists to CPython's permanent generation (``gc.freeze()``): before the first
    boot, then at the end of the boot's second cycle (the boot's modules and objects), and every
    ``deep_every`` cycles after that, where it first unfreezes and collects everything (a deep
    collection, 20-80 ms).  A flight ``gc.collect()`` then walks only what was made since the last
    freeze.

    What it changes: nothing that reference counting frees (all of the flight's per-cycle
    garbage: arrays die when the last reference goes, and the heap accountant records the free
    then); garbage in reference *cycles* among objects older than the last freeze is found at the
    next deep collection (at most ``deep_every`` cycles, ~17 min at 3 Hz) instead of the next
    flight collection.  Until then the accountant still counts its arrays, so the twin's
    ``gc.mem_free()`` can only read low, never high.  A reset unfreezes at once and refreezes after
    the new boot's second cycle: the previous boot's objects (cyclic, as module graphs are) are
    collected by the new boot's own ``gc.collect()`` as before.  A mission through a reset gives the
    same summary, arrays and flight log with it and with the old rule (tests/twin/test_speed_paths.py)."""

    def __init__(self, deep_every=3000, refreeze=True):
        self.deep_every = int(deep_every)
        self.refreeze = bool(refreeze)    # False: freeze once before the first boot (the old rule)
        self.k = 0                        # cycles since the boot
        self.deep_collections = 0

    def start(self):
        gc.collect()
        gc.freeze()
        self.k = 0

    def cycle(self):
        """End of a flight cycle (the runner's on_cycle hook)."""
        self.k += 1
        if self.refreeze and self.k % self.deep_every == 2:
            self.deep()

    def deep(self):
        gc.unfreeze()
        gc.collect()
        gc.freeze()
        self.deep_collections += 1

    def reset(self):
        """The board reset: the next boot's collections walk everything until its second cycle."""
        if self.refreeze:
            gc.unfreeze()
            self.k = 0

    def stop(self):
        gc.unfreeze()


class Recorder:
    """board.on_cycle hook: one row of truth + flight state per ADCS cycle."""

    def __init__(self, sim, n_rows, pbar=None, every=1):
        self.sim = sim
        self.n = 0
        self.every = max(1, int(every))
        self.k = 0
        self.data = {k: np.zeros((n_rows,) + s) for k, s in FIELDS.items()}
        self.pbar = pbar
        self.adcs = None
        self.t0_ns = None
        self.boots = []          # one record per reset: what the ADCS had before, what it restored
        self.pre_reset = None    # snapshot of the ADCS when the board reset (set by the runner)
        self.collector = None    # a FlightCollector (run_mission sets it): told of every cycle's end

    def _grow(self):
        for k, v in self.data.items():
            self.data[k] = np.concatenate([v, np.zeros_like(v)], axis=0)

    def __call__(self, adcs):
        if self.pre_reset is not None and adcs is not self.pre_reset.get("_adcs"):
            pre, self.pre_reset = self.pre_reset, None
            pre.pop("_adcs", None)
            post = snapshot(adcs, self.sim, self.t0_ns)
            post.pop("_adcs", None)
            self.boots.append({"before": pre, "after": post})
        self.adcs = adcs
        self.k += 1
        if self.collector is not None:
            self.collector.cycle()
        if self.pbar is not None:
            self.pbar.step(adcs)
        if (self.k - 1) % self.every:
            return
        if self.n >= len(self.data["t_s"]):
            self._grow()
        tr = self.sim.truth_state()     # views, copied into the rows below
        if self.t0_ns is None:
            self.t0_ns = int(tr.t_ns)
        i = self.n
        d = self.data
        m = adcs.meas
        d["t_s"][i] = (int(tr.t_ns) - self.t0_ns) / 1e9
        d["mode"][i] = adcs.mode
        d["rate_deg_s"][i] = m.rate_deg_s
        d["sigma_att_deg"][i] = adcs.sigma_att_deg
        d["sigma_bias_deg_s"][i] = adcs.est.sigma_bias_deg_s
        d["mem_free"][i] = adcs.mem_free
        d["est_ready"][i] = 1.0 if adcs.est.ready else 0.0
        d["in_sun"][i] = 1.0 if m.in_sun else 0.0
        d["sun_valid"][i] = 1.0 if m.sun_valid else 0.0
        d["lit_true"][i] = tr.lit_fraction
        d["magcal_n"][i] = adcs.magcal.n if adcs.magcal is not None else 0
        # the flight's vectors, read in one pass (_arrs: the same values as _arr one by one)
        names = ["q_est", "bias_est", "gyro", "mag_raw", "mag_body", "sun_raw", "dipole_cmd", "sun_eci_model"]
        vecs = [adcs.q_est, adcs.bias_est, m.gyro, m.mag_raw, m.mag_body, m.sun_raw, adcs.dipole, adcs.env.s_eci]
        if m.sun_valid:
            names.append("sun_body_est")
            vecs.append(m.sun_body)
        else:
            d["sun_body_est"][i] = np.nan
        if m.sun_albedo_removed:
            names.append("albedo_est")
            vecs.append(m.sun_albedo)
        else:
            d["albedo_est"][i] = np.nan
        if adcs.C_est is not None:
            names += ["C_est", "alpha_est", "eps_est"]
            vecs += [adcs.C_est, adcs.alpha_est, adcs.eps_est]
        for name, v in zip(names, _arrs(vecs)):
            d[name][i] = v
        d["q_true"][i] = tr.q
        d["bias_true"][i] = tr.gyro_bias_rad_s
        d["omega_true"][i] = tr.omega_rad_s
        d["B_body_true"][i] = tr.B_body_uT
        d["sun_body_true"][i] = tr.sun_body
        d["dipole_true"][i] = tr.dipole_Am2
        d["albedo_true"][i] = tr.albedo
        d["pointing_err_deg"][i] = adcs.ctl.pointing_err_deg if adcs.mode == 6 else np.nan
        d["faults"][i] = adcs.faults
        d["mem_errors"][i] = adcs.mem_errors
        d["read_errors"][i] = adcs.read_errors
        d["slips"][i] = adcs.slips
        flt = adcs.est.filter
        d["mekf_rejected"][i] = sum(getattr(flt, "rejected", {}).values()) if flt is not None else 0
        self._record_est(adcs, i)
        self.n += 1

    def _record_est(self, adcs, i):
        d = self.data
        d["sigma"][i] = np.nan
        d["mag_s_est"][i] = d["mag_zeta_est"][i] = d["mag_bias_est"][i] = np.nan
        est = adcs.est.filter
        if est is None or not adcs.est.ready:
            return
        try:
            F = np.asarray(est.F, float)
            D = np.asarray(est.D, float)[: F.shape[0]]
            sg = np.linalg.norm(F, axis=0) * D                # P = diag(D) F^T F diag(D), any F
            d["sigma"][i, : min(33, len(sg))] = sg[:33]
            if getattr(est, "mode", None) == "simultaneous":
                d["mag_s_est"][i] = _arr(est.mag_s)
                d["mag_zeta_est"][i] = _arr(est.mag_zeta)
                d["mag_bias_est"][i] = _arr(est.mag_bias_uT)
        except (AttributeError, TypeError, ValueError):
            pass

    def arrays(self):
        return {k: v[: self.n].copy() for k, v in self.data.items()}


def snapshot(adcs, sim, t0_ns=None):
    """What a reset must not lose, read off an ADCS (desktop side): the mode, the calibrations,
    the counters, and the time (s since the start of the simulation)."""
    cal = adcs.cal
    t = int(sim.truth().t_ns)
    return {"t_s": (t - (t if t0_ns is None else t0_ns)) / 1e9, "mode": int(adcs.mode),
            "mode_name": adcs.mode_name, "magcal_done": bool(cal.magcal_done),
            "magcal_failed": bool(cal.magcal_failed), "diodecal_done": bool(cal.diodecal_done),
            "mag_params": None if cal.mag_params is None else [float(x) for x in cal.mag_params],
            "C": None if cal.C_est is None else [float(cal.C_est[j]) for j in range(6)],
            "faults": int(adcs.faults), "mem_errors": int(adcs.mem_errors), "read_errors": int(adcs.read_errors),
            "boots": int(adcs.ckpt.boots), "reset_cause": adcs.ckpt.reason, "_adcs": adcs}


_DESKTOP_FLOATS = []


def _desktop_floats():
    if not _DESKTOP_FLOATS:
        from ulab._core import desktop_floats, desktop_floats_many
        _DESKTOP_FLOATS.extend((desktop_floats, desktop_floats_many))
    return _DESKTOP_FLOATS


def _arrs(vectors):
    """[_arr(v) for v in vectors], in one call when they are all 1-D float shim arrays."""
    r = _desktop_floats()[1](vectors)
    return r if r is not None else [_arr(v) for v in vectors]


def _arr(a):
    """ulab-shim array (or list) -> float64 numpy: the floats a[i] would give (30-bit), read in
    one call for a shim float vector (ulab._core.desktop_floats: the same values and heap
    transients as reading element by element)."""
    r = _desktop_floats()[0](a)
    if r is not None:
        return r
    try:
        return np.array([float(a[i]) for i in range(len(a))])
    except TypeError:
        return np.asarray(a, float)


# ---------------------------------------------------------------- runner

def load_code_module():
    """firmware/code.py as a module (its __main__ guard keeps it from running)."""
    spec = importlib.util.spec_from_file_location("adcs_code_py", CODE_PY)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def run_mission(scenario="pycubed_1u", seed=1, duration_s=None, out_dir=None, config=None, config_path=None,
                sim_overrides=None, progress=False, log=None, record_every=1, orbits=3.0, keep_cal=False,
                board_wrapper=None, max_resets=100, drive_init=None, collector=None):
    """Fly the flight software on the twin.

    scenario: sim scenario name or path; seed: int; duration_s: mission length
    (default ``orbits`` orbital periods); config: dict of flight-config
    overrides (validated by adcs.config; bad keys reported in the summary),
    config_path: a config file to load instead; sim_overrides: dotted scenario
    overrides; progress: True for a tqdm bar (boards/twin/progress.py), or a callable given the
    MissionProgress every 0.5 s; log: callable for the flight REPL output
    (default: collected, not printed); board_wrapper: ``f(board, cfg) -> board`` puts a wrapper
    between the flight and the twin board (boards/twin/recorder.py records the traffic, boards/twin/faults.py
    injects faults).  A ``microcontroller.TwinReset`` reaching the runner (``microcontroller.reset()``, the
    watchdog, an injected reset or brownout) reboots the board: the flight application and its modules
    are rebuilt from scratch, only the drive (``out_dir/drive``) and the NVM survive, a brownout boots
    into safe mode and runs ``firmware/safemode.py`` first, and the run goes on (at most ``max_resets``).
    ``drive_init(drive, sim)`` prepares the drive folder before the first boot.  ``collector``: what the
    flight's ``gc.collect()`` walks (a FlightCollector; default ``FlightCollector()``).
    Returns a dict with 'summary' (JSON-able; ``resets``, ``boots``: what each reset kept) and 'arrays' (numpy).
    """
    shimpath.activate()
    from sim import Simulator, load_scenario
    from boards.twin import heap
    from boards.twin.adcs_board import Board, MissionComplete
    from adcs import config as fconfig

    sc = load_scenario(scenario, sim_overrides) if sim_overrides else load_scenario(scenario)
    sim = Simulator(sc, seed=int(seed))
    if duration_s is None:
        duration_s = orbits * sim.orbit_period_s
    duration_s = float(duration_s)
    config = dict(config or {})
    if config_path:
        cfg = fconfig.load(config_path)
        cfg.update(config)
    else:
        cfg = fconfig.Config(config)
    # the CIRCUITPY drive of this board: out_dir/drive, or a temporary folder; the flight's store
    # (/adcs_cal, /adcs_state, /adcs_safe: adcs/persist.py) lands there.  A fresh mission is a
    # fresh board: its store is emptied (keep_cal keeps the calibration record) and its NVM erased.
    tmp_drive = None
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
        drive = os.path.join(out_dir, "drive")
    else:
        import tempfile
        drive = tmp_drive = tempfile.mkdtemp(prefix="adcs_twin_drive_")
    os.makedirs(drive, exist_ok=True)
    for f in os.listdir(drive):
        if f.startswith(("adcs_state.", "adcs_safe.")) or (f.startswith("adcs_cal.") and not keep_cal):
            os.remove(os.path.join(drive, f))
    import microcontroller
    microcontroller.nvm[0:len(microcontroller.nvm)] = b"\xff" * len(microcontroller.nvm)
    shimpath.set_clock(shimpath.Clock(simulated=True))
    microcontroller.twin_boot("POWER_ON")
    _purge_flight_modules()
    if drive_init is not None:
        drive_init(drive, sim)          # e.g. a calibration store written before the first boot
    board = Board(sim, duration_s=duration_s)
    board.twin_drive = drive
    if board_wrapper is not None:
        board = board_wrapper(board, cfg)
    n_cycles = int(duration_s * 1000 / cfg.cycle_ms) + 2
    pbar = None
    if progress:
        # a bar whose ETA knows the filter's cost (boards/twin/progress.py); a callable
        # progress gets the MissionProgress every 0.5 s instead of a bar (campaign workers)
        from boards.twin.progress import MissionProgress
        pbar = MissionProgress(n_cycles, cfg, bar=not callable(progress),
                               on_update=progress if callable(progress) else None)
    rec = Recorder(sim, n_cycles // max(1, record_every) + 2, pbar=pbar, every=record_every)
    board.on_cycle = rec
    lines = []
    printer = log if log is not None else lines.append
    code = load_code_module()
    # the flight loop calls gc.collect() every cycle (as on the device): what that walks on
    # CPython is FlightCollector's; the compiled kernels (numba) are loaded first, so that their
    # objects are frozen with the desktop's
    import ulab._kernels
    ulab._kernels.warm()
    if hasattr(sim, "warm_kernels"):
        sim.warm_kernels()
    collector = FlightCollector() if collector is None else collector
    rec.collector = collector
    collector.start()
    wall0 = time.perf_counter()
    heap.reset_peak()
    ended = "duration"
    resets = 0
    try:
        with heap.measure() as hm, shimpath.circuitpy_drive(drive):
            while True:
                try:
                    code.main(board=board, cfg=cfg, log=printer)
                    ended = "returned"
                    break
                except MissionComplete:
                    ended = "duration"
                    break
                except microcontroller.TwinReset as e:
                    # microcontroller.reset() semantics: RAM is gone (the application object and every
                    # flight module), the drive and the NVM stay; the run goes on after the boot time
                    resets += 1
                    if resets > max_resets:
                        ended = "reset loop (%d resets)" % resets
                        break
                    rec.pre_reset = snapshot(rec.adcs, sim, rec.t0_ns) if rec.adcs is not None else None
                    collector.reset()
                    printer("[twin] reset: %s" % e)
                    try:
                        code = _reboot(board, e, cfg, printer)
                    except MissionComplete:
                        ended = "duration"
                        break
                    if config_path:
                        cfg = fconfig.load(config_path)
                        cfg.update(config)
                    else:
                        cfg = fconfig.Config(config)
    finally:
        collector.stop()          # nothing left frozen, whatever ends the run
    wall = time.perf_counter() - wall0
    fin = getattr(board, "finish", None)
    if fin is not None:
        fin()
    if tmp_drive:
        import shutil
        shutil.rmtree(tmp_drive, ignore_errors=True)
    if pbar is not None:
        pbar.close()
    adcs = rec.adcs
    arrays = rec.arrays()
    summary = summarize(arrays, adcs, sim, cfg)
    summary.update({
        "scenario": sc["meta"]["name"], "seed": int(seed), "duration_s": duration_s,
        "orbit_period_s": float(sim.orbit_period_s), "cycle_ms": int(cfg.cycle_ms),
        "settle_ms": int(cfg.settle_ms), "cycles": int(adcs.cycle) if adcs else 0, "ended": ended,
        "wall_s": wall, "heap_peak_bytes": int(hm.peak_bytes), "heap_live_bytes": int(hm.live_bytes),
        "heap_device_bytes": int(heap.HEAP_BYTES), "heap_resident_bytes": int(heap.RESIDENT_BYTES),
        "config_errors": list(cfg.errors),
        "config": cfg.as_dict(), "board": getattr(board, "name", "?"), "resets": resets, "boots": rec.boots,
        # what re-flies this mission (adcs report prints the command) and the truth the
        # report's calibration plots compare against
        "config_overrides": {k: v for k, v in (config or {}).items() if k != "cal_path"},
        "config_file": config_path, "sim_overrides": dict(sim_overrides or {}),
        "truth_cal": _truth_cal(sim),
        # the DETUMBLE "dnm" law's field predictor: TRIAD attitudes made (0 for the other laws)
        "detumble_triad_fixes": int(adcs.ctl.predictor.n_fix) if adcs and adcs.ctl.predictor is not None else 0,
        # ... and the gyro-bias solves its TRIADs gave (adcs.detumble.TriadBias)
        "detumble_triad_bias_solves": int(adcs.ctl.triad_bias.n_sol) if adcs and adcs.ctl.triad_bias is not None else 0,
    })
    if hasattr(board, "chip_counts"):            # the drivers board: transfers its fake chips answered
        summary["chip_transfers"] = board.chip_counts()
    result = {"summary": summary, "arrays": arrays, "adcs": adcs, "log": lines}
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
        np.savez_compressed(os.path.join(out_dir, "mission.npz"), **arrays)
        with open(os.path.join(out_dir, "summary.json"), "w") as f:
            json.dump(summary, f, indent=2, default=_json_default)
        with open(os.path.join(out_dir, "flight_log.txt"), "w") as f:
            f.write("\n".join(str(x) for x in lines) + "\n")
    return result


SAFEMODE_PY = os.path.join(REPO, "firmware", "safemode.py")
BOOT_S = 2.0                      # reset to code.py on the PyCubed (bootloader, CircuitPython start, imports)


def _purge_flight_modules():
    import sys
    for name in list(sys.modules):
        if name == "adcs" or name.startswith("adcs.") or name == "adcs_code_py":
            del sys.modules[name]


def _reboot(board, exc, cfg, printer):
    """The board after a TwinReset ``exc``: the chip's reset cause, the boot time passed in the
    simulator (coils as the reset left them: a software or watchdog reset leaves the DRV8830s
    driving, a brownout switches them off), safe mode for a brownout (``firmware/safemode.py`` runs
    and must reset again), then a fresh ``code.py``.  -> the new code module."""
    import runpy

    import microcontroller
    import supervisor
    brownout = getattr(exc, "twin_brownout", False)
    reason = str(microcontroller.cpu.reset_reason).rsplit(".", 1)[-1]
    if brownout:
        reason = "BROWNOUT"
    microcontroller.twin_boot(reason, safe_mode="BROWNOUT" if brownout else None)
    if brownout and hasattr(board, "coils_off"):
        board.coils_off()
    _purge_flight_modules()
    hold = getattr(board, "twin_idle", None)
    if hold is not None:
        hold(BOOT_S)
    if str(supervisor.runtime.safe_mode_reason).rsplit(".", 1)[-1] != "NONE":
        try:
            runpy.run_path(SAFEMODE_PY, run_name="__main__")
        except microcontroller.TwinReset:
            microcontroller.twin_boot(str(microcontroller.cpu.reset_reason).rsplit(".", 1)[-1])
            _purge_flight_modules()
            if hold is not None:
                hold(BOOT_S)
        else:
            printer("[twin] safemode.py returned without a reset: the board stays in safe mode")
            while True:
                hold(60.0)         # until MissionComplete
    return load_code_module()


def _truth_cal(sim):
    """The run's true calibration parameters (JSON-able): diodes C, alpha, eps (rad), magnetometer
    (a, b, c, rho, lam, phi) and bias (uT)."""
    tr = sim.truth()
    return {k: np.asarray(getattr(tr, a), float).tolist() for k, a in (
        ("diode_C", "diode_C"), ("diode_alpha", "diode_alpha"), ("diode_eps", "diode_eps"),
        ("mag_params", "mag_params"), ("mag_bias_uT", "mag_bias_uT"))}


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


# ---------------------------------------------------------------- metrics

MODE_NAMES = ("BOOT", "DETUMBLE", "MAG_CAL", "DIODE_CAL", "FINE_DETUMBLE", "MEKF", "POINTING", "SAFE")


def _mean(x):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.mean(x)) if len(x) else None


def summarize(a, adcs, sim, cfg):
    s = {}
    t = a["t_s"]
    mode = a["mode"].astype(int)
    # phase timeline from the flight's own transition log
    tl = []
    if adcs is not None:
        t0 = adcs.timeline[0][0] if adcs.timeline else adcs.t_boot_ns
        for tn, m in adcs.timeline:
            tl.append({"t_s": (tn - adcs.t_boot_ns) / 1e9, "mode": MODE_NAMES[m]})
        s["events"] = [{"t_s": (e[0] - adcs.t_boot_ns) / 1e9, "text": e[2]} for e in adcs.events]
        s["faults"] = adcs.faults
        s["mem_errors"] = adcs.mem_errors
        cal = adcs.cal
        if cal.simcal_rms_uT >= 0.0 or cal.simcal_rejected:
            s["simcal"] = {"rejected": bool(cal.simcal_rejected), "rms_uT": float(cal.simcal_rms_uT),
                           "batch_rms_uT": float(cal.simcal_ref_rms_uT)}
        s["read_errors"] = adcs.read_errors
        s["final_mode"] = adcs.mode_name
        _ = t0
    s["timeline"] = tl
    # rates
    wt = np.degrees(np.linalg.norm(a["omega_true"], axis=1)) if len(t) else np.array([])
    s["rate_true_deg_s_initial"] = float(wt[0]) if len(wt) else None
    s["rate_true_deg_s_final"] = float(wt[-1]) if len(wt) else None
    det = mode == 1
    if det.any():
        s["rate_true_deg_s_end_detumble"] = float(wt[np.nonzero(det)[0][-1]])
    # attitude
    ready = a["est_ready"] > 0.5
    if ready.any():
        err = q_err_deg(a["q_est"], a["q_true"])
        idx = np.nonzero(ready)[0]
        s["att_err_deg_final"] = float(np.mean(err[idx[-10:]]))
        s["att_err_deg_first"] = float(err[idx[0]])
        for name, num in (("DIODE_CAL", 3), ("FINE_DETUMBLE", 4), ("MEKF", 5), ("POINTING", 6)):
            m = ready & (mode == num)
            if m.any():
                e = err[m]
                s["att_err_deg_%s" % name] = {"mean": float(np.mean(e)), "median": float(np.median(e)),
                                               "last": float(e[-1]), "n": int(m.sum())}
        lit_t = a["lit_true"] > 0.5
        for tag, sel in (("lit", lit_t), ("eclipse", ~lit_t)):
            m = ready & (mode >= 3) & sel
            if m.any():
                s["att_err_deg_after_cal_%s" % tag] = {"mean": float(np.mean(err[m])),
                                                        "median": float(np.median(err[m])), "n": int(m.sum())}
        be = np.degrees(np.linalg.norm(a["bias_est"] - a["bias_true"], axis=1))
        s["bias_err_deg_s_final"] = float(be[idx[-1]])
    s["bias_true_deg_s"] = float(np.degrees(np.linalg.norm(a["bias_true"][0]))) if len(t) else None
    # magnetometer: field-vector error over the MAG_CAL window (thesis metric)
    tr = sim.truth()
    mc = mode == 2
    if mc.any():
        raw = a["mag_raw"][mc]
        Bt = a["B_body_true"][mc]
        s["field_err_deg_initial"] = _mean(vec_angle_deg(raw, Bt))
        if adcs is not None and adcs.magcal is not None and adcs.magcal.calibrated:
            Ti = np.array([[float(adcs.magcal.T_inv[i, j]) for j in range(3)] for i in range(3)])
            bb = np.array([float(adcs.magcal.bias[i]) for i in range(3)])
            corr = (raw - bb) @ Ti.T
            s["field_err_deg_final"] = _mean(vec_angle_deg(corr, Bt))
    if adcs is not None and adcs.magcal is not None and adcs.magcal.result is not None:
        r = adcs.magcal.result
        p = np.array([float(r.params[i]) for i in range(9)])
        tp = np.asarray(tr.mag_params, float)
        tb = np.asarray(tr.mag_bias_uT, float)
        s["magcal"] = {
            "converged": bool(r.converged), "reason": r.reason, "n_samples": int(r.n_samples),
            "tries": adcs.cal.magcal_tries, "residual_rms_uT": float(r.residual_rms_uT),
            "scale_err": (p[0:3] - tp[0:3]).tolist(), "angle_err_deg": np.degrees(p[3:6] - tp[3:6]).tolist(),
            "bias_err_uT": (p[6:9] - tb).tolist(),
            "scale_err_max": float(np.max(np.abs(p[0:3] - tp[0:3]))),
            "angle_err_deg_max": float(np.degrees(np.max(np.abs(p[3:6] - tp[3:6])))),
            "bias_err_uT_max": float(np.max(np.abs(p[6:9] - tb))),
        }
    # magnetometer as flown: calibrated reading vs truth whenever calibrated
    post = mode >= 3
    if post.any():
        s["field_err_deg_flight_after_cal"] = _mean(vec_angle_deg(a["mag_body"][post], a["B_body_true"][post]))
    # sun vector: thesis metric (LS diode vector, nominal vs final params), lit samples
    lit = (a["lit_true"] > 0.5) & (np.linalg.norm(a["sun_raw"], axis=1) > 0.1)
    if lit.any():
        I = a["sun_raw"][lit]
        st = a["sun_body_true"][lit]
        s_nom = ls_sun_vectors(I, np.ones(6), diode_normals(NOMINAL_ALPHA, NOMINAL_EPS))
        s["sun_err_deg_initial"] = _mean(vec_angle_deg(s_nom, st))
        if len(a["C_est"]) and np.any(a["C_est"][-1] != 0):
            s_fin = ls_sun_vectors(I, a["C_est"][-1], diode_normals(a["alpha_est"][-1], a["eps_est"][-1]))
            s["sun_err_deg_final"] = _mean(vec_angle_deg(s_fin, st))
            # the same with the true albedo removed (what the diode calibration itself achieved)
            Ce = a["C_est"][-1]
            alb = a["albedo_true"][lit]
            s_na = ls_sun_vectors(I - Ce[None, :] * alb, Ce, diode_normals(a["alpha_est"][-1], a["eps_est"][-1]))
            s_na0 = ls_sun_vectors(I - alb, np.ones(6), diode_normals(NOMINAL_ALPHA, NOMINAL_EPS))
            s["sun_err_deg_initial_no_albedo"] = _mean(vec_angle_deg(s_na0, st))
            s["sun_err_deg_final_no_albedo"] = _mean(vec_angle_deg(s_na, st))
        sv = a["sun_valid"][lit] > 0.5
        if sv.any():
            s["sun_err_deg_flight"] = _mean(vec_angle_deg(a["sun_body_est"][lit][sv], st[sv]))
    if len(a["C_est"]) and np.any(a["C_est"][-1] != 0):
        s["diode"] = {
            "C_err_max": float(np.max(np.abs(a["C_est"][-1] - tr.diode_C))),
            "C_err_mean": float(np.mean(np.abs(a["C_est"][-1] - tr.diode_C))),
            "C_err_initial_mean": float(np.mean(np.abs(1.0 - tr.diode_C))),
            "angle_err_deg_mean": float(np.degrees(np.mean(np.abs(np.concatenate(
                [a["alpha_est"][-1] - tr.diode_alpha, a["eps_est"][-1] - tr.diode_eps]))))),
            "angle_err_deg_initial_mean": float(np.degrees(np.mean(np.abs(np.concatenate(
                [NOMINAL_ALPHA - tr.diode_alpha, NOMINAL_EPS - tr.diode_eps]))))),
        }
    s["mem_free_min"] = float(np.min(a["mem_free"])) if len(t) else None
    est = adcs.est.filter if adcs is not None else None
    if est is not None:
        s["mekf"] = {"mode": est.mode, "n_predict": int(getattr(est, "n_predict", 0)),
                     "n_update": int(getattr(est, "n_update", 0)), "reinits": int(getattr(est, "reinits", 0)),
                     "rejected": {k: int(v) for k, v in getattr(est, "rejected", {}).items()}}
    pm = mode == 6
    if pm.any():
        pe = a["pointing_err_deg"][pm]
        s["pointing_err_deg"] = {"mean": _mean(pe), "median": float(np.nanmedian(pe)),
                                 "last_10pct_mean": _mean(pe[int(0.9 * len(pe)):])}
        # true pointing error: configured axis vs true Sun direction
        ax = np.asarray(cfg.pointing_axis, float)
        ax = ax / np.linalg.norm(ax)
        s["pointing_err_deg_true"] = _mean(vec_angle_deg(np.broadcast_to(ax, a["sun_body_true"][pm].shape),
                                                         a["sun_body_true"][pm]))
        s["sun_pointing"] = sun_pointing_metrics(a, ax, float(sim.orbit_period_s), sim.coils, cfg)
    return s


def sun_pointing_metrics(a, axis_B, orbit_s, coils, cfg, settle_s=600.0, acquired_deg=5.0):
    """Sun pointing against truth (issue 14): the configured body axis vs the true Sun direction.

    * ``acquire_s``: from the first POINTING entry until the error first stays below
      ``acquired_deg`` for ``settle_s`` in sunlight (None if never);
    * ``lit_after_1orbit``: mean / p95 / max of the error in sunlight (true lit fraction > 0.5)
      while in POINTING, from entry + 1 orbit (the issue's window; n = 0 when the run is shorter);
    * ``reacquire_s``: per eclipse exit in that window, the time until the error is back below
      ``acquired_deg`` (None if not before the next eclipse or the end);
    * ``coil_Wh_per_orbit`` and ``duty``: electrical energy of the coils while in POINTING, from
      the true per-axis dipole (V = |m| R / (N A), P = V^2 / R) energised for cycle - settle of
      each cycle, per orbit; duty = fraction of POINTING cycles with any coil on."""
    t = a["t_s"]
    mode = a["mode"].astype(int)
    pm = mode == 6
    if not pm.any():
        return None
    err = vec_angle_deg(np.broadcast_to(axis_B, a["sun_body_true"].shape), a["sun_body_true"])
    lit = a["lit_true"] > 0.5
    i0 = int(np.nonzero(pm)[0][0])
    t0 = float(t[i0])
    out = {"entry_s": t0, "acquired_deg": acquired_deg, "settle_s": settle_s}
    ok = pm & lit & (err < acquired_deg)
    acq = None
    run0 = None
    for i in range(i0, len(t)):
        if ok[i]:
            if run0 is None:
                run0 = i
            if t[i] - t[run0] >= settle_s:
                acq = float(t[run0] - t0)
                break
        elif lit[i] or not pm[i]:
            run0 = None
    out["acquire_s"] = acq
    win = pm & lit & (t >= t0 + orbit_s)
    e = err[win]
    out["lit_after_1orbit"] = ({"mean": float(np.mean(e)), "p95": float(np.percentile(e, 95)),
                                "max": float(np.max(e)), "n": int(len(e))} if len(e) else {"n": 0})
    re = []
    after = t >= t0 + orbit_s
    for i in np.nonzero(after[1:] & lit[1:] & ~lit[:-1])[0] + 1:
        j = i
        while j < len(t) and lit[j] and not (err[j] < acquired_deg):
            j += 1
        re.append(float(t[j] - t[i]) if j < len(t) and lit[j] else None)
    out["reacquire_s"] = re
    dt_on = (cfg.cycle_ms - cfg.settle_ms) / 1000.0
    V = np.abs(a["dipole_true"][pm]) / np.asarray(coils.m_per_volt)[None, :]
    P = np.sum(V * V / np.asarray(coils.r)[None, :], axis=1)
    dur = float(np.sum(pm)) * cfg.cycle_ms / 1000.0
    out["coil_Wh_per_orbit"] = float(np.sum(P) * dt_on / 3600.0 / (dur / orbit_s)) if dur > 0 else None
    out["duty"] = float(np.mean(np.any(a["dipole_true"][pm] != 0.0, axis=1)))
    out["pointing_s"] = dur
    return out
