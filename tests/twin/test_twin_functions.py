"""Every ulab.numpy / scipy / utils function of the 6.5.3 list works on simple input and
agrees with numpy/scipy (float64 references, float32 tolerances)."""

import math
import struct

import numpy
import pytest
import scipy.special

from ulab import numpy as np
from ulab import scipy as spy
from ulab import utils
from ulab._names import NUMPY_FUNCTIONS

A = np.array([3.0, -1.0, 2.0, 0.5])
AN = numpy.array([3.0, -1.0, 2.0, 0.5])


def close(x, ref, tol=2e-6):
    return numpy.allclose(numpy.asarray(x, dtype=float), ref, rtol=tol, atol=tol)


def test_every_listed_function_is_callable():
    for name in NUMPY_FUNCTIONS:
        assert callable(getattr(np, name)), name


def test_array_manipulation():
    assert close(np.flip(A), AN[::-1])
    assert close(np.roll(A, 1), numpy.roll(AN, 1))
    assert close(np.diff(A), numpy.diff(AN))
    assert close(np.sort(A), numpy.sort(AN))
    assert np.argsort(A, axis=0).tolist() == numpy.argsort(AN).tolist() and np.argsort(A, axis=0).dtype == np.uint16
    with pytest.raises(NotImplementedError):          # ulab 6.5.3's default axis is None: not implemented
        np.argsort(A)
    assert close(np.delete(A, 1), numpy.delete(AN, 1))
    assert close(np.compress(np.array([1, 0, 1, 0]), A), AN[[0, 2]])
    assert [t.tolist() for t in np.nonzero(np.array([0.0, 1.0, 0.0, 2.0]))] == [[1, 3]]
    assert close(np.diag(np.diag(A)), AN)
    assert np.trace(np.eye(3)) == 3.0
    assert np.size(np.zeros((2, 3))) == 6 and np.size(np.zeros((2, 3)), axis=1) == 3
    assert close(np.where(A > 0, A, 0.0), numpy.where(AN > 0, AN, 0.0))
    assert close(np.around(np.array([1.26, -2.5]), decimals=1), [1.3, -2.5])
    assert close(np.clip(A, -0.5, 2.0), numpy.clip(AN, -0.5, 2.0))
    assert close(np.maximum(A, 1.0), numpy.maximum(AN, 1.0)) and close(np.minimum(A, 1.0), numpy.minimum(AN, 1.0))
    assert np.all(A > -2) is True and np.any(A > 2.5) is True
    assert np.median(A) == pytest.approx(numpy.median(AN))
    assert np.min(A) == -1.0 and np.argmin(A) == 1


def test_creation():
    assert close(np.arange(0, 1, 0.25), numpy.arange(0, 1, 0.25))
    assert np.arange(4).dtype == np.int16
    assert close(np.logspace(0, 2, 3), [1.0, 10.0, 100.0], tol=1e-5)
    assert close(np.full((2, 2), 7.0), numpy.full((2, 2), 7.0))
    assert np.empty(3).shape == (3,) and np.asarray(A) is A
    raw = bytearray(struct.pack("<3h", 1, -2, 300))
    f = np.frombuffer(raw, dtype=np.int16)
    assert f.tolist() == [1, -2, 300]
    raw[0] = 5                                      # shares the buffer, like ulab
    assert f[0] == 5


def test_math_functions():
    x = np.array([0.1, 0.5, 0.9])
    xn = numpy.array([0.1, 0.5, 0.9])
    for f, g in [(np.acosh, lambda v: numpy.arccosh(v + 1)), (np.asinh, numpy.arcsinh), (np.atanh, numpy.arctanh),
                 (np.cosh, numpy.cosh), (np.sinh, numpy.sinh), (np.tanh, numpy.tanh), (np.tan, numpy.tan),
                 (np.expm1, numpy.expm1), (np.log, numpy.log), (np.log2, numpy.log2), (np.log10, numpy.log10),
                 (np.degrees, numpy.degrees), (np.radians, numpy.radians), (np.ceil, numpy.ceil),
                 (np.floor, numpy.floor), (np.sinc, numpy.sinc)]:
        arg = x + 1 if f is np.acosh else x
        assert close(f(arg), g(xn), tol=5e-6), f.__name__
    assert np.isfinite(np.array([1.0, np.inf, np.nan])).tolist() == [True, False, False]
    assert np.isinf(np.array([1.0, -np.inf])).tolist() == [False, True]


