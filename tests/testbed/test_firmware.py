"""The compiled testbed firmware (build/testbed/testbed.elf) running in simavr,
talked to over its UART pseudo-terminal by the host client, with the
TCA9548A, six LIS3MDL and three MCP4725 modelled on its TWI bus.

What the firmware drives is read by the harness from the simulated chip: PWM
on-time per LED pin from the timer registers, DAC codes from the I2C traffic,
the coil-enable pin; times are simulated CPU cycles (16 MHz)."""
import struct
import time

import pytest

from ground import hitl_protocol as P
from ground.hitl_link import FirmwareError, ProtocolVersionError, TestbedLink
from ground.hitl_sim import TestbedSim, sim_seconds

LSB = 6842 / 100.0     # LIS3MDL counts per microtesla at +-4 gauss
REPLY_S = 20.0         # wall-clock patience: the simulation slows down on a loaded machine


def on_times(sim, want, since, timeout=REPLY_S):
    ev = sim.wait_for("LED", lambda e: [n for n, _ in e["n"]] == want, timeout=timeout, since=since)
    return ev


def test_boot_state_everything_off_and_pwm_configured(sim):
    # Boot ends with the last DAC's EEPROM programmed (25 ms each).
    sim.wait_for("DAC", lambda e: e["axis"] == "Z" and e["ee_code"] == 2048)
    st = sim.status()                              # prints every output
    assert sim.leds() == [(0, 256)] * 6
    assert sim.latest("EN")["coil_enable"] == 0
    dacs = {e["axis"]: e for e in sim.of_kind("DAC")}
    for a in "XYZ":
        # The factory-fresh DACs (EEPROM 0 = full negative current) are
        # re-programmed to midscale, their power-on value from now on.
        assert dacs[a]["code"] == 2048 and dacs[a]["ee_code"] == 2048 and dacs[a]["pd"] == 0
    pwm = {e["pin"]: e for e in sim.of_kind("PWM")}
    assert sorted(pwm) == sorted(P.LED_PINS)
    for pin, e in pwm.items():
        # Fast PWM, TOP 0xFF, clk/8: 2048 cycles = 7812.5 Hz on all three timers.
        assert e["period"] == 2048, pin
        assert e["mode"] == ("wgm5" if pin in ("D9", "D10") else "wgm3"), pin
    assert st["conflicts"] == 0


def test_handshake_reports_versions_and_devices(sim):
    lk = TestbedLink(sim.pty, reply_timeout=REPLY_S)
    try:
        info = lk.hello(link_timeout_ms=700)
        assert (info.proto_major, info.proto_minor) == (P.PROTO_MAJOR, P.PROTO_MINOR)
        assert info.fw_version == (1, 0, 0)
        assert info.mag_present == 0x3F and info.mag_alt_addr == 0 and info.dac_present == 0x07
        assert info.link_timeout_ms == 700
        assert info.mag_lsb_per_gauss == 6842 and info.mag_odr_hz == 80
        assert info.reset_cause & 0x01                  # MCUSR PORF: a power-on reset, not the watchdog
        assert info.state & P.ST_SESSION
    finally:
        lk.close()


def test_wrong_protocol_version_is_refused(sim):
    lk = TestbedLink(sim.pty, reply_timeout=REPLY_S)
    try:
        with pytest.raises(ProtocolVersionError, match="protocol 1.x, this host 2.0"):
            lk.hello(major=2)
        with pytest.raises(FirmwareError, match="NO_SESSION"):
            lk.set_leds([100] * 6)                # no session after a refused HELLO
        assert lk.hello().proto_major == 1          # the right version still works
    finally:
        lk.close()


def test_led_levels_give_the_default_table_duty(sim, link):
    table = P.default_lut()
    for levels in ([65535, 32768, 1000, 0, 100, 65000], [0, 65535, 12345, 54321, 257, 1]):
        m = sim.mark()
        link.set_leds(levels)
        want = [P.led_on_time(v, table) for v in levels]
        ev = on_times(sim, want, m)
        assert all(d == 256 for _, d in ev["n"])
    # Level 0 disconnects the compare output and holds the pin low: no
    # one-count spike (fast PWM with OCR = 0 would leave 1/256 on).
    assert want[0] == 0 and ev["n"][0] == (0, 256)


