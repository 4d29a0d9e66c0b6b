"""The checks every `adcs` subcommand makes before it works (one place for all of them).

A subcommand calls these first, before it creates a folder or a file, and raises
:class:`UsageError` with one line naming the value, what is allowed and where the
value came from; ``ground/cli.py`` prints it as ``adcs COMMAND: ...`` and exits 2.

* numbers from the command line: :func:`number` (finite, range, integer);
* ``KEY=VALUE`` lists: :func:`parse_kv` with one value syntax for every command
  (:func:`parse_value`: integers, floats, true/false, TOML lists and quoted strings,
  else the bare text);
* the flight config (``--config FILE``, ``--set KEY=VALUE``) through the flight's own
  validator, ``firmware/lib/adcs/config.py`` (the same KEYS and ranges the board
  applies, so ground and flight agree), with the near key for a misspelt one:
  :func:`flight_config`;
* the truth scenario and its ``--sim`` overrides through ``sim/scenario.py``:
  :func:`scenario`;
* a mission epoch and length inside the on-board IGRF coefficient table
  (``firmware/lib/adcs/igrf14.txt``): :func:`igrf_span`;
* the deprecated spellings of the options (one release): :class:`Deprecated`.

The option vocabulary shared by the subcommands: ``--set KEY=VALUE`` is the flight
config, ``--sim KEY=VALUE`` a truth-scenario override, ``--duration-s`` seconds and
``--orbits`` orbits of the scenario's nominal period, ``--seed`` a non-negative int.
"""
import argparse
import difflib
import math
import os
import sys
import tomllib

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
IGRF_FILE = os.path.join(REPO, "firmware", "lib", "adcs", "igrf14.txt")
# the truth simulator's IGRF-14 (brahe 1.8 igrf_ecef) raises after this epoch
# ("IGRF epoch 2031.41 is outside valid range [1900.0, 2030.0]")
TRUTH_IGRF_END = 2030.0


class UsageError(Exception):
    """Bad input to an `adcs` subcommand: one line (value, allowed range, source); exit 2."""


# ----------------------------------------------------------------------------- numbers
def number(opt, value, lo=None, hi=None, lo_open=False, integer=False, unit=""):
    """Check a command-line number: finite, inside [lo, hi] (or (lo, hi] with lo_open)."""
    if value is None:
        return None
    u = (" " + unit) if unit else ""
    if integer:
        allowed = "an integer"
    else:
        allowed = "a finite number"
    if lo is not None and hi is not None:
        allowed += " in %s%s, %s]%s" % ("(" if lo_open else "[", _g(lo), _g(hi), u)
    elif lo is not None:
        allowed += " %s %s%s" % (">" if lo_open else ">=", _g(lo), u)
    elif hi is not None:
        allowed += " <= %s%s" % (_g(hi), u)
    bad = isinstance(value, bool) or not isinstance(value, (int, float))
    if not bad and not integer and not math.isfinite(value):
        bad = True
    if not bad and integer and int(value) != value:
        bad = True
    if not bad and lo is not None and (value <= lo if lo_open else value < lo):
        bad = True
    if not bad and hi is not None and value > hi:
        bad = True
    if bad:
        raise UsageError("%s %s: must be %s (command line)" % (opt, _g(value), allowed))
    return value


def _g(v):
    return ("%g" % v) if isinstance(v, float) else str(v)


def seed(opt, value):
    return number(opt, value, lo=0, hi=2 ** 63 - 1, integer=True)


def length(args):
    """Check ``--duration-s`` / ``--orbits`` of ``args`` (both > 0 when given)."""
    number("--duration-s", getattr(args, "duration_s", None), lo=0.0, lo_open=True, unit="s")
    number("--orbits", getattr(args, "orbits", None), lo=0.0, lo_open=True)


# ----------------------------------------------------------------------------- KEY=VALUE
def parse_value(text, toml=True):
    """One value syntax for every ``KEY=VALUE`` option: ``5`` int, ``0.3``/``1e-3`` float,
    ``true``/``false`` (or ``True``/``False``) bool, with ``toml`` a TOML list ``[0, 0, 1]``
    or a quoted string ``"a b"``; anything else is the text itself (``MAG_CAL``,
    ``2021-01-01T00:00:00``, and without ``toml`` ``[0, 0, 1]``, which the flight config's
    validator parses itself).  Flight-config values (``--set``) are parsed without ``toml``:
    exactly what ``adcs montecarlo`` always did, so its run identity is unchanged."""
    v = text.strip()
    for conv in (int, float):
        try:
            return conv(v)
        except ValueError:
            pass
    if v in ("true", "True"):
        return True
    if v in ("false", "False"):
        return False
    if toml and v[:1] in "[\"'":
        try:
            x = tomllib.loads("v = " + v)["v"]
        except tomllib.TOMLDecodeError:
            return v
        if isinstance(x, (list, str)):
            return x
    return v


