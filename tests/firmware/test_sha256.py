"""adcs.sha256 (the board's SHA-256 / HMAC-SHA256 for telecommand authentication) against the
published vectors: FIPS 180-4 examples (NIST CSRC "SHA256.pdf" one- and two-block messages, the
896-bit message, the empty string) and RFC 4231 test cases 1-7 (case 5: truncated to 128 bits, as
the telecommand MAC is), on CPython and on the device interpreter (32-bit MicroPython 1.25,
REPR_C: 31-bit small ints, build/micropython/micropython), with both engines there (pure Python
and the interpreter's hashlib); plus every message length 0..130 (the padding boundaries 55/56/64)
against CPython's hashlib, and zero allocation per MAC on the device."""
import hashlib
import hmac
import json
import os
import random
import subprocess

import pytest

from adcs import sha256 as S
from tests.twin.devinterp import device_exe
from tests.twin.mpy import FIRMWARE_LIB

# (message, SHA-256 hex): FIPS 180-4 / NIST CSRC example values
SHA_VECTORS = [
    (b"", "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"),
    (b"abc", "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"),
    (b"abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq",
     "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1"),
    (b"abcdefghbcdefghicdefghijdefghijkefghijklfghijklmghijklmnhijklmnoijklmnopjklmnopqklmnopqrlmnopqrsmnopqrstnopqrstu",
     "cf5b16a778af8380036ce59e7b0492370b249b11e8f07a51afac45037afee9d1"),
]
# (key, data, HMAC-SHA256 hex, possibly truncated): RFC 4231 Sec. 4.2-4.8
HMAC_VECTORS = [
    (b"\x0b" * 20, b"Hi There", "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7"),
    (b"Jefe", b"what do ya want for nothing?", "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"),
    (b"\xaa" * 20, b"\xdd" * 50, "773ea91e36800e46854db8ebd09181a72959098b3ef8c122d9635514ced565fe"),
    (bytes(range(1, 26)), b"\xcd" * 50, "82558a389a443c0ea4cc819899f2083a85f0faa3e578f8077a2e3ff46729665b"),
    (b"\x0c" * 20, b"Test With Truncation", "a3b6167473100ee06e0c796c2955552b"),
    (b"\xaa" * 131, b"Test Using Larger Than Block-Size Key - Hash Key First",
     "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54"),
    (b"\xaa" * 131, b"This is a test using a larger than block-size key and a larger than block-size data. The key "
                    b"needs to be hashed before being used by the HMAC algorithm.",
     "9b09ffa71b942fcb27635fbcd5b0e944bfdc63644f0713938a7f51535c3a35e2"),
]


def _mac(key, data, engine):
    out = bytearray(32)
    S.HMAC(key, engine).digest_into(data, 0, len(data), out)
    return bytes(out).hex()


def test_fips_180_4_examples():
    for msg, want in SHA_VECTORS:
        assert S.digest(msg).hex() == want, msg[:10]


@pytest.mark.parametrize("engine", ["pure", "auto"])
def test_rfc_4231_cases(engine):
    for key, data, want in HMAC_VECTORS:
        assert _mac(key, data, engine)[:len(want)] == want, (key[:4], data[:10])


def test_every_length_across_the_padding_boundaries_matches_hashlib():
    rng = random.Random(4231)
    key = bytes(rng.randrange(256) for _ in range(32))
    for n in range(131):
        m = bytes(rng.randrange(256) for _ in range(n))
        assert S.digest(m) == hashlib.sha256(m).digest(), n
        assert _mac(key, m, "pure") == hmac.new(key, m, hashlib.sha256).hexdigest(), n
    # a window of a larger buffer (the telecommand MACs bytes 2 .. end of data of its frame)
    buf = bytes(rng.randrange(256) for _ in range(230))
    out = bytearray(32)
    S.HMAC(key, "pure").digest_into(buf, 2, 212, out)
    assert bytes(out) == hmac.new(key, buf[2:212], hashlib.sha256).digest()


def test_a_wrong_key_or_message_gives_another_mac():
    k = b"k" * 32
    a = _mac(k, b"SET_MODE 7", "pure")
    assert a != _mac(b"j" + k[1:], b"SET_MODE 7", "pure") and a != _mac(k, b"SET_MODE 6", "pure")


