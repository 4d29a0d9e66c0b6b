"""Differential corpus: the ulab calls and operators the flight code uses (and their traps), run
as the SAME script on the device interpreter (boards/micropython/, real ulab 6.5.3) and on the
twin's shim (boards/twin/shim/), outcome by outcome (tests/twin/test_ulab_device_diff.py).

Each case is an expression (or statements that set ``r``) evaluated in a fresh namespace made by
SETUP.  The script prints one line per case: ``<index> <value>`` or ``<index> !<ExceptionType>``;
values are serialised exactly (float32 bytes of arrays, Python floats packed as float32).
"""

SETUP = """
from ulab import numpy as np
from ulab import scipy as spy
a = np.array([1.0, -2.5, 3.25])
b = np.array([0.5, 4.0, -1.0])
M = np.array([[4.0, 1.0, 0.5], [1.0, 3.0, 0.25], [0.5, 0.25, 2.0]])
L = np.array([[2.0, 0.0, 0.0], [0.5, 1.5, 0.0], [0.25, 0.1, 1.2]])
A = np.array([[1.0, 2.0, 0.5], [0.0, 1.5, -1.0], [2.0, 0.1, 0.3], [0.7, -0.4, 1.1]])
q = np.array([0.7, 0.1, -0.5, 0.5])
i = np.array([1, 2, 3], dtype=np.int16)
u = np.array([1, 2, 3], dtype=np.uint8)
"""

