"""Earth-albedo truth model: Bhanderi's cell model on the TOMS reflectivity grid, per diode.

Physics (thesis §2.2 and §3.2.3; D. Bhanderi, PhD thesis, Aalborg 2005, and his Earth Albedo
Toolbox ``albedo.m``; per-diode sum after Springmann & Cutler, JGCD 37(6), 2014):

* The Earth is a sphere of radius R = 6371.01 km divided into the cells of the reflectivity grid
  (``sy`` rows of latitude from the south pole, ``sx`` columns of longitude from -180°).
* A cell counts when it lies inside both the satellite's and the Sun's visible caps; a cap is the
  set of cells whose centre is within the great-circle angle ``acos(R/|r|)`` of the sub-point.
* Incident power on a cell  E_in = AM0 · A_cell · cos(φ_in), φ_in being the angle between the
  cell centre and the centre of the grid cell that contains the sub-solar point (quantised to the
  grid exactly as the toolbox does, clipped at 90°).
* Irradiance at the satellite from that cell (Lambertian)  P = E_in · ρ · cos(φ_out) / (π d²),
  with d the cell→satellite distance and φ_out the angle between the cell's outward normal and
  the cell→satellite direction.  P is in W/m² on a surface facing the cell.
* Diode j with unit normal n_j receives  E_a,j = Σ_cells P · max(0, n_jᵀ ĝ),  ĝ = unit(cell − r_sat).

Every vector is Earth-fixed (ECEF): satellite position, the **Earth→Sun** vector, and the diode
normals (the caller rotates body normals into ECEF with its attitude).  This avoids the three
frame defects of the thesis code (ECI position, satellite→Sun vector, body normals dotted with
Earth-frame directions; ``thesis-reference-code.md`` §7.1).

Public API
----------
``albedo_cells(r_sat_ecef_m, r_sun_ecef_m, refl)``  -> (sy, sx) W/m², the toolbox's matrix.
``AlbedoModel.load(path=None)``                    -> model on the TOMS grid (or built-in fallback).
``AlbedoModel.diode_irradiance(r_sat, r_sun, normals_ecef)`` -> (n,) E_a,j / E_AM0.
``AlbedoModel.total_irradiance(r_sat, r_sun)``    -> Σ P / E_AM0 (surface facing every cell).
``AlbedoModel.cells(r_sat, r_sun)``               -> (sy, sx) W/m² (same as ``albedo_cells``).
``install_grid(src_path)``                         -> copy a grid into the user cache.
``bench()``                                        -> print time per call.

Command line: ``python -m sim.albedo bench`` / ``python -m sim.albedo install PATH`` /
``python -m sim.albedo where``.  See ``sim/ALBEDO.md``.
"""

import math
import os
import shutil
import sys
import time
import warnings
from pathlib import Path

import numpy as np

__all__ = [
    "AM0_W_M2",
    "EARTH_RADIUS_M",
    "GRID_FILENAME",
    "GRID_ENV_VAR",
    "AlbedoGridError",
    "AlbedoFallbackWarning",
    "AlbedoModel",
    "albedo_cells",
    "cache_path",
    "install_grid",
    "fallback_grid",
    "load_grid",
    "find_grid",
    "packaged_grid_path",
    "grid_sha256",
    "bench",
]

AM0_W_M2 = 1366.9          # the toolbox's CONST.AM0, W/m²
EARTH_RADIUS_M = 6371.01e3  # the toolbox's CONST.EMR, m (spherical Earth)
GRID_FILENAME = "toms_reflectivity_2005_mean.npy"
GRID_ENV_VAR = "ADCS_ALBEDO_GRID"
# The copy shipped with the package (sim/data/, package data in pyproject.toml): the same
# 180 x 288 float64 values as GRID_FILENAME, zlib-compressed as one array "refl" in an .npz
# (265 KB instead of 415 KB).  PACKAGED_SHA256 is the SHA-256 of the array's C-order
# little-endian float64 bytes, equal to those of ../shared/data/albedo/GRID_FILENAME
# (provenance and licence: sim/data/README.md).
PACKAGED_FILENAME = "toms_reflectivity_2005_mean.npz"
PACKAGED_SHA256 = "05f5f770604be05fca5ab223e00553c6ba38dc04f736603224526b7193adc121"
SHARED_ENV_VAR = "ADCS_SHARED_DIR"
TOMS_SHAPE = (180, 288)

_HALF_PI = math.pi / 2.0


class AlbedoGridError(ValueError):
    """The reflectivity grid file is missing, unreadable or malformed."""


class AlbedoFallbackWarning(UserWarning):
    """The TOMS grid was not found and the coarse built-in model is used instead."""


# --------------------------------------------------------------------------------------------
# Toolbox index helpers (idx2rad.m / rad2idx.m), scalar, bit-faithful
# --------------------------------------------------------------------------------------------

def _round_half_away(x):
    """MATLAB ``round``: halves away from zero (Python's round() is banker's rounding)."""
    a = abs(x)
    r = math.floor(a)
    if a - r >= 0.5:
        r += 1.0
    return math.copysign(r, x)


