"""Telemetry dictionary: ids unique and stable, beacon round trip flight
packer -> ground decoder (the ground imports the file by path, as
ground/cmd_* would), mismatch detection."""
import importlib.util
import math
import os
import struct

import pytest

from adcs import telemetry as tlm

HERE = os.path.dirname(os.path.abspath(__file__))
TLM_PATH = os.path.join(HERE, "..", "..", "firmware", "lib", "adcs", "telemetry.py")


def ground_dictionary():
    spec = importlib.util.spec_from_file_location("ground_tlm", TLM_PATH)
    m = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(m)
    return m


def test_ids_and_names_unique_and_beacon_channels_exist():
    ids = [r[0] for r in tlm.CHANNELS]
    names = [r[1] for r in tlm.CHANNELS]
    assert len(set(ids)) == len(ids) and len(set(names)) == len(names)
    assert len({r[0] for r in tlm.EVENTS}) == len(tlm.EVENTS)
    for cid in tlm.BEACON:
        tlm.channel(cid)
    for r in tlm.CHANNELS:
        assert r[2] in "BHIbhf" and r[3] >= 1
    assert tlm.BEACON_SIZE == struct.calcsize(tlm.BEACON_FORMAT) <= 252    # RFM9x payload limit


def test_round_trip_every_channel():
    p = tlm.BeaconPacker()
    expect = {}
    k = 0
    for cid in tlm.BEACON:
        _, name, code, n, _, _ = tlm.channel(cid)
        i = p.index(name)
        vals = []
        for j in range(n):
            k += 1
            v = (k * 0.37 - 3.0) if code == "f" else (k * 7) % 200
            p.values[i + j] = v
            vals.append(v)
        expect[name] = vals
    buf = bytes(p.pack())
    g = ground_dictionary()
    d = g.decode_beacon(buf)
    assert d["seq"] == 1
    for name, vals in expect.items():
        got = d[name] if isinstance(d[name], tuple) else (d[name],)
        assert len(got) == len(vals)
        for a, b in zip(got, vals):
            assert a == pytest.approx(b, rel=1e-6, abs=1e-6), name   # float32 exact to 1e-7
    assert d["mode_name"] == tlm.mode_name(expect["mode"][0])


def test_integer_fields_clamp_instead_of_raising():
    p = tlm.BeaconPacker()
    p.values[p.index("faults")] = 10 ** 6
    p.values[p.index("mode")] = -4
    d = tlm.decode_beacon(p.pack())
    assert d["faults"] == 65535 and d["mode"] == 0


def test_decoder_rejects_mismatches():
    buf = bytearray(tlm.BeaconPacker().pack())
    with pytest.raises(ValueError, match="bytes"):
        tlm.decode_beacon(buf[:-1])
    bad = bytearray(buf)
    bad[0] = ord("X")
    with pytest.raises(ValueError, match="sync"):
        tlm.decode_beacon(bad)
    bad = bytearray(buf)
    bad[2] = tlm.DICT_VERSION + 1
    with pytest.raises(ValueError, match="version"):
        tlm.decode_beacon(bad)
    bad = bytearray(buf)
    bad[3] ^= 0xFF
    with pytest.raises(ValueError, match="hash"):
        tlm.decode_beacon(bad)


def test_hash_tracks_layout():
    h0 = tlm.dictionary_hash()
    old = tlm.CHANNELS
    try:
        tlm.CHANNELS = tuple((r[0], r[1], "d" if r[1] == "t_s" else r[2], r[3], r[4], r[5]) for r in old)
        assert tlm.dictionary_hash() != h0
    finally:
        tlm.CHANNELS = old
    assert tlm.dictionary_hash() == h0 == tlm.DICT_HASH


def test_json_dictionary_has_units_and_modes():
    d = tlm.dictionary_json()
    assert d["metadata"]["beaconSize"] == tlm.BEACON_SIZE
    units = {c["name"]: c["unit"] for c in d["channels"]}
    assert units["bias_est_rad_s"] == "rad/s" and units["mag_body_uT"] == "uT"
    assert [m["name"] for m in d["modes"]][1] == "DETUMBLE"
    assert not math.isnan(d["metadata"]["projectVersion"])
