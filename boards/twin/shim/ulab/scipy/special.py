"""ulab.scipy.special (6.5.3): erf, erfc, gamma, gammaln."""

import math as _math

import numpy as _np

from .._numpy_impl import _ufunc

erf = _ufunc(_np.vectorize(_math.erf, otypes=[_np.float64]), "erf")
erfc = _ufunc(_np.vectorize(_math.erfc, otypes=[_np.float64]), "erfc")
gamma = _ufunc(_np.vectorize(_math.gamma, otypes=[_np.float64]), "gamma")
gammaln = _ufunc(_np.vectorize(_math.lgamma, otypes=[_np.float64]), "gammaln")