def _rad2idx(theta, phi, sy, sx):
    """Toolbox rad2idx: (azimuth, polar angle) -> 1-based (i, j).  i may be sy+1, j may be sx+1
    (the toolbox only wraps 0 to 1); the result is used only through idx2rad, as there."""
    dx = 2.0 * math.pi / (1.0 * sx)
    dy = math.pi / sy
    i = _round_half_away((math.pi - dy / 2 - phi) / dy) + 1
    j = _round_half_away((theta + math.pi - dx / 2) / dx) + 1
    if i == 0:
        i = 1.0
    if j == 0:
        j = 1.0
    return i, j


def _idx2rad(i, j, sy, sx):
    """Toolbox idx2rad: 1-based indices -> (azimuth θ, polar angle φ) of the cell centre."""
    dx = 2 * math.pi / sx
    dy = math.pi / sy
    phi = math.pi - dy / 2 - (i - 1) * dy
    theta = (j - 1) * dx - math.pi + dx / 2
    return theta, phi


def _cart2sph(v):
    """MATLAB cart2sph, with the elevation turned into the polar angle as albedo.m does."""
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    hxy = math.hypot(x, y)
    r = math.hypot(hxy, z)
    elev = math.atan2(z, hxy)
    az = math.atan2(y, x)
    return az, math.pi / 2 - elev, r


# --------------------------------------------------------------------------------------------
# Precomputed per-grid geometry
# --------------------------------------------------------------------------------------------

class _Cells:
    """A set of grid cells as contiguous arrays (structure of arrays): flat index, polar-angle
    terms, centre (3, n) in m, outward unit normal (3, n), area (m²) and reflectivity; ``cols``
    (made when first asked, _columns) the distinct longitudes and each cell's index into them."""

    __slots__ = ("idx", "sinphi", "cosphi", "theta", "xyz", "unit", "area", "refl", "cols")

    def take(self, pos):
        """The subset at positions ``pos`` of this set, as new contiguous arrays."""
        out = _Cells()
        out.cols = None
        for k in self.__slots__[:-1]:
            v = getattr(self, k)
            if v is None:
                setattr(out, k, None)
            elif v.ndim == 2:                      # (3, n) component rows
                setattr(out, k, np.ascontiguousarray(np.take(v, pos, axis=1)))
            else:
                setattr(out, k, np.take(v, pos))
        return out


class _Geometry:
    """Cell centres, areas, unit normals and polar-angle terms of an (sy, sx) grid, flattened in
    C order (index = row*sx + col).  Values are computed with the toolbox's own expressions."""

    _cache = {}

    @classmethod
    def of(cls, sy, sx):
        key = (int(sy), int(sx))
        g = cls._cache.get(key)
        if g is None:
            g = cls(*key)
            cls._cache[key] = g
        return g

    def __init__(self, sy, sx):
        self.sy, self.sx = sy, sx
        ii = np.arange(1, sy + 1, dtype=np.float64)  # 1-based, as the toolbox
        jj = np.arange(1, sx + 1, dtype=np.float64)
        dx = 2 * math.pi / sx
        dy = math.pi / sy
        phi_r = math.pi - dy / 2 - (ii - 1) * dy          # polar angle per row  (idx2rad)
        theta_c = (jj - 1) * dx - math.pi + dx / 2        # azimuth per column  (idx2rad)
        # cellarea.m (note its own grid-size expressions)
        d2r = math.pi / 180
        dphi = (180 / float(sy)) * d2r
        dtheta = (360 / float(sx)) * d2r
        area_r = EARTH_RADIUS_M ** 2 * dtheta * (np.cos(phi_r - dphi / 2) - np.cos(phi_r + dphi / 2))
        # sph2cart(theta, pi/2 - phi, R)
        elev = math.pi / 2 - phi_r
        z_r = EARTH_RADIUS_M * np.sin(elev)
        rc_r = EARTH_RADIUS_M * np.cos(elev)
        n = sy * sx
        rows = np.repeat(np.arange(sy), sx)
        c = _Cells()
        c.idx = np.arange(n)
        c.theta = np.tile(theta_c, sy)
        c.sinphi = np.sin(phi_r)[rows]
        c.cosphi = np.cos(phi_r)[rows]
        c.area = area_r[rows]
        xyz = np.empty((3, n))
        xyz[0] = rc_r[rows] * np.cos(c.theta)
        xyz[1] = rc_r[rows] * np.sin(c.theta)
        xyz[2] = z_r[rows]
        norm = np.sqrt(xyz[0] * xyz[0] + xyz[1] * xyz[1] + xyz[2] * xyz[2])
        c.xyz = xyz
        c.unit = xyz / norm                 # outward normal grid/norm(grid)
        c.refl = None
        self.cells = c
        self.unit_rows = np.ascontiguousarray(c.unit.T)   # (n, 3), for candidate selection


def _cap_cos(theta0, phi0, r0, sinphi, cosphi, theta):
    """cos of each cell's great-circle angle from the sub-point (θ0, φ0), and the cap radius
    acos(R/r0) (earthfov.m, with the toolbox's "LEO shortcut" for r0 < R)."""
    if r0 < EARTH_RADIUS_M:
        r0 = r0 + EARTH_RADIUS_M
    rho = math.acos(EARTH_RADIUS_M / r0)
    c = np.cos(theta0 - theta)
    c *= math.sin(phi0) * sinphi
    c += math.cos(phi0) * cosphi
    return c, rho


