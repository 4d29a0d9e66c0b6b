# ADCS configuration: defaults, validation, load from the drive, atomic save.
#
# The configuration is a small file on the CIRCUITPY drive, either JSON
# (``/adcs_config.json``: one object) or ``key = value`` lines
# (``/adcs_config.txt``; ``#`` starts a comment).  Every key is checked against
# ``KEYS`` (type and range; ``spec(key)``).  A bad value, an unknown key or a malformed file
# never stops the ADCS: the offending key keeps its default and a clear message
# naming the key goes into ``Config.errors`` (the app logs them as events).
#
# Saving writes a temporary file, syncs it and renames it over the old one, so a
# reset during the write never leaves a half-written configuration.
#
# CircuitPython + plain Python only (no ulab needed here).
import os

# The keys with their defaults, ranges and descriptions (one place, a constant table that stays in
# flash when frozen; ground tools read it through spec() and KEYS).
from adcs.config_spec import KEYS

try:
    import json
except ImportError:  # pragma: no cover - every target has json
    json = None

CONFIG_VERSION = 1

START_MODES = ("DETUMBLE", "MAG_CAL", "DIODE_CAL", "FINE_DETUMBLE", "MEKF", "POINTING", "SAFE")
CAL_FILTERS = ("diode-cal", "simultaneous")

DEFAULT_PATHS = ("/adcs_config.json", "/adcs_config.txt")


class ConfigError(ValueError):
    # A configuration value that fails validation (the message names the key).
    pass


class Config:
    # Validated configuration: one attribute per key of KEYS, plus ``errors``
    # (list of messages naming each rejected key) and ``source`` (path or None).

    def __init__(self, values=None):
        for row in KEYS:
            d = row[1]
            setattr(self, row[0], list(d) if isinstance(d, tuple) else d)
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
            except (ValueError, TypeError, OverflowError) as e:  # never raises: a value validate missed
                bad.append("config: key %r rejected (%s: %s)" % (k, type(e).__name__, e))
        self.errors.extend(bad)
        return bad

    def as_dict(self):
        d = {}
        for row in KEYS:
            d[row[0]] = getattr(self, row[0])
        return d

    def get(self, key, default=None):
        return getattr(self, key, default)


def spec(key):
    # -> (default, type, lo, hi) of ``key`` (a list key's default as a new list), or None when
    # there is no such key.  The type is the default's (config_spec.py).
    for row in KEYS:
        if row[0] == key:
            d = row[1]
            if isinstance(d, bool):
                return d, bool, None, None
            if isinstance(d, tuple):
                return list(d), list, row[2], row[3]
            return d, type(d), row[2], row[3]
    return None


def validate(key, value):
    # Return ``value`` converted to the type of ``key``; raise ConfigError
    # naming the key when it is unknown, of the wrong type or out of range.
    s = spec(key) if isinstance(key, str) else None
    if s is None:
        raise ConfigError("config: unknown key '%s'" % key)
    default, typ, lo, hi = s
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
            x = _float(key, x)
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
            if typ is int and f - f == 0.0 and f == int(f):
                value = int(f)
            else:
                raise ConfigError("config: key '%s' must be an integer, got %r" % (key, s))
    if typ is int:
        if isinstance(value, float):
            if value - value != 0.0 or value != int(value):
                raise ConfigError("config: key '%s' must be an integer, got %r" % (key, value))
            value = int(value)
        if not isinstance(value, int):
            raise ConfigError("config: key '%s' must be an integer, got %r" % (key, value))
    else:
        if not isinstance(value, (int, float)):
            raise ConfigError("config: key '%s' must be a number, got %r" % (key, value))
        value = _float(key, value)
        if value - value != 0.0:
            raise ConfigError("config: key '%s' must be finite, got %r" % (key, value))
    if lo is not None and value < lo:
        raise ConfigError("config: key '%s' = %r is below the minimum %r" % (key, value, lo))
    if hi is not None and value > hi:
        raise ConfigError("config: key '%s' = %r is above the maximum %r" % (key, value, hi))
    return value


def _float(key, x):
    # float(x), a too-large int (OverflowError on CPython) reported as a ConfigError
    try:
        return float(x)
    except OverflowError:
        raise ConfigError("config: key '%s' must be finite" % key)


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


MAX_BYTES = 16384   # a config file holding every key is ~3 KB; a larger one is not read


