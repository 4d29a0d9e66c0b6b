# SHA-256 (FIPS 180-4 Sec. 6.2) and HMAC-SHA256 (RFC 2104 / FIPS 198-1) for the telecommand
# authentication (adcs/telecommand.py).
#
#     mac = HMAC(key)                          # key: 32 bytes (any length works, RFC 2104)
#     mac.digest_into(buf, start, end, out)    # out[0:32] = HMAC-SHA256(key, buf[start:end])
#     digest(data) -> 32 bytes                 # plain SHA-256 (tests, key check values)
#
# Two engines.  ``hashlib`` when the firmware has it (the pycubed_adcs image turns CircuitPython's
# hashlib on, boards/pycubed/firmware/adcs_frozen.mk: ``hashlib.new("sha256")``; MicroPython's is
# ``hashlib.sha256()``); otherwise the allocation-free pure-Python SHA-256 of adcs/sha256_soft.py,
# imported only then (the pycubed_adcs image does not freeze it).  With it, HMAC keeps the
# compressed (K ^ ipad) and (K ^ opad) states from the key set-up, so a message of up to 55 bytes
# costs two compressions (RFC 2104 Sec. 4, "precomputed" variant).
#
# Verified against FIPS 180-4 / NIST CSRC examples and RFC 4231 on CPython and on the device
# interpreter (tests/firmware/test_sha256.py); cost in firmware/README.md (Telecommands).
#
# CircuitPython / MicroPython + struct only (no ulab).  Ground tools use CPython's hmac instead.
try:
    import hashlib as _hashlib
except ImportError:  # the stock PyCubed CircuitPython
    _hashlib = None


_SHARED = []


def _shared():
    # one pure engine for every key (its schedule and constants are ~1.1 KB)
    if not _SHARED:
        from adcs.sha256_soft import Sha256
        _SHARED.append(Sha256())
    return _SHARED[0]


def _engine_new():
    # -> (kind, factory): "new" (CircuitPython hashlib.new), "sha256" (MicroPython/CPython), or None
    h = _hashlib
    if h is None:
        return None
    f = getattr(h, "new", None)
    if f is not None:
        try:
            f("sha256")
            return lambda: f("sha256")
        except (ValueError, TypeError):
            pass
    f = getattr(h, "sha256", None)
    if f is not None:
        return f
    return None


class HMAC:
    # HMAC-SHA256 with a fixed key (RFC 2104): H((K0 ^ opad) || H((K0 ^ ipad) || m)).
    # ``engine``: "auto" (hashlib if present, else pure), "pure" or "hashlib"; ``self.engine``
    # names the one in use.  Nothing is allocated per MAC by the pure engine.
    def __init__(self, key, engine="auto"):
        factory = _engine_new() if engine != "pure" else None
        if engine == "hashlib" and factory is None:
            raise ValueError("sha256: no hashlib with sha256 on this firmware")
        k0 = bytearray(64)
        if len(key) > 64:
            k0[0:32] = digest(key, factory)
        else:
            k0[0:len(key)] = key
        self._hl = factory
        self.inner = bytearray(32)
        if factory is not None:
            self.engine = "hashlib"
            self._ipad = bytes(k0[j] ^ 0x36 for j in range(64))
            self._opad = bytes(k0[j] ^ 0x5C for j in range(64))
            return
        self.engine = "pure"
        s = self._sha = _shared()
        self._ih = [0] * 8
        self._il = [0] * 8
        self._oh = [0] * 8
        self._ol = [0] * 8
        for pad, th, tl in ((0x36, self._ih, self._il), (0x5C, self._oh, self._ol)):
            s.reset()
            for j in range(64):
                s.block[j] = k0[j] ^ pad
            s.compress()
            s.save(th, tl)
        for j in range(64):
            k0[j] = 0

    def digest_into(self, buf, start, end, out):
        # out[0:32] = HMAC-SHA256(key, buf[start:end])
        f = self._hl
        if f is not None:
            h = f()
            h.update(self._ipad)
            h.update(memoryview(buf)[start:end])
            inner = h.digest()
            h = f()
            h.update(self._opad)
            h.update(inner)
            d = h.digest()
            for j in range(32):
                out[j] = d[j]
            return out
        s = self._sha
        s.load(self._ih, self._il)
        s.run(buf, start, end, 64)
        s.out(self.inner)
        s.load(self._oh, self._ol)
        s.run(self.inner, 0, 32, 64)
        s.out(out)
        return out


def digest(data, factory=None):
    # SHA-256 of data -> 32 bytes (allocates; tests and key set-up)
    if factory is not None:
        h = factory()
        h.update(data)
        return h.digest()
    from adcs.sha256_soft import Sha256
    s = Sha256()
    s.run(data, 0, len(data), 0)
    out = bytearray(32)
    s.out(out)
    return bytes(out)
