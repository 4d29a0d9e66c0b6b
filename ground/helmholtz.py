"""Helmholtz-coil design for the HITL testbed (thesis section 4.2.1).

* Closed forms: the on-axis field of one circular loop (Eq. 4.1) and the centre field of a
  Helmholtz pair spaced by its radius (Eq. 4.2); the on-axis field of a square loop; the
  off-axis field of a circular loop through complete elliptic integrals (``scipy.special``;
  Simpson et al., NASA/TM-2013-217919), used as the outside reference for the numerical field.
* The numerical field: Biot-Savart integrated along each coil, vectorised over field points
  and straight segments (each segment integrated exactly; a circle is a polygon of ``n_seg``
  segments, whose error falls as 1/n_seg^2).
* Design figures: current for a target field, the uniform region (the volume, connected to the
  centre, where ``|B - B_0| <= tol |B_0|``, default 1 %) of circular and square pairs (square
  Helmholtz spacing 0.5445 x side, where d^2B/dz^2 = 0 at the centre), the smallest three-axis
  cage whose uniform region holds a 1U or 3U box, and the heating ``I^2 R`` of each coil for an
  AWG copper wire.

Units: SI (m, A, T) throughout; the printing layer converts to uT / mA / cm.
"""
import math

import numpy as np
from scipy import constants, special

MU0 = constants.mu_0                # T m / A (CODATA; the thesis's 4 pi 1e-7 to 1e-10)
RHO_CU = 1.7241e-8                  # ohm m, annealed copper at 20 C (IACS, the AWG tables' basis)
SQUARE_SPACING = 0.5445             # square Helmholtz pair: spacing / side (Firester 1966)
BOXES = {"1U": (0.10, 0.10, 0.10), "3U": (0.10, 0.10, 0.34)}   # CubeSat envelopes, m (x, y, z)


# ----------------------------------------------------------------------------- closed forms
def loop_axis_field(current, radius, x, turns=1):
    """On-axis field (T) of a circular loop at distance x from its plane (thesis Eq. 4.1)."""
    return MU0 * turns * current * radius ** 2 / (2.0 * (radius ** 2 + np.asarray(x, float) ** 2) ** 1.5)


def helmholtz_center_field(current, radius, turns):
    """Centre field (T) of a circular pair spaced by its radius (thesis Eq. 4.2)."""
    return (4.0 / 5.0) ** 1.5 * MU0 * turns * current / radius


def current_for_field(field_T, radius, turns):
    """Current (A) for a centre field of a circular Helmholtz pair (Eq. 4.2 inverted)."""
    return field_T * radius / ((4.0 / 5.0) ** 1.5 * MU0 * turns)


def square_loop_axis_field(current, side, z, turns=1):
    """On-axis field (T) of a square loop of side a: mu0 N I a^2 / (2 pi (a^2/4 + z^2) sqrt(a^2/2 + z^2))."""
    z = np.asarray(z, float)
    a = side
    return MU0 * turns * current * a * a / (2.0 * math.pi * (a * a / 4.0 + z * z) * np.sqrt(a * a / 2.0 + z * z))


def loop_field_exact(current, radius, rho, z):
    """(B_rho, B_z) in T of a circular loop (radius R in the plane z = 0, current counter-clockwise
    about +z) at cylindrical (rho, z), from complete elliptic integrals (Simpson et al. 2013):
    alpha^2 = R^2 + r^2 - 2 R rho, beta^2 = R^2 + r^2 + 2 R rho, k^2 = 1 - alpha^2 / beta^2,
    B_rho = mu0 I z / (2 pi alpha^2 beta rho) [(R^2 + r^2) E - alpha^2 K],
    B_z = mu0 I / (2 pi alpha^2 beta) [(R^2 - r^2) E + alpha^2 K], r^2 = rho^2 + z^2."""
    rho = np.asarray(rho, float)
    z = np.asarray(z, float)
    R = radius
    r2 = rho * rho + z * z
    a2 = R * R + r2 - 2.0 * R * rho
    b2 = R * R + r2 + 2.0 * R * rho
    b = np.sqrt(b2)
    m = 1.0 - a2 / b2
    K = special.ellipk(m)
    E = special.ellipe(m)
    c = MU0 * current / math.pi
    bz = c / (2.0 * a2 * b) * ((R * R - r2) * E + a2 * K)
    with np.errstate(invalid="ignore", divide="ignore"):
        br = np.where(rho > 0.0, c * z / (2.0 * a2 * b * np.where(rho > 0, rho, 1.0)) * ((R * R + r2) * E - a2 * K), 0.0)
    return br, bz


