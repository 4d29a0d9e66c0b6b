"""ulab.scipy (6.5.3): linalg, optimize, signal, special."""

from . import linalg, optimize, signal, special  # noqa: F401


def __getattr__(name):
    from .._core import absent
    from .._names import HINTS
    raise absent("ulab.scipy.%s" % name, HINTS.get(name, ""))
