"""Scenario files (TOML, stdlib tomllib): schema, validation, defaults, profiles.

`load_scenario(path_or_name, overrides=None)` returns a nested dict with every
key of SCHEMA resolved (file value, else noise-profile value, else default).
A name without a slash or suffix ("pycubed_1u") refers to sim/scenarios/<name>.toml.
`overrides` is a dict of dotted keys, e.g. {"orbit.forces.drag": False}.
Invalid files raise ScenarioError naming the field and the allowed range.
"""
import copy
import difflib
import math
import os
import tomllib

SCENARIO_DIR = os.path.join(os.path.dirname(__file__), "scenarios")

_D2R = math.pi / 180.0


class ScenarioError(ValueError):
    pass


# key: (kind, default, constraint). kind: float, int, bool, str, vec3, vec4, mat3, choice
# constraint: (lo, hi) for numbers / vectors (each element), tuple of choices for choice.
_INF = float("inf")
SCHEMA = {
    "meta.name": ("str", "unnamed", None),
    "meta.description": ("str", "", None),
    "epoch.utc": ("str", "2025-06-01T00:00:00", None),
    # orbit
    "orbit.kind": ("choice", "sampled", ("sampled", "keplerian", "tle")),
    "orbit.alt_km_mean": ("float", 421.0, (150.0, 2000.0)),
    "orbit.alt_km_sigma": ("float", 10.0, (0.0, 200.0)),
    "orbit.e_mean": ("float", 0.0001717, (0.0, 0.1)),
    "orbit.e_sigma": ("float", 0.001, (0.0, 0.05)),
    "orbit.i_deg_mean": ("float", 51.6426, (0.0, 180.0)),
    "orbit.i_deg_sigma": ("float", 12.0, (0.0, 90.0)),
    "orbit.raan_deg_mean": ("float", 178.1369, (-360.0, 360.0)),
    "orbit.raan_deg_sigma": ("float", 20.0, (0.0, 360.0)),
    "orbit.argp_deg_mean": ("float", 174.7410, (-360.0, 360.0)),
    "orbit.argp_deg_sigma": ("float", 20.0, (0.0, 360.0)),
    "orbit.M_deg_mean": ("float", 330.7918, (-360.0, 360.0)),
    "orbit.M_deg_sigma": ("float", 50.0, (0.0, 360.0)),
    "orbit.a_km": ("float", 6378.1363 + 421.0, (6528.0, 50000.0)),
    "orbit.e": ("float", 0.0001717, (0.0, 0.9)),
    "orbit.i_deg": ("float", 51.6426, (0.0, 180.0)),
    "orbit.raan_deg": ("float", 178.1369, (-360.0, 360.0)),
    "orbit.argp_deg": ("float", 174.7410, (-360.0, 360.0)),
    "orbit.M_deg": ("float", 330.7918, (-360.0, 360.0)),
    "orbit.tle_line1": ("str", "", None),
    "orbit.tle_line2": ("str", "", None),
    "orbit.forces.gravity_degree": ("int", 20, (0, 120)),
    "orbit.forces.gravity_order": ("int", 20, (0, 120)),
    "orbit.forces.gravity_model": ("choice", "EGM2008_120", ("EGM2008_120", "GGM05S", "JGM3")),
    "orbit.forces.drag": ("bool", True, None),
    "orbit.forces.srp": ("bool", True, None),
    "orbit.forces.third_body": ("bool", True, None),
    "orbit.forces.max_step_s": ("float", 10.0, (1.0, 60.0)),
    "orbit.forces.abs_tol": ("float", 1e-8, (1e-14, 1e-2)),
    "orbit.forces.rel_tol": ("float", 1e-10, (1e-14, 1e-4)),
    # spacecraft
    "spacecraft.mass_kg": ("float", 1.3, (0.05, 200.0)),
    "spacecraft.inertia_kg_m2": ("mat3", [[2.48e-3, 0.0, 0.0], [0.0, 2.48e-3, 0.0], [0.0, 0.0, 2.17e-3]], (-10.0, 10.0)),
    "spacecraft.dims_m": ("vec3", [0.1, 0.1, 0.1135], (0.01, 3.0)),
    "spacecraft.com_offset_m": ("vec3", [0.0, 0.0, 0.0], (-0.5, 0.5)),
    "spacecraft.cd": ("float", 2.2, (0.5, 5.0)),
    "spacecraft.cr": ("float", 1.5, (0.0, 2.0)),
    "spacecraft.specular": ("float", 0.1, (0.0, 1.0)),
    "spacecraft.drag_area_m2": ("float", 0.011, (1e-5, 100.0)),
    "spacecraft.srp_area_m2": ("float", 0.011, (1e-5, 100.0)),
    "spacecraft.residual_dipole_Am2": ("vec3", [0.0, 0.0, 0.0], (-1.0, 1.0)),
    "spacecraft.residual_dipole_sigma_Am2": ("float", 1e-3, (0.0, 1.0)),
    # attitude
    "attitude.dt_s": ("float", 0.1, (1e-3, 1.0)),
    "attitude.initial": ("choice", "detumbled", ("detumbled", "tumbling", "fixed", "dispersed")),
    # "dispersed": |omega0| uniform in [omega0_min_deg_s, omega0_max_deg_s] about an axis uniform on
    # the sphere (Willis et al. 2024: 30 deg/s, random direction)
    "attitude.omega0_min_deg_s": ("float", 30.0, (0.0, 360.0)),
    "attitude.omega0_max_deg_s": ("float", 30.0, (0.0, 360.0)),
    "attitude.omega0_rad_s": ("vec3", [0.0, 0.0, 0.0], (-10.0, 10.0)),
    "attitude.q0": ("vec4", [0.0, 0.0, 0.0, 0.0], (-1.0, 1.0)),
    "attitude.torques.gravity_gradient": ("bool", True, None),
    "attitude.torques.residual_dipole": ("bool", True, None),
    "attitude.torques.aero": ("bool", True, None),
    "attitude.torques.srp": ("bool", True, None),
    "attitude.torques.control": ("bool", True, None),
    # numerics
    "sim.knot_s": ("float", 1.0, (0.1, 10.0)),
    "sim.chunk_s": ("float", 60.0, (10.0, 3600.0)),
    # sensors
    "sensors.profile": ("choice", "thesis-stated", ("thesis-stated", "thesis-effective")),
    "sensors.realism": ("bool", False, None),
    "sensors.gyro.rate_hz": ("float", 25.0, (0.1, 1000.0)),
    "sensors.gyro.noise_rad_s": ("float", None, (0.0, 1.0)),
    "sensors.gyro.bias_walk_rad_s_sqrt_s": ("float", None, (0.0, 1e-2)),
    "sensors.gyro.bias0_sigma_rad_s": ("float", None, (0.0, 1.0)),
    "sensors.gyro.range_deg_s": ("float", 500.0, (125.0, 2000.0)),
    "sensors.magnetometer.rate_hz": ("float", 25.0, (0.1, 1000.0)),
    "sensors.magnetometer.noise_uT": ("float", None, (0.0, 100.0)),
    "sensors.magnetometer.scale_sigma": ("float", 0.2, (0.0, 1.0)),
    "sensors.magnetometer.angle_sigma_deg": ("float", None, (0.0, 30.0)),
    "sensors.magnetometer.bias_sigma_uT": ("float", 1.0, (0.0, 100.0)),
    "sensors.magnetometer.lsb_uT": ("float", 1.0 / 16.0, (1e-4, 10.0)),
    "sensors.magnetometer.range_uT": ("float", 1300.0, (100.0, 5000.0)),      # BMM150 x, y: +-1300 uT
    "sensors.magnetometer.range_z_uT": ("float", 2500.0, (100.0, 5000.0)),    # BMM150 z: +-2500 uT
    # per-axis gain of the PyCubed bmx160.py driver's single 1/16 uT/LSB decoding of the
    # BMM150 words (pycubed-hardware.md §4.1: x, y ~1.7-1.8x high, z ~0.8x); applied
    # after T when sensors.realism is on; [1, 1, 1] = a correct driver
    "sensors.magnetometer.driver_gain": ("vec3", [1.0, 1.0, 1.0], (0.1, 10.0)),
    "sensors.sun.rate_hz": ("float", 5.0, (0.1, 100.0)),
    "sensors.sun.noise": ("float", None, (0.0, 1.0)),
    "sensors.sun.C_sigma": ("float", 0.15, (0.0, 0.5)),
    "sensors.sun.angle_sigma_deg": ("float", 4.0, (0.0, 30.0)),
    "sensors.sun.albedo": ("bool", True, None),
    "sensors.sun.albedo_grid": ("str", "", None),
    # synthetic weather on the truth reflectivity map (sim.albedo.cloud_perturbed), drawn per
    # seed: lognormal factor sigma (0 = the TOMS annual mean as is) over a scale_deg length
    "sensors.sun.albedo_cloud_sigma": ("float", 0.0, (0.0, 2.0)),
    "sensors.sun.albedo_cloud_scale_deg": ("float", 10.0, (0.5, 90.0)),
    "sensors.sun.sun_distance_scaling": ("bool", True, None),
    "sensors.sun.saturation": ("float", 1.0, (0.05, 10.0)),
    "sensors.sun.lsb": ("float", 1.0 / 4096.0, (1e-7, 0.1)),
    # TSL2561 integration time (realism only): 0 = off (saturation/lsb above as given);
    # 13.7, 101 or 402 ms: one new reading per integration period, raw-count clip at the
    # driver thresholds (4900, 37000, 65000), count scale proportional to the integration
    # time, with sensors.sun.saturation = the reading that clips at 402 ms
    "sensors.sun.integration_ms": ("choice", 0.0, (0.0, 13.7, 101.0, 402.0)),
    "sensors.position.rate_hz": ("float", 1.0, (0.01, 100.0)),
    "sensors.position.noise_km": ("float", None, (0.0, 1000.0)),
    # actuators
    "actuators.coils.turns": ("vec3", [100.0, 100.0, 100.0], (1.0, 10000.0)),
    "actuators.coils.area_m2": ("vec3", [0.0064, 0.0064, 0.0064], (1e-5, 1.0)),
    "actuators.coils.resistance_ohm": ("vec3", [45.0, 45.0, 45.0], (0.1, 10000.0)),
    "actuators.coils.driver": ("choice", "drv8830", ("drv8830", "ideal")),
    "actuators.coils.leak_uT_per_Am2": ("vec3", [400.0, 400.0, 400.0], (0.0, 1e5)),
}