# ----------------------------------------------------------------------------- geometry
def _frame(axis):
    """Orthonormal (u, v, w) with w along the coil axis ('x', 'y', 'z' or a vector)."""
    if isinstance(axis, str):
        w = np.eye(3)["xyz".index(axis)]
    else:
        w = np.asarray(axis, float) / np.linalg.norm(axis)
    t = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(w, t)
    u /= np.linalg.norm(u)
    return u, np.cross(w, u), w


def circle_path(radius, center=(0, 0, 0), axis="z", n_seg=360):
    """Closed polygon (n_seg + 1, 3) of a circular loop, counter-clockwise about ``axis``."""
    u, v, _ = _frame(axis)
    t = np.linspace(0.0, 2.0 * math.pi, n_seg + 1)
    t[-1] = 0.0
    return np.asarray(center, float) + radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)


def square_path(side, center=(0, 0, 0), axis="z"):
    """Closed square loop (5, 3) of the given side, counter-clockwise about ``axis``."""
    u, v, _ = _frame(axis)
    h = side / 2.0
    c = [(h, -h), (h, h), (-h, h), (-h, -h), (h, -h)]
    return np.asarray(center, float) + np.array([a * u + b * v for a, b in c])


class Coil:
    """``turns`` turns along the closed path ``path`` (all turns at the same place)."""

    def __init__(self, path, turns):
        self.path = np.asarray(path, float)
        self.turns = int(turns)

    def length(self):
        """Wire length (m) of all turns."""
        return self.turns * float(np.sum(np.linalg.norm(np.diff(self.path, axis=0), axis=1)))


