"""The twin's ulab shim against the real ulab 6.5.3 on the device interpreter (boards/micropython/):
the same snippets (tests/twin/ulab_corpus.py) run on both, and must have the same outcome class.

* where the device raises, the shim raises the same exception type (the twin must fail where the
  board fails);
* where the device returns a value, the shim returns the same kind of value (array: same shape and
  dtype; int, bool, None, tuple) equal within float32 rounding, unless the case is in STRICTER: the
  shim raises on purpose there (the device would silently do the wrong thing), each with its reason.
"""
import binascii
import contextlib
import io
import struct
import subprocess

import numpy
import pytest

from tests.twin import ulab_corpus as uc
from tests.twin.devinterp import device_exe

# the shim raises where the device returns something misleading (boards/twin/README.md)
STRICTER = {
    "array_ragged": "a ragged list gives a zero-padded array on the device",
    "reshape_int": "reshape takes a tuple in the shim (the documented form)",
    "list_index": "a list index silently returns None on the device",
    "float_index": "a float index silently returns None on the device",
    "eq_self": "`a == a` is a plain True on the device (identity short-cut)",
    "eq": "`==` between arrays: use np.equal (ulab manual)",
    "eq_s": "`==` with arrays: use np.equal (ulab manual)",
    "req_s": "`==` with arrays: use np.equal (ulab manual)",
    "ne": "`!=` with arrays: use np.not_equal (ulab manual)",
    "bool": "bool(array) is len(a) != 0 on the device, not its contents",
    "bool_zero": "bool(array) is len(a) != 0 on the device, not its contents",
    "solve_tri_matrix": "solve_triangular with a matrix right-hand side returns garbage on the device",
}

RTOL, ATOL = 2e-6, 1e-6      # float32: a few ulp (libm, and Python float literals are 30-bit on the device)


def _device_lines():
    exe = device_exe()
    p = subprocess.run([exe, "-X", "heapsize=1M", "-c", uc.script()], capture_output=True, text=True, timeout=120)
    assert "CORPUS-DONE" in p.stdout, "the corpus did not run on the device interpreter:\n%s%s" % (p.stdout, p.stderr)
    return _parse(p.stdout)


def _shim_lines():
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(uc.script(), {})        # noqa: S102 - the corpus, on the shim (tests/twin/conftest activates it)
    return _parse(buf.getvalue())


def _parse(text):
    out = {}
    for line in text.splitlines():
        k, _, v = line.partition(" ")
        if k.isdigit():
            out[int(k)] = v
    return out


@pytest.fixture(scope="module")
def outcomes():
    return _device_lines(), _shim_lines()


def _value(s):
    """Serialised value -> comparable Python object (arrays as (shape, dtype, numpy values))."""
    if s.startswith("A"):
        shape, dtype, hx = s[1:].split(":")
        raw = binascii.unhexlify(hx)
        np_t = {"102": "<f4", "66": "u1", "98": "i1", "72": "<u2", "104": "<i2", "63": "u1"}[dtype]
        return ("A", shape, dtype, numpy.frombuffer(raw, dtype=np_t))
    if s.startswith("F"):
        return ("F", struct.unpack("<f", binascii.unhexlify(s[1:]))[0])
    if s.startswith("L["):
        return ("L", [_value(x) for x in _split(s[2:-1])])
    return (s[0], s[1:])


def _split(s):
    parts, depth, cur = [], 0, ""
    for ch in s:
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
            continue
        depth += ch in "[("
        depth -= ch in "])"
        cur += ch
    if cur:
        parts.append(cur)
    return parts


def _same(d, s):
    if d[0] != s[0]:
        return False
    if d[0] == "A":
        if d[1:3] != s[1:3]:
            return False
        if d[2] == "102":
            return numpy.allclose(d[3], s[3], rtol=RTOL, atol=ATOL, equal_nan=True)
        return numpy.array_equal(d[3], s[3])
    if d[0] == "F":
        return numpy.isclose(d[1], s[1], rtol=RTOL, atol=ATOL, equal_nan=True)
    if d[0] == "L":
        return len(d[1]) == len(s[1]) and all(_same(x, y) for x, y in zip(d[1], s[1]))
    return d == s


def test_corpus_ran_everywhere(outcomes):
    dev, shim = outcomes
    assert sorted(dev) == sorted(shim) == list(range(len(uc.CASES)))


@pytest.mark.parametrize("k", range(len(uc.CASES)), ids=[n for n, _ in uc.CASES])
def test_shim_outcome_matches_the_device(outcomes, k):
    dev, shim = outcomes
    name, code = uc.CASES[k]
    d, s = dev[k], shim[k]
    if d.startswith("!"):
        assert s == d, "%s (%s): the device raises %s, the shim gives %s" % (name, code, d[1:], s)
        return
    if s.startswith("!"):
        assert name in STRICTER, ("%s (%s): the device returns %s, the shim raises %s (add it to STRICTER only "
                                  "with a reason)" % (name, code, d[:60], s[1:]))
        return
    assert name not in STRICTER, "%s is listed in STRICTER but the shim no longer raises" % name
    assert _same(_value(d), _value(s)), "%s (%s): device %s, shim %s" % (name, code, d[:120], s[:120])


def test_the_named_device_failures():
    """Issue 11's two: `2 < array` and a 3-D array raise TypeError on ulab 6.5.3, and on the shim."""
    names = ("rlt", "rle", "rgt", "rge", "rfloordiv", "rand_i", "zeros_3d", "ones_3d", "full_3d", "eye_M")
    idx = [k for k, (n, _) in enumerate(uc.CASES) if n in names]
    assert len(idx) == len(names)
    dev, shim = _device_lines(), _shim_lines()
    for k in idx:
        assert dev[k] == "!TypeError" and shim[k] == "!TypeError", (uc.CASES[k], dev[k], shim[k])