# Noise profiles (thesis-reference-code.md §3.4). Values fill keys the file leaves unset.
PROFILES = {
    "thesis-stated": {   # thesis Table 5.3 (and Table 5.2 for the angles)
        "sensors.magnetometer.noise_uT": 0.3,
        "sensors.gyro.noise_rad_s": 2.73e-4,
        "sensors.gyro.bias_walk_rad_s_sqrt_s": 1.45e-5,
        "sensors.gyro.bias0_sigma_rad_s": 5.0 * _D2R,   # not stated in the thesis; the code's N(0, 5 deg/s)
        "sensors.position.noise_km": 20.0,
        "sensors.sun.noise": 0.01,
        "sensors.magnetometer.angle_sigma_deg": 4.0,
    },
    "thesis-effective": {   # what the thesis code actually simulated
        "sensors.magnetometer.noise_uT": 0.3e-6 * 0.2,     # sigma_B*dt applied to uT: ~6e-8 uT
        "sensors.gyro.noise_rad_s": 2.73e-4 * 0.2,         # sigma*dt at HEAD: 5.46e-5 rad/s
        "sensors.gyro.bias_walk_rad_s_sqrt_s": 3.4e-6,     # per-RK-stage draws ~ 1.5e-6 per 0.2 s step
        "sensors.gyro.bias0_sigma_rad_s": 5.0 * _D2R,
        "sensors.position.noise_km": 20.0,
        "sensors.sun.noise": 0.01,
        "sensors.magnetometer.angle_sigma_deg": 3.0,       # thesis-time commits (4 deg from 2022-08-10)
    },
}