def _cap_mask(theta0, phi0, r0, sinphi, cosphi, theta):
    """earthfov.m on a set of cells: True where the great-circle angle from the sub-point
    (θ0, φ0) is <= acos(R/r0).  MATLAB's acos of a value just above 1 has real part 0, which
    the toolbox then compares as real: clipping to [-1, 1] reproduces that."""
    c, rho = _cap_cos(theta0, phi0, r0, sinphi, cosphi, theta)
    # arccos(clip(c)) <= rho, with the arccos taken only near the edge: arccos falls with a slope
    # of magnitude >= 1, so where c is more than 1e-9 from cos(rho) the test is c > cos(rho)
    # (the rounding of cos, arccos and c is ~1e-16); the same booleans (tests/sim/test_albedo.py)
    cr = math.cos(rho)
    m = c > cr
    near = np.abs(c - cr) <= 1e-9
    if near.any():
        cn = _clip1(c[near])
        m[near] = np.arccos(cn, out=cn) <= rho
    return m


def _cap_mask_reference(theta0, phi0, r0, sinphi, cosphi, theta):
    """_cap_mask as earthfov.m computes it, arccos on every cell (the reference form)."""
    c, rho = _cap_cos(theta0, phi0, r0, sinphi, cosphi, theta)
    _clip1(c)
    return np.arccos(c, out=c) <= rho


def _cell_kernel(sat, sun, sy, sx, cs, bound=None, ein_cache=None):
    """albedo.m on the cell set ``cs`` (a _Cells with refl).

    ``bound`` = (u0, lim), optional: every cell of ``cs`` is known to lie within the angle ``lim``
    of the unit vector ``u0``.  When that whole disc is inside (or outside) the sunlit cap by more
    than 1e-6 rad, the per-cell sunlit test is skipped, because it would return all True (or all
    False); this is exact, the test's rounding error being far below 1e-6 rad near the cap edge.

    ``ein_cache``, optional: a 4-list [cells, (si, sj), e_in, e_in * refl] kept by the caller; the incident
    irradiance per cell depends only on the cell set and the sub-solar grid cell (which moves one
    cell in about 5 minutes), so it is reused while both are the same (the same numbers).

    The per-cell work (both caps, the cell -> satellite geometry, P) runs in one pass of
    sim/_albedo_kernel.py's numba kernels: the same operations in the same order as
    ``_cell_kernel_reference`` (tests/sim/test_albedo.py compares them).

    Returns None when no cell is both visible and sunlit, else (P, d, dist): P in W/m² per cell
    of ``cs`` (0 for cells that do not count), the (3, n) satellite-minus-cell vectors and |d|."""
    from sim import _albedo_kernel as AK

    th_sat, ph_sat, r_sat = _cart2sph(sat)
    th_sun, ph_sun, r_sun = _cart2sph(sun)
    lit = _disc_lit(sun, r_sun, bound)
    if lit is False:
        return None                         # the whole candidate disc is on the night side
    rho_a = _cap_rho(r_sat)
    rho_b = _cap_rho(r_sun)
    n = cs.theta.shape[0]
    m = np.empty(n, dtype=bool)
    ut, col = _columns(cs)
    if AK.cap_masks(math.sin(ph_sat), math.cos(ph_sat), math.cos(rho_a), rho_a, th_sat, lit is None,
                    math.sin(ph_sun), math.cos(ph_sun), math.cos(rho_b), rho_b, th_sun,
                    cs.sinphi, cs.cosphi, ut, col, m) == 0:
        return None
    p0 = _incident(sun, th_sun, ph_sun, sy, sx, cs, ein_cache)[1]
    p = np.empty(n)
    d = np.empty((3, n))
    dist = np.empty(n)
    AK.cell_power(float(sat[0]), float(sat[1]), float(sat[2]), cs.xyz, cs.unit, p0, m, p, d, dist)
    return p, d, dist


def _disc_lit(sun, r_sun, bound):
    """With ``bound`` = (u0, lim) (every cell within ``lim`` of ``u0``): False when that whole disc
    is on the night side by more than 1e-6 rad, True when it is all inside the sunlit cap by as
    much, else (and without a bound) None: the per-cell sunlit test decides."""
    if bound is None:
        return None
    u0, lim = bound
    rho_sun = math.acos(EARTH_RADIUS_M / (r_sun if r_sun >= EARTH_RADIUS_M else r_sun + EARTH_RADIUS_M))
    ang = math.acos(max(-1.0, min(1.0, float(u0 @ sun) / r_sun)))
    if ang - lim > rho_sun + 1e-6:
        return False
    if ang + lim < rho_sun - 1e-6:
        return True
    return None


def _columns(cs):
    # (distinct longitudes, each cell's index into them) of a cell set: the caps' cos(θ0 - θ)
    # is taken once per grid column (<= sx) instead of once per cell, on the very same θ values
    c = getattr(cs, "cols", None)
    if c is None:
        u, inv = np.unique(cs.theta, return_inverse=True)
        c = cs.cols = (np.ascontiguousarray(u), np.ascontiguousarray(inv.ravel(), dtype=np.int64))
    return c


