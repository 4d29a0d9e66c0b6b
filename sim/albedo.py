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
    "bench",
]

AM0_W_M2 = 1366.9          # the toolbox's CONST.AM0, W/m²
EARTH_RADIUS_M = 6371.01e3  # the toolbox's CONST.EMR, m (spherical Earth)
GRID_FILENAME = "toms_reflectivity_2005_mean.npy"
GRID_ENV_VAR = "ADCS_ALBEDO_GRID"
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
        theta = np.tile(theta_c, sy)
        rows = np.repeat(np.arange(sy), sx)
        xyz = np.empty((n, 3))
        xyz[:, 0] = rc_r[rows] * np.cos(theta)
        xyz[:, 1] = rc_r[rows] * np.sin(theta)
        xyz[:, 2] = z_r[rows]
        norm = np.sqrt(np.einsum("ij,ij->i", xyz, xyz))
        self.theta = theta
        self.sinphi = np.sin(phi_r)[rows]
        self.cosphi = np.cos(phi_r)[rows]
        self.area = area_r[rows]
        self.xyz = xyz
        self.unit = xyz / norm[:, None]                   # outward normal = grid/norm(grid)
        self.all_idx = np.arange(n)


def _cap_mask(theta0, phi0, r0, sinphi, cosphi, theta):
    """earthfov.m on a set of cells: True where the great-circle angle from the sub-point
    (θ0, φ0) is <= acos(R/r0).  MATLAB's acos of a value just above 1 has real part 0, which
    the toolbox then compares as real: clipping to [-1, 1] reproduces that."""
    if r0 < EARTH_RADIUS_M:          # the toolbox's "LEO shortcut"
        r0 = r0 + EARTH_RADIUS_M
    rho = math.acos(EARTH_RADIUS_M / r0)
    c = math.sin(phi0) * sinphi * np.cos(theta0 - theta) + math.cos(phi0) * cosphi
    np.clip(c, -1.0, 1.0, out=c)
    return np.arccos(c) <= rho


def _cell_kernel(sat, sun, geo, refl_flat, idx, c_sinphi, c_cosphi, c_theta):
    """albedo.m restricted to the candidate cells ``idx`` (with their gathered polar terms).

    Returns (cells, P, d) : flat indices of contributing cells, P in W/m², and the
    satellite-minus-cell vectors (m,3) (for ĝ = -d/|d|)."""
    sy, sx = geo.sy, geo.sx
    th_sat, ph_sat, r_sat = _cart2sph(sat)
    th_sun, ph_sun, r_sun = _cart2sph(sun)
    # satellite field of view on the candidates
    m = _cap_mask(th_sat, ph_sat, r_sat, c_sinphi, c_cosphi, c_theta)
    sel = idx[m]
    if sel.size == 0:
        return sel, np.empty(0), np.empty((0, 3))
    sp, cp, th = c_sinphi[m], c_cosphi[m], c_theta[m]
    # sunlit part of it
    m2 = _cap_mask(th_sun, ph_sun, r_sun, sp, cp, th)
    sel = sel[m2]
    if sel.size == 0:
        return sel, np.empty(0), np.empty((0, 3))
    sp, cp, th = sp[m2], cp[m2], th[m2]
    # incident angle from the centre of the sub-solar grid cell (gridangle.m), clipped at 90°
    si, sj = _rad2idx(th_sun, ph_sun, sy, sx)
    th2, ph2 = _idx2rad(si, sj, sy, sx)
    c = sp * math.sin(ph2) * np.cos(th - th2) + cp * math.cos(ph2)
    np.clip(c, -1.0, 1.0, out=c)
    phi_in = np.minimum(np.arccos(c), _HALF_PI)
    e_in = AM0_W_M2 * geo.area[sel] * np.cos(phi_in)
    # cell -> satellite geometry
    d = sat[None, :] - geo.xyz[sel]
    dist2 = np.einsum("ij,ij->i", d, d)
    dist = np.sqrt(dist2)
    cos_out = np.einsum("ij,ij->i", d, geo.unit[sel]) / dist
    np.clip(cos_out, -1.0, 1.0, out=cos_out)
    cos_out = np.cos(np.arccos(cos_out))   # the toolbox's cos(acos(.)), kept for fidelity
    p = e_in * refl_flat[sel] * cos_out / (math.pi * dist2)
    return sel, p, d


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
    sel, p, _ = _cell_kernel(sat, sun, geo, refl.ravel(), geo.all_idx,
                             geo.sinphi, geo.cosphi, geo.theta)
    out = np.zeros(refl.size)
    out[sel] = p
    return out.reshape(refl.shape)


