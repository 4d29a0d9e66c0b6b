# ADCS configuration: defaults, validation, load from the drive, atomic save.
#
# The configuration is a small file on the CIRCUITPY drive, either JSON
# (``/adcs_config.json``: one object) or ``key = value`` lines
# (``/adcs_config.txt``; ``#`` starts a comment).  Every key is checked against
# ``SPEC`` (type and range).  A bad value, an unknown key or a malformed file
# never stops the ADCS: the offending key keeps its default and a clear message
# naming the key goes into ``Config.errors`` (the app logs them as events).
#
# Saving writes a temporary file, syncs it and renames it over the old one, so a
# reset during the write never leaves a half-written configuration.
#
# CircuitPython + plain Python only (no ulab needed here).
import os

try:
    import json
except ImportError:  # pragma: no cover - every target has json
    json = None

CONFIG_VERSION = 1

# name: (default, type, lo, hi).  lo/hi None = unbounded; for str the (lo, hi) pair is unused.
# Units are in the names.  Each key's description is the comment next to it (comments cost no
# device heap; strings in SPEC would stay resident).
SPEC = {
    # --- loop timing -------------------------------------------------------
    "cycle_ms": (1000, int, 50, 60000),  # control/estimation period (thesis used 200 ms = 5 Hz)
    "settle_ms": (100, int, 0, 5000),  # coils-off settle time before the magnetometer is read
    "status_every": (60, int, 0, 1000000),  # print a one-line status every N cycles (0 = never)
    "beacon_every": (10, int, 0, 1000000),  # pack a telemetry beacon every N cycles (0 = never)
    # --- detumble (thesis tau_1) --------------------------------------------
    "detumble_exit_deg_s": (15.0, float, 0.01, 360.0),  # tau_1: leave DETUMBLE when |raw gyro| is below this
    "detumble_hold_s": (30, int, 0, 86400),  # the rate must stay below the threshold this long
    "detumble_max_s": (21600, int, 10, 10000000),  # time cap of DETUMBLE (then MAG_CAL anyway, logged)
    # rough DETUMBLE law: 'bdot' (magnetometer only, immune to the gyro bias) or 'bcross' (raw gyro, thesis)
    "detumble_law": ("bdot", str, None, None),
    # B-cross/B-dot gain k in N m s; 0 = Avanzini-Giulietti from inertia and orbit (too weak for the DRV8830 dead
    # band below VSET 6)
    "bcross_gain": (4.0e-5, float, 0.0, 1.0),
    # principal inertias (kg m^2) for the controllers
    "inertia_kg_m2": ([2.48e-3, 2.45e-3, 2.17e-3], list, 1e-6, 100.0),
    "orbit_alt_km": (420.0, float, 150.0, 2000.0),  # nominal altitude for the detumble gain (mean motion)
    "dipole_max_Am2": (0.07, float, 0.0, 10.0),  # per-axis dipole saturation used by the controllers
    # --- magnetometer calibration -------------------------------------------
    "magcal_sample_s": (60, int, 1, 3600),  # one magnetometer sample every this many seconds (coils off)
    "magcal_samples": (186, int, 12, 2000),  # samples per attempt (186 at 60 s is 2 orbits)
    "magcal_extend_samples": (60, int, 0, 2000),  # extra samples collected after a failed solve
    "magcal_max_tries": (3, int, 1, 20),  # attempts before giving up (raw magnetometer kept, logged)
    # --- diode calibration (calibrating MEKF) -------------------------------
    "diodecal_sigma_C": (0.01, float, 0.0, 10.0),  # exit when every diode scale-factor sigma is below this
    "diodecal_sigma_ang_deg": (1.0, float, 0.0, 90.0),  # ... and every azimuth/elevation sigma is below this
    "diodecal_sigma_att_deg": (3.0, float, 0.0, 180.0),  # ... and the attitude sigma is below this
    "diodecal_min_s": (600, int, 0, 10000000),  # minimum time in DIODE_CAL
    "diodecal_max_s": (5400, int, 10, 10000000),  # time cap of DIODE_CAL
    "sun_on": (0.8, float, 0.0, 10.0),  # sun-flag hysteresis: lit when the diode-based |s| exceeds this
    "sun_off": (0.7, float, 0.0, 10.0),  # ... and dark again when it falls below this
    "use_eclipse_model": (True, bool, None, None),  # also require the geometric eclipse model to say lit
    # --- fine detumble (thesis tau_2) ---------------------------------------
    "fine_exit_deg_s": (1.0, float, 0.001, 360.0),  # tau_2: leave FINE_DETUMBLE when |gyro - bias| is below this
    "fine_hold_s": (60, int, 0, 86400),  # the rate must stay below tau_2 this long
    "fine_max_s": (10800, int, 10, 10000000),  # time cap of FINE_DETUMBLE
    # --- MEKF (attitude + bias) ---------------------------------------------
    # MEKF initial attitude sigma at a TRIAD (re)start (thesis 8 deg)
    "mekf_sigma0_att_deg": (8.0, float, 0.1, 180.0),
    # sensor noise figures the filter's W and V are derived from (adcs.app ADCS.mekf_config): datasheet /
    # characterisation values.  Defaults: thesis Table 5.3 (gyro 2.73e-4 rad/s, bias walk 1.45e-5, 0.3 uT,
    # 20 km, diodes 0.01).  The thesis-as-run sensors ("thesis-effective") are mekf_gyro_noise_rad_s=5.46e-5,
    # mekf_gyro_walk_rad_s_rts=3.4e-6, mekf_mag_noise_uT=0.01.  The previous filter (thesis Eq. 5.29 W,
    # independent of the sensors) is mekf_att_noise_rad_rts=1.118034e-3, mekf_gyro_noise_rad_s=0,
    # mekf_gyro_walk_rad_s_rts=1.118034e-4, mekf_pos_sigma_km=0, mekf_mag_ref_frac=0, mekf_diode_resid=0,
    # mekf_diode_cal_consider=false.
    # attitude process-noise density (rad/sqrt(s)) on top of the gyro noise: model-error floor (thesis Eq. 5.29 was
    # 5e-4 per 0.2 s step = 1.118e-3)
    "mekf_att_noise_rad_rts": (2.0e-5, float, 0.0, 1.0),
    # gyro white noise per sample (rad/s, 1 sigma); one sample held per cycle gives sigma*dt of attitude noise per
    # step
    "mekf_gyro_noise_rad_s": (2.73e-4, float, 0.0, 1.0),
    # gyro-bias random-walk density (rad/s/sqrt(s); thesis Table 5.3; Eq. 5.29 W was 1.118e-4)
    "mekf_gyro_walk_rad_s_rts": (1.45e-5, float, 0.0, 1.0),
    # magnetometer white noise per axis (uT, 1 sigma; thesis Table 5.3)
    "mekf_mag_noise_uT": (0.3, float, 1e-6, 100.0),
    # position-fix error per axis (km, 1 sigma): IGRF reference error 2.3 sigma_r / r of |B| per axis
    "mekf_pos_sigma_km": (20.0, float, 0.0, 1000.0),
    # further field-reference error per axis as a fraction of |B| (magnetometer calibration residual, IGRF
    # truncation; ~0.2-0.3 % measured on the twin)
    "mekf_mag_ref_frac": (0.003, float, 0.0, 0.5),
    # diode signal white noise (AM0 units, 1 sigma; thesis Table 5.3)
    "mekf_diode_noise": (0.01, float, 1e-6, 10.0),
    # after DIODE_CAL, add the diode calibration's remaining variance (sC^2 + salpha^2 + seps^2) to the MEKF diode
    # noise
    "mekf_diode_cal_consider": (True, bool, None, None),
    # unmodelled diode signal (albedo-model and calibration error, AM0 units, 1 sigma; ~0.01-0.03 on the twin) added
    # to mekf_diode_noise in quadrature
    "mekf_diode_resid": (0.02, float, 0.0, 10.0),
    "mekf_sigma_att_deg": (2.0, float, 0.0, 180.0),  # leave MEKF for POINTING when the attitude sigma is below this
    "mekf_sigma_bias_deg_s": (0.05, float, 0.0, 100.0),  # ... and the gyro-bias sigma is below this
    "mekf_min_s": (300, int, 0, 10000000),  # minimum time in MEKF before POINTING
    "pointing_enable": (True, bool, None, None),  # enter POINTING when pointing.py exists and MEKF converged
    "pointing_target": ("sun", str, None, None),  # pointing target: 'sun' (point pointing_axis at the Sun)
    "pointing_axis": ([0.0, 0.0, 1.0], list, -1.0, 1.0),  # body axis to point (unit vector, body frame)
    # above this attitude sigma POINTING only damps the rate (B-cross), e.g. in eclipse
    "pointing_max_sigma_deg": (5.0, float, 0.01, 180.0),
    # POINTING falls back to FINE_DETUMBLE above this |w - b^|
    "pointing_max_rate_deg_s": (3.0, float, 0.01, 360.0),
    "pointing_max_aborts": (3, int, 1, 1000),  # after this many rate fall-backs POINTING is disabled (MEKF hold)
    # pointing PD natural frequency (rad/s); 0.004 gives dipoles below the DRV8830 dead band
    "pointing_wn_rad_s": (0.05, float, 1e-5, 1.0),
    # --- models -------------------------------------------------------------
    "igrf_degree": (10, int, 1, 13),  # IGRF degree evaluated on board
    # give the MEKF the on-board albedo model (albedo.py) for the diode rows
    "use_albedo": (True, bool, None, None),
    # --- persistence ----------------------------------------------------------
    # calibration store (reloaded at boot, skips finished phases); '' = off
    "cal_path": ("/adcs_cal.json", str, None, None),
    # --- faults and SAFE ----------------------------------------------------
    "fault_limit": (5, int, 1, 1000),  # consecutive faulted cycles before SAFE
    "safe_hold_s": (600, int, 1, 10000000),  # time in SAFE before retrying DETUMBLE
    "start_mode": ("DETUMBLE", str, None, None),  # mode at boot (DETUMBLE, MAG_CAL, DIODE_CAL, FINE_DETUMBLE, MEKF)
    # calibrating filter in DIODE_CAL: 'diode-cal' (24 states, after batch magcal) or 'simultaneous' (33 states,
    # thesis 5.2: also estimates the magnetometer s, zeta, beta_B)
    "diodecal_filter": ("diode-cal", str, None, None),
    # --- simultaneous calibration (diodecal_filter = 'simultaneous') ---------
    # initial attitude sigma of the simultaneous filter: its TRIAD uses the UNcalibrated magnetometer (errors of
    # 20-40 deg seen in the Monte Carlo)
    "simcal_sigma0_att_deg": (30.0, float, 0.1, 180.0),
    "simcal_min_s": (5400, int, 0, 10000000),  # minimum time in DIODE_CAL with the simultaneous filter
    "simcal_sigma_s": (0.01, float, 0.0, 10.0),  # ... exit also needs every magnetometer scale sigma below this
    "simcal_sigma_zeta_deg": (0.5, float, 0.0, 90.0),  # ... and every non-orthogonality sigma below this
    "simcal_sigma_bmag_uT": (0.3, float, 0.0, 100.0),  # ... and every magnetometer bias sigma below this
    # accept the filter's magnetometer calibration only if its |B| residual on the DIODE_CAL samples is below this
    # (and near the batch fit's); else batch fallback
    "simcal_check_rms_uT": (2.0, float, 0.0, 100.0),
}

