# The calibration store: the finished calibrations as one record of the persistent store
# (adcs/persist.py: A/B slots, CRC-32, version, sequence number) named cfg.cal_path (default
# /adcs_cal: the drive files /adcs_cal.a and /adcs_cal.b, NVM as the fallback).  The payload is
# compact JSON, so a record read off the drive is still legible.
#
# Record (version 1):
#     {"version": 1, "t_ns": int,
#      "mag_params": [a, b, c, rho, lam, phi, x0, y0, z0],        # Eq. 3.11, rad and uT
#      "diode_C": [6], "diode_alpha": [6, rad], "diode_eps": [6, rad],
#      "magcal_failed": true}                # present when the magnetometer calibration gave up
# Either calibration may be absent.  Ground tools write the record with this module too
# (ground/diodecal.py loads it by path).
#
# CircuitPython only.
from adcs import persist

VERSION = 1


def record(t_ns, mag_params=None, C=None, alpha=None, eps=None, magcal_failed=False):
    # The store's dict for the given calibrations (None: not included).
    d = {"version": VERSION, "t_ns": t_ns}
    if mag_params is not None:
        d["mag_params"] = [float(x) for x in mag_params]
    if C is not None:
        d["diode_C"] = [float(C[j]) for j in range(6)]
        d["diode_alpha"] = [float(alpha[j]) for j in range(6)]
        d["diode_eps"] = [float(eps[j]) for j in range(6)]
    if magcal_failed:
        d["magcal_failed"] = True
    return d


def save(path, d):
    # Write ``d`` as the newest copy of record ``path``, mirrored: persist writes the slot without
    # the newest good copy, so a second save puts ``d`` in the other slot too.  A calibration
    # then survives one copy corrupted at rest (a bad CRC falls back to the other copy, which is
    # the same record, not an older calibration), and a cleared calibration cannot come back
    # from the older slot.  A reset during the first write leaves the previous record in both
    # slots; during the second, the first copy is the newest good one.  -> "drive" or "nvm"
    # (the first copy).  Raises OSError when no medium takes it (a drive read-only to the code
    # and no NVM) for the caller to log; the mirror copy failing alone is not an error.
    import gc
    import json
    data = json.dumps(d).encode()
    where = persist.save(path, data, VERSION)
    gc.collect()          # the first copy's buffers (slot reads, record, read-back) before the second
    try:
        persist.save(path, data, VERSION)
    except OSError:
        pass
    data = None
    gc.collect()          # and the second's, before the cycle goes on (a once-a-mission event)
    return where


def _floats(d, key, n):
    v = d.get(key)
    if v is None:
        return None
    if not isinstance(v, list) or len(v) != n:
        raise ValueError("%s is not a list of %d numbers" % (key, n))
    out = []
    for x in v:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise ValueError("%s holds a non-number" % key)
        x = float(x)
        if x != x or x > 1e30 or x < -1e30:
            raise ValueError("%s holds a non-finite number" % key)
        out.append(x)
    return out


def load(path):
    # -> (dict, note): the stored calibrations, checked (lists of finite numbers of the right
    # length; the diode lists come together), or (None, reason).  ``note`` names a refused copy
    # even when an older good one was used.  Never raises.
    data, note = persist.load(path, VERSION)
    if data is None:
        return None, note
    try:
        import json
        d = json.loads(data)
        if not isinstance(d, dict):
            raise ValueError("not a JSON object")
        out = {"t_ns": d.get("t_ns", 0), "magcal_failed": d.get("magcal_failed") is True,
               "mag_params": _floats(d, "mag_params", 9)}
        C = _floats(d, "diode_C", 6)
        a = _floats(d, "diode_alpha", 6)
        e = _floats(d, "diode_eps", 6)
        if (C is None) != (a is None) or (C is None) != (e is None):
            raise ValueError("diode_C, diode_alpha and diode_eps must come together")
        out["diode_C"] = C
        out["diode_alpha"] = a
        out["diode_eps"] = e
        return out, note
    except Exception as e:  # noqa: BLE001 - a loader never raises
        return None, "%s: bad calibration record (%s %s)" % (path, type(e).__name__, e)
