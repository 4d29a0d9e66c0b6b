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


def test_compiled_inverse_equals_the_reference_gauss_jordan_bit_for_bit():
    """inv() runs ulab's Gauss-Jordan compiled (numba): the same float32 inverse as the numpy
    reference _invert, for well-conditioned and badly scaled matrices, for pivots below eps that
    need a row swap (and one exactly at float32(eps)), and the same refusal of a singular one."""
    import numpy as onp

    from ulab import _linalg

    def both(A):
        a1, a2 = A.astype(onp.float32), A.astype(onp.float32)
        u = onp.eye(A.shape[0], dtype=onp.float32)
        ok = _linalg._kernels.gauss_jordan(a1, u, _linalg._EPS32)
        with onp.errstate(all="ignore"):
            ref = _linalg._invert(a2)
        assert ok == (ref is not None)
        if ok:
            assert u.tobytes() == ref.tobytes()
        return ok

    rng = onp.random.default_rng(13)
    for n in (1, 2, 3, 6, 9, 12):
        for _ in range(20):
            G = rng.standard_normal((n, n)) * 10.0 ** rng.uniform(-3, 3)
            assert both(onp.eye(n) + G @ G.T)               # the MEKF's I + R^T R kind
            assert both(G) or n == 1 and G[0, 0] == 0.0
        if n >= 2:
            G = rng.standard_normal((n, n))
            G[0, 0] = 1e-9                                    # swap needed at the first pivot
            assert both(G)
            G[0, 0] = float(_linalg._EPS32)                   # the threshold itself
            both(G)
            G[:, 0] = 0.0
            assert not both(G)                                # singular: refused by both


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


def test_compiled_dot_equals_the_cumsum_reference_bit_for_bit():
    """np.dot's in-order float32 accumulation runs compiled (numba); it must give exactly the
    float32 cumsum reference, for every memory layout the shim passes (dense, transposed, strided
    views), vectors, special values (signed zeros, inf, nan, overflow) and the MEKF's sizes."""
    import numpy as onp

    from ulab import _kernels, _numpy_impl

    rng = onp.random.default_rng(11)
    f = onp.float32
    for m, k, n in ((1, 1, 1), (3, 3, 1), (1, 3, 1), (3, 3, 3), (33, 33, 33), (9, 33, 33), (6, 4, 7)):
        x = (rng.standard_normal((m, k)) * 10.0 ** rng.uniform(-5, 5, (m, k))).astype(f)
        y = (rng.standard_normal((k, n)) * 10.0 ** rng.uniform(-5, 5, (k, n))).astype(f)
        x.flat[:: 5] = -0.0
        forms_x = [x, onp.asfortranarray(x), onp.repeat(x, 2, axis=1)[:, ::2]]
        forms_y = [y, onp.asfortranarray(y), onp.repeat(y, 2, axis=0)[::2]]
        for xx in forms_x:
            for yy in forms_y:
                got = _kernels.seqdot(xx, yy)
                ref = _numpy_impl._seqdot_ref(xx, yy)
                assert got.dtype == onp.float32 and got.tobytes() == ref.tobytes(), (m, k, n)
    sp = onp.array([[-0.0, -0.0], [onp.inf, 1.0], [onp.nan, 2.0], [3e38, 3e38]], f)
    v = onp.array([[1.0, 1.0], [0.0, -1.0]], f)
    assert _kernels.seqdot(sp, v).tobytes() == _numpy_impl._seqdot_ref(sp, v).tobytes()
    # through np.dot: vector . vector, matrix . vector, vector . matrix, transposed operands
    M = np.array(rng.standard_normal((4, 4)).tolist())
    w = np.array(rng.standard_normal(4).tolist())
    Mn, wn = numpy.asarray(M), numpy.asarray(w)
    assert np.dot(w, w) == _core_s30(_numpy_impl._seqdot_ref(wn[None, :], wn[:, None])[0, 0])
    assert numpy.asarray(np.dot(M.T, w)).tobytes() == _numpy_impl._seqdot_ref(Mn.T, wn[:, None])[:, 0].tobytes()
    assert numpy.asarray(np.dot(w, M[1:3, :].T)).tobytes() == \
        _numpy_impl._seqdot_ref(wn[None, :], Mn[1:3, :].T)[0].tobytes()


def _core_s30(x):
    from ulab._core import s30
    return s30(x)


def test_cholesky_symmetry_check_and_30_bit_reads_compiled():
    """cholesky's asymmetry test and zeroing of the upper triangle, and the desktop's vector
    read of 30-bit scalars, compiled: the same as the numpy/struct forms they replace."""
    import numpy as onp

    from ulab import _core, _kernels

    rng = onp.random.default_rng(13)
    eps = onp.float32(1.2e-7)
    for n in (1, 2, 7, 33):
        A = rng.standard_normal((n, n)).astype(onp.float32)
        S = onp.tril(A) + onp.tril(A, -1).T
        iu = onp.triu_indices(n, 1)
        for M in (S, A, S + onp.float32(1e-7) * onp.eye(n, k=1, dtype=onp.float32)):
            ref_asym = bool(onp.any(onp.abs(M[iu] - M.T[iu]) > eps)) if n > 1 else False
            L = M.copy()
            assert _kernels.asym_zero_upper(L, eps) == ref_asym
            if not ref_asym:
                z = M.copy()
                z[iu] = 0
                assert L.tobytes() == z.tobytes()
            else:
                assert L.tobytes() == M.tobytes()
    with pytest.raises(ValueError, match="asymmetric"):
        np.linalg.cholesky(np.array([[2.0, 1.0], [1.0001, 2.0]]))
    u = rng.integers(0, 2 ** 32, 50000, dtype=onp.uint64).astype(onp.uint32)
    vals = u.view(onp.float32)
    a = np.zeros(len(vals))
    a._a[:] = vals
    got = _core.desktop_floats(a)
    ref = onp.array([_core.s30(v) for v in vals])
    assert got.view(onp.uint64).tobytes() == ref.view(onp.uint64).tobytes()
    assert _core.desktop_floats([1.0]) is None and _core.desktop_floats(np.zeros((2, 2))) is None


def test_warm_loads_every_compiled_form_the_shim_uses():
    """The mission runner loads the kernels before it freezes the desktop's objects; a mission's
    calls must then find every form loaded (no new numba signature)."""
    from ulab import _kernels

    _kernels.warm()
    disp = {k: v for k, v in vars(_kernels).items() if hasattr(v, "signatures")}
    before = {k: set(map(str, v.signatures)) for k, v in disp.items()}
    M = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, 2.0]])
    v = np.array([1.0, 2.0, 3.0])
    for x, y in ((M, M), (M.T, M), (M, M.T), (M.T, M.T), (M[0:2, 0:2], M[1:3, 1:3]), (M[:, 0:2].T, M)):
        np.dot(x, y)
    np.dot(M, v), np.dot(v, M), np.dot(v, v), np.dot(M[1], v), np.dot(M[:, 1], v)
    np.linalg.cholesky(M), np.linalg.norm(v), np.mean(M, axis=0), np.std(v), np.sum(M)
    spy.linalg.solve_triangular(np.linalg.cholesky(M), v), spy.linalg.solve_triangular(M, v, lower=False)
    after = {k: set(map(str, v.signatures)) for k, v in disp.items()}
    assert after == before