def test_uploaded_gamma_tables_per_led(sim, link):
    gammas = [2.2, 1.0, 1.8, 2.6, 0.5, 3.0]
    tables = [P.gamma_lut(g) for g in gammas]
    for k, t in enumerate(tables):
        link.set_lut(k, t)
    assert [link.get_lut(k) for k in range(6)] == tables
    for levels in ([32768] * 6, [8192, 16384, 24576, 40000, 50000, 60000]):
        m = sim.mark()
        link.set_leds(levels)
        on_times(sim, [P.led_on_time(v, tables[k]) for k, v in enumerate(levels)], m)
    # A table that decreases is refused, naming the breakpoint, and not applied.
    bad = list(tables[0])
    bad[5] = bad[4] - 1
    with pytest.raises(FirmwareError, match=r"BAD_VALUE \(detail 6\)"):
        link.set_lut(0, bad)
    assert link.get_lut(0) == tables[0]
    for k in range(6):
        link.set_lut(k, P.default_lut())


def test_coil_codes_reach_the_dacs_and_enable(sim, link):
    m = sim.mark()
    link.set_coils([100, -2048, 2047])
    want = {"X": 2148, "Y": 0, "Z": 4095}
    for a, code in want.items():
        sim.wait_for("DAC", lambda e, a=a, code=code: e["axis"] == a and e["code"] == code, since=m)
    sim.wait_for("EN", lambda e: e["coil_enable"] == 1, since=m)
    assert link.heartbeat().state & P.ST_COILS_ON
    # Out of range (sent raw: the client refuses it itself) -> BAD_VALUE, naming the axis.
    seq = link.send(P.MSG_SET_COILS, struct.pack("<3h", 0, 0, 2048))
    with pytest.raises(FirmwareError, match=r"BAD_VALUE \(detail 2\)"):
        link.wait_reply(seq, "SET_COILS")
    assert sim.dac_codes() == want
    m = sim.mark()
    link.stop()
    sim.wait_for("EN", lambda e: e["coil_enable"] == 0, since=m)
    for a in "XYZ":
        sim.wait_for("DAC", lambda e, a=a: e["axis"] == a and e["code"] == 2048, since=m)


def test_each_magnetometer_reports_its_field_through_the_mux(sim, link):
    fields = [(12.5, -30.0, 45.0), (-50.0, 0.0, 10.0), (0.3, 0.7, -0.9),
              (250.0, -250.0, 100.0), (-12.0, 33.3, -44.4), (0.0, 0.0, 0.0)]
    for k, b in enumerate(fields):
        sim.set_field(k, b)
    sim.sleep_sim(0.03)   # > 2 samples at 80 Hz
    rep = link.read_mags()
    assert rep.valid == 0x3F and rep.fresh == 0x3F
    for k, b in enumerate(fields):
        assert rep.counts[k] == tuple(round(v * LSB) for v in b), k
        assert rep.field_uT(k, 6842) == pytest.approx(b, abs=0.5 / LSB)
    # Swap the fields: every sensor's report follows its own.
    for k, b in enumerate(fields):
        sim.set_field(k, fields[5 - k])
    sim.sleep_sim(0.03)
    rep = link.read_mags()
    for k in range(6):
        assert rep.counts[k] == tuple(round(v * LSB) for v in fields[5 - k]), k
    assert sim.status()["conflicts"] == 0


def test_mag_stream_period_in_firmware_time(sim, link):
    link.stream_mags(20)
    reps = [link.next_mag_report(timeout=5) for _ in range(15)]
    link.stream_mags(0)
    dts = [b.t_ms - a.t_ms for a, b in zip(reps, reps[1:])]
    assert all(19 <= d <= 21 for d in dts), dts
    assert [b.sweep - a.sweep for a, b in zip(reps, reps[1:])] == [1] * 14
    assert all(r.valid == 0x3F for r in reps)
    with pytest.raises(FirmwareError, match="BAD_VALUE"):
        link.stream_mags(5)                         # below the 20 ms minimum


def test_unplugged_magnetometer_is_flagged_and_reprobed(sim, link):
    sim.command("UNPLUG 2")
    rep = link.read_mags()
    assert rep.valid == 0x3F & ~0x04 and rep.counts[2] == (0, 0, 0)
    assert link.heartbeat().i2c_errors > 0
    sim.set_field(2, (5.0, 6.0, 7.0))
    sim.command("PLUG 2")           # a freshly powered sensor: power-down until configured
    deadline = time.monotonic() + 20
    while True:                     # the firmware re-probes missing sensors once a second
        rep = link.read_mags()
        if rep.valid == 0x3F and rep.fresh & 0x04:
            break
        assert time.monotonic() < deadline, "sensor 2 was not re-probed"
        sim.sleep_sim(0.1)
    assert rep.counts[2] == tuple(round(v * LSB) for v in (5.0, 6.0, 7.0))


