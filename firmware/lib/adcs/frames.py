# Time scales and the ECI <-> ECEF rotation, for the flight computer.
#
# Conventions (boards/README.md): time is an ``int`` ``t_ns`` = UTC nanoseconds
# since J2000 = 2000-01-01T12:00:00 UTC, counted as 86400 s per day (leap
# seconds are not counted inside ``t_ns``; TT = UTC + TAI-UTC + 32.184 s uses the
# small leap-second table below).  ECI is GCRF (= J2000/EME2000 to 0.02"), ECEF is
# ITRF without polar motion.
#
# On the device Python floats have 30 bits (22-bit significand) and arrays are
# float32 (ulab-on-circuitpython.md section 5).  Every long angle is therefore
# reduced *in integer arithmetic* before it becomes a float: ``_turns`` returns
# frac(t_ns * num / den) from exact long-int products, quantised to 2**-24 turn
# (0.08"), so the Earth-rotation angle is good to ~0.2" on the device, not 20".
#
# Rotation used (CIO based, IERS Conventions 2010 Eq. 5.1 without polar motion):
#     r_ECEF = R3(ERA) . C(X, Y) . r_ECI
# ERA = Earth rotation angle (IAU 2000, Eq. 5.15), C = GCRS->CIRS matrix built
# from the CIP coordinates X, Y (Eq. 5.10 with s ~ 0), X and Y from the IAU 2006
# polynomials plus the four largest nutation terms.  Measured against ERFA
# ``c2t06a`` (full IAU 2006/2000A, xp = yp = 0) over 2000-2035
# (tests/firmware/test_frames.py): < 0.1" with UT1 known (dut1_s set),
# vs 0.14 deg for ERA alone and 0.35 deg for GMST alone in 2025 (precession
# ignored).  UT1-UTC (|DUT1| < 0.9 s, i.e. up to 13.5") is the largest remaining
# term unless it is uploaded: set ``frames.DUT1_NS``.
import math

from ulab import numpy as np

NS_PER_S = 1000000000
NS_PER_DAY = 86400 * NS_PER_S
NS_PER_CENTURY = 36525 * NS_PER_DAY
DAYS_1970_TO_2000 = 10957            # days from 1970-01-01 to 2000-01-01
ARCSEC = math.pi / 648000.0          # rad per arcsecond
TWO_PI = 2.0 * math.pi

# UT1 - UTC in ns (IERS Bulletin A; upload it if known). 0 = unknown.
DUT1_NS = 0
# TAI - UTC leap seconds from 2000 on: (t_ns at which it starts, TAI-UTC s).
_LEAPS = ((-43200 * NS_PER_S, 32), (189345600 * NS_PER_S, 33), (284040000 * NS_PER_S, 34),
          (394372800 * NS_PER_S, 35), (488980800 * NS_PER_S, 36), (536500800 * NS_PER_S, 37))


def _check_t(t_ns):
    if not isinstance(t_ns, int):
        raise TypeError("t_ns must be an int (UTC ns since J2000), got %r" % (t_ns,))