# (name, code): code is an expression, or statements (containing "r =") that set r
CASES = [
    # --- creation ---------------------------------------------------------------------------
    ("zeros", "np.zeros(3)"), ("zeros2", "np.zeros((2, 3))"), ("ones", "np.ones((2, 2))"),
    ("eye", "np.eye(3)"), ("eye_M", "np.eye(2, 3)"), ("eye_kwM", "np.eye(2, M=3)"),
    ("full", "np.full((2, 2), 1.5)"), ("empty_shape", "np.empty((2, 3)).shape"),
    ("array_list", "np.array([1, 2, 3])"), ("array_nested", "np.array([[1, 2], [3, 4]])"),
    ("array_int16", "np.array([1, 2, -3], dtype=np.int16)"), ("array_of_array", "np.array(a)"),
    ("array_scalar", "np.array(1.0)"), ("array_ragged", "np.array([[1, 2], [3]])"),
    ("zeros_3d", "np.zeros((2, 2, 2))"), ("ones_3d", "np.ones((1, 2, 3))"), ("full_3d", "np.full((2, 2, 2), 1.0)"),
    ("empty_3d", "np.empty((2, 2, 2))"), ("array_3d", "np.array([[[1.0]]])"),
    ("reshape_3d", "a.reshape((1, 1, 3))"), ("zeros_0d", "np.zeros(())"),
    ("arange", "np.arange(4)"), ("arange_f", "np.arange(0.0, 1.0, 0.25)"), ("linspace", "np.linspace(0, 1, 5)"),
    ("frombuffer", "np.frombuffer(bytearray(b'\\x00\\x00\\x80\\x3f\\x00\\x00\\x00\\x40'), dtype=np.float)"),
    ("frombuffer count into a longer buffer",
     "np.frombuffer(bytearray(b'\\x00\\x00\\x80\\x3f\\x00\\x00\\x00\\x40\\x00'), dtype=np.float, count=1)"),
    ("frombuffer offset, whole elements after it",
     "np.frombuffer(bytearray(b'\\x00\\x00\\x00\\x80\\x3f'), dtype=np.float, offset=1)"),
    ("frombuffer count positional", "np.frombuffer(bytearray(8), np.float, 1)"),
    ("diag_v", "np.diag(a)"), ("diag_m", "np.diag(M)"),
    # --- properties and views ---------------------------------------------------------------
    ("T", "M.T"), ("transpose", "A.transpose()"), ("shape", "A.shape"), ("size", "A.size"), ("len", "len(A)"),
    ("dtype", "i.dtype"), ("itemsize", "a.itemsize"), ("strides", "A.strides"), ("copy", "A.copy()"),
    ("flatten", "M.flatten()"), ("reshape", "A.reshape((3, 4))"), ("reshape_int", "a.reshape(3)"),
    ("tolist", "M.tolist()"), ("row", "M[1]"), ("col_slice", "M[:, 1]"), ("elem", "M[1, 2]"), ("neg_index", "a[-1]"),
    ("slice_step", "q[::2]"), ("set_slice", "r = np.zeros(4)\nr[1:3] = a[0:2]"),
    ("set_row", "r = np.zeros((2, 3))\nr[1] = a"), ("set_col", "r = np.zeros((3, 3))\nr[:, 0] = a"),
    ("set_elem", "r = np.zeros(3)\nr[1] = 2.5"), ("set_bcast", "r = np.zeros((2, 2))\nr[:] = 1.0"),
    ("list_index", "a[[0, 1]]"), ("float_index", "a[1.0]"), ("bool_mask", "a[a > 0]"),
    ("bool_mask_2d", "M[M > 1]"), ("shape_assign", "r = A.copy()\nr.shape = (2, 6)\nr = r.shape"),
    ("index_out", "a[3]"), ("flat", "[x for x in M.flat]"), ("iter_rows", "[len(x) for x in A]"),
    # --- arithmetic ---------------------------------------------------------------------------
    ("add", "a + b"), ("sub", "a - b"), ("mul", "a * b"), ("div", "a / b"), ("pow", "abs(a) ** 0.5"),
    ("add_s", "a + 1"), ("mul_s", "a * 0.5"), ("div_s", "a / 3.0"), ("rmul", "2 * a"), ("radd", "2 + a"),
    ("rsub", "1 - a"), ("rdiv", "1.0 / b"), ("rpow", "2 ** a"), ("floordiv", "a // 2"), ("rfloordiv", "7 // b"),
    ("neg", "-a"), ("pos", "+a"), ("abs", "abs(a)"), ("bcast_row", "M + a"), ("bcast_col", "A * np.array([[2.0], [1.0], [0.5], [3.0]])"),
    ("bcast_bad", "M + q"), ("int_div", "i / 2"), ("int_add", "i + 1"), ("uint8_wrap", "u - 2"),
    ("int_mix", "i + u"), ("int_float", "i * 0.5"),
    ("iadd", "r = a.copy()\nr += b"), ("isub", "r = a.copy()\nr -= 1.0"), ("imul", "r = M.copy()\nr *= 2.0"),
    ("idiv", "r = a.copy()\nr /= 4.0"), ("ipow", "r = abs(a)\nr **= 2"), ("idiv_int", "r = i.copy()\nr /= 2"),
    ("mod", "a % 2"), ("rmod", "2 % a"), ("matmul", "eval('a @ b')"),
    ("and_i", "i & 2"), ("rand_i", "2 & i"), ("or_i", "i | 1"), ("ror_i", "1 | i"), ("xor_i", "i ^ 3"),
    ("rxor_i", "3 ^ i"), ("lshift", "i << 1"), ("rlshift", "1 << i"), ("and_f", "a & b"), ("invert_i", "~i"),
    ("invert_f", "~a"),
    # --- comparisons --------------------------------------------------------------------------
    ("lt", "a < b"), ("le", "a <= 1.0"), ("gt", "a > 0"), ("ge", "a >= b"), ("rlt", "2 < a"), ("rle", "2 <= a"),
    ("rgt", "2 > a"), ("rge", "2.0 >= a"), ("eq_self", "a == a"), ("eq", "a == b"), ("eq_s", "a == 1.0"),
    ("req_s", "1.0 == a"), ("ne", "a != b"), ("bool", "bool(a)"), ("bool_zero", "bool(np.zeros(1))"),
    ("in", "1.0 in a"), ("equal", "np.equal(a, b)"), ("not_equal", "np.not_equal(a, a)"),
    # --- functions ---------------------------------------------------------------------------
    ("dot_vv", "np.dot(a, b)"), ("dot_mv", "np.dot(M, a)"), ("dot_mm", "np.dot(M, L)"), ("dot_vm", "np.dot(a, M)"),
    ("dot_am", "np.dot(A.T, A)"), ("dot_list", "np.dot([1.0, 2.0, 3.0], a)"), ("dot_bad", "np.dot(M, q)"),
    ("sum", "np.sum(a)"), ("sum_ax0", "np.sum(A, axis=0)"), ("sum_ax1", "np.sum(A, axis=1)"), ("mean", "np.mean(a)"),
    ("mean_ax", "np.mean(A, axis=0)"), ("min", "np.min(a)"), ("max", "np.max(A)"), ("max_ax", "np.max(A, axis=1)"),
    ("median", "np.median(np.array([3.0, 1.0, 2.0, 5.0]))"), ("std", "np.std(a)"), ("argmax", "np.argmax(a)"),
    ("argmin", "np.argmin(a)"), ("sqrt", "np.sqrt(abs(a))"), ("sqrt_neg", "np.sqrt(a)"), ("sin", "np.sin(a)"),
    ("cos", "np.cos(a)"), ("exp", "np.exp(a)"), ("log", "np.log(abs(a))"), ("atan", "np.atan(a)"),
    ("arctan2", "np.arctan2(a, b)"), ("acos", "np.acos(np.array([0.5, -1.0, 1.0]))"), ("sin_scalar", "np.sin(0.5)"),
    ("clip", "np.clip(a, -1.0, 1.0)"), ("where", "np.where(a > 0, a, b)"), ("isfinite", "np.isfinite(a / np.array([1.0, 0.0, 2.0]))"),
    ("interp", "np.interp(np.array([0.5, 1.5]), np.array([0.0, 1.0, 2.0]), np.array([0.0, 10.0, 30.0]))"),
    ("all", "np.all(a > -3)"), ("any", "np.any(a > 3)"), ("maximum", "np.maximum(a, b)"), ("minimum", "np.minimum(a, 0.0)"),
    ("cross", "np.cross(a, b)"), ("cross_2d", "np.cross(M, M)"), ("concat", "np.concatenate((a, b))"),
    ("concat_list", "np.concatenate([a, b])"), ("concat_ax1", "np.concatenate((M, L), axis=1)"),
    ("concat_dtype", "np.concatenate((a, i))"), ("sort", "np.sort(b)"), ("argsort", "np.argsort(b)"),
    ("flip", "np.flip(a)"), ("roll", "np.roll(a, 1)"), ("around", "np.around(a * 1.37, decimals=1)"),
    ("trace", "np.trace(M)"), ("diff", "np.diff(a)"), ("nonzero", "np.nonzero(np.array([0.0, 1.0, 0.0, 2.0]))"),
    ("polyval", "np.polyval([1.0, 2.0, 3.0], a)"),
    # --- linalg ---------------------------------------------------------------------------------
    ("norm_v", "np.linalg.norm(a)"), ("norm_m", "np.linalg.norm(M)"), ("norm_ax", "np.linalg.norm(A, axis=1)"),
    ("norm_q", "np.linalg.norm(np.array([1.0, 0.0, 0.0, 0.0]))"), ("inv", "np.linalg.inv(M)"),
    ("inv_sing", "np.linalg.inv(np.zeros((2, 2)))"), ("inv_small", "np.linalg.inv(np.eye(2) * 1e-8)"),
    ("det", "np.linalg.det(M)"), ("cholesky", "np.linalg.cholesky(M)"),
    ("cholesky_asym", "np.linalg.cholesky(A[0:3])"), ("cholesky_npd", "np.linalg.cholesky(-M)"),
    ("eig", "r = np.linalg.eig(M)\nr = (np.sort(r[0]), r[1].shape)"), ("eig_asym", "np.linalg.eig(A[0:3])"),
    ("qr", "r = np.linalg.qr(A)\nr = (abs(r[0]), abs(r[1]))"), ("qr_complete", "np.linalg.qr(A, mode='complete')[1].shape"),
    ("qr_r", "np.linalg.qr(A, mode='r')"),
    ("solve_tri", "spy.linalg.solve_triangular(L, a, lower=True)"),
    ("solve_tri_default", "spy.linalg.solve_triangular(L, a)"),
    ("solve_tri_upper", "spy.linalg.solve_triangular(L.T.copy(), a, lower=False)"),
    ("solve_tri_view", "spy.linalg.solve_triangular(L.T, a, lower=False)"),
    ("solve_tri_matrix", "spy.linalg.solve_triangular(L, M, lower=True)"),
    # the MEKF's update (adcs/mekf_update.py): a dot result is dense, so its reshape is a view and
    # its diagonal can be raised in place through a strided flat view; a row of a dense 2-D array
    # (also of a column-sliced view of one) is a dense right-hand side
    ("dot result diagonal through a reshape view",
     "r = np.dot(A.T, A)\nd = r.reshape((9,))[0:9:4]\nd += 1.0"),
    ("solve_tri row of a column-sliced view",
     "Z = np.zeros((3, 6))\nZ[:, 3:6] = M\nr = spy.linalg.solve_triangular(L, Z[:, 3:6][1, :], lower=True)"),
    ("in-place broadcast of a row vector and a column over a 2-D view",
     "r = np.zeros((3, 6))\nr[:, 0:3] = M\nv = r[0:2, 0:3]\nv *= a\nv *= b[0:2].reshape((2, 1))"),
    ("solve_tri_sing", "spy.linalg.solve_triangular(np.zeros((3, 3)), a)"),
    ("cho_solve", "spy.linalg.cho_solve(L, a)"),
]