# --------------------------------------------------------------------------------------------
# Grid location and loading
# --------------------------------------------------------------------------------------------

def cache_path():
    """User cache location of the grid: $XDG_CACHE_HOME (default ~/.cache)/pycubed-adcs/<file>."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pycubed-adcs" / GRID_FILENAME


def _shared_candidates():
    out = []
    env = os.environ.get(SHARED_ENV_VAR)
    if env:
        out.append(Path(env) / "albedo" / GRID_FILENAME)
        out.append(Path(env) / "data" / "albedo" / GRID_FILENAME)
    repo = Path(__file__).resolve().parent.parent
    out.append(repo.parent / "shared" / "data" / "albedo" / GRID_FILENAME)
    return out


def load_grid(path):
    """Load and validate a reflectivity grid file (.npy, no pickle). Raises AlbedoGridError."""
    p = Path(path)
    if not p.is_file():
        raise AlbedoGridError("albedo grid file not found: %s" % p)
    try:
        a = np.load(p, allow_pickle=False)
    except Exception as exc:  # numpy raises several types for corrupt files
        raise AlbedoGridError("cannot read albedo grid %s as a .npy array: %s" % (p, exc)) from None
    if not isinstance(a, np.ndarray):
        raise AlbedoGridError("albedo grid %s is not a single .npy array (got %s)"
                              % (p, type(a).__name__))
    return _check_refl(a, "albedo grid %s" % p)


def find_grid():
    """The first grid file that exists among: $ADCS_ALBEDO_GRID, the user cache, ../shared/data.
    Returns a Path or None.  A set but missing $ADCS_ALBEDO_GRID is an error."""
    env = os.environ.get(GRID_ENV_VAR)
    if env:
        p = Path(env).expanduser()
        if not p.is_file():
            raise AlbedoGridError("%s=%s does not name an existing file" % (GRID_ENV_VAR, env))
        return p
    for p in [cache_path()] + _shared_candidates():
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
        self._refl_flat = self.refl.ravel()
        self._cand = None          # (u0, rho0, idx, sinphi, cosphi, theta)
        self.rebuilds = 0

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def load(cls, path=None, margin_rad=0.02, quiet=False):
        """Model on the TOMS grid from ``path``, $ADCS_ALBEDO_GRID, the user cache or
        ../shared/data (first found); otherwise the coarse built-in fallback with a warning."""
        p = Path(path).expanduser() if path is not None else find_grid()
        if p is not None:
            return cls(load_grid(p), source=str(p), margin_rad=margin_rad)
        msg = ("TOMS albedo grid not found; using the coarse built-in fallback (zonal reflectivity "
               "profile, mean 0.356, no longitude structure). " + _HOWTO
               % (GRID_FILENAME, cache_path(), GRID_ENV_VAR))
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
            idx = geo.all_idx
        else:
            idx = np.flatnonzero(geo.unit @ u >= math.cos(lim))
        c = (u, rho, idx, geo.sinphi[idx], geo.cosphi[idx], geo.theta[idx])
        self._cand = c
        self.rebuilds += 1
        return c

    def _eval(self, r_sat, r_sun):
        sat, sun = _check_sat_sun(r_sat, r_sun)
        _, _, idx, sp, cp, th = self._candidates(sat)
        return _cell_kernel(sat, sun, self._geo, self._refl_flat, idx, sp, cp, th)

    # -- outputs -----------------------------------------------------------------------------
    def cells(self, r_sat_ecef_m, r_sun_ecef_m):
        """(sy, sx) per-cell irradiance in W/m², identical to ``albedo_cells``."""
        sel, p, _ = self._eval(r_sat_ecef_m, r_sun_ecef_m)
        out = np.zeros(self.refl.size)
        out[sel] = p
        return out.reshape(self.shape)

    def total_irradiance(self, r_sat_ecef_m, r_sun_ecef_m):
        """Σ_cells P / E_AM0: albedo on a surface facing every cell at once (the toolbox total)."""
        _, p, _ = self._eval(r_sat_ecef_m, r_sun_ecef_m)
        return float(p.sum()) / AM0_W_M2

    def diode_irradiance(self, r_sat_ecef_m, r_sun_ecef_m, normals_ecef):
        """Albedo on each diode over AM0:  E_a,j / E_AM0 = Σ P·max(0, n_jᵀĝ) / E_AM0.

        r_sat_ecef_m : (3,) satellite position, Earth-fixed, m.
        r_sun_ecef_m : (3,) Earth->Sun vector, Earth-fixed, m.
        normals_ecef : (n, 3) or (3,) unit diode normals expressed in ECEF (the caller applies
                       the attitude: n_ECEF = R_ECEF<-ECI · Q(q) · n_B).
        Returns an (n,) float64 array (shape (1,) for a single normal)."""
        nrm = _normals(normals_ecef)
        sel, p, d = self._eval(r_sat_ecef_m, r_sun_ecef_m)
        if sel.size == 0:
            return np.zeros(nrm.shape[0])
        # ĝ = unit(cell - sat) = -d/|d|;  weight P/|d| folded in to skip one division pass
        w = p / np.sqrt(np.einsum("ij,ij->i", d, d))
        proj = nrm @ d.T                  # (n, m) = n_j · d = -|d| n_j·ĝ
        np.negative(proj, out=proj)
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


def bench(model=None, n_calls=2000, alt_m=420e3, out=sys.stdout):
    """Time ``diode_irradiance`` for six diodes along a circular 51.6° orbit sampled at 5 Hz
    (ECEF: Earth rotation included), with a sunlit geometry.  Prints and returns µs per call."""
    if model is None:
        model = AlbedoModel.load()
    r = EARTH_RADIUS_M + alt_m
    n_orbit = math.sqrt(3.986004418e14 / r ** 3)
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
    # keep the run sunlit-ish: the Sun along +x ECEF, and the satellite on the day side
    model.diode_irradiance(sats_e[0], sun, nb)
    rb0 = model.rebuilds
    t0 = time.perf_counter()
    acc = 0.0
    lit = 0
    for k in range(n_calls):
        e = model.diode_irradiance(sats_e[k], sun, nb)
        acc += float(e.sum())
        lit += bool(e.any())
    dt = time.perf_counter() - t0
    us = dt / n_calls * 1e6
    tot = model.total_irradiance(np.array([r, 0.0, 0.0]), np.array([1.496e11, 0.0, 0.0]))
    print("albedo grid: %s %s" % (model.source, model.shape), file=out)
    print("diode_irradiance, 6 diodes, %d calls at 5 Hz along a %.0f km orbit: %.1f us/call "
          "(%d day-side calls, %d candidate rebuilds)"
          % (n_calls, alt_m / 1e3, us, lit, model.rebuilds - rb0), file=out)
    print("  -> albedo at 5 Hz costs %.2f ms per simulated second (%.0fx real time if alone)"
          % (5 * us / 1e3, 1e6 / (5 * us)), file=out)
    print("total albedo at %.0f km, Sun at zenith: %.4f AM0" % (alt_m / 1e3, tot), file=out)
    t0 = time.perf_counter()
    albedo_cells(sats_e[0], sun, model.refl)
    print("albedo_cells (full grid, no culling): %.2f ms/call"
          % ((time.perf_counter() - t0) * 1e3), file=out)
    return us


def _main(argv):
    import argparse
    ap = argparse.ArgumentParser(prog="python -m sim.albedo", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("bench", help="time diode_irradiance")
    b.add_argument("--calls", type=int, default=2000)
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
                GRID_ENV_VAR, cache_path(), ", ".join(str(p) for p in _shared_candidates())))
            print("used: %s" % (find_grid() or "none -> built-in fallback"))
    except AlbedoGridError as exc:
        print("error: %s" % exc, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