def _flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        key = prefix + k
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _rng(c):
    lo, hi = c
    return "[%g, %g]" % (lo, hi)


def _check(key, val, where):
    kind, _default, c = SCHEMA[key]

    def bad(msg):
        raise ScenarioError("%s: %s = %r %s" % (where, key, val, msg))

    if kind == "str":
        if not isinstance(val, str):
            bad("must be a string")
        return val
    if kind == "bool":
        if not isinstance(val, bool):
            bad("must be true or false")
        return val
    if kind == "choice":
        numeric = not isinstance(c[0], str)
        if (numeric and (isinstance(val, bool) or not isinstance(val, (int, float)))) or val not in c:
            bad("is not allowed (allowed: %s)" % ", ".join("%g" % x if numeric else x for x in c))
        return float(val) if numeric else val
    if kind in ("float", "int"):
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            bad("must be a number in %s" % _rng(c))
        if kind == "int" and not float(val).is_integer():
            bad("must be an integer in %s" % _rng(c))
        if not (c[0] <= val <= c[1]) or (isinstance(val, float) and math.isnan(val)):
            bad("is out of range %s" % _rng(c))
        return int(val) if kind == "int" else float(val)
    n = {"vec3": 3, "vec4": 4}.get(kind)
    if n is not None:
        if not isinstance(val, list) or len(val) != n or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in val):
            bad("must be a list of %d numbers" % n)
        for x in val:
            if not (c[0] <= x <= c[1]):
                bad("has an element out of range %s" % _rng(c))
        return [float(x) for x in val]
    if kind == "mat3":
        if not isinstance(val, list) or len(val) != 3 or not all(isinstance(r, list) and len(r) == 3 for r in val):
            bad("must be a 3x3 list of lists")
        for r in val:
            for x in r:
                if isinstance(x, bool) or not isinstance(x, (int, float)) or not (c[0] <= x <= c[1]):
                    bad("must hold numbers in %s" % _rng(c))
        return [[float(x) for x in r] for r in val]
    raise AssertionError(kind)