def parse_kv(items, opt, toml=True):
    """['k=v', ...] -> {k: parse_value(v, toml)} (later items win); 'k' without '=' is refused."""
    out = {}
    for it in items or []:
        if "=" not in it:
            raise UsageError("%s %r: expected KEY=VALUE (command line)" % (opt, it))
        k, v = it.split("=", 1)
        k = k.strip()
        if not k:
            raise UsageError("%s %r: empty KEY in KEY=VALUE (command line)" % (opt, it))
        out[k] = parse_value(v, toml)
    return out


def near(word, choices):
    """' (did you mean X?)' for the closest of ``choices``, else ''."""
    m = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return " (did you mean %s?)" % m[0] if m else ""


# ----------------------------------------------------------------------------- flight config
def _fconfig():
    from boards.twin import shimpath

    shimpath.activate()
    from adcs import config as fconfig

    return fconfig


def flight_config(sets=None, config_path=None, base=None, set_opt="--set"):
    """Validate the flight config a command will fly with, as the board would.

    ``base``: dict of the command's own settings (e.g. --quick's); ``config_path``: a
    config file as on the drive (must exist; every error in it is refused); ``sets``:
    the ``--set`` dict (overrides both).  Each key goes through the flight's own
    ``adcs.config.validate`` (config_spec.py KEYS: types and ranges), then the flight's cross-checks
    (e.g. settle_ms < cycle_ms).  Returns the validated ``adcs.config.Config``.
    """
    fconfig = _fconfig()
    if config_path is not None:
        if not os.path.isfile(config_path):
            raise UsageError("--config %s: no such file (a flight config file, JSON or key = value lines)"
                             % config_path)
        cfg = fconfig.load(config_path)
        if cfg.errors:
            raise UsageError("--config %s: %s" % (config_path, "; ".join(cfg.errors)))
    else:
        cfg = fconfig.Config()
    for src, values in (("command", base), (set_opt, sets)):
        for k, v in (values or {}).items():
            try:
                setattr(cfg, k, fconfig.validate(k, v))
            except fconfig.ConfigError as e:
                hint = (near(k, [r[0] for r in fconfig.KEYS]) if fconfig.spec(k) is None else _range(fconfig, k))
                raise UsageError("%s %s=%s: %s%s (flight config, firmware/lib/adcs/config_spec.py)"
                                 % (set_opt if src == set_opt else "flight config", k, v, _strip(e), hint))
    fconfig.cross_check(cfg)
    if cfg.errors:
        msgs = [_strip(e).replace("; defaults used", "").replace("; default used", "") for e in cfg.errors]
        raise UsageError("%s: %s (flight config cross-check, firmware/lib/adcs/config.py)"
                         % (set_opt, "; ".join(msgs)))
    return cfg


def _strip(e):
    s = str(e)
    return s[len("config: "):] if s.startswith("config: ") else s


def _range(fconfig, k):
    _d, typ, lo, hi = fconfig.spec(k)
    if typ in (int, float) and (lo is not None or hi is not None):
        return " (allowed %s in [%s, %s])" % (typ.__name__, lo, hi)
    return ""


# ----------------------------------------------------------------------------- scenario
def scenario(name, overrides=None, opt="--sim", sources=None, build_seed=None):
    """Load and validate the truth scenario with its overrides; ScenarioError -> UsageError
    naming the option an override came from (``sources``: key -> option, default ``opt``).
    With ``build_seed`` the simulator is also built once (0.2 s), which checks what only it
    can (e.g. that sensors.sun.albedo_grid names a readable grid)."""
    import warnings

    from sim import environment
    from sim.scenario import ScenarioError, load_scenario

    overrides = overrides or {}

    def src(e, values=False):
        hit = [k for k in overrides if k in str(e) or (values and str(overrides[k]) in str(e))]
        return " (%s)" % (sources or {}).get(hit[0], opt) if hit else ""

    try:
        sc = load_scenario(name, overrides or None)
        environment.parse_utc(sc["epoch"]["utc"])
    except ScenarioError as e:
        raise UsageError("scenario: %s%s" % (e, src(e))) from None
    except ValueError as e:
        raise UsageError("scenario %s: %s%s" % (name, e, src(e))) from None
    if build_seed is not None:
        from sim import Simulator

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")       # the run itself warns (e.g. albedo fallback)
                Simulator(sc, seed=int(build_seed))
        except (ValueError, RuntimeError) as e:
            raise UsageError("scenario %s: %s%s" % (sc["_source"], e, src(e, values=True))) from None
    return sc


# ----------------------------------------------------------------------------- IGRF table
def igrf_epochs(path=IGRF_FILE):
    """The EPOCHS line of the on-board coefficient file (decimal years)."""
    with open(path) as f:
        for line in f:
            if line.startswith("EPOCHS"):
                return [float(x) for x in line.split()[1:]]
    raise UsageError("%s has no EPOCHS line" % path)


