"""Host side of the testbed protocol, without the firmware: the CRC against its
published check value, the frame codec, and that the Python constants agree
with the firmware's headers (one statement each side, checked here)."""
import os
import re
import struct

import pytest

from ground import hitl_protocol as P

FW = os.path.join(os.path.dirname(__file__), "..", "..", "boards", "testbed", "firmware")


def _defines(name):
    out = {}
    with open(os.path.join(FW, name)) as f:
        for m in re.finditer(r"^#define\s+(\w+)\s+(\(?[^/\n]*?\)?)\s*(?:/\*.*)?$", f.read(), re.M):
            out[m.group(1)] = m.group(2).strip()
    return out


def test_crc16_ccitt_false_check_value():
    # The CRC catalogue's check value of CRC-16/CCITT-FALSE ("123456789").
    assert P.crc16(b"123456789") == 0x29B1
    assert P.crc16(b"") == 0xFFFF


def test_python_constants_match_firmware_header():
    d = _defines("protocol.h")
    names = [n for n in d if re.match(r"(PROTO_|FRAME_|MSG_|ERR_|ST_|INTERBYTE|LINK_TIMEOUT|MAG_PERIOD|"
                                      r"N_|LUT_POINTS|PAYLOAD_)", n)]
    assert len(names) > 40
    for n in names:
        assert hasattr(P, n), f"{n} is in protocol.h but not in ground/hitl_protocol.py"
        assert getattr(P, n) == int(d[n], 0), f"{n}: protocol.h {d[n]} != hitl_protocol {getattr(P, n)}"


def test_device_constants_are_the_datasheet_values():
    d = _defines("devices.h")
    # LIS3MDL (ST DocID024204 Table 16) register map and its identity.
    assert int(d["LIS3MDL_WHO_AM_I"], 0) == 0x0F and int(d["LIS3MDL_WHO_AM_I_VALUE"], 0) == 0x3D
    for i, reg in enumerate(["CTRL_REG1", "CTRL_REG2", "CTRL_REG3", "CTRL_REG4", "CTRL_REG5"]):
        assert int(d["LIS3MDL_" + reg], 0) == 0x20 + i
    assert int(d["LIS3MDL_STATUS_REG"], 0) == 0x27
    assert [int(d["LIS3MDL_OUT_" + a], 0) for a in ("X_L", "X_H", "Y_L", "Y_H", "Z_L", "Z_H")] == list(
        range(0x28, 0x2E))
    assert int(d["LIS3MDL_LSB_PER_GAUSS"]) == 6842
    assert int(d["LIS3MDL_ADDR_SA1_LOW"], 0) == 0x1C and int(d["LIS3MDL_ADDR_SA1_HIGH"], 0) == 0x1E
    assert int(d["TCA9548A_ADDR"], 0) == 0x70
    # MCP4725 (Microchip DS22039): address 1100 A2 A1 A0; command bits.
    assert [int(d["MCP4725_ADDR_" + a], 0) for a in "XYZ"] == [0x60, 0x61, 0x62]
    assert int(d["MCP4725_CMD_WRITE_DAC"], 0) == 0b010 << 5
    assert int(d["MCP4725_CMD_WRITE_DAC_EEPROM"], 0) == 0b011 << 5


def test_frame_round_trip_and_resync():
    frames = [P.encode_frame(P.MSG_SET_LEDS, 7, P.pack_leds([1, 2, 3, 4, 5, 65535])),
              P.encode_frame(P.MSG_HEARTBEAT, 8),
              P.encode_frame(P.MSG_SET_COILS, 9, P.pack_coils([-2048, 0, 2047]))]
    bad = bytearray(frames[1])
    bad[-1] ^= 0x01                               # corrupt the CRC of the middle one
    stream = b"\x00\xA5\x13" + frames[0] + bytes(bad) + b"\xA5\x5A\xFF" + frames[2]
    dec = P.FrameDecoder()
    out = []
    for i in range(0, len(stream), 3):            # fed in pieces
        out += dec.feed(stream[i:i + 3])
    assert [(f.type, f.seq) for f in out] == [(P.MSG_SET_LEDS, 7), (P.MSG_SET_COILS, 9)]
    assert struct.unpack("<3h", out[1].payload) == (-2048, 0, 2047)
    assert dec.crc_errors == 1 and dec.length_errors == 1


def test_encoders_refuse_out_of_range_values():
    with pytest.raises(ValueError, match="level 65536"):
        P.pack_leds([0, 0, 65536, 0, 0, 0])
    with pytest.raises(ValueError, match="axis Y code 2048"):
        P.pack_coils([0, 2048, 0])
    with pytest.raises(ValueError, match="exceeds"):
        P.encode_frame(P.MSG_SET_LUT, 0, bytes(49))


def test_led_on_time_table_endpoints():
    lin = P.default_lut()
    assert P.led_on_time(0, lin) == 0 and P.led_on_time(65535, lin) == 256
    assert P.led_on_time(32768, lin) == 128
    g = P.gamma_lut(2.2)
    assert P.led_on_time(32768, g) < 64           # 0.5**2.2 = 0.22