START_MODES = ("DETUMBLE", "MAG_CAL", "DIODE_CAL", "FINE_DETUMBLE", "MEKF", "POINTING", "SAFE")
CAL_FILTERS = ("diode-cal", "simultaneous")

DEFAULT_PATHS = ("/adcs_config.json", "/adcs_config.txt")


class ConfigError(ValueError):
    # A configuration value that fails validation (the message names the key).
    pass


class Config:
    # Validated configuration: one attribute per key of SPEC, plus ``errors``
    # (list of messages naming each rejected key) and ``source`` (path or None).

    def __init__(self, values=None):
        for k in SPEC:
            d = SPEC[k][0]
            setattr(self, k, list(d) if isinstance(d, list) else d)
        self.errors = []
        self.source = None
        if values:
            self.update(values)

    def update(self, values):
        # Validate and apply a dict.  Bad keys keep their old value; returns
        # the list of messages for the rejected ones (also appended to errors).
        bad = []
        for k in values:
            try:
                setattr(self, k, validate(k, values[k]))
            except ConfigError as e:
                bad.append(str(e))
        self.errors.extend(bad)
        return bad

    def as_dict(self):
        d = {}
        for k in SPEC:
            d[k] = getattr(self, k)
        return d

    def get(self, key, default=None):
        return getattr(self, key, default)


