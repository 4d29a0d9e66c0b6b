"""adcs.config: defaults, validation errors naming the key, malformed files
never crash, atomic save never corrupts the stored file."""
import json
import os

import pytest

from adcs import config


def test_defaults_are_valid_and_typed():
    cfg = config.Config()
    assert cfg.errors == []
    for k, (default, typ, lo, hi) in [(r[0], config.spec(r[0])) for r in config.KEYS]:
        assert config.validate(k, default) == default, k
        assert isinstance(getattr(cfg, k), typ), k
    assert cfg.settle_ms < cfg.cycle_ms


@pytest.mark.parametrize("key,value,words", [
    ("cycle_ms", "fast", ["cycle_ms", "int"]),
    ("cycle_ms", 10, ["cycle_ms", "minimum"]),
    ("cycle_ms", 1.5, ["cycle_ms", "integer"]),
    ("detumble_exit_deg_s", 1e9, ["detumble_exit_deg_s", "maximum"]),
    ("detumble_exit_deg_s", float("nan"), ["detumble_exit_deg_s", "finite"]),
    ("use_albedo", "maybe", ["use_albedo", "true/false"]),
    ("start_mode", "PANIC", ["start_mode", "DETUMBLE"]),
    ("inertia_kg_m2", [1.0, 2.0], ["inertia_kg_m2", "3 numbers"]),
    ("inertia_kg_m2", [1.0, -2.0, 1.0], ["inertia_kg_m2", "outside"]),
    ("no_such_key", 1, ["no_such_key", "unknown"]),
    ("cycle_ms", True, ["cycle_ms", "number"]),
])
def test_validate_names_the_key(key, value, words):
    with pytest.raises(config.ConfigError) as e:
        config.validate(key, value)
    for w in words:
        assert w in str(e.value)


def test_string_forms_are_converted():
    assert config.validate("cycle_ms", " 200 ") == 200
    assert config.validate("cycle_ms", "200.0") == 200
    assert config.validate("sun_on", "0.9") == pytest.approx(0.9)
    assert config.validate("use_albedo", "Yes") is True
    assert config.validate("inertia_kg_m2", "[1e-3, 2e-3, 3e-3]") == [1e-3, 2e-3, 3e-3]


def test_load_missing_file_gives_defaults(tmp_path):
    cfg = config.load(str(tmp_path / "absent.json"))
    assert cfg.errors == [] and cfg.source is None
    assert cfg.cycle_ms == config.spec("cycle_ms")[0]


def test_load_text_file_with_bad_lines(tmp_path):
    p = tmp_path / "adcs_config.txt"
    p.write_text("# comment\ncycle_ms = 500   # 2 Hz\nsettle_ms = 'oops'\nthis is not a pair\n"
                 "detumble_exit_deg_s = 10\n")
    cfg = config.load(str(p))
    assert cfg.source == str(p)
    assert cfg.cycle_ms == 500 and cfg.detumble_exit_deg_s == 10.0
    assert cfg.settle_ms == config.spec("settle_ms")[0]       # bad value -> default
    text = " | ".join(cfg.errors)
    assert "settle_ms" in text and "line 4" in text


def test_load_malformed_json_keeps_defaults(tmp_path):
    p = tmp_path / "adcs_config.json"
    p.write_text('{"cycle_ms": 500,, }')
    cfg = config.load(str(p))
    assert cfg.cycle_ms == config.spec("cycle_ms")[0]
    assert any("malformed JSON" in e for e in cfg.errors)
    p.write_text("[1, 2]")
    assert any("object" in e for e in config.load(str(p)).errors)


def test_cross_checks_repair(tmp_path):
    cfg = config.Config({"cycle_ms": 200, "settle_ms": 300})
    config.cross_check(cfg)
    assert cfg.settle_ms < cfg.cycle_ms and any("settle_ms" in e for e in cfg.errors)
    cfg = config.Config({"sun_on": 0.5, "sun_off": 0.6})
    config.cross_check(cfg)
    assert cfg.sun_off <= cfg.sun_on


def test_save_is_atomic_and_validated(tmp_path):
    p = str(tmp_path / "adcs_config.json")
    config.save({"cycle_ms": 200, "use_albedo": True}, p)
    assert json.load(open(p)) == {"cycle_ms": 200, "use_albedo": True}
    before = open(p).read()
    with pytest.raises(config.ConfigError, match="cycle_ms"):
        config.save({"cycle_ms": -5}, p)
    assert open(p).read() == before                     # nothing written on a bad value
    assert not os.path.exists(p + ".tmp")
    config.save({"cycle_ms": 400}, p)
    assert config.load(p).cycle_ms == 400


def test_save_fallback_rename_and_bak_recovery(tmp_path, monkeypatch):
    """On a filesystem where rename cannot replace (FAT), save goes through a
    .bak; if a reset leaves only the .bak, load still finds the config."""
    p = str(tmp_path / "adcs_config.json")
    config.save({"cycle_ms": 300}, p)
    real = os.rename

    def fat_rename(a, b):
        if os.path.exists(b):
            raise OSError(17, "exists")
        real(a, b)
    monkeypatch.setattr(config.os, "rename", fat_rename)
    config.save({"cycle_ms": 600}, p)
    assert config.load(p).cycle_ms == 600 and not os.path.exists(p + ".bak")
    monkeypatch.setattr(config.os, "rename", real)
    os.rename(p, p + ".bak")                             # power lost between the two renames
    cfg = config.load(p)
    assert cfg.cycle_ms == 600 and cfg.source == p + ".bak"


def test_shipped_drive_config_is_valid():
    here = os.path.dirname(os.path.abspath(__file__))
    path = os.path.join(here, "..", "..", "firmware", "adcs_config.json")
    cfg = config.load(path)
    assert cfg.source is not None and cfg.errors == []


def test_calibrating_filter_choice():
    assert config.Config({}).diodecal_filter == "diode-cal"
    assert config.Config({"diodecal_filter": "simultaneous"}).diodecal_filter == "simultaneous"
    c = config.Config({"diodecal_filter": "kalman"})
    assert c.diodecal_filter == "diode-cal"                     # bad value keeps the default
    assert any("diodecal_filter" in e for e in c.errors)        # and the error names the key