DRIVER = """
import struct
import binascii

_SETUP = %r
_CASES = %r


def _ser(v):
    if isinstance(v, np.ndarray):
        c = np.array(v)  # dense copy, same dtype
        return "A%%s:%%d:%%s" %% (tuple(v.shape), v.dtype, binascii.hexlify(c.tobytes()).decode())
    if v is None:
        return "N"
    if isinstance(v, bool):
        return "B%%d" %% v
    if isinstance(v, int):
        return "I%%d" %% v
    if isinstance(v, float):
        return "F" + binascii.hexlify(struct.pack("<f", v)).decode()
    if isinstance(v, (tuple, list)):
        return "L[" + ",".join(_ser(x) for x in v) + "]"
    if isinstance(v, str):
        return "S" + v
    return "?" + type(v).__name__


for _k in range(len(_CASES)):
    _g = {}
    exec(_SETUP, _g)
    np = _g["np"]
    _code = _CASES[_k]
    try:
        if "r =" in _code:
            exec(_code, _g)
            _v = _g["r"]
        else:
            _v = eval(_code, _g)
        _out = _ser(_v)
    except Exception as _e:  # noqa: BLE001
        _out = "!" + type(_e).__name__
    print("%%d %%s" %% (_k, _out))
print("CORPUS-DONE")
"""


def script():
    """The driver script (CircuitPython-compatible): runs every case, prints its outcome."""
    return DRIVER % (SETUP, [c for _, c in CASES])