def validate(key, value):
    # Return ``value`` converted to the type of ``key``; raise ConfigError
    # naming the key when it is unknown, of the wrong type or out of range.
    if key not in SPEC:
        raise ConfigError("config: unknown key '%s'" % key)
    default, typ, lo, hi = SPEC[key]
    if typ is bool:
        if isinstance(value, bool):
            v = value
        elif isinstance(value, str) and value.strip().lower() in ("true", "yes", "on", "1"):
            v = True
        elif isinstance(value, str) and value.strip().lower() in ("false", "no", "off", "0"):
            v = False
        elif isinstance(value, int) and value in (0, 1):
            v = bool(value)
        else:
            raise ConfigError("config: key '%s' must be true/false, got %r" % (key, value))
        return v
    if typ is list:
        if isinstance(value, str):
            parts = value.replace("[", " ").replace("]", " ").replace(",", " ").split()
            try:
                value = [float(x) for x in parts]
            except ValueError:
                raise ConfigError("config: key '%s' must be 3 numbers, got %r" % (key, value))
        if not isinstance(value, (list, tuple)) or len(value) != 3:
            raise ConfigError("config: key '%s' must be a list of 3 numbers, got %r" % (key, value))
        out = []
        for x in value:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or x != x:
                raise ConfigError("config: key '%s' must be a list of 3 numbers, got %r" % (key, value))
            x = float(x)
            if (lo is not None and x < lo) or (hi is not None and x > hi):
                raise ConfigError("config: key '%s' element %r outside [%r, %r]" % (key, x, lo, hi))
            out.append(x)
        return out
    if typ is str:
        if not isinstance(value, str):
            raise ConfigError("config: key '%s' must be a string, got %r" % (key, value))
        v = value.strip()
        if key == "start_mode" and v not in START_MODES:
            raise ConfigError("config: key 'start_mode' must be one of %s, got %r" % (", ".join(START_MODES), v))
        if key == "diodecal_filter" and v not in CAL_FILTERS:
            raise ConfigError("config: key 'diodecal_filter' must be one of %s, got %r" % (", ".join(CAL_FILTERS), v))
        return v
    # numbers
    if isinstance(value, bool):
        raise ConfigError("config: key '%s' must be a number, got %r" % (key, value))
    if isinstance(value, str):
        s = value.strip()
        try:
            value = int(s) if typ is int else float(s)
        except ValueError:
            try:
                f = float(s)
            except ValueError:
                raise ConfigError("config: key '%s' must be %s, got %r" % (key, typ.__name__, s))
            if typ is int and f == int(f):
                value = int(f)
            else:
                raise ConfigError("config: key '%s' must be an integer, got %r" % (key, s))
    if typ is int:
        if isinstance(value, float):
            if value != value or value != int(value):
                raise ConfigError("config: key '%s' must be an integer, got %r" % (key, value))
            value = int(value)
        if not isinstance(value, int):
            raise ConfigError("config: key '%s' must be an integer, got %r" % (key, value))
    else:
        if not isinstance(value, (int, float)):
            raise ConfigError("config: key '%s' must be a number, got %r" % (key, value))
        value = float(value)
        if value != value or value in (float("inf"), float("-inf")):
            raise ConfigError("config: key '%s' must be finite, got %r" % (key, value))
    if lo is not None and value < lo:
        raise ConfigError("config: key '%s' = %r is below the minimum %r" % (key, value, lo))
    if hi is not None and value > hi:
        raise ConfigError("config: key '%s' = %r is above the maximum %r" % (key, value, hi))
    return value