def biot_savart(coils, points, current, chunk=200000):
    """Field (T), shape (P, 3), of ``coils`` carrying ``current`` at ``points`` (P, 3).

    Biot-Savart integrated exactly along each straight segment a->b of every coil:
    B = mu0 N I / (4 pi) (r1 x r2)(|r1| + |r2|) / (|r1| |r2| (|r1| |r2| + r1 . r2)),
    r1 = p - a, r2 = p - b; vectorised over points x segments in chunks."""
    pts = np.atleast_2d(np.asarray(points, float))
    A, Bv, W = [], [], []
    for c in coils:
        A.append(c.path[:-1])
        Bv.append(c.path[1:])
        W.append(np.full(len(c.path) - 1, float(c.turns)))
    A = np.concatenate(A)
    Bv = np.concatenate(Bv)
    W = np.concatenate(W) * (MU0 * current / (4.0 * math.pi))
    out = np.zeros((len(pts), 3))
    step = max(1, chunk // len(A))
    for i in range(0, len(pts), step):
        p = pts[i:i + step, None, :]
        r1 = p - A[None]
        r2 = p - Bv[None]
        n1 = np.linalg.norm(r1, axis=2)
        n2 = np.linalg.norm(r2, axis=2)
        cr = np.cross(r1, r2)
        den = n1 * n2 * (n1 * n2 + np.sum(r1 * r2, axis=2))
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.where(den > 1e-30, W[None] * (n1 + n2) / den, 0.0)
        out[i:i + step] = np.sum(cr * f[:, :, None], axis=1)
    return out


# ----------------------------------------------------------------------------- pairs and cages
class Pair:
    """Two equal coaxial coils, ``shape`` 'circle' (size = radius) or 'square' (size = side),
    spaced ``spacing`` apart along ``axis``, ``turns`` per coil, currents in the same sense."""

    def __init__(self, shape, size, turns, spacing=None, axis="z", n_seg=120):
        if shape not in ("circle", "square"):
            raise ValueError("shape %r must be 'circle' or 'square'" % shape)
        if not (size > 0 and turns >= 1):
            raise ValueError("size %g must be > 0 and turns %g >= 1" % (size, turns))
        self.shape = shape
        self.size = float(size)
        self.turns = int(turns)
        self.spacing = float(spacing) if spacing is not None else helmholtz_spacing(shape, size)
        self.axis = axis
        _, _, w = _frame(axis)
        self.w = w
        self.coils = []
        for sgn in (-0.5, 0.5):
            c = sgn * self.spacing * w
            path = circle_path(size, c, axis, n_seg) if shape == "circle" else square_path(size, c, axis)
            self.coils.append(Coil(path, turns))

    def field(self, points, current):
        return biot_savart(self.coils, points, current)

    def center_field(self, current):
        return float(np.dot(self.field(np.zeros((1, 3)), current)[0], self.w))

    def wire_length_per_coil(self):
        return self.coils[0].length()

    def half_extent(self):
        """Half the coil's transverse width (m): radius, or half the side."""
        return self.size if self.shape == "circle" else self.size / 2.0


def helmholtz_spacing(shape, size):
    """Helmholtz spacing: the radius for a circle, 0.5445 x side for a square."""
    return size if shape == "circle" else SQUARE_SPACING * size


def square_optimal_spacing():
    """Spacing/side of a square pair with d^2 B_z/dz^2 = 0 at the centre (on-axis closed form)."""
    from scipy.optimize import brentq

    def d2(sp):
        h = 1e-3
        f = lambda z: (square_loop_axis_field(1.0, 1.0, z - sp / 2) + square_loop_axis_field(1.0, 1.0, z + sp / 2))
        return (f(h) - 2.0 * f(0.0) + f(-h)) / (h * h)

    return brentq(d2, 0.3, 0.8, xtol=1e-10)


def deviation(pair, points, current=1.0):
    """|B - B_0| / |B_0| at ``points`` (the vector deviation from the centre field)."""
    B0 = pair.field(np.zeros((1, 3)), current)[0]
    B = pair.field(points, current)
    return np.linalg.norm(B - B0, axis=1) / np.linalg.norm(B0)


_UR_CACHE = {}


def uniform_region(pair, tol=0.01, n=28):
    """The region within ``tol`` of the centre field, connected to the centre.

    Evaluated on an n^3 cell-centred grid over one octant of the box between the coils (the
    pair is symmetric under the three reflections), extent half the spacing along the axis and
    the coil's half width across it.  Returns a dict: ``volume_m3``, ``axial_m`` and
    ``radial_m`` (extents of the region along and across the axis, full widths), ``cube_m``
    (the largest centred axis-aligned cube inside it) and the grid (for plots)."""
    key = (pair.shape, pair.size, pair.spacing, str(pair.axis), len(pair.coils[0].path), tol, n)
    if key not in _UR_CACHE:          # the deviation depends on geometry only (not turns, current)
        _UR_CACHE[key] = _uniform_region(pair, tol, n)
    return _UR_CACHE[key]


def _uniform_region(pair, tol, n):
    from scipy import ndimage

    _, _, w = _frame(pair.axis)
    ax = int(np.argmax(np.abs(w)))
    ext = np.full(3, pair.half_extent())
    ext[ax] = pair.spacing / 2.0
    h = ext / n
    g = [(np.arange(n) + 0.5) * h[i] for i in range(3)]
    X, Y, Z = np.meshgrid(g[0], g[1], g[2], indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    dev = deviation(pair, pts).reshape(n, n, n)
    inside = dev <= tol
    lab, _ = ndimage.label(inside)
    region = lab == lab[0, 0, 0] if inside[0, 0, 0] else np.zeros_like(inside)
    vol = 8.0 * float(np.sum(region)) * float(np.prod(h))
    idx = np.arange(n)

    def extent(axis_i):
        line = region[tuple(idx if k == axis_i else 0 for k in range(3))]
        m = np.nonzero(~line)[0]
        return 2.0 * (m[0] if len(m) else n) * h[axis_i]

    radial_axes = [k for k in range(3) if k != ax]
    # largest centred cube: the largest c with every grid cell inside [0, c/2]^3 in the region
    cube = 0.0
    hmin = float(np.min(h))
    for m_ in range(1, n + 1):
        c = m_ * hmin
        sel = tuple(g[k] <= c + 1e-12 for k in range(3))
        if c > 2 * ext.min() or not np.all(region[np.ix_(*sel)]):
            break
        cube = 2.0 * c
    return {"volume_m3": vol, "axial_m": extent(ax), "radial_m": min(extent(k) for k in radial_axes),
            "cube_m": cube, "max_dev_grid": float(dev.max()), "grid": g, "dev": dev, "axis_index": ax}


def box_deviation(pair, box, n=7):
    """Largest |B - B_0| / |B_0| over a box (x, y, z sizes, m) centred in the pair (n^3 points
    on one octant including faces and corners; the pair is mirror-symmetric)."""
    g = [np.linspace(0.0, b / 2.0, n) for b in box]
    X, Y, Z = np.meshgrid(*g, indexing="ij")
    return float(np.max(deviation(pair, np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1))))


def size_for_box(shape, box, axis="z", tol=0.01, turns=1, clearance=0.02):
    """Smallest coil size (radius or side, m) of a Helmholtz pair along ``axis`` whose field
    stays within ``tol`` over the ``box`` and which physically clears it (the box plus
    ``clearance`` fits between the coils and inside their width)."""
    from scipy.optimize import brentq

    ai = "xyz".index(axis)
    trans = max(b for k, b in enumerate(box) if k != ai)
    # geometric minimum: box fits inside the coil's width and between the coils
    if shape == "circle":
        g_min = max(math.hypot(*[b for k, b in enumerate(box) if k != ai]) / 2.0 + clearance,
                    box[ai] + clearance)
    else:
        g_min = max(trans + 2 * clearance, (box[ai] + clearance) / SQUARE_SPACING)

    def f(size):
        return box_deviation(Pair(shape, size, turns, axis=axis), box) - tol

    if f(g_min) <= 0:
        return g_min
    hi = g_min * 2.0
    while f(hi) > 0:
        hi *= 2.0
    return brentq(f, g_min, hi, xtol=1e-4)


def cage(shape, box, tol=0.01, nest=1.06, clearance=0.02):
    """A three-axis cage for ``box`` (x, y, z sizes, m): per axis the smallest pair that keeps
    ``tol`` over the box, then nested so that every pair sits outside the previous one
    (each at least ``nest`` x the next-inner size).  Returns {axis: size}, innermost first
    (ordered by the required size)."""
    need = {a: size_for_box(shape, box, a, tol, clearance=clearance) for a in "xyz"}
    order = sorted(need, key=lambda a: need[a])
    out = {}
    prev = 0.0
    for a in order:
        s = max(need[a], prev * nest)
        out[a] = s
        prev = s
    return out


# ----------------------------------------------------------------------------- wire and heating
def awg_diameter_m(awg):
    """Bare copper diameter (m) of an AWG gauge: 0.127 mm x 92^((36 - n)/39) (ASTM B258)."""
    return 0.127e-3 * 92.0 ** ((36.0 - awg) / 39.0)


def wire_resistance_ohm(length_m, awg, rho=RHO_CU):
    d = awg_diameter_m(awg)
    return rho * length_m / (math.pi * d * d / 4.0)


def heating(pair, current, awg):
    """{'length_m', 'resistance_ohm', 'power_W', 'voltage_V'} per coil for this current."""
    L = pair.wire_length_per_coil()
    R = wire_resistance_ohm(L, awg)
    return {"length_m": L, "resistance_ohm": R, "power_W": current * current * R, "voltage_V": current * R}


# ----------------------------------------------------------------------------- the thesis's coil
def thesis_table_4_1(radius=0.20, turns=300, current=1e-3, target_T=125e-6, thesis_spacing=0.16, n=28):
    """The Table 4.1 figures checked with Eq. 4.2 and Biot-Savart: the field that 1 mA gives,
    the current 125 uT needs, and what the 16 cm spacing of the table does instead of R."""
    b_eq = helmholtz_center_field(current, radius, turns)
    I_need = current_for_field(target_T, radius, turns)
    p_R = Pair("circle", radius, turns)
    p_16 = Pair("circle", radius, turns, spacing=thesis_spacing)
    return {"B_1mA_eq42_T": b_eq, "B_1mA_biot_savart_T": p_R.center_field(current),
            "I_for_target_A": I_need, "target_T": target_T,
            "B_1mA_16cm_T": p_16.center_field(current),
            "uniform_R": uniform_region(p_R, n=n), "uniform_16cm": uniform_region(p_16, n=n),
            "pair_R": p_R, "pair_16cm": p_16}


# ----------------------------------------------------------------------------- plot
def plot_uniformity(path, pairs, box=None, tol=0.01, n=81):
    """PNG: for each (label, pair) the relative deviation |B - B0|/|B0| in the plane through the
    axis (log colour scale, 0.1 % / 1 % / 10 % contours, box outline), and the on-axis
    field profiles normalised to the centre."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    k = len(pairs)
    fig, axs = plt.subplots(1, k + 1, figsize=(4.2 * (k + 1), 4.0))
    for a, (label, p) in zip(axs[:k], pairs):
        _, _, w = _frame(p.axis)
        u = _frame(p.axis)[0]
        ext = max(p.half_extent(), p.spacing / 2.0) * 1.15
        s = np.linspace(-ext, ext, n)
        S1, S2 = np.meshgrid(s, s, indexing="xy")       # S1 along the axis, S2 across
        pts = S1.ravel()[:, None] * w + S2.ravel()[:, None] * u
        dev = deviation(p, pts).reshape(n, n)
        im = a.pcolormesh(S1 * 100, S2 * 100, np.clip(dev, 1e-5, 1.0), norm=LogNorm(1e-4, 1.0), shading="auto",
                          cmap="viridis")
        cs = a.contour(S1 * 100, S2 * 100, dev, levels=[0.001, tol, 0.1], colors=["w", "r", "k"], linewidths=1)
        a.clabel(cs, fmt={0.001: "0.1%", tol: "%g%%" % (100 * tol), 0.1: "10%"}, fontsize=7)
        for c in (-0.5, 0.5):
            a.plot([c * p.spacing * 100] * 2, [-p.half_extent() * 100, p.half_extent() * 100], "orange", lw=3)
        if box is not None:
            ai = int(np.argmax(np.abs(w)))
            ui = int(np.argmax(np.abs(u)))
            bx, by = box[ai] / 2 * 100, box[ui] / 2 * 100
            a.plot([-bx, bx, bx, -bx, -bx], [-by, -by, by, by, -by], "m--", lw=1)
        a.set_title(label, fontsize=9)
        a.set_xlabel("along the axis [cm]")
        a.set_ylabel("across [cm]")
        a.set_aspect("equal")
        fig.colorbar(im, ax=a, label="|B - B0| / |B0|", shrink=0.8)
    a = axs[k]
    for label, p in pairs:
        _, _, w = _frame(p.axis)
        z = np.linspace(-p.spacing * 1.5, p.spacing * 1.5, 301)
        B = p.field(z[:, None] * w, 1.0) @ w
        a.plot(z * 100, B / B[150], label=label)
    a.axhline(1 - tol, color="r", lw=0.8, ls=":")
    a.axhline(1 + tol, color="r", lw=0.8, ls=":")
    a.set_xlabel("position on the axis [cm]")
    a.set_ylabel("B / B(centre)")
    a.set_ylim(0.5, 1.1)
    a.legend(fontsize=7)
    a.set_title("on-axis field (cf. thesis Fig. 4.4)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
