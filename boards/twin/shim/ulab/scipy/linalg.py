"""ulab.scipy.linalg (6.5.3): solve_triangular(A, b, lower=True) and cho_solve(L, b) only."""

from .._linalg import solve_triangular, cho_solve  # noqa: F401


def __getattr__(name):
    from .._core import absent
    from .._names import HINTS
    raise absent("ulab.scipy.linalg.%s" % name, HINTS.get(name, ""))


def __dir__():
    return ["cho_solve", "solve_triangular"]
