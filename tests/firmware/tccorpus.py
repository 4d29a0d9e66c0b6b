"""A seeded corpus of telecommand byte streams (issue 15 item 5): authentic frames of every
opcode (valid and invalid arguments) and the attacks and accidents the receiver must reject and
count: forged MACs, wrong keys and SPIs, bit flips, replays, reordering, truncation at every kind of
place, oversized and wrong-version headers, garbage around frames, random bytes.  Same seed, same
corpus; ``corpus()`` -> [(name, bytes)].  The key is the corpus's own (KEY, SPI), never a flight key."""
import hashlib
import hmac
import random
import struct

from adcs import telecommand as T

KEY = bytes(range(0x40, 0x60))
SPI = 3
OTHER_KEY = bytes(range(0x41, 0x61))


def key_file_text():
    return "# corpus key\n%d %s\n" % (SPI, KEY.hex())


def mac(key=KEY):
    return lambda body: hmac.new(key, body, hashlib.sha256).digest()


def command(rng):
    """A random (opcode, data): mostly well-formed, sometimes with a bad argument."""
    op = rng.choice([T.SET_MODE, T.SET_CONFIG, T.UPLOAD_ORBIT, T.UPLOAD_CAL, T.CLEAR_CAL, T.REQUEST_TLM])
    if op == T.SET_MODE:
        return op, bytes([rng.choice([1, 2, 3, 4, 5, 6, 7, 7, 0, 8, 255])])
    if op == T.SET_CONFIG:
        k, typ, val = rng.choice([(b"beacon_every", 0, struct.pack("<i", rng.choice([5, 20, -1, 10 ** 7]))),
                                  (b"sun_on", 1, struct.pack("<f", rng.choice([0.9, 0.5, 99.0]))),
                                  (b"use_albedo", 2, bytes([rng.choice([0, 1])])),
                                  (b"detumble_law", 3, b"\x05bdot" if rng.random() < 0.7 else b"\x04xxxx"),
                                  (b"no_such_key", 0, struct.pack("<i", 1)),
                                  (b"pointing_axis", 4, struct.pack("<3f", 0.0, 0.0, 1.0))])
        return op, bytes([0, len(k)]) + k + bytes([typ]) + val
    if op == T.UPLOAD_ORBIT:
        r = rng.choice([6778.0, 100.0, float("nan")])
        return op, struct.pack("<3f3fq", r, 0.0, 0.0, 0.0, 7.67, 0.0, 820497600 * 10 ** 9)
    if op == T.UPLOAD_CAL:
        which = rng.choice([1, 2, 3, 0])
        d = bytes([which])
        if which & 1:
            d += struct.pack("<9f", 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 2.0, 3.0)
        if which & 2:
            d += struct.pack("<18f", *([1.0] * 6 + [0.1] * 12))
        return op, d
    if op == T.CLEAR_CAL:
        return op, bytes([rng.choice([1, 2, 3, 0, 9])])
    return op, b""


def frame(rng, seq, key=KEY, spi=SPI):
    op, data = command(rng)
    return T.encode(op, data, spi, seq, mac(key))


def _flip(rng, b):
    b = bytearray(b)
    i = rng.randrange(len(b))
    b[i] ^= 1 << rng.randrange(8)
    return bytes(b)


def _reseal(b):
    # recompute the CRC of a tampered frame (a forger can; only the MAC stops it)
    b = bytearray(b)
    b[-2:] = struct.pack("<H", T.crc16(b, 2, len(b) - 2))
    return bytes(b)


def corpus(n=400, seed=15):
    rng = random.Random(seed)
    out = []
    while len(out) < n:
        i = len(out)
        kind = rng.choice(["valid", "sequence", "forged", "wrongkey", "spi", "flip", "replay", "reorder",
                           "truncated", "truncated_end", "oversize", "version", "garbage", "random", "mixed"])
        f1 = frame(rng, 5)
        f2 = frame(rng, 6)
        if kind == "valid":
            data = f1
        elif kind == "sequence":
            data = b"".join(frame(rng, s) for s in (1, 2, 3, 10))
        elif kind == "forged":                 # payload changed, CRC recomputed, MAC kept
            b = bytearray(f1)
            b[T.HEADER - 1 if rng.random() < 0.3 else rng.randrange(2, len(b) - T.MAC_LEN - 2)] ^= 0x5A
            data = _reseal(b) + f2
        elif kind == "wrongkey":
            data = frame(rng, 5, OTHER_KEY) + f2
        elif kind == "spi":
            data = frame(rng, 5, KEY, SPI + 1) + f2
        elif kind == "flip":
            data = _flip(rng, f1) + f2
        elif kind == "replay":
            data = f1 + f1 + f2 + f1
        elif kind == "reorder":
            data = f2 + f1
        elif kind == "truncated":
            data = f1[:rng.randrange(1, len(f1))] + f2
        elif kind == "truncated_end":
            data = f1 + f2[:rng.randrange(1, len(f2))]
        elif kind == "oversize":
            b = bytearray(f1)
            b[4:6] = struct.pack("<H", rng.choice([T.MAX_DATA + 1, 0xFFFF, 1000]))
            data = bytes(b) + bytes(rng.randrange(256) for _ in range(rng.randrange(300))) + f2
        elif kind == "version":
            b = bytearray(f1)
            b[2] = rng.choice([0, 2, 255])
            data = _reseal(b) + f2
        elif kind == "garbage":
            g = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80)))
            data = g + f1 + g + b"\xeb" + f2 + b"\xeb\x90"
        elif kind == "random":
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 600)))
        else:
            parts = [f1, f2, _flip(rng, f1), f1[:9], frame(rng, 7), frame(rng, 7)]
            rng.shuffle(parts)
            data = b"".join(parts)
        out.append(("%03d_%s" % (i, kind), data))
    return out