def test_integer_bitwise():
    a = np.array([12, 10], dtype=np.uint8)
    b = np.array([10, 6], dtype=np.uint8)
    assert np.bitwise_and(a, b).tolist() == [8, 2]
    assert np.bitwise_or(a, b).tolist() == [14, 14]
    assert np.bitwise_xor(a, b).tolist() == [6, 12]
    assert np.left_shift(a, np.array([1, 2], dtype=np.uint8)).tolist() == [24, 40]
    assert np.right_shift(a, np.array([1, 2], dtype=np.uint8)).tolist() == [6, 2]
    with pytest.raises(TypeError, match="float"):
        np.bitwise_and(A, A)


def test_polynomials_integration_convolution_interp():
    x = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.array([1.0, 3.0, 7.0, 13.0])          # x^2 + x + 1
    assert close(np.polyfit(x, y, 2), [1.0, 1.0, 1.0], tol=1e-4)
    assert close(np.polyval(np.array([1.0, 1.0, 1.0]), x), [1.0, 3.0, 7.0, 13.0])
    assert np.trapz(y, x) == pytest.approx(numpy.trapezoid([1, 3, 7, 13], [0, 1, 2, 3]))
    assert close(np.convolve(np.array([1.0, 2.0]), np.array([1.0, 1.0, 1.0])), [1, 3, 3, 2])
    assert close(np.interp(np.array([0.5, 2.5]), x, y), [2.0, 10.0])
    with pytest.raises(ValueError, match="equal length"):
        np.interp(np.array([0.5]), x, np.array([1.0, 2.0]))
    sq = np.vectorize(lambda v: v * v)
    assert close(sq(x), [0, 1, 4, 9])


def test_io_round_trip(tmp_path):
    m = np.array([[1.0, 2.0], [3.0, 4.5]])
    np.save(str(tmp_path / "m.npy"), m)
    assert np.load(str(tmp_path / "m.npy")).tolist() == m.tolist()
    np.savetxt(str(tmp_path / "m.txt"), m)
    assert np.loadtxt(str(tmp_path / "m.txt")).tolist() == m.tolist()
    np.set_printoptions(threshold=20)
    assert np.get_printoptions()["threshold"] == 20
    np.set_printoptions(threshold=10)


def test_fft_and_utils():
    re = np.array([1.0, 0.0, -1.0, 0.0])
    r, i = np.fft.fft(re)
    ref = numpy.fft.fft([1.0, 0.0, -1.0, 0.0])
    assert close(r, ref.real) and close(i, ref.imag)
    rr, ii = np.fft.ifft(r, i)
    assert close(rr, [1.0, 0.0, -1.0, 0.0])
    with pytest.raises(ValueError, match="power of 2"):
        np.fft.fft(np.zeros(3))
    buf = struct.pack("<2h", -3, 7)
    assert utils.from_int16_buffer(buf).tolist() == [-3.0, 7.0]
    assert utils.from_uint16_buffer(struct.pack("<H", 65535)).tolist() == [65535.0]
    assert close(utils.spectrogram(re), numpy.abs(ref))


def test_scipy_submodules():
    assert spy.optimize.bisect(lambda v: v * v - 2.0, 0.0, 2.0) == pytest.approx(math.sqrt(2), abs=1e-5)
    assert spy.optimize.newton(lambda v: v * v - 2.0, 1.0) == pytest.approx(math.sqrt(2), abs=1e-5)
    assert spy.optimize.fmin(lambda v: (v - 1.5) ** 2, 0.0) == pytest.approx(1.5, abs=1e-3)
    x = np.array([0.5, 1.0, 2.0])
    xn = numpy.array([0.5, 1.0, 2.0])
    assert close(spy.special.erf(x), scipy.special.erf(xn), tol=1e-6)
    assert close(spy.special.erfc(x), scipy.special.erfc(xn), tol=1e-6)
    assert close(spy.special.gamma(x), scipy.special.gamma(xn), tol=1e-6)
    assert close(spy.special.gammaln(x), scipy.special.gammaln(xn), tol=1e-5)
    sos = np.array([[1.0, 0.0, 0.0, 1.0, -0.5, 0.0]])   # y[n] = x[n] + 0.5 y[n-1]
    y = spy.signal.sosfilt(sos, np.array([1.0, 0.0, 0.0]))
    assert close(y, [1.0, 0.5, 0.25])


