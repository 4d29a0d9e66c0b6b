# The calibration store: the finished calibrations as one JSON record on the drive
# (cfg.cal_path, default /adcs_cal.json), written atomically (temporary file, then rename).
#
# Record (version 1):
#     {"version": 1, "t_ns": int,
#      "mag_params": [a, b, c, rho, lam, phi, x0, y0, z0],        # Eq. 3.11, rad and uT
#      "diode_C": [6], "diode_alpha": [6, rad], "diode_eps": [6, rad]}
# Either calibration may be absent.  Ground tools write the record with this module too
# (ground/diodecal.py loads it by path).
#
# CircuitPython only.
VERSION = 1


def record(t_ns, mag_params=None, C=None, alpha=None, eps=None):
    # The store's dict for the given calibrations (None: not included).
    d = {"version": VERSION, "t_ns": t_ns}
    if mag_params is not None:
        d["mag_params"] = mag_params
    if C is not None:
        d["diode_C"] = [float(C[j]) for j in range(6)]
        d["diode_alpha"] = [float(alpha[j]) for j in range(6)]
        d["diode_eps"] = [float(eps[j]) for j in range(6)]
    return d


def save(path, d):
    # Write ``d`` to ``path`` atomically (``path``.tmp, then rename; where the filesystem
    # cannot rename over a file, the old one is removed first).  Raises OSError (e.g. a drive
    # that is read-only to the code, boot.py) for the caller to log.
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


def load(path):
    # -> the stored dict; raises OSError when there is no store, ValueError (or another
    # exception) when it is unreadable.
    import json
    with open(path, "r") as f:
        return json.load(f)