def _errors_after(link, seq_or_none, timeout=REPLY_S):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if link.events:
            return link.events.popleft()
        time.sleep(0.01)
    raise AssertionError("no unsolicited error frame")


def test_malformed_frames_get_error_replies_and_the_firmware_carries_on(sim, link):
    link.stop_heartbeat()
    link.events.clear()
    before = link.heartbeat()

    # Bad CRC: the reply names the frame's type and sequence.
    seq = link.next_seq()
    fr = bytearray(P.encode_frame(P.MSG_SET_LEDS, seq, P.pack_leds([9] * 6)))
    fr[-2] ^= 0xFF
    link.send_raw(bytes(fr))
    with pytest.raises(FirmwareError, match="BAD_CRC"):
        link.wait_reply(seq, "bad CRC")

    # Unknown type.
    seq = link.send(0x42, b"")
    with pytest.raises(FirmwareError, match=r"BAD_TYPE \(detail 66\)"):
        link.wait_reply(seq, "bad type")

    # Payload length wrong for the type.
    seq = link.send(P.MSG_SET_LEDS, b"\x00" * 5)
    with pytest.raises(FirmwareError, match=r"BAD_PAYLOAD \(detail 5\)"):
        link.wait_reply(seq, "short SET_LEDS")

    # Oversized: LEN above the maximum; the header cannot be trusted (ref_type 0).
    link.send_raw(bytes((0xA5, 0x5A, 200, P.MSG_SET_LEDS, 0)) + bytes(30))
    err = _errors_after(link, None)
    assert (err.code, err.detail, err.ref_type) == (P.ERR_BAD_LENGTH, 200, 0)

    # Truncated: a frame that stops; reported after the inter-byte timeout.
    sim.sleep_sim(0.05)
    seq = link.next_seq()
    link.send_raw(P.encode_frame(P.MSG_SET_LEDS, seq, P.pack_leds([9] * 6))[:9])
    with pytest.raises(FirmwareError, match=r"TRUNCATED \(detail 9\)"):
        link.wait_reply(seq, "truncated")

    # ... and it still works, with every error counted.
    m = sim.mark()
    link.set_leds([65535] * 6)
    on_times(sim, [256] * 6, m)
    after = link.heartbeat()
    assert after.crc_errors - before.crc_errors == 1
    assert after.framing_errors - before.framing_errors == 3   # type, length, truncated
    assert after.state & P.ST_SESSION


def test_commands_before_hello_are_refused():
    with TestbedSim(build=False) as s:
        lk = TestbedLink(s.pty, reply_timeout=REPLY_S)
        try:
            for call in (lambda: lk.set_leds([1] * 6), lambda: lk.set_coils([1, 1, 1]), lk.heartbeat):
                with pytest.raises(FirmwareError, match="NO_SESSION"):
                    call()
            assert s.leds() == [(0, 256)] * 6
        finally:
            lk.close(stop=False)


def test_link_loss_turns_everything_off_after_the_timeout_in_simulated_time(sim):
    lk = TestbedLink(sim.pty, reply_timeout=REPLY_S)
    try:
        lk.hello(link_timeout_ms=1000)       # long enough for a stalled host to set things up
        m = sim.mark()
        lk.set_leds([40000] * 6)
        lk.set_coils([500, -500, 1000])
        sim.wait_for("EN", lambda e: e["coil_enable"] == 1, since=m)
        on = sim.wait_for("LED", lambda e: e["n"][0][0] > 0, since=m)
        # Silence.  The LEDs go dark, the coil amplifiers off and the DACs to midscale.
        off = sim.wait_for("LED", lambda e: all(n == 0 for n, _ in e["n"]), since=m, timeout=30)
        en = sim.wait_for("EN", lambda e: e["coil_enable"] == 0, since=m, timeout=30)
        dt = sim_seconds(off["t"] - off["rx"])
        # 1000 ms after the last byte, to the firmware's 1 ms clock and the
        # harness's 1 ms sampling.
        assert 0.999 <= dt <= 1.005, dt
        assert abs(sim_seconds(en["t"] - off["t"])) <= 0.002
        assert on["t"] < off["t"]
        for a in "XYZ":
            sim.wait_for("DAC", lambda e, a=a: e["axis"] == a and e["code"] == 2048, since=m)
        err = _errors_after(lk, None, timeout=10)
        assert err.code == P.ERR_LINK_LOST
        with pytest.raises(FirmwareError, match="NO_SESSION"):
            lk.set_leds([1] * 6)
        info = lk.hello()
        assert not info.state & P.ST_LINK_LOST      # a new session clears the latch
    finally:
        lk.close()