def parse_text(text):
    # Parse ``key = value`` lines into a dict of strings.  Returns
    # (dict, errors).  Blank lines and ``#`` comments are skipped; a line without
    # ``=`` is reported with its line number.
    out = {}
    errors = []
    n = 0
    for line in text.split("\n"):
        n += 1
        i = line.find("#")
        if i >= 0:
            line = line[:i]
        line = line.strip()
        if not line:
            continue
        j = line.find("=")
        if j <= 0:
            errors.append("config: line %d is not 'key = value': %r" % (n, line))
            continue
        k = line[:j].strip()
        v = line[j + 1:].strip()
        if len(v) >= 2 and v[0] == v[-1] and v[0] in "\"'":
            v = v[1:-1]
        out[k] = v
    return out, errors


def parse(text, is_json):
    # Parse file text (JSON object or key = value lines) -> (dict, errors).
    if is_json:
        if json is None:
            return {}, ["config: json module unavailable"]
        try:
            d = json.loads(text)
        except ValueError as e:
            return {}, ["config: malformed JSON (%s); all defaults kept" % e]
        if not isinstance(d, dict):
            return {}, ["config: JSON top level must be an object; all defaults kept"]
        return d, []
    return parse_text(text)


def _exists(path):
    try:
        os.stat(path)
        return True
    except OSError:
        return False


