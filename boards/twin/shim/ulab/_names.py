"""The ulab 6.5.3 API as shipped by CircuitPython 9.2/10 (ulab-on-circuitpython.md §2).

Single source of truth for the shim modules and for the compatibility-gate lint.
"""

NUMPY_FUNCTIONS = (
    "acos acosh all any arange arctan2 argmax argmin argsort around array asarray asin asinh "
    "atan atanh bitwise_and bitwise_or bitwise_xor ceil clip compress concatenate convolve cos cosh "
    "cross degrees delete diag diff dot empty equal exp expm1 eye flip floor frombuffer full "
    "get_printoptions interp isfinite isinf left_shift linspace load loadtxt log log10 log2 "
    "logspace max maximum mean median min minimum ndinfo nonzero not_equal ones polyfit polyval "
    "radians right_shift roll save savetxt set_printoptions sin sinc sinh size sort sqrt std sum "
    "tan tanh trace trapz vectorize where zeros").split()
NUMPY_CONSTANTS = ["e", "pi", "inf", "nan"]
NUMPY_DTYPES = ["bool", "uint8", "int8", "uint16", "int16", "float"]
# ``ndarray`` (the type) and the two submodules are attributes of ulab.numpy as well.
NUMPY_OTHER = ["ndarray", "linalg", "fft"]
NUMPY = NUMPY_FUNCTIONS + NUMPY_CONSTANTS + NUMPY_DTYPES + NUMPY_OTHER

NUMPY_LINALG = ["cholesky", "det", "eig", "inv", "norm", "qr"]
NUMPY_FFT = ["fft", "ifft"]
SCIPY = ["linalg", "optimize", "signal", "special"]
SCIPY_LINALG = ["solve_triangular", "cho_solve"]
SCIPY_OPTIMIZE = ["bisect", "fmin", "newton"]
SCIPY_SIGNAL = ["sosfilt"]
SCIPY_SPECIAL = ["erf", "erfc", "gamma", "gammaln"]
UTILS = ["from_int16_buffer", "from_uint16_buffer", "from_int32_buffer", "from_uint32_buffer", "spectrogram"]
ULAB = ["numpy", "scipy", "utils", "__version__"]

NDARRAY_METHODS = ["reshape", "transpose", "copy", "flatten", "tobytes", "tolist", "byteswap", "sort"]
NDARRAY_PROPERTIES = ["T", "shape", "size", "itemsize", "strides", "dtype", "flat"]

# Helpful pointers for names people reach for (shown in the error message).
HINTS = {
    "matmul": "use np.dot(a, b)", "hstack": "use np.concatenate((a, b)) for 1-D arrays (axis=0, the default), np.concatenate((a, b), axis=1) for 2-D",
    "vstack": "use np.concatenate((a, b), axis=0)", "stack": "use np.concatenate",
    "arccos": "ulab spells it acos", "arcsin": "ulab spells it asin", "arctan": "ulab spells it atan (arctan2 exists)",
    "float32": "use np.float (float32 is the only float dtype)", "float64": "there is no double on the device",
    "int32": "integer dtypes are 8- and 16-bit only", "int64": "integer dtypes are 8- and 16-bit only",
    "identity": "use np.eye", "zeros_like": "use np.zeros(a.shape)", "ones_like": "use np.ones(a.shape)",
    "copy": "use a.copy()", "transpose": "use a.transpose() or a.T", "reshape": "use a.reshape((m, n))",
    "isnan": "use np.isfinite", "round": "use np.around", "absolute": "use abs(a)", "abs": "use abs(a)",
    "outer": "use np.dot of an (n,1) and a (1,m) array", "newaxis": "reshape instead",
    "random": "ULAB_NUMPY_HAS_RANDOM_MODULE is 0 on the PyCubed", "solve": "use scipy.linalg.solve_triangular "
    "on a factor, or cho_solve(L, b)", "svd": "no SVD in ulab", "pinv": "no pinv in ulab",
    "lstsq": "solve via qr + solve_triangular", "eigh": "use linalg.eig (symmetric only)",
    "eigvals": "use linalg.eig", "cumsum": "no cumsum in ulab", "prod": "no prod in ulab",
    "complex": "ULAB_SUPPORTS_COMPLEX is 0", "take": "take arrived in ulab 6.6", "bincount": "arrived in ulab 6.10",
    "cho_factor": "use numpy.linalg.cholesky (lower)", "cholesky": "use ulab.numpy.linalg.cholesky",
    "integrate": "scipy.integrate arrived in ulab 6.7", "user": "ULAB_HAS_USER_MODULE is 0",
}