def _cap_rho(r0):
    # the cap radius acos(R/r0) of _cap_cos (earthfov.m, with the toolbox's LEO shortcut)
    if r0 < EARTH_RADIUS_M:
        r0 = r0 + EARTH_RADIUS_M
    return math.acos(EARTH_RADIUS_M / r0)


def _incident(sun, th_sun, ph_sun, sy, sx, cs, ein_cache):
    """(e_in, e_in * refl) per cell: the incident irradiance from the centre of the sub-solar grid
    cell (gridangle.m), clipped at 90°, reused from ``ein_cache`` while the cell set and the
    sub-solar grid cell are the same."""
    si, sj = _rad2idx(th_sun, ph_sun, sy, sx)
    if ein_cache is not None and ein_cache[0] is cs and ein_cache[1] == (si, sj):
        return ein_cache[2], ein_cache[3]
    th2, ph2 = _idx2rad(si, sj, sy, sx)
    c = np.cos(cs.theta - th2)
    c *= cs.sinphi * math.sin(ph2)
    c += cs.cosphi * math.cos(ph2)
    _clip1(c)
    np.arccos(c, out=c)
    np.minimum(c, _HALF_PI, out=c)
    np.cos(c, out=c)
    e_in = (AM0_W_M2 * cs.area) * c
    p0 = e_in * cs.refl
    if ein_cache is not None:
        ein_cache[:] = [cs, (si, sj), e_in, p0]
    return e_in, p0


def _cell_kernel_reference(sat, sun, sy, sx, cs, bound=None, ein_cache=None):
    """_cell_kernel in numpy array operations: the reference form (the same arguments and
    returns, the same numbers; albedo.m's per-cell work as ~25 array operations)."""
    th_sat, ph_sat, r_sat = _cart2sph(sat)
    th_sun, ph_sun, r_sun = _cart2sph(sun)
    lit = _disc_lit(sun, r_sun, bound)      # satellite field of view and sunlit cap
    if lit is False:
        return None
    m = _cap_mask(th_sat, ph_sat, r_sat, cs.sinphi, cs.cosphi, cs.theta)
    if lit is None:
        m &= _cap_mask(th_sun, ph_sun, r_sun, cs.sinphi, cs.cosphi, cs.theta)
    if not m.any():
        return None
    p0 = _incident(sun, th_sun, ph_sun, sy, sx, cs, ein_cache)[1]
    # cell -> satellite geometry
    d = sat[:, None] - cs.xyz
    dist = np.sqrt(np.einsum("ij,ij->j", d, d))
    cos_out = np.einsum("ij,ij->j", d, cs.unit)
    cos_out /= dist
    _clip1(cos_out)
    np.cos(np.arccos(cos_out, out=cos_out), out=cos_out)   # the toolbox's cos(acos(.))
    p = p0 * cos_out
    p /= math.pi * (dist * dist)
    p *= m
    return p, d, dist


def _clip1(a):
    """In-place clip to [-1, 1] (np.clip has a larger per-call overhead)."""
    np.minimum(a, 1.0, out=a)
    np.maximum(a, -1.0, out=a)
    return a


# --------------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------------

def _vec3(v, name):
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError("%s must be a 3-vector of numbers (%s)" % (name, exc)) from None
    if a.shape != (3,):
        raise ValueError("%s must have shape (3,), got %s" % (name, a.shape))
    if not np.isfinite(a).all():
        raise ValueError("%s must be finite, got %s" % (name, a))
    return a


def _check_sat_sun(r_sat, r_sun):
    sat = _vec3(r_sat, "r_sat_ecef_m")
    sun = _vec3(r_sun, "r_sun_ecef_m")
    rs = math.sqrt(float(sat @ sat))
    if rs < EARTH_RADIUS_M:
        raise ValueError(
            "r_sat_ecef_m has norm %.6g m, inside the Earth (R = %.6g m); positions are in metres, "
            "Earth-fixed" % (rs, EARTH_RADIUS_M))
    ru = math.sqrt(float(sun @ sun))
    if ru <= EARTH_RADIUS_M:
        if ru == 0.0:
            raise ValueError("r_sun_ecef_m is the zero vector; pass the Earth->Sun vector (ECEF, m)")
        raise ValueError(
            "r_sun_ecef_m has norm %.6g m, inside the Earth; pass the Earth->Sun vector (ECEF, m, "
            "about 1.496e11)" % ru)
    return sat, sun


