"""adcs.config.load() never raises, for any bytes in the file (issue 15): fuzzed with
hypothesis on CPython and with a seeded corpus under the real MicroPython 1.29.

Every load gives a Config whose every key holds a value the flight's validator accepts,
and a list of string reasons; a file that is not UTF-8 text gives the defaults and
says so."""
import json
import os

from hypothesis import HealthCheck, given, settings, strategies as st

from adcs import config
from tests.firmware import fuzzcorpus
from tests.twin.mpy import FIRMWARE_LIB, run_micropython

HYPOTHESIS_CASES = 1500          # per strategy below (3 strategies x 2 file kinds)


def _check_loaded(cfg):
    assert isinstance(cfg, config.Config)
    assert all(isinstance(e, str) for e in cfg.errors)
    for k in [r[0] for r in config.KEYS]:
        v = getattr(cfg, k)
        assert config.validate(k, v) == v, k
    assert cfg.settle_ms < cfg.cycle_ms and cfg.sun_off <= cfg.sun_on


def _load_bytes(tmp_path, body, ext):
    p = tmp_path / ("adcs_config." + ext)
    p.write_bytes(body)
    return config.load(str(p))


def test_non_utf8_bytes_give_defaults_and_a_reason(tmp_path):
    for ext in ("json", "txt"):
        cfg = _load_bytes(tmp_path, b"\xff\xfe\x00garbage", ext)
        _check_loaded(cfg)
        assert cfg.as_dict() == config.Config().as_dict()
        assert len(cfg.errors) == 1 and "not UTF-8" in cfg.errors[0]


def test_bom_huge_and_overflowing_files(tmp_path):
    cfg = _load_bytes(tmp_path, b"\xef\xbb\xbf{\"cycle_ms\": 500}", "json")
    assert cfg.cycle_ms == 500 and cfg.errors == []
    cfg = _load_bytes(tmp_path, b" " * (config.MAX_BYTES + 1), "json")
    assert "larger than" in cfg.errors[0] and cfg.as_dict() == config.Config().as_dict()
    cfg = _load_bytes(tmp_path, b"{\"detumble_exit_deg_s\": 1" + b"0" * 400 + b", \"cycle_ms\": 500}", "json")
    assert cfg.cycle_ms == 500 and any("detumble_exit_deg_s" in e for e in cfg.errors)
    cfg = _load_bytes(tmp_path, b"fine_hold_s = " + b"9" * 5000 + b"\n", "txt")
    assert cfg.fine_hold_s == config.spec("fine_hold_s")[0] and any("fine_hold_s" in e for e in cfg.errors)
    cfg = _load_bytes(tmp_path, b"[" * 100000, "json")
    _check_loaded(cfg)
    assert cfg.errors


_SETTINGS = settings(max_examples=HYPOTHESIS_CASES, deadline=None, derandomize=True,
                     suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
_json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=8)
_keys = st.sampled_from(sorted(r[0] for r in config.KEYS)) | st.text(max_size=12)


@_SETTINGS
@given(body=st.binary(max_size=600), ext=st.sampled_from(("json", "txt")))
def test_fuzz_random_bytes(tmp_path, body, ext):
    _check_loaded(_load_bytes(tmp_path, body, ext))


@_SETTINGS
@given(d=st.dictionaries(_keys, _json_values, max_size=10), flips=st.lists(
    st.tuples(st.integers(0, 10 ** 6), st.integers(0, 255)), max_size=4))
def test_fuzz_json_objects_of_spec_keys(tmp_path, d, flips):
    body = bytearray(json.dumps(d).encode())
    for i, b in flips:
        if body:
            body[i % len(body)] = b
    _check_loaded(_load_bytes(tmp_path, bytes(body), "json"))


@_SETTINGS
@given(lines=st.lists(st.tuples(_keys, st.text(max_size=20)), max_size=10))
def test_fuzz_key_value_text(tmp_path, lines):
    body = "".join("%s = %s\n" % kv for kv in lines).encode("utf-8", "surrogatepass")
    _check_loaded(_load_bytes(tmp_path, body, "txt"))


def test_seeded_corpus_on_cpython(tmp_path):
    corpus = fuzzcorpus.config_corpus()
    paths = fuzzcorpus.write(corpus, str(tmp_path))
    assert len(paths) == 400
    for p in paths:
        _check_loaded(config.load(p))


MPY_PROBE = """
import sys
from adcs import config
ok = 0
crashed = 0
for p in open(sys_argv_list).read().split("\\n"):
    if not p:
        continue
    try:
        cfg = config.load(p)
        for k in [r[0] for r in config.KEYS]:
            v = getattr(cfg, k)
            if config.validate(k, v) != v:
                raise AssertionError("key %s holds %r" % (k, v))
        if not (cfg.settle_ms < cfg.cycle_ms):
            raise AssertionError("cross-check")
        ok += 1
        print("OK", p.rsplit("/", 1)[1], len(cfg.errors))
    except Exception as e:
        crashed += 1
        print("CRASH", p, type(e).__name__, e)
print("TOTAL", ok, crashed)
"""


def test_seeded_corpus_under_micropython(tmp_path):
    """The same 400 files under the real MicroPython 1.29 unix port: zero crashes, and the
    non-UTF-8 case reported as such (the bug of issue 15)."""
    corpus = fuzzcorpus.config_corpus()
    paths = fuzzcorpus.write(corpus, str(tmp_path / "corpus"))
    listing = tmp_path / "list.txt"
    listing.write_text("\n".join(os.path.abspath(p) for p in paths) + "\n")
    code = "sys_argv_list = %r\n" % str(listing) + MPY_PROBE
    out = run_micropython(code, path=[FIRMWARE_LIB], heapsize="4m", timeout=300)
    lines = out.splitlines()
    assert lines[-1] == "TOTAL %d 0" % len(corpus), "\n".join(x for x in lines if x.startswith("CRASH"))[:3000]
    counts = {ln.split()[1]: int(ln.split()[2]) for ln in lines if ln.startswith("OK")}
    assert counts["nasty001.json"] == 1 and counts["nasty001.txt"] == 1      # b"\xff\xfe\x00garbage"
