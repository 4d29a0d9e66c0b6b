"""ulab.scipy.optimize (6.5.3): bisect, fmin, newton (curve_fit is compiled out)."""

from .._core import s30 as _s30


def bisect(fun, a, b, xtol=2.4e-7, maxiter=100):
    fa, fb = fun(a), fun(b)
    if fa * fb > 0:
        raise ValueError("function has the same sign at the ends of the interval")
    for _ in range(maxiter):
        mid = 0.5 * (a + b)
        fm = fun(mid)
        if fa * fm <= 0:
            b = mid
        else:
            a, fa = mid, fm
        if abs(b - a) < xtol:
            break
    return _s30(0.5 * (a + b))


def newton(fun, x0, tol=2.4e-7, rtol=0.0, maxiter=50):
    x = x0
    h = 1e-3
    for _ in range(maxiter):
        fx = fun(x)
        d = (fun(x + h) - fx) / h
        if d == 0:
            break
        dx = fx / d
        x -= dx
        if abs(dx) < tol + rtol * abs(x):
            break
    return _s30(x)


def fmin(fun, x0, xatol=2.4e-7, fatol=2.4e-7, maxiter=200):
    """1-D Nelder–Mead, as ulab's fmin (scalar x0 only)."""
    if not isinstance(x0, (int, float)):
        raise TypeError("fmin: x0 must be a scalar (ulab's fmin is one-dimensional)")
    x1 = float(x0)
    x2 = x1 * 1.05 if x1 != 0 else 0.00025
    f1, f2 = fun(x1), fun(x2)
    for _ in range(maxiter):
        if f2 < f1:
            x1, x2, f1, f2 = x2, x1, f2, f1
        if abs(x2 - x1) < xatol and abs(f2 - f1) < fatol:
            break
        xr = 2 * x1 - x2
        fr = fun(xr)
        if fr < f1:
            xe = 3 * x1 - 2 * x2
            fe = fun(xe)
            if fe < fr:
                x2, f2 = xe, fe
            else:
                x2, f2 = xr, fr
        else:
            xc = 0.5 * (x1 + x2)
            fc = fun(xc)
            if fc < f2:
                x2, f2 = xc, fc
            else:
                x2 = 0.5 * (x1 + x2)
                f2 = fun(x2)
    return _s30(x1)