def igrf_span(epoch_utc, duration_s, allow, flag="--igrf-extrapolate", source="epoch.utc"):
    """Refuse a mission whose span [epoch, epoch + duration] leaves the on-board IGRF
    table unless ``allow`` (then a one-line note: the flight extrapolates the secular
    variation and flags it).  Returns the years outside (0.0 inside)."""
    import datetime as _dt

    from sim import environment

    d0 = environment.parse_utc(epoch_utc)
    d1 = d0 + _dt.timedelta(seconds=float(duration_s))
    ep = igrf_epochs()
    first = _dt.datetime(int(ep[0]), 1, 1)
    last = _dt.datetime(int(ep[-1]), 1, 1)
    out = 0.0
    if d0 < first:
        out = (first - d0).total_seconds() / (365.25 * 86400)
        where = "%.2f years before the first epoch %.1f" % (out, ep[0])
    elif d1 > last:
        out = (d1 - last).total_seconds() / (365.25 * 86400)
        where = "%.2f years after the last epoch %.1f" % (out, ep[-1])
    if out == 0.0:
        return 0.0
    if d1 > _dt.datetime(int(TRUTH_IGRF_END), 1, 1):
        raise UsageError("%s %s (+%.0f s) ends after %.1f: the truth simulator's IGRF-14 (brahe) ends there, as "
                         "does the on-board table (firmware/lib/adcs/igrf14.txt), so no mission can be flown past "
                         "it; choose an earlier epoch" % (source, epoch_utc, duration_s, TRUTH_IGRF_END))
    msg = ("%s %s (+%.0f s) is outside the on-board IGRF table %.1f-%.1f (firmware/lib/adcs/igrf14.txt): %s"
           % (source, epoch_utc, duration_s, ep[0], ep[-1], where))
    if not allow:
        raise UsageError(msg + "; choose an epoch inside it, or pass %s to fly it with the flight's "
                         "secular-variation extrapolation (flagged in its events)" % flag)
    print("note: %s; flying anyway (%s): the flight extrapolates the secular variation and flags it"
          % (msg, flag), file=sys.stderr)
    return out


# ----------------------------------------------------------------------------- deprecated spellings
class Deprecated(argparse.Action):
    """An old option spelling kept for one release: acts as ``new`` and prints a one-line note.

        p.add_argument("--sim-set", action=Deprecated, new="--sim", dest="sim", append=True,
                       help=argparse.SUPPRESS)
    """

    def __init__(self, option_strings, dest, new=None, append=False, convert=None, **kw):
        self.new = new
        self.append = append
        self.convert = convert
        super().__init__(option_strings, dest, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        print("%s: %s is deprecated (kept for one release): use %s" % (parser.prog, option_string, self.new),
              file=sys.stderr)
        if self.convert is not None:
            try:
                values = self.convert(values)
            except ValueError:
                parser.error("argument %s: invalid value %r" % (option_string, values))
        if self.append:
            cur = list(getattr(namespace, self.dest, None) or [])
            cur.append(values)
            setattr(namespace, self.dest, cur)
        else:
            setattr(namespace, self.dest, values)


# ----------------------------------------------------------------------------- the shared options
def add_length_options(p, default_orbits, what="run", duration_dest="duration_s"):
    """``--duration-s S`` (overrides ``--orbits``) and ``--orbits N``; ``--duration`` is the
    deprecated spelling of ``--duration-s``."""
    p.add_argument("--duration-s", dest=duration_dest, type=float, default=None, metavar="S",
                   help="%s length in seconds (overrides --orbits)" % what)
    p.add_argument("--orbits", type=float, default=default_orbits,
                   help="%s length in orbits of the scenario's nominal period (default %s)"
                        % (what, "one orbit" if default_orbits is None else "%g" % default_orbits))
    p.add_argument("--duration", dest=duration_dest, action=Deprecated, new="--duration-s", convert=float,
                   help=argparse.SUPPRESS)


def add_flight_set_option(p):
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one flight-config key (repeatable), e.g. --set cycle_ms=200; checked by the "
                        "flight's own validator (firmware/lib/adcs/config_spec.py)")


def add_sim_option(p, dest="sim", old=None):
    """``--sim KEY=VALUE`` (repeatable) scenario overrides; ``old``: a deprecated spelling."""
    p.add_argument("--sim", dest=dest, action="append", default=[], metavar="KEY=VALUE",
                   help="override one truth-scenario key (repeatable, TOML value syntax), e.g. "
                        "--sim sensors.profile=thesis-effective (keys: sim/README.md)")
    if old:
        p.add_argument(old, dest=dest, action=Deprecated, new="--sim", append=True, help=argparse.SUPPRESS)


def add_igrf_option(p):
    p.add_argument("--igrf-extrapolate", action="store_true",
                   help="fly an epoch outside the on-board IGRF table (firmware/lib/adcs/igrf14.txt, 2020-2030): "
                        "the flight extrapolates the secular variation and flags it; refused without this")