def test_heartbeat_keeps_the_link_and_reports_counters(sim):
    lk = TestbedLink(sim.pty, reply_timeout=REPLY_S)
    try:
        # Host stalls of 0.15 s have been seen on a loaded 2-core machine, so the
        # timeout is 0.5 s against heartbeats every 0.04 s (wall clock).
        lk.hello(link_timeout_ms=500)
        lk.start_heartbeat(0.04)
        m = sim.mark()
        lk.set_leds([65535] * 6)
        t_on = sim.wait_for("LED", lambda e: e["n"][0][0] == 256, since=m)["t"]
        t_end = t_on + 2 * 16_000_000               # two simulated seconds, 4 timeouts
        deadline = time.monotonic() + 60
        clock = []
        while True:
            now = sim.now_cycles()
            clock.append((time.monotonic(), now))
            if now >= t_end:
                break
            assert time.monotonic() < deadline
            time.sleep(0.1)
        leds = [e for e in sim.of_kind("LED", since=m) if e["t"] > t_on]
        sends = [t for t, _, _ in lk.tx_log]
        gaps = max(b - a for a, b in zip(sends, sends[1:]))
        rate = [(c1 - c0) / 16e6 / (w1 - w0) for (w0, c0), (w1, c1) in zip(clock, clock[1:])]
        assert all(e["n"][0][0] == 256 for e in leds), (
            f"LEDs changed under heartbeats: max host send gap {gaps:.3f} s, sim rate {rate}, "
            f"off at {[e['t'] - e['rx'] for e in leds if e['n'][0][0] == 0][:1]}")
        lk.stop_heartbeat()
        hb = lk.heartbeat()
        assert lk.last_heartbeat is not None and lk.last_heartbeat.state & P.ST_SESSION
        assert hb.state & P.ST_SESSION and hb.rx_frames >= 10
        assert hb.seq_gaps == 0 and hb.crc_errors == 0
        assert not [e for e in lk.events if not isinstance(e, P.ErrorReply) or e.code == P.ERR_LINK_LOST]
    finally:
        lk.close()


def test_missing_dac_and_alternate_mag_address(built):
    with TestbedSim(args=["--no-dac", "1", "--mag-addr", "3=0x1E", "--no-mag", "5"], build=False) as s:
        lk = TestbedLink(s.pty, reply_timeout=REPLY_S)
        try:
            info = lk.hello(link_timeout_ms=3000)
            assert info.dac_present == 0b101
            assert info.mag_present == 0x1F and info.mag_alt_addr == 0x08
            with pytest.raises(FirmwareError, match=r"DEVICE \(detail 33\)"):
                lk.set_coils([10, 10, 10])
            assert s.latest("EN")["coil_enable"] == 0
            s.set_field(3, (1.0, 2.0, 3.0))
            s.sleep_sim(0.03)
            rep = lk.read_mags()
            assert rep.valid == 0x1F and rep.counts[3] == tuple(round(v * LSB) for v in (1.0, 2.0, 3.0))
        finally:
            lk.close()


def test_led_tables_survive_a_power_cycle(built, tmp_path):
    ee = tmp_path / "eeprom.bin"
    table = P.gamma_lut(2.2)
    with TestbedSim(args=["--eeprom", ee], build=False) as s:
        lk = TestbedLink(s.pty, reply_timeout=REPLY_S)
        try:
            assert not lk.hello(link_timeout_ms=3000).state & P.ST_LUT_EEPROM
            lk.set_lut(4, table)
        finally:
            lk.close()
    with TestbedSim(args=["--eeprom", ee], build=False) as s:
        lk = TestbedLink(s.pty, reply_timeout=REPLY_S)
        try:
            assert lk.hello(link_timeout_ms=3000).state & P.ST_LUT_EEPROM
            assert lk.get_lut(4) == table and lk.get_lut(3) == P.default_lut()
            m = s.mark()
            lk.set_leds([30000] * 6)
            want = [P.led_on_time(30000, table if k == 4 else P.default_lut()) for k in range(6)]
            on_times(s, want, m)
        finally:
            lk.close()