def test_compiled_running_means_equal_the_reference_loops_bit_for_bit():
    """norm / sum / mean / std run ulab's element-by-element float32 recurrences compiled
    (numba); they must give exactly what the numpy-scalar reference loops give."""
    import numpy as onp

    from ulab import _linalg, _numpy_impl

    rng = onp.random.default_rng(5)
    for shape in ((1,), (7,), (33,), (33, 33), (5, 9), (200,)):
        x = (rng.standard_normal(shape) * 10.0 ** rng.uniform(-6, 4, shape)).astype(onp.float32)
        a = np.array(x.tolist())
        v = onp.ascontiguousarray(x.ravel())
        assert onp.float32(_linalg._kernels.run_mean_sq(v)).tobytes() == _linalg._norm_loop(v).tobytes()
        axes = (None,) if len(shape) == 1 else (None, 0, 1)
        for ax in axes:
            for std in (False, True):
                M1, S1, n1 = _numpy_impl._welford(a, ax, std)
                M2, S2, n2 = _numpy_impl._welford_loop(a, ax, std)
                assert n1 == n2
                assert onp.asarray(M1, onp.float32).tobytes() == onp.asarray(M2, onp.float32).tobytes()
                if std:
                    assert onp.asarray(S1, onp.float32).tobytes() == onp.asarray(S2, onp.float32).tobytes()


def test_compiled_triangular_solve_equals_the_reference_loop_bit_for_bit():
    """solve_triangular's substitution runs compiled (numba); it must give exactly what the
    numpy-scalar reference loop gives, lower and upper, including the MEKF's 33 x 33 Cholesky
    factors with a zero-led right-hand side."""
    import numpy as onp

    from ulab import _linalg

    rng = onp.random.default_rng(7)
    for n in (1, 3, 9, 33):
        G = rng.standard_normal((n, n)) * 3.0
        L = onp.linalg.cholesky(onp.eye(n) + G.T @ G).astype(onp.float32)
        for a in (L, onp.ascontiguousarray(L.T)):
            for lower in (True, False):
                b = (rng.standard_normal(n) * 10.0 ** rng.uniform(-5, 2, n)).astype(onp.float32)
                b[:n // 3] = 0.0
                k = _linalg._kernels.tri_solve(a, b, lower)
                r = _linalg._tri_solve_loop(a, b, lower)
                assert k.dtype == onp.float32 and k.tobytes() == r.tobytes()


def test_compiled_cholesky_equals_the_reference_loop_bit_for_bit():
    """cholesky runs ulab's loop compiled (numba): the same float32 factor as the numpy-scalar
    reference, and the same failure (not positive definite) on an indefinite matrix."""
    import numpy as onp

    from ulab import _linalg

    rng = onp.random.default_rng(9)
    for n in (1, 2, 6, 33):
        G = rng.standard_normal((n, n)) * 10.0 ** rng.uniform(-3, 2)
        A = (onp.eye(n) + G.T @ G).astype(onp.float32)
        A = onp.tril(A) + onp.tril(A, -1).T
        k = onp.tril(A).astype(onp.float32)
        assert _linalg._kernels.cholesky_lower(k) == -1
        r = _linalg._cholesky_loop(onp.tril(A).astype(onp.float32))
        assert k.tobytes() == r.tobytes()
        assert onp.allclose(k.astype(float) @ k.T.astype(float), A, rtol=1e-4, atol=1e-4 * abs(A).max())
    bad = onp.array([[1.0, 2.0], [2.0, 1.0]], onp.float32)
    assert _linalg._kernels.cholesky_lower(onp.tril(bad)) == 1
    with pytest.raises(ValueError, match="not positive definite"):
        _linalg._cholesky_loop(onp.tril(bad))