def load(path=None):
    # Build a Config from the file at ``path`` (or the first of
    # DEFAULT_PATHS that exists).  Never raises: a missing file gives the
    # defaults; a malformed file or bad keys give defaults for those keys and
    # messages in ``cfg.errors``.
    cfg = Config()
    paths = (path,) if path else DEFAULT_PATHS
    for p in paths:
        if not _exists(p):
            if _exists(p + ".bak"):  # a reset inside save()'s fallback rename
                p = p + ".bak"
            else:
                continue
        try:
            with open(p, "r") as f:
                text = f.read()
        except OSError as e:
            cfg.errors.append("config: cannot read %s (%s)" % (p, e))
            continue
        d, errs = parse(text, p.endswith(".json") or p.endswith(".json.bak"))
        cfg.errors.extend(errs)
        cfg.update(d)
        cfg.source = p
        break
    _cross_check(cfg)
    return cfg


def _cross_check(cfg):
    # Relations between keys (reported, then repaired to defaults).
    if cfg.settle_ms >= cfg.cycle_ms:
        cfg.errors.append("config: key 'settle_ms' (%d) must be below cycle_ms (%d); default used"
                          % (cfg.settle_ms, cfg.cycle_ms))
        cfg.settle_ms = min(SPEC["settle_ms"][0], cfg.cycle_ms // 2)
    if cfg.detumble_law not in ("bdot", "bcross"):
        cfg.errors.append("config: key 'detumble_law' must be 'bdot' or 'bcross', got %r; default used" % cfg.detumble_law)
        cfg.detumble_law = "bdot"
    if cfg.pointing_target not in ("sun",):
        cfg.errors.append("config: key 'pointing_target' must be 'sun', got %r; default used" % cfg.pointing_target)
        cfg.pointing_target = "sun"
    if cfg.sun_off > cfg.sun_on:
        cfg.errors.append("config: key 'sun_off' must not exceed sun_on; defaults used")
        cfg.sun_on = SPEC["sun_on"][0]
        cfg.sun_off = SPEC["sun_off"][0]


def dumps(values):
    # Serialise a dict of (validated) values as JSON, one key per line.
    keys = sorted(values)
    lines = []
    for k in keys:
        lines.append("  %s: %s" % (json.dumps(k), json.dumps(values[k])))
    return "{\n" + ",\n".join(lines) + "\n}\n"


def save(values, path="/adcs_config.json"):
    # Validate every value (raises ConfigError naming the first bad key, and
    # then nothing is written), write ``path + '.tmp'``, sync, rename over
    # ``path``.  A reset mid-write leaves the old file intact.
    if isinstance(values, Config):
        values = values.as_dict()
    clean = {}
    for k in values:
        clean[k] = validate(k, values[k])
    text = dumps(clean) if path.endswith(".json") else "".join(
        "%s = %s\n" % (k, clean[k]) for k in sorted(clean))
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
        try:
            f.flush()
        except (AttributeError, OSError):
            pass
    try:
        os.sync()
    except (AttributeError, OSError):
        pass
    # os.rename over an existing file: fine on FAT (CircuitPython) only after
    # removing the target; keep the window small and never lose both copies.
    try:
        os.rename(tmp, path)
    except OSError:
        bak = path + ".bak"
        if _exists(bak):
            os.remove(bak)
        os.rename(path, bak)
        os.rename(tmp, path)
        os.remove(bak)
    return clean