def _check_refl(refl, what="reflectivity grid"):
    try:
        a = np.asarray(refl, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise AlbedoGridError("%s is not numeric (%s)" % (what, exc)) from None
    if a.ndim != 2 or a.shape[0] < 2 or a.shape[1] < 2:
        raise AlbedoGridError(
            "%s must be a 2-D (latitude rows x longitude columns) array, got shape %s"
            % (what, a.shape))
    if not np.isfinite(a).all():
        raise AlbedoGridError("%s contains non-finite values" % what)
    lo, hi = float(a.min()), float(a.max())
    if lo < 0.0 or hi > 2.0:
        raise AlbedoGridError(
            "%s values must be reflectivity fractions in [0, 2], got range [%g, %g] "
            "(percent instead of fraction?)" % (what, lo, hi))
    return np.ascontiguousarray(a)


# --------------------------------------------------------------------------------------------
# The toolbox function
# --------------------------------------------------------------------------------------------

def albedo_cells(r_sat_ecef_m, r_sun_ecef_m, refl):
    """Per-cell albedo irradiance at the satellite, W/m², exactly as the toolbox's ``albedo.m``.

    r_sat_ecef_m : Earth centre -> satellite, Earth-fixed, metres.
    r_sun_ecef_m : Earth centre -> Sun, Earth-fixed, metres (only its direction and the sunlit-cap
                   radius acos(R/|sun|) matter).
    refl         : (sy, sx) reflectivity grid, row 0 = south pole, column 0 = -180° + half a cell.
    Returns an (sy, sx) array (zero outside the sunlit and satellite-visible cells)."""
    sat, sun = _check_sat_sun(r_sat_ecef_m, r_sun_ecef_m)
    refl = _check_refl(refl)
    geo = _Geometry.of(*refl.shape)
    _columns(geo.cells)                     # kept with the grid's cells, copied by _with_refl
    cs = _with_refl(geo.cells, refl)
    res = _cell_kernel(sat, sun, geo.sy, geo.sx, cs)
    if res is None:
        return np.zeros(refl.shape)
    return res[0].reshape(refl.shape)


def _with_refl(cells, refl):
    out = _Cells()
    for k in _Cells.__slots__:
        setattr(out, k, getattr(cells, k, None))
    out.refl = np.ascontiguousarray(refl, dtype=np.float64).ravel()
    return out


# --------------------------------------------------------------------------------------------
# Grid location and loading
# --------------------------------------------------------------------------------------------

def cache_path():
    """User cache location of the grid: $XDG_CACHE_HOME (default ~/.cache)/pycubed-adcs/<file>."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pycubed-adcs" / GRID_FILENAME


def _shared_candidates():
    """The reference bundle: $ADCS_SHARED_DIR/{,data/}albedo/ when that variable is set (it
    replaces the default), else <repo>/../shared/data/albedo/."""
    env = os.environ.get(SHARED_ENV_VAR)
    if env:
        return [Path(env) / "albedo" / GRID_FILENAME, Path(env) / "data" / "albedo" / GRID_FILENAME]
    repo = Path(__file__).resolve().parent.parent
    return [repo.parent / "shared" / "data" / "albedo" / GRID_FILENAME]


def packaged_grid_path():
    """The TOMS grid shipped inside the package (sim/data/), whether or not it is present."""
    return Path(__file__).resolve().parent / "data" / PACKAGED_FILENAME


def _packaged_candidates():
    return [packaged_grid_path()]


def grid_sha256(refl):
    """SHA-256 (hex) of a grid's values as C-order little-endian float64 bytes."""
    import hashlib

    return hashlib.sha256(np.ascontiguousarray(refl, dtype="<f8").tobytes()).hexdigest()


def load_grid(path):
    """Load and validate a reflectivity grid file: a .npy array, or an .npz holding one array
    named "refl" (the packaged form); no pickle.  The packaged copy is also checked against
    PACKAGED_SHA256.  Raises AlbedoGridError."""
    p = Path(path)
    if not p.is_file():
        raise AlbedoGridError("albedo grid file not found: %s" % p)
    try:
        a = np.load(p, allow_pickle=False)
        if hasattr(a, "files"):                  # an .npz archive (NpzFile)
            with a:
                names = list(a.files)
                a = a["refl"] if names == ["refl"] else ("NpzFile with %s" % ", ".join(names) or "nothing")
    except Exception as exc:  # numpy raises several types for corrupt files
        raise AlbedoGridError("cannot read albedo grid %s as a .npy array: %s" % (p, exc)) from None
    if not isinstance(a, np.ndarray):
        raise AlbedoGridError("albedo grid %s is not a single .npy array or an .npz of one array "
                              "'refl' (got %s)" % (p, a if isinstance(a, str) else type(a).__name__))
    a = _check_refl(a, "albedo grid %s" % p)
    if p.name == PACKAGED_FILENAME and p.parent == packaged_grid_path().parent \
            and grid_sha256(a) != PACKAGED_SHA256:
        raise AlbedoGridError("the packaged albedo grid %s is damaged (SHA-256 of its values %s, "
                              "expected %s); reinstall the package" % (p, grid_sha256(a), PACKAGED_SHA256))
    return a


def find_grid():
    """The first grid file that exists among: $ADCS_ALBEDO_GRID, the user cache, ../shared/data,
    the copy shipped in the package (sim/data/).  Returns a Path or None (only when the package
    copy was removed).  A set but missing $ADCS_ALBEDO_GRID is an error."""
    env = os.environ.get(GRID_ENV_VAR)
    if env:
        p = Path(env).expanduser()
        if not p.is_file():
            raise AlbedoGridError("%s=%s does not name an existing file" % (GRID_ENV_VAR, env))
        return p
    for p in [cache_path()] + _shared_candidates() + _packaged_candidates():
        if p.is_file():
            return p
    return None


# Fallback: a zonal (latitude-only) reflectivity profile, an even polynomial in sin(latitude).
# Coefficients chosen by a least-squares fit to the zonal means of the TOMS 2005 mean grid; the
# profile's area-weighted mean is 0.356 (the TOMS value) and it runs from 0.22 at the equator to
# about 0.95 at the poles.  No longitude structure (no continents, no cloud bands).
_FALLBACK_COEF = (0.2172, 0.1529, 0.0965, 0.4812)   # 1, s^2, s^4, s^6
FALLBACK_SHAPE = (90, 144)                           # 2° x 2.5° cells


def fallback_grid(shape=FALLBACK_SHAPE):
    """The coarse built-in reflectivity model: (sy, sx) grid of the zonal profile above."""
    sy, sx = shape
    lat = np.radians(-90.0 + (np.arange(sy) + 0.5) * 180.0 / sy)
    s2 = np.sin(lat) ** 2
    c0, c2, c4, c6 = _FALLBACK_COEF
    prof = c0 + s2 * (c2 + s2 * (c4 + s2 * c6))
    return np.ascontiguousarray(np.repeat(prof[:, None], sx, axis=1))


_HOWTO = (
    "Get the TOMS grid (%s, 180x288 float64 .npy; the 2005 annual mean of Bhanderi's Earth Albedo "
    "Toolbox, see sim/ALBEDO.md) and either run `python -m sim.albedo install PATH`, copy it to %s, "
    "or set %s=PATH.")


def install_grid(src_path):
    """Validate a grid file and copy it into the user cache; returns the destination Path."""
    a = load_grid(src_path)
    if a.shape != TOMS_SHAPE:
        warnings.warn("installing a %dx%d grid; the TOMS grid is 180x288" % a.shape, stacklevel=2)
    dst = cache_path()
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_suffix(".tmp.npy")
    shutil.copyfile(str(src_path), str(tmp))
    os.replace(str(tmp), str(dst))
    return dst


# --------------------------------------------------------------------------------------------
# The model the simulator uses
# --------------------------------------------------------------------------------------------

def cloud_perturbed(refl, sigma, scale_deg, rng):
    """A reflectivity grid with synthetic "weather": ``refl * exp(sigma f - sigma^2 / 2)``,
    clipped to [0, 1], with ``f`` a unit-variance Gaussian random field smoothed over
    ``scale_deg`` (1-sigma of the kernel, in grid degrees of latitude; periodic in longitude).
    The lognormal factor keeps the map positive and its expectation unchanged.  The TOMS
    annual mean has no day-to-day clouds, and the flight's zonal albedo table is derived from
    the same data, so a sensitivity run with this perturbation separates the two."""
    from scipy.ndimage import gaussian_filter

    refl = _check_refl(refl)
    if not (sigma >= 0.0 and math.isfinite(sigma)):
        raise ValueError("cloud sigma must be a finite fraction >= 0, got %r" % (sigma,))
    if not (scale_deg > 0.0 and math.isfinite(scale_deg)):
        raise ValueError("cloud scale must be a positive angle in degrees, got %r" % (scale_deg,))
    sy, sx = refl.shape
    cells = scale_deg / (180.0 / sy)
    f = gaussian_filter(rng.standard_normal((sy, sx)), sigma=(cells, cells * sx / (2.0 * sy)),
                        mode=("nearest", "wrap"))
    f = (f - f.mean()) / f.std()
    return np.clip(refl * np.exp(sigma * f - 0.5 * sigma * sigma), 0.0, 1.0)


class AlbedoModel:
    """Bhanderi cell model on one reflectivity grid, with a cached candidate-cell set.

    Speed: cells that can be inside the satellite's visible cap are gathered once into
    contiguous arrays (cap radius + ``margin_rad``) and reused while the sub-satellite direction
    moves less than the margin allows; every call then runs the toolbox's exact tests and
    formulas on that set, so the result is identical to ``albedo_cells`` (the cached set is a
    superset of the visible cells, never an approximation)."""

    def __init__(self, refl, source="array", margin_rad=0.02):
        self.refl = _check_refl(refl)
        self.shape = self.refl.shape
        self.source = str(source)
        self.is_fallback = self.source == "fallback"
        if not (margin_rad >= 0.0 and math.isfinite(margin_rad)):
            raise ValueError("margin_rad must be a finite angle >= 0, got %r" % (margin_rad,))
        self.margin_rad = float(margin_rad)
        self._geo = _Geometry.of(*self.shape)
        self._all = _with_refl(self._geo.cells, self.refl)
        self._cand = None          # (u0, rho0, _Cells, rho0 + margin)
        self.rebuilds = 0

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def load(cls, path=None, margin_rad=0.02, quiet=False):
        """Model on the TOMS grid from ``path``, $ADCS_ALBEDO_GRID, the user cache, ../shared/data
        or the package's own copy (first found); otherwise (package copy removed) the coarse
        built-in fallback with a warning."""
        p = Path(path).expanduser() if path is not None else find_grid()
        if p is not None:
            return cls(load_grid(p), source=str(p), margin_rad=margin_rad)
        msg = ("TOMS albedo grid not found (not even the package's own copy %s); using the coarse "
               "built-in fallback (zonal reflectivity profile, mean 0.356, no longitude structure). "
               % packaged_grid_path() + _HOWTO % (GRID_FILENAME, cache_path(), GRID_ENV_VAR))
        if not quiet:
            warnings.warn(msg, AlbedoFallbackWarning, stacklevel=2)
        return cls(fallback_grid(), source="fallback", margin_rad=margin_rad)

    # -- candidate set -----------------------------------------------------------------------
    def _candidates(self, sat):
        r = math.sqrt(float(sat @ sat))
        rho = math.acos(EARTH_RADIUS_M / r)
        u = sat / r
        c = self._cand
        if c is not None:
            # valid while every visible cell is still within rho0 + margin of the cached centre
            cosang = min(1.0, max(-1.0, float(u @ c[0])))
            if math.acos(cosang) + (rho - c[1]) <= self.margin_rad - 1e-9:
                return c
        geo = self._geo
        lim = rho + self.margin_rad
        if lim >= math.pi:
            cs = self._all
        else:
            cs = self._all.take(np.flatnonzero(geo.unit_rows @ u >= math.cos(lim)))
        c = (u, rho, cs, lim)
        self._cand = c
        self.rebuilds += 1
        return c

    def _eval(self, r_sat, r_sun, checked=True):
        sat, sun = _check_sat_sun(r_sat, r_sun) if checked else (r_sat, r_sun)
        u0, _, cs, lim = self._candidates(sat)
        ein = self.__dict__.setdefault("_ein_cache", [None, None, None, None])
        return cs, _cell_kernel(sat, sun, self.shape[0], self.shape[1], cs, (u0, lim), ein)

    # -- outputs -----------------------------------------------------------------------------
    def cells(self, r_sat_ecef_m, r_sun_ecef_m):
        """(sy, sx) per-cell irradiance in W/m², identical to ``albedo_cells``."""
        cs, res = self._eval(r_sat_ecef_m, r_sun_ecef_m)
        out = np.zeros(self.refl.size)
        if res is not None:
            out[cs.idx] = res[0]
        return out.reshape(self.shape)

    def total_irradiance(self, r_sat_ecef_m, r_sun_ecef_m):
        """Σ_cells P / E_AM0: albedo on a surface facing every cell at once (the toolbox total)."""
        _, res = self._eval(r_sat_ecef_m, r_sun_ecef_m)
        return 0.0 if res is None else float(res[0].sum()) / AM0_W_M2

    def diode_irradiance(self, r_sat_ecef_m, r_sun_ecef_m, normals_ecef):
        """Albedo on each diode over AM0:  E_a,j / E_AM0 = Σ P·max(0, n_jᵀĝ) / E_AM0.

        r_sat_ecef_m : (3,) satellite position, Earth-fixed, m.
        r_sun_ecef_m : (3,) Earth->Sun vector, Earth-fixed, m.
        normals_ecef : (n, 3) or (3,) unit diode normals expressed in ECEF (the caller applies
                       the attitude: n_ECEF = R_ECEF<-ECI · Q(q) · n_B).
        Returns an (n,) float64 array (shape (1,) for a single normal)."""
        return self._diode_irradiance(r_sat_ecef_m, r_sun_ecef_m, _normals(normals_ecef), True)

    def _diode_irradiance(self, r_sat_ecef_m, r_sun_ecef_m, nrm, checked):
        """diode_irradiance on (n, 3) float64 normals; ``checked=False`` (the simulator's own call,
        its vectors made by itself: float64 (3,), finite, outside the Earth) skips the checks."""
        _, res = self._eval(r_sat_ecef_m, r_sun_ecef_m, checked)
        if res is None:
            return np.zeros(nrm.shape[0])
        p, d, dist = res
        # ĝ = unit(cell - sat) = -d/|d|, so n_j·ĝ = -(n_j·d)/|d|; the 1/|d| goes into the weight
        w = p / dist
        proj = (-nrm) @ d                  # (n, m)
        np.maximum(proj, 0.0, out=proj)
        return (proj @ w) / AM0_W_M2


def _normals(normals):
    try:
        n = np.asarray(normals, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError("normals_ecef must be an (n, 3) array of numbers (%s)" % exc) from None
    if n.ndim == 1:
        n = n[None, :]
    if n.ndim != 2 or n.shape[1] != 3 or n.shape[0] < 1:
        raise ValueError("normals_ecef must have shape (n, 3) or (3,), got %s"
                         % (np.shape(normals),))
    if not np.isfinite(n).all():
        raise ValueError("normals_ecef must be finite")
    nn = np.einsum("ij,ij->i", n, n)
    bad = np.flatnonzero(np.abs(nn - 1.0) > 2e-6)
    if bad.size:
        raise ValueError("normals_ecef row %d has norm %.6g; diode normals must be unit vectors "
                         "(zero or unnormalised normal)" % (bad[0], math.sqrt(nn[bad[0]])))
    return n


# --------------------------------------------------------------------------------------------
# Benchmark
# --------------------------------------------------------------------------------------------

def _nominal_normals_body():
    # boards/README.md: azimuth/elevation of the six diodes (+X, -X, +Y, -Y, +Z, -Z)
    az = np.array([0.0, math.pi, math.pi / 2, -math.pi / 2, 0.0, math.pi])
    el = np.array([-math.pi / 4, math.pi / 4, 0.0, 0.0, math.pi / 4, -math.pi / 4])
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)


def bench(model=None, n_calls=None, alt_m=420e3, out=None):
    """Time ``diode_irradiance`` for six diodes at 5 Hz along one circular 51.64° orbit (ECEF, so
    Earth rotation is included), Sun in the orbit's rough plane so the run has day and night.
    Prints and returns the mean µs per call over the whole orbit."""
    if out is None:
        out = sys.stdout
    if model is None:
        model = AlbedoModel.load()
    r = EARTH_RADIUS_M + alt_m
    n_orbit = math.sqrt(3.986004418e14 / r ** 3)
    if n_calls is None:
        n_calls = int(2 * math.pi / n_orbit / 0.2)        # one orbit at 5 Hz
    w_e = 7.2921150e-5
    inc = math.radians(51.64)
    nb = _nominal_normals_body()
    sun = np.array([1.496e11, 0.0, 2.0e10])
    t = np.arange(n_calls) * 0.2
    u = n_orbit * t
    sats = np.stack([np.cos(u), np.sin(u) * math.cos(inc), np.sin(u) * math.sin(inc)], 1) * r
    ang = -w_e * t           # ECI -> ECEF about z
    ce, se = np.cos(ang), np.sin(ang)
    sats_e = np.stack([ce * sats[:, 0] - se * sats[:, 1], se * sats[:, 0] + ce * sats[:, 1],
                       sats[:, 2]], 1)
    # a rotating attitude, so the normals (in ECEF) change every call as in the simulator
    spin = 0.05 * t
    normals = []
    for k in range(n_calls):
        c, s = math.cos(spin[k]), math.sin(spin[k])
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        normals.append(nb @ rot.T)
    model.diode_irradiance(sats_e[0], sun, normals[0])
    rb0 = model.rebuilds
    times = np.empty(n_calls)
    lit = np.zeros(n_calls, dtype=bool)
    clock = time.perf_counter
    t_all = clock()
    for k in range(n_calls):
        t0 = clock()
        e = model.diode_irradiance(sats_e[k], sun, normals[k])
        times[k] = clock() - t0
        lit[k] = e.any()
    wall = clock() - t_all
    us = times.mean() * 1e6
    day = times[lit].mean() * 1e6 if lit.any() else float("nan")
    night = times[~lit].mean() * 1e6 if (~lit).any() else float("nan")
    tot = model.total_irradiance(np.array([r, 0.0, 0.0]), np.array([1.496e11, 0.0, 0.0]))
    print("albedo grid: %s %s" % (model.source, model.shape), file=out)
    print("diode_irradiance, 6 diodes, %d calls (one orbit at 5 Hz, %.0f km): mean %.1f us/call; "
          "albedo-lit calls %.1f us (%d), dark calls %.1f us (%d); median %.1f us, max %.1f us; "
          "%d candidate rebuilds"
          % (n_calls, alt_m / 1e3, us, day, lit.sum(), night, (~lit).sum(),
             np.median(times) * 1e6, times.max() * 1e6, model.rebuilds - rb0), file=out)
    print("  -> albedo at 5 Hz costs %.2f ms per simulated second (%.0fx real time if alone; "
          "loop wall %.2f s)" % (5 * us / 1e3, 1e6 / (5 * us), wall), file=out)
    print("total albedo at %.0f km, Sun at zenith: %.4f AM0" % (alt_m / 1e3, tot), file=out)
    albedo_cells(sats_e[0], sun, model.refl)
    t0 = clock()
    for k in range(20):
        albedo_cells(sats_e[k * (n_calls // 20)], sun, model.refl)
    print("albedo_cells (full grid, no culling, reference path): %.2f ms/call"
          % ((clock() - t0) / 20 * 1e3), file=out)
    return us


def _main(argv):
    import argparse
    ap = argparse.ArgumentParser(prog="python -m sim.albedo", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("bench", help="time diode_irradiance")
    b.add_argument("--calls", type=int, default=None, help="default: one orbit at 5 Hz")
    b.add_argument("--grid", default=None, help="grid file (default: the usual search)")
    i = sub.add_parser("install", help="copy a grid file into the user cache")
    i.add_argument("path")
    sub.add_parser("where", help="show where the grid is looked for and which one is used")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "bench":
            bench(AlbedoModel.load(args.grid), n_calls=args.calls)
        elif args.cmd == "install":
            print("installed %s" % install_grid(args.path))
        else:
            print("search order: argument, $%s, %s, %s" % (
                GRID_ENV_VAR, cache_path(),
                ", ".join(str(p) for p in _shared_candidates() + _packaged_candidates())))
            print("used: %s" % (find_grid() or "none -> built-in fallback"))
    except AlbedoGridError as exc:
        print("error: %s" % exc, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