DEVICE_PROBE = r"""
import gc
from adcs import sha256 as S
V = %s
res = {"sha": [], "hmac": {}, "len": {}}
for m, want in V["sha"]:
    res["sha"].append(S.digest(bytes.fromhex(m)).hex() == want)
for eng in ("pure", "hashlib"):
    ok = []
    for k, d, want in V["hmac"]:
        out = bytearray(32)
        S.HMAC(bytes.fromhex(k), eng).digest_into(bytes.fromhex(d), 0, len(d) // 2, out)
        ok.append(bytes(out).hex()[:len(want)] == want)
    res["hmac"][eng] = ok
# every length 0..130: the pure engine against the interpreter's own hashlib
import hashlib
key = bytes(range(32))
hp = S.HMAC(key, "pure")
hh = S.HMAC(key, "hashlib")
bad = []
for n in range(131):
    m = bytes((7 * i + n) & 0xFF for i in range(n))
    a = bytearray(32)
    b = bytearray(32)
    hp.digest_into(m, 0, n, a)
    hh.digest_into(m, 0, n, b)
    if a != b or S.digest(m) != hashlib.sha256(m).digest():
        bad.append(n)
res["len"] = bad
def alloc(h, n):
    buf = bytearray(64)
    out = bytearray(32)
    gc.collect()
    gc.disable()
    f0 = gc.mem_free()
    for i in range(n):
        h.digest_into(buf, 0, 40, out)
    f1 = gc.mem_free()
    gc.enable()
    return f0 - f1
res["alloc_per_mac"] = alloc(hp, 20) - alloc(hp, 0)
res["engine_auto"] = S.HMAC(key).engine
import json
print("RESULT", json.dumps(res))
"""


def test_vectors_on_the_device_interpreter():
    """The same vectors on the 32-bit MicroPython (REPR_C, 31-bit small ints): both engines pass,
    all lengths agree with the interpreter's hashlib, and a MAC allocates nothing."""
    exe = device_exe()
    vec = {"sha": [(m.hex(), h) for m, h in SHA_VECTORS], "hmac": [(k.hex(), d.hex(), h) for k, d, h in HMAC_VECTORS]}
    code = DEVICE_PROBE % json.dumps(vec)
    r = subprocess.run([exe, "-X", "heapsize=256k", "-c", code], capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, MICROPYPATH=FIRMWARE_LIB))
    assert r.returncode == 0, r.stderr[-2000:]
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")][0]
    res = json.loads(line[7:])
    assert res["sha"] == [True] * len(SHA_VECTORS)
    assert res["hmac"]["pure"] == [True] * len(HMAC_VECTORS)
    assert res["hmac"]["hashlib"] == [True] * len(HMAC_VECTORS)
    assert res["len"] == []
    assert res["alloc_per_mac"] == 0
    assert res["engine_auto"] == "hashlib"


def test_circuitpythons_hashlib_spelling_is_used(monkeypatch):
    """CircuitPython's hashlib has only new(name, data=None) -> Hash(update, digest, digest_size);
    with such a module the HMAC runs on it and still meets RFC 4231."""
    calls = []

    class CPHash:
        def __init__(self, name):
            calls.append(name)
            self._h = hashlib.new(name)

        def update(self, b):
            self._h.update(bytes(b))

        def digest(self):
            return self._h.digest()

    class CPHashlib:
        @staticmethod
        def new(name, data=None):
            if name not in ("sha1", "sha256"):
                raise ValueError("Unsupported hash algorithm")
            return CPHash(name)

    monkeypatch.setattr(S, "_hashlib", CPHashlib)
    for key, data, want in HMAC_VECTORS:
        h = S.HMAC(key)
        assert h.engine == "hashlib"
        out = bytearray(32)
        assert bytes(h.digest_into(data, 0, len(data), out)).hex()[:len(want)] == want
    assert set(calls) == {"sha256"}
    monkeypatch.setattr(S, "_hashlib", None)
    assert S.HMAC(b"k" * 32).engine == "pure"