def _unflatten(flat):
    out = {}
    for key, v in flat.items():
        parts = key.split(".")
        d = out
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = v
    return out


def resolve_path(path_or_name):
    p = str(path_or_name)
    if os.sep not in p and "/" not in p and not p.endswith(".toml"):
        cand = os.path.join(SCENARIO_DIR, p + ".toml")
        if not os.path.exists(cand):
            raise ScenarioError("unknown scenario %r%s (built-in: %s)" % (p, _near(p, builtin_names()),
                                                                         ", ".join(builtin_names())))
        return cand
    if not os.path.isfile(p):
        what = "is a directory, not a scenario file" if os.path.isdir(p) else "does not exist"
        raise ScenarioError("scenario file %s %s (a TOML file, or a built-in name: %s)"
                            % (p, what, ", ".join(builtin_names())))
    return p


def builtin_names():
    """The built-in scenario names (sim/scenarios/*.toml)."""
    return sorted(f[:-5] for f in os.listdir(SCENARIO_DIR) if f.endswith(".toml"))


def _near(word, choices):
    m = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return " (did you mean %s?)" % m[0] if m else ""


def load_scenario(path_or_name, overrides=None):
    """Load, validate and resolve a scenario -> nested dict (see module doc)."""
    if isinstance(path_or_name, dict):
        raw, where = copy.deepcopy(path_or_name), "scenario dict"
    else:
        path = resolve_path(path_or_name)
        where = os.path.basename(path)
        with open(path, "rb") as f:
            try:
                raw = tomllib.load(f)
            except tomllib.TOMLDecodeError as exc:
                raise ScenarioError("%s: not valid TOML: %s" % (where, exc)) from exc
    flat = _flatten(raw)
    for k, v in (overrides or {}).items():
        flat[k] = v
    unknown = [k for k in flat if k not in SCHEMA]
    if unknown:
        raise ScenarioError("%s: unknown key %s%s (see sim/README.md for the allowed keys)"
                            % (where, unknown[0], _near(unknown[0], SCHEMA)))
    resolved = {}
    for k in flat:
        resolved[k] = _check(k, flat[k], where)
    prof = PROFILES[resolved.get("sensors.profile", SCHEMA["sensors.profile"][1])]
    for k, (kind, default, _c) in SCHEMA.items():
        if k not in resolved:
            resolved[k] = copy.deepcopy(prof.get(k, default))
    # cross-field checks
    from sim.environment import parse_utc

    try:
        parse_utc(resolved["epoch.utc"])
    except ValueError as exc:
        raise ScenarioError("%s: %s" % (where, exc)) from None
    if resolved["orbit.forces.gravity_order"] > resolved["orbit.forces.gravity_degree"]:
        raise ScenarioError("%s: orbit.forces.gravity_order = %d must not exceed gravity_degree = %d"
                            % (where, resolved["orbit.forces.gravity_order"], resolved["orbit.forces.gravity_degree"]))
    if resolved["orbit.kind"] == "tle" and not (resolved["orbit.tle_line1"] and resolved["orbit.tle_line2"]):
        raise ScenarioError("%s: orbit.kind = 'tle' needs orbit.tle_line1 and orbit.tle_line2" % where)
    if resolved["orbit.kind"] == "keplerian":
        a = resolved["orbit.a_km"]
        e = resolved["orbit.e"]
        if a * (1.0 - e) < 6378.1363 + 100.0:
            raise ScenarioError("%s: orbit.a_km = %g with orbit.e = %g puts perigee below 100 km altitude"
                                % (where, a, e))
    J = resolved["spacecraft.inertia_kg_m2"]
    _check_inertia(J, where)
    q0 = resolved["attitude.q0"]
    if resolved["attitude.initial"] == "fixed":
        n = math.sqrt(sum(x * x for x in q0))
        if abs(n - 1.0) > 1e-6:
            raise ScenarioError("%s: attitude.q0 = %r must be a unit quaternion when attitude.initial = 'fixed' "
                                "(norm %.6g)" % (where, q0, n))
    if resolved["attitude.omega0_min_deg_s"] > resolved["attitude.omega0_max_deg_s"]:
        raise ScenarioError("%s: attitude.omega0_min_deg_s = %g must not exceed attitude.omega0_max_deg_s = %g"
                            % (where, resolved["attitude.omega0_min_deg_s"], resolved["attitude.omega0_max_deg_s"]))
    if resolved["sim.chunk_s"] / resolved["sim.knot_s"] != round(resolved["sim.chunk_s"] / resolved["sim.knot_s"]):
        raise ScenarioError("%s: sim.chunk_s must be a multiple of sim.knot_s" % where)
    if abs(resolved["sim.knot_s"] / resolved["attitude.dt_s"] - round(resolved["sim.knot_s"] / resolved["attitude.dt_s"])) > 1e-9:
        raise ScenarioError("%s: sim.knot_s = %g must be a multiple of attitude.dt_s = %g"
                            % (where, resolved["sim.knot_s"], resolved["attitude.dt_s"]))
    sc = _unflatten(resolved)
    a_nom = (resolved["orbit.a_km"] if resolved["orbit.kind"] == "keplerian"
             else 6378.1363 + resolved["orbit.alt_km_mean"]) * 1e3
    sc["orbit"]["period_s"] = 2.0 * math.pi * math.sqrt(a_nom ** 3 / 3.986004415e14)
    sc["_source"] = where
    return sc


def _check_inertia(J, where):
    import numpy as np

    A = np.array(J)
    if not np.allclose(A, A.T, rtol=0, atol=1e-12):
        raise ScenarioError("%s: spacecraft.inertia_kg_m2 must be symmetric" % where)
    ev = np.linalg.eigvalsh(A)
    if ev.min() <= 0:
        raise ScenarioError("%s: spacecraft.inertia_kg_m2 must be positive definite (eigenvalues %s)" % (where, ev))
    s = np.sort(ev)
    if s[2] > s[0] + s[1] + 1e-12:
        raise ScenarioError("%s: spacecraft.inertia_kg_m2 violates the triangle inequality of principal moments %s"
                            % (where, s))
