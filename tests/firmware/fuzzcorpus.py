"""Seeded fuzz corpora for the flight-side loaders (config file, IGRF coefficient file).

The same corpus is loaded on CPython (the twin) and under the real MicroPython 1.29
unix port (tests/twin/mpy.py), so every case is a file of bytes.  ``config_corpus()``
and ``igrf_corpus()`` return ``[(name, bytes)]``; same seed, same corpus.
"""
import json
import os
import random

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
IGRF_FILE = os.path.join(REPO, "firmware", "lib", "adcs", "igrf14.txt")

NASTY_VALUES = [
    None, True, False, 0, -1, 1, 10 ** 40, -(10 ** 40), 10 ** 400, 1e308, -1e308, 1e-320, 0.5, "", " ", "nan",
    "inf", "-inf", "1e999", "9" * 400, "0x10", "true", "MAG_CAL", "simultaneous", "\u00e9\u4e2d", [], [1, 2],
    [1, 2, 3], [1e400, 0, 0], ["a", "b", "c"], [[1], [2], [3]], {}, {"a": 1}, "[1, 2, 3]", "1,2,3",
]
NASTY_BYTES = [
    b"", b"\xff\xfe\x00garbage", b"\x00", b"\xef\xbb\xbf", b"\xef\xbb\xbf{\"cycle_ms\": 500}", b"{", b"}", b"[",
    b"[" * 5000, b"{\"a\":" * 3000, b"\"" * 100, b"null", b"[]", b"42", b"\"str\"", b"{}", b"{\"cycle_ms\": }",
    b"\xc3\x28", b"\xe2\x82", b"\xf0\x9f\x98", b"\xed\xa0\x80", b"\xf4\x90\x80\x80", b"=", b"==\n=\n", b"#\n#=#",
    b"cycle_ms = \xff\n", b"\r\n\r\n", b"cycle_ms = 500\r\nsettle_ms = 50\r\n", b"\x1b[2J", b"a" * 20000,
    b"{\"cycle_ms\": 1e400}", b"{\"cycle_ms\": 1" + b"0" * 400 + b"}", b"{\"cycle_ms\": NaN}",
    b"{\"cycle_ms\": Infinity}", b"{\"pointing_axis\": [1e400, 0, 0]}", b"{\"settle_ms\": 5000, \"cycle_ms\": 50}",
    b"{\"sun_off\": 9, \"sun_on\": 0}", b"{\"cycle_ms\": 500, \"cycle_ms\": \"x\"}", b"{\"\\ud800\": 1}",
]


def _valid_config(rng, keys):
    d = {}
    for k in rng.sample(keys, rng.randint(1, min(12, len(keys)))):
        d[k] = rng.choice(NASTY_VALUES) if rng.random() < 0.5 else rng.choice([0, 1, 50, 500, 1.5, "x", [0, 0, 1]])
    return d


def _mutate(rng, b):
    b = bytearray(b)
    for _ in range(rng.randint(1, 8)):
        op = rng.random()
        if not b or op < 0.3:
            b.insert(rng.randint(0, len(b)), rng.randrange(256))
        elif op < 0.6:
            b[rng.randrange(len(b))] = rng.randrange(256)
        elif op < 0.8:
            del b[rng.randrange(len(b))]
        else:
            i = rng.randrange(len(b))
            b = b[:i]
    return bytes(b)


def config_corpus(n=400, seed=15):
    """``n`` config files: the nasty cases above, then seeded JSON / key = value files of
    KEYS with nasty values, byte-mutated copies of them and random bytes."""
    from adcs.config_spec import KEYS

    keys = sorted(r[0] for r in KEYS) + ["no_such_key", "errors", "source", "__class__", ""]
    rng = random.Random(seed)
    out = [("nasty%03d.%s" % (i, ext), b) for i, b in enumerate(NASTY_BYTES) for ext in ("json", "txt")]
    while len(out) < n:
        i = len(out)
        d = _valid_config(rng, keys)
        r = rng.random()
        if r < 0.3:
            body = json.dumps(d).encode()
            ext = "json"
        elif r < 0.55:
            body = "".join("%s = %s\n" % (k, v) for k, v in d.items()).encode("utf-8", "surrogatepass")
            ext = "txt"
        elif r < 0.85:
            body = _mutate(rng, json.dumps(d).encode())
            ext = rng.choice(("json", "txt"))
        else:
            body = bytes(rng.randrange(256) for _ in range(rng.randint(0, 300)))
            ext = rng.choice(("json", "txt"))
        out.append(("case%03d.%s" % (i, ext), body))
    return out[:n]


def igrf_corpus(n=300, seed=16):
    """``n`` IGRF coefficient files: the real igrf14.txt truncated, byte-mutated, with rows
    or header lines changed, non-UTF-8 and random bytes."""
    real = open(IGRF_FILE, "rb").read()
    lines = real.split(b"\n")
    rng = random.Random(seed)
    fixed = [b"", b"\xff\xfe\x00garbage", b"IGRF 14 13 3\n", b"EPOCHS\n", b"EPOCHS 2020.0\n1 0 1 2\n",
             b"IGRF 14 x 3\nEPOCHS 2020.0 2025.0\n", b"EPOCHS 2020.5 2025.0\n1 0 0 0 0 0\n",
             b"EPOCHS 2025.0 2020.0\n", b"EPOCHS nan inf\n", b"IGRF 14 1 2\nEPOCHS 2020.0 2025.0\n1 0 nan 0 0 0\n",
             b"IGRF 14 1 2\nEPOCHS 2020.0 2025.0\n1 0 1e400 0 0 0\n1 1 0 0 0 0\n",
             b"IGRF 14 1 2\nEPOCHS 2020.0 2025.0\n99 0 0 0 0 0\n", b"IGRF 14 1 2\nEPOCHS 2020.0 2025.0\n1 5 0 0 0 0\n",
             b"IGRF 14 1 2\nEPOCHS 2020.0 2025.0\n-1 0 0 0 0 0\n", real.replace(b"EPOCHS", b"EPOCH"),
             real[: len(real) // 2], real + b"\xff", b"a" * 50000, real.replace(b"\n", b"\r\n"), b"\n" * 1000]
    out = [("nasty%03d.txt" % i, b) for i, b in enumerate(fixed)]
    while len(out) < n:
        i = len(out)
        r = rng.random()
        if r < 0.4:
            body = _mutate(rng, real)
        elif r < 0.6:
            ls = list(lines)
            j = rng.randrange(len(ls))
            parts = ls[j].split()
            if parts:
                parts[rng.randrange(len(parts))] = rng.choice([b"x", b"nan", b"1e400", b"-0", b"", b"99", b"\xff"])
            ls[j] = b" ".join(parts)
            body = b"\n".join(ls)
        elif r < 0.8:
            ls = list(lines)
            del ls[rng.randrange(len(ls))]
            body = b"\n".join(ls)
        else:
            body = bytes(rng.randrange(256) for _ in range(rng.randint(0, 400)))
        out.append(("case%03d.txt" % i, body))
    return out[:n]


def write(corpus, folder):
    """Write the corpus as files in ``folder``; returns the list of paths (corpus order)."""
    os.makedirs(folder, exist_ok=True)
    paths = []
    for name, body in corpus:
        p = os.path.join(folder, name)
        with open(p, "wb") as f:
            f.write(body)
        paths.append(p)
    return paths