def _turns(n, num, den):
    # frac(n * num / den) in [0, 1) from exact integer arithmetic (2**-24 turn steps).
    return (((n * num) % den) * 16777216 // den) / 16777216.0


def days_from_civil(y, m, d):
    # Days from 1970-01-01 to the proleptic Gregorian date y-m-d (H. Hinnant's algorithm).
    y -= m <= 2
    era = (y if y >= 0 else y - 399) // 400
    yoe = y - era * 400
    doy = (153 * (m + (-3 if m > 2 else 9)) + 2) // 5 + d - 1
    doe = yoe * 365 + yoe // 4 - yoe // 100 + doy
    return era * 146097 + doe - 719468


def t_ns_from_utc(y, mo, d, h=0, mi=0, s=0, ns=0):
    # UTC calendar date -> t_ns (int).
    days = days_from_civil(y, mo, d) - DAYS_1970_TO_2000
    return ((days * 86400 + h * 3600 + mi * 60 + s) - 43200) * NS_PER_S + ns


def year_start_ns(year):
    # t_ns of year-01-01T00:00 UTC (the IGRF epoch 'year.0', as ppigrf dates it).
    return t_ns_from_utc(year, 1, 1)


def split_days(t_ns):
    # -> (int days, float fraction of day in [0, 1)) since J2000 UTC.
    _check_t(t_ns)
    d = t_ns // NS_PER_DAY
    return d, (t_ns - d * NS_PER_DAY) / NS_PER_DAY


def tt_minus_utc_ns(t_ns):
    # TT - UTC in ns (32.184 s + TAI-UTC from the leap table).
    leap = 32
    for start, value in _LEAPS:
        if t_ns >= start:
            leap = value
    return leap * NS_PER_S + 32184000000


def julian_centuries_tt(t_ns):
    # T = Julian centuries of TT since J2000.0 as a float (30-bit on the device:
    # good to ~1e-7 century = 5 min; use only for slow terms, never for angles
    # with fast rates; those go through _turns).
    _check_t(t_ns)
    return (t_ns + tt_minus_utc_ns(t_ns) - 64184000000) / NS_PER_CENTURY


def era_rad(t_ns):
    # Earth rotation angle, IAU 2000 (IERS 2010 Eq. 5.15):
    # ERA = 2 pi (0.7790572732640 + 1.00273781191135448 Du), Du = UT1 days since J2000.
    # Evaluated in exact integers; returned in [0, 2 pi).
    _check_t(t_ns)
    n = t_ns + DUT1_NS
    den = NS_PER_DAY * 10 ** 17
    total = (n * 273781191135448 + (n % NS_PER_DAY) * 10 ** 17 + 7790572732640 * NS_PER_DAY * 10000) % den
    return TWO_PI * ((total * 16777216 // den) / 16777216.0)


def gmst_rad(t_ns):
    # Greenwich mean sidereal time, IAU 2006 (ERA + accumulated precession in RA,
    # Capitaine et al. 2003): GMST = ERA + 0.014506" + 4612.156534" T + 1.3915817" T^2.
    t = julian_centuries_tt(t_ns)
    g = era_rad(t_ns) + (0.014506 + (4612.156534 + 1.3915817 * t) * t) * ARCSEC
    return g % TWO_PI


def cip_xy(t_ns):
    # CIP X, Y in rad: IAU 2006 polynomial part plus the four largest IAU 2000A
    # nutation terms (Omega, 2L_sun, 2L_moon, 2 Omega; IERS 2010 Tables 5.2a/b).
    t = julian_centuries_tt(t_ns)
    om = (125.04455501 - 1934.1361849 * t) * (math.pi / 180.0)
    ls2 = 2.0 * (280.4665 + 36000.7698 * t) * (math.pi / 180.0)
    lm2 = 2.0 * (218.3165 + 481267.8813 * t) * (math.pi / 180.0)
    x = (-0.016617 + (2004.191898 + (-0.4297829 - 0.19861834 * t) * t) * t
         - 6.844318 * math.sin(om) - 0.523908 * math.sin(ls2) - 0.090552 * math.sin(lm2)
         + 0.082169 * math.sin(2.0 * om))
    y = (-0.006951 + (-0.025896 + (-22.4072747 + 0.00190059 * t) * t) * t
         + 9.205236 * math.cos(om) + 0.573033 * math.cos(ls2) + 0.097847 * math.cos(lm2)
         - 0.089618 * math.cos(2.0 * om))
    return x * ARCSEC, y * ARCSEC


MODE_FULL = 0      # R3(ERA) . C(X, Y)        (default)
MODE_ERA = 1       # R3(ERA) only              (precession/nutation ignored)
MODE_GMST = 2      # R3(GMST) only             (classic z-rotation, equinox based)
MODE = MODE_FULL


def eci_to_ecef_matrix(t_ns, out, mode=None):
    # Fill the 3x3 float array out with the ECI(GCRF)->ECEF rotation; returns out.
    if mode is None:
        mode = MODE
    th = gmst_rad(t_ns) if mode == MODE_GMST else era_rad(t_ns)
    c = math.cos(th)
    s = math.sin(th)
    if mode != MODE_FULL:
        out[0, 0] = c
        out[0, 1] = s
        out[0, 2] = 0.0
        out[1, 0] = -s
        out[1, 1] = c
        out[1, 2] = 0.0
        out[2, 0] = 0.0
        out[2, 1] = 0.0
        out[2, 2] = 1.0
        return out
    x, y = cip_xy(t_ns)
    a = 0.5 + 0.125 * (x * x + y * y)       # 1/(1 + sqrt(1 - X^2 - Y^2)) to O(X^4)
    # C = GCRS->CIRS (IERS 2010 Eq. 5.10, s ~ 0):
    c00 = 1.0 - a * x * x
    c01 = -a * x * y
    c11 = 1.0 - a * y * y
    c22 = 1.0 - a * (x * x + y * y)
    # out = R3(ERA) . C
    out[0, 0] = c * c00 + s * c01
    out[0, 1] = c * c01 + s * c11
    out[0, 2] = -c * x - s * y
    out[1, 0] = -s * c00 + c * c01
    out[1, 1] = -s * c01 + c * c11
    out[1, 2] = s * x - c * y
    out[2, 0] = x
    out[2, 1] = y
    out[2, 2] = c22
    return out


class Frames:
    # Holds the preallocated rotation matrix; cache keyed on t_ns.

    def __init__(self, mode=None):
        self.mode = MODE if mode is None else mode
        self.m = np.zeros((3, 3))
        self._t = None

    def matrix(self, t_ns):
        if t_ns != self._t:
            eci_to_ecef_matrix(t_ns, self.m, self.mode)
            self._t = t_ns
        return self.m

    def eci_to_ecef(self, v_eci, t_ns, out):
        # out = M v (v a float ndarray of 3; out may alias v).
        out[:] = np.dot(self.matrix(t_ns), v_eci)
        return out

    def ecef_to_eci(self, v_ecef, t_ns, out):
        # out = M^T v (v a float ndarray of 3; out may alias v).
        out[:] = np.dot(v_ecef, self.matrix(t_ns))
        return out
