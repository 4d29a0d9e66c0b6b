# Sun direction and cylindrical eclipse, on board (CircuitPython + ulab).
#
#     from adcs import sun
#     d_km = sun.sun_eci(t_ns, s_hat)               # s_hat[0:3] = Earth->Sun unit vector, ECI (EME2000)
#     d_km = sun.sun_from_sat(r_eci_km, t_ns, out)  # out = satellite->Sun unit vector; returns distance (km)
#     lit = sun.in_sunlight(r_eci_km, s_hat)        # cylindrical shadow: False = umbra
#
# Montenbruck & Gill, "Satellite Orbits" (2000) Eqs. 3.43-3.44, low-precision
# series, with the perihelion-drift correction (anchors.md section 5.2):
#     M = 357.5256 deg + 35999.049 deg T
#     lambda = 282.9400 deg + 0.3222 deg T + M + 6892" sin M + 72" sin 2M
#     r = (149.619 - 2.499 cos M - 0.021 cos 2M) 1e6 km,   beta = 0
#     s = r [cos lambda, sin lambda cos eps, sin lambda sin eps],  eps = 23.43929111 deg
# T = Julian centuries of TT since J2000.  The +0.3222 deg T term (the drift of
# Omega + omega in the J2000 frame) removes the 0.08-0.1 deg bias the uncorrected
# series has today.  M is reduced in exact integer arithmetic (frames._turns), so
# 30-bit device floats cost < 0.5".  Measured against ERFA epv00 (geometric,
# tests/firmware/test_sun.py): ~12" mean / ~35" max over 2000-2035.
# Eclipse: cylindrical umbra of radius R_E behind the Earth (no penumbra),
# as the thesis simulation did (thesis-reference-code.md section 7.3).
import math

from adcs import frames

R_EARTH_KM = 6378.137            # WGS-84 equatorial radius (km)
_EPS = 23.43929111 * math.pi / 180.0
_CE = math.cos(_EPS)
_SE = math.sin(_EPS)
_TWO_PI = 2.0 * math.pi
# 35999.049 deg/century as turns: tt_ns * 35999049 / (360000 * NS_PER_CENTURY)
_M_DEN = 360000 * frames.NS_PER_CENTURY


def sun_eci(t_ns, out):
    # out[0:3] = unit Earth->Sun vector in ECI (EME2000); returns the distance in km.
    if not isinstance(t_ns, int):
        raise TypeError("t_ns must be an int (UTC ns since J2000), got %r" % (t_ns,))
    tt_ns = t_ns + frames.tt_minus_utc_ns(t_ns) - 64184000000     # TT since J2000.0 TT
    t = tt_ns / frames.NS_PER_CENTURY                               # slow terms only
    m_turn = frames._turns(tt_ns, 35999049, _M_DEN) + 357.5256 / 360.0
    if m_turn >= 1.0:
        m_turn -= 1.0
    m = _TWO_PI * m_turn
    sm = math.sin(m)
    cm = math.cos(m)
    s2m = 2.0 * sm * cm
    c2m = cm * cm - sm * sm
    # lambda in turns, kept < 1 before scaling (30-bit floats)
    lam = m_turn + (282.9400 + 0.3222 * t) / 360.0 + (6892.0 * sm + 72.0 * s2m) / 1296000.0
    lam -= math.floor(lam)
    lam *= _TWO_PI
    cl = math.cos(lam)
    sl = math.sin(lam)
    out[0] = cl
    out[1] = sl * _CE
    out[2] = sl * _SE
    return (149.619 - 2.499 * cm - 0.021 * c2m) * 1.0e6


def sun_from_sat(r_eci_km, t_ns, out):
    # out[0:3] = unit satellite->Sun vector (ECI); returns satellite-Sun distance in km.
    d = sun_eci(t_ns, out)
    x = d * out[0] - r_eci_km[0]
    y = d * out[1] - r_eci_km[1]
    z = d * out[2] - r_eci_km[2]
    n = math.sqrt(x * x + y * y + z * z)
    out[0] = x / n
    out[1] = y / n
    out[2] = z / n
    return n


def in_sunlight(r_eci_km, s_hat):
    # Cylindrical shadow test: False when the satellite is in the Earth's umbra
    # cylinder (behind the Earth, within R_E of the Earth-Sun line).
    p = r_eci_km[0] * s_hat[0] + r_eci_km[1] * s_hat[1] + r_eci_km[2] * s_hat[2]
    if p >= 0.0:
        return True
    x = r_eci_km[0] - p * s_hat[0]
    y = r_eci_km[1] - p * s_hat[1]
    z = r_eci_km[2] - p * s_hat[2]
    return x * x + y * y + z * z >= R_EARTH_KM * R_EARTH_KM