def load(path=None):
    # Build a Config from the file at ``path`` (or the first of
    # DEFAULT_PATHS that exists).  Never raises, for any content of the file
    # (non-UTF-8 bytes, NULs, deep nesting, huge numbers...): a missing file gives
    # the defaults; a malformed file or bad keys give defaults for those keys and
    # messages in ``cfg.errors`` (fuzzed: tests/firmware/test_config_fuzz.py).
    cfg = Config()
    try:
        _load_into(cfg, path)
    except Exception as e:  # noqa: BLE001 - the last resort of "never raises": all defaults
        cfg = Config()
        cfg.errors.append("config: %s while loading (%s); all defaults kept" % (type(e).__name__, e))
    cross_check(cfg)          # compares validated numbers only: cannot raise
    return cfg


def _load_into(cfg, path):
    paths = (path,) if path else DEFAULT_PATHS
    for p in paths:
        if not _exists(p):
            if _exists(p + ".bak"):  # a reset inside save()'s fallback rename
                p = p + ".bak"
            else:
                continue
        try:
            with open(p, "rb") as f:
                raw = f.read(MAX_BYTES + 1)
        except OSError as e:
            cfg.errors.append("config: cannot read %s (%s)" % (p, e))
            continue
        cfg.source = p
        if len(raw) > MAX_BYTES:
            cfg.errors.append("config: %s is larger than %d bytes; all defaults kept" % (p, MAX_BYTES))
            break
        try:
            text = raw.decode("utf-8")
        except ValueError:  # UnicodeDecodeError (CPython) / UnicodeError (MicroPython)
            cfg.errors.append("config: %s is not UTF-8 text; all defaults kept" % p)
            break
        if text[:1] == "\ufeff":      # a byte-order mark some editors write
            text = text[1:]
        d, errs = parse(text, p.endswith(".json") or p.endswith(".json.bak"))
        cfg.errors.extend(errs)
        cfg.update(d)
        break


def cross_check(cfg):
    # Relations between keys (reported, then repaired to defaults).
    if cfg.settle_ms >= cfg.cycle_ms:
        cfg.errors.append("config: key 'settle_ms' (%d) must be below cycle_ms (%d); default used"
                          % (cfg.settle_ms, cfg.cycle_ms))
        cfg.settle_ms = min(spec("settle_ms")[0], cfg.cycle_ms // 2)
    if cfg.detumble_law not in ("bdot", "bcross", "projection", "dnm"):
        cfg.errors.append("config: key 'detumble_law' must be 'bdot', 'bcross', 'projection' or 'dnm', got %r; default used"
                          % cfg.detumble_law)
        cfg.detumble_law = spec("detumble_law")[0]
    if cfg.fine_law not in ("detumble", "bcross"):
        cfg.errors.append("config: key 'fine_law' must be 'detumble' or 'bcross', got %r; default used" % cfg.fine_law)
        cfg.fine_law = spec("fine_law")[0]
    if cfg.pointing_law not in ("spin", "pd"):
        cfg.errors.append("config: key 'pointing_law' must be 'spin' or 'pd', got %r; default used" % cfg.pointing_law)
        cfg.pointing_law = spec("pointing_law")[0]
    if cfg.pointing_law == "spin" and not cfg.pointing_max_rate_deg_s > cfg.pointing_spin_deg_s:
        cfg.errors.append("config: key 'pointing_max_rate_deg_s' (%g) must exceed pointing_spin_deg_s (%g); "
                          "defaults used" % (cfg.pointing_max_rate_deg_s, cfg.pointing_spin_deg_s))
        cfg.pointing_max_rate_deg_s = spec("pointing_max_rate_deg_s")[0]
        cfg.pointing_spin_deg_s = spec("pointing_spin_deg_s")[0]
    if cfg.pointing_target not in ("sun",):
        cfg.errors.append("config: key 'pointing_target' must be 'sun', got %r; default used" % cfg.pointing_target)
        cfg.pointing_target = "sun"
    if cfg.sun_off > cfg.sun_on:
        cfg.errors.append("config: key 'sun_off' must not exceed sun_on; defaults used")
        cfg.sun_on = spec("sun_on")[0]
        cfg.sun_off = spec("sun_off")[0]
    if cfg.watchdog_s and cfg.watchdog_s * 1000 < 2 * cfg.cycle_ms:
        # fed once per cycle: the period must cover a cycle and an overrun
        cfg.errors.append("config: key 'watchdog_s' (%d) must be 0 or at least 2 cycle_ms (%d ms); watchdog off"
                          % (cfg.watchdog_s, cfg.cycle_ms))
        cfg.watchdog_s = 0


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
