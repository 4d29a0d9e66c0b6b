/*
 * HITL light-box firmware for an Arduino Uno (ATmega328P, 16 MHz), plain C on
 * avr-libc (no Arduino core).  It
 *   - drives the six face LEDs by PWM through a per-LED linearisation table,
 *   - reads the six face LIS3MDL magnetometers through a TCA9548A,
 *   - sets the three Helmholtz axes through one MCP4725 DAC each,
 *   - speaks the framed protocol of protocol.h with the host,
 *   - turns LEDs and coils off when the link goes quiet.
 * Thesis chapter 4 (the testbed) and boards/testbed/README.md.
 */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/eeprom.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <util/crc16.h>
#include <string.h>

#include "devices.h"
#include "hal.h"
#include "protocol.h"

/* MCUSR at reset, saved before anything clears it (the watchdog stays armed
 * after a watchdog reset on the ATmega328P, so it is disabled at once). */
uint8_t reset_cause __attribute__((section(".noinit")));
void early_init(void) __attribute__((naked, used, section(".init3")));
void early_init(void)
{
    reset_cause = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

/* ------------------------------------------------------------------- CRC */
static uint16_t crc16_update(uint16_t crc, uint8_t b)
{
    return _crc_xmodem_update(crc, b);   /* poly 0x1021, MSB first */
}

/* ------------------------------------------------------------- transmit */
static uint8_t tx_seq;
static uint16_t tx_dropped;

/* Queue one frame.  Replies wait for room; optional frames (the periodic
 * magnetometer report) are dropped and counted when the buffer is short. */
static void send_frame(uint8_t type, const uint8_t *payload, uint8_t len, uint8_t optional)
{
    if (optional && uart_tx_free() < (uint16_t)len + FRAME_OVERHEAD) {
        tx_dropped++;
        return;
    }
    uint8_t seq = tx_seq++;
    uint16_t crc = 0xFFFF;
    crc = crc16_update(crc, len);
    crc = crc16_update(crc, type);
    crc = crc16_update(crc, seq);
    uart_putc(FRAME_SYNC0);
    uart_putc(FRAME_SYNC1);
    uart_putc(len);
    uart_putc(type);
    uart_putc(seq);
    for (uint8_t i = 0; i < len; i++) {
        crc = crc16_update(crc, payload[i]);
        uart_putc(payload[i]);
    }
    uart_putc((uint8_t)crc);
    uart_putc((uint8_t)(crc >> 8));
}

static void send_ack(uint8_t ref_type, uint8_t ref_seq)
{
    uint8_t p[2] = {ref_type, ref_seq};
    send_frame(MSG_ACK, p, 2, 0);
}

static uint16_t n_errors_sent;
static void send_error(uint8_t ref_type, uint8_t ref_seq, uint8_t code, uint8_t detail)
{
    uint8_t p[4] = {ref_type, ref_seq, code, detail};
    n_errors_sent++;
    send_frame(MSG_ERROR, p, 4, 0);
}

static void put16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static uint16_t get16(const uint8_t *p) { return (uint16_t)p[0] | ((uint16_t)p[1] << 8); }

/* ---------------------------------------------------------------- LEDs */
/* Per-LED table: duty (0..65535 = 0..100 % on-time) at the 17 levels
 * x_i = i * 65535 / 16, linear interpolation between them.  The host measures
 * each LED's light against duty and uploads the inverse (SET_LUT); the default
 * is the identity (on-time proportional to the commanded level). */
static uint16_t lut[N_LEDS][LUT_POINTS];
static uint16_t led_level[N_LEDS];
static uint8_t lut_from_eeprom;

#define EE_MAGIC 0x4C54   /* "TL" */
struct ee_image {
    uint16_t magic;
    uint16_t table[N_LEDS][LUT_POINTS];
    uint16_t crc;
};
static struct ee_image EEMEM ee;

static uint16_t lut_crc(const uint16_t table[N_LEDS][LUT_POINTS])
{
    const uint8_t *b = (const uint8_t *)table;
    uint16_t crc = 0xFFFF;
    for (uint16_t i = 0; i < sizeof(uint16_t) * N_LEDS * LUT_POINTS; i++)
        crc = crc16_update(crc, b[i]);
    return crc;
}

static void lut_default(uint8_t k)
{
    for (uint8_t i = 0; i < LUT_POINTS; i++)
        lut[k][i] = (uint16_t)(((uint32_t)i * 65535UL + 8) / 16);
}

static void lut_load(void)
{
    uint16_t magic = eeprom_read_word(&ee.magic);
    eeprom_read_block(lut, ee.table, sizeof(lut));
    uint16_t crc = eeprom_read_word(&ee.crc);
    lut_from_eeprom = (magic == EE_MAGIC && crc == lut_crc(lut));
    if (!lut_from_eeprom)
        for (uint8_t k = 0; k < N_LEDS; k++)
            lut_default(k);
}

static void lut_store(void)
{
    /* eeprom_update_* writes only changed bytes (3.4 ms each). */
    eeprom_update_block(lut, ee.table, sizeof(lut));
    eeprom_update_word(&ee.crc, lut_crc(lut));
    eeprom_update_word(&ee.magic, EE_MAGIC);
    lut_from_eeprom = 1;
}

/* Level (0..65535) -> PWM on-time n in 1/256 of a period (0..256). */
static uint16_t led_duty_n(uint8_t k, uint16_t level)
{
    uint32_t pos = (uint32_t)level * (LUT_POINTS - 1);
    uint8_t i = (uint8_t)(pos / 65535UL);
    uint32_t frac = pos % 65535UL;
    uint32_t d = lut[k][i];
    if (i < LUT_POINTS - 1)
        d += ((uint32_t)(lut[k][i + 1] - lut[k][i]) * frac) / 65535UL;
    return (uint16_t)((d * 256UL + 32767UL) / 65535UL);
}

static void leds_apply(void)
{
    for (uint8_t k = 0; k < N_LEDS; k++)
        pwm_set(k, led_duty_n(k, led_level[k]));
}

static void leds_off(void)
{
    memset(led_level, 0, sizeof(led_level));
    leds_apply();
}

/* ---------------------------------------------------------- I2C devices */
static uint16_t i2c_errors;
static uint8_t mux_select(uint8_t channels)
{
    uint8_t e = twi_write(TCA9548A_ADDR, &channels, 1);
    if (e)
        i2c_errors++;
    return e;
}

/* Magnetometers. */
static uint8_t mag_present, mag_alt;   /* bit k: sensor k answered; at 0x1E */
static uint32_t mag_next_probe_ms;

static uint8_t mag_addr(uint8_t k)
{
    return (mag_alt & (1 << k)) ? LIS3MDL_ADDR_SA1_HIGH : LIS3MDL_ADDR_SA1_LOW;
}

static uint8_t mag_configure(uint8_t addr)
{
    /* CTRL_REG1..5 in one auto-incremented write. */
    uint8_t w[6] = {LIS3MDL_CTRL_REG1 | LIS3MDL_AUTO_INCREMENT,
                    LIS3MDL_CTRL_REG1_VALUE, LIS3MDL_CTRL_REG2_VALUE,
                    LIS3MDL_CTRL_REG3_VALUE, LIS3MDL_CTRL_REG4_VALUE,
                    LIS3MDL_CTRL_REG5_VALUE};
    if (twi_write(addr, w, sizeof(w)))
        return 1;
    uint8_t r[5];
    if (twi_write_read(addr, LIS3MDL_CTRL_REG1 | LIS3MDL_AUTO_INCREMENT, r, 5))
        return 1;
    return memcmp(r, w + 1, 5) != 0;
}

/* Probe every face whose sensor is missing (all of them at start-up). */
static void mags_probe(uint8_t which)
{
    static const uint8_t addrs[2] = {LIS3MDL_ADDR_SA1_LOW, LIS3MDL_ADDR_SA1_HIGH};
    for (uint8_t k = 0; k < N_MAGS; k++) {
        if (!(which & (1 << k)))
            continue;
        wdt_reset();
        mag_present &= ~(1 << k);
        mag_alt &= ~(1 << k);
        if (mux_select(1 << k))
            continue;
        for (uint8_t a = 0; a < 2; a++) {
            uint8_t who = 0;
            if (twi_write_read(addrs[a], LIS3MDL_WHO_AM_I, &who, 1) == 0
                && who == LIS3MDL_WHO_AM_I_VALUE) {
                if (mag_configure(addrs[a]) == 0) {
                    mag_present |= 1 << k;
                    if (a)
                        mag_alt |= 1 << k;
                }
                break;
            }
        }
    }
    mux_select(TCA9548A_NONE);
}

/* One sweep of the six sensors: STATUS_REG and OUT_X_L..OUT_Z_H in one
 * auto-incremented read each.  Fills a MAG_REPORT payload. */
static uint16_t mag_sweeps;
static void mags_sweep(uint8_t *p)
{
    uint32_t t = millis();
    uint8_t valid = 0, fresh = 0;
    memset(p, 0, PAYLOAD_MAG_REPORT);
    for (uint8_t k = 0; k < N_MAGS; k++) {
        if (!(mag_present & (1 << k)))
            continue;
        uint8_t r[7];
        if (mux_select(1 << k)
            || twi_write_read(mag_addr(k), LIS3MDL_STATUS_REG | LIS3MDL_AUTO_INCREMENT, r, 7)) {
            i2c_errors++;
            mag_present &= ~(1 << k);      /* re-probed once a second */
            continue;
        }
        valid |= 1 << k;
        if (r[0] & LIS3MDL_ZYXDA)
            fresh |= 1 << k;
        memcpy(p + 8 + 6 * k, r + 1, 6);   /* X, Y, Z little-endian (BLE = 0) */
    }
    mux_select(TCA9548A_NONE);
    p[0] = (uint8_t)t; p[1] = (uint8_t)(t >> 8); p[2] = (uint8_t)(t >> 16); p[3] = (uint8_t)(t >> 24);
    put16(p + 4, mag_sweeps++);
    p[6] = valid;
    p[7] = fresh;
}

/* Coils: MCP4725 -> bipolar transconductance amplifier, midscale = 0 A. */
static const uint8_t dac_addr[N_AXES] = {MCP4725_ADDR_X, MCP4725_ADDR_Y, MCP4725_ADDR_Z};
static uint8_t dac_present;
static uint8_t coils_on;

static uint8_t dac_fast_write(uint8_t axis, uint16_t code)
{
    uint8_t w[2] = {MCP4725_CMD_FAST_WRITE | (MCP4725_PD_NORMAL << 4) | ((code >> 8) & 0x0F),
                    (uint8_t)code};
    uint8_t e = twi_write(dac_addr[axis], w, 2);
    if (e)
        i2c_errors++;
    return e;
}

static void coils_off(void)
{
    COIL_ENABLE_PORT &= ~_BV(COIL_ENABLE_BIT);   /* amplifiers off first */
    for (uint8_t a = 0; a < N_AXES; a++)
        if (dac_present & (1 << a))
            dac_fast_write(a, MCP4725_MIDSCALE);
    coils_on = 0;
}

/* Find the DACs and make midscale their power-on value (written to EEPROM
 * only when it is not already, to spare the EEPROM). */
static void dacs_probe(void)
{
    dac_present = 0;
    for (uint8_t a = 0; a < N_AXES; a++) {
        uint8_t r[5];
        wdt_reset();
        if (twi_read(dac_addr[a], r, 5))
            continue;
        dac_present |= 1 << a;
        uint16_t ee_code = ((uint16_t)(r[3] & 0x0F) << 8) | r[4];
        uint8_t ee_pd = (r[3] >> 5) & 0x03;
        if (ee_code != MCP4725_MIDSCALE || ee_pd != MCP4725_PD_NORMAL) {
            uint8_t w[3] = {MCP4725_CMD_WRITE_DAC_EEPROM | (MCP4725_PD_NORMAL << 1),
                            (uint8_t)(MCP4725_MIDSCALE >> 4),
                            (uint8_t)(MCP4725_MIDSCALE << 4)};
            if (twi_write(dac_addr[a], w, 3) == 0) {
                uint32_t t0 = millis();
                do {
                    if (twi_read(dac_addr[a], r, 1))
                        break;
                } while (!(r[0] & MCP4725_RDY) && millis() - t0 < MCP4725_EEPROM_WRITE_MAX_MS);
            }
        }
    }
    coils_off();
}

/* ------------------------------------------------------------- session */
static uint8_t session_open, link_lost_latched;
static uint16_t link_timeout_ms = LINK_TIMEOUT_DEFAULT_MS;
static uint32_t last_rx_ms;
static uint16_t mag_period_ms;           /* 0 = not streaming */
static uint32_t mag_next_ms;
static uint8_t last_host_seq, have_host_seq;
static uint16_t rx_frames, crc_errors, framing_errors, seq_gaps;

static void all_off(void)
{
    leds_off();
    coils_off();
    mag_period_ms = 0;
}

static uint8_t state_bits(void)
{
    return (session_open ? ST_SESSION : 0) | (coils_on ? ST_COILS_ON : 0)
         | (mag_period_ms ? ST_STREAMING : 0) | (link_lost_latched ? ST_LINK_LOST : 0)
         | (lut_from_eeprom ? ST_LUT_EEPROM : 0);
}

static void handle_hello(uint8_t seq, const uint8_t *p, uint8_t len)
{
    if (len != 4) {
        send_error(MSG_HELLO, seq, ERR_BAD_PAYLOAD, len);
        return;
    }
    all_off();
    if (p[0] != PROTO_MAJOR) {
        session_open = 0;
        send_error(MSG_HELLO, seq, ERR_VERSION, PROTO_MAJOR);
        return;
    }
    uint16_t t = get16(p + 2);
    if (t == 0)
        t = LINK_TIMEOUT_DEFAULT_MS;
    if (t < LINK_TIMEOUT_MIN_MS || t > LINK_TIMEOUT_MAX_MS) {
        session_open = 0;
        send_error(MSG_HELLO, seq, ERR_BAD_VALUE, 2);
        return;
    }
    link_timeout_ms = t;
    /* A new session starts its counters afresh. */
    rx_frames = 1;
    crc_errors = framing_errors = seq_gaps = tx_dropped = i2c_errors = 0;
    mags_probe((uint8_t)~mag_present & 0x3F);
    session_open = 1;
    link_lost_latched = 0;
    uint8_t r[PAYLOAD_HELLO_REPLY];
    r[0] = seq;
    r[1] = PROTO_MAJOR;
    r[2] = PROTO_MINOR;
    r[3] = FW_MAJOR;
    r[4] = FW_MINOR;
    r[5] = FW_PATCH;
    r[6] = reset_cause;
    r[7] = mag_present;
    r[8] = mag_alt;
    r[9] = dac_present;
    put16(r + 10, link_timeout_ms);
    put16(r + 12, LIS3MDL_LSB_PER_GAUSS);
    r[14] = LIS3MDL_ODR_HZ;
    r[15] = state_bits();
    send_frame(MSG_HELLO_REPLY, r, sizeof(r), 0);
}

static void handle_set_leds(uint8_t seq, const uint8_t *p, uint8_t len)
{
    if (len != 2 * N_LEDS) {
        send_error(MSG_SET_LEDS, seq, ERR_BAD_PAYLOAD, len);
        return;
    }
    for (uint8_t k = 0; k < N_LEDS; k++)
        led_level[k] = get16(p + 2 * k);
    leds_apply();
    send_ack(MSG_SET_LEDS, seq);
}

static void handle_set_coils(uint8_t seq, const uint8_t *p, uint8_t len)
{
    if (len != 2 * N_AXES) {
        send_error(MSG_SET_COILS, seq, ERR_BAD_PAYLOAD, len);
        return;
    }
    int16_t c[N_AXES];
    for (uint8_t a = 0; a < N_AXES; a++) {
        c[a] = (int16_t)get16(p + 2 * a);
        if (c[a] < -2048 || c[a] > 2047) {
            send_error(MSG_SET_COILS, seq, ERR_BAD_VALUE, a);
            return;
        }
    }
    for (uint8_t a = 0; a < N_AXES; a++) {
        if (!(dac_present & (1 << a))) {
            coils_off();
            send_error(MSG_SET_COILS, seq, ERR_DEVICE, 0x20 + a);
            return;
        }
    }
    for (uint8_t a = 0; a < N_AXES; a++) {
        if (dac_fast_write(a, (uint16_t)(MCP4725_MIDSCALE + c[a]))) {
            coils_off();
            send_error(MSG_SET_COILS, seq, ERR_DEVICE, 0x20 + a);
            return;
        }
    }
    COIL_ENABLE_PORT |= _BV(COIL_ENABLE_BIT);
    coils_on = 1;
    send_ack(MSG_SET_COILS, seq);
}

static void handle_read_mags(uint8_t seq, const uint8_t *p, uint8_t len)
{
    if (len != 2) {
        send_error(MSG_READ_MAGS, seq, ERR_BAD_PAYLOAD, len);
        return;
    }
    uint16_t period = get16(p);
    if (period != 0 && (period < MAG_PERIOD_MIN_MS || period > MAG_PERIOD_MAX_MS)) {
        send_error(MSG_READ_MAGS, seq, ERR_BAD_VALUE, 0);
        return;
    }
    send_ack(MSG_READ_MAGS, seq);
    mag_period_ms = period;
    if (period == 0) {
        uint8_t r[PAYLOAD_MAG_REPORT];
        mags_sweep(r);
        send_frame(MSG_MAG_REPORT, r, sizeof(r), 0);
    } else {
        mag_next_ms = millis();
    }
}

static void handle_heartbeat(uint8_t seq, uint8_t len)
{
    if (len != 0) {
        send_error(MSG_HEARTBEAT, seq, ERR_BAD_PAYLOAD, len);
        return;
    }
    uint8_t r[PAYLOAD_HEARTBEAT_REPLY];
    uint32_t t = millis();
    r[0] = seq;
    r[1] = state_bits();
    r[2] = (uint8_t)t; r[3] = (uint8_t)(t >> 8); r[4] = (uint8_t)(t >> 16); r[5] = (uint8_t)(t >> 24);
    put16(r + 6, rx_frames);
    put16(r + 8, crc_errors);
    put16(r + 10, framing_errors);
    put16(r + 12, i2c_errors);
    put16(r + 14, seq_gaps);
    put16(r + 16, tx_dropped);
    send_frame(MSG_HEARTBEAT_REPLY, r, sizeof(r), 0);
}

static void send_lut(uint8_t seq, uint8_t k)
{
    uint8_t r[2 + 2 * LUT_POINTS];
    r[0] = seq;
    r[1] = k;
    for (uint8_t i = 0; i < LUT_POINTS; i++)
        put16(r + 2 + 2 * i, lut[k][i]);
    send_frame(MSG_LUT_REPLY, r, sizeof(r), 0);
}

static void handle_set_lut(uint8_t seq, const uint8_t *p, uint8_t len)
{
    if (len != 1 + 2 * LUT_POINTS) {
        send_error(MSG_SET_LUT, seq, ERR_BAD_PAYLOAD, len);
        return;
    }
    uint8_t k = p[0];
    if (k >= N_LEDS) {
        send_error(MSG_SET_LUT, seq, ERR_BAD_VALUE, 0);
        return;
    }
    uint16_t prev = 0;
    for (uint8_t i = 0; i < LUT_POINTS; i++) {
        uint16_t v = get16(p + 1 + 2 * i);
        if (v < prev) {                  /* must be non-decreasing */
            send_error(MSG_SET_LUT, seq, ERR_BAD_VALUE, 1 + i);
            return;
        }
        prev = v;
    }
    for (uint8_t i = 0; i < LUT_POINTS; i++)
        lut[k][i] = get16(p + 1 + 2 * i);
    lut_store();
    leds_apply();
    send_ack(MSG_SET_LUT, seq);
}

static void dispatch(uint8_t type, uint8_t seq, const uint8_t *p, uint8_t len)
{
    last_rx_ms = millis();
    rx_frames++;
    if (have_host_seq && seq != (uint8_t)(last_host_seq + 1) && type != MSG_HELLO)
        seq_gaps++;
    last_host_seq = seq;
    have_host_seq = 1;

    if (type == MSG_HELLO) {
        handle_hello(seq, p, len);
        return;
    }
    switch (type) {
    case MSG_SET_LEDS: case MSG_SET_COILS: case MSG_READ_MAGS: case MSG_HEARTBEAT:
    case MSG_SET_LUT: case MSG_GET_LUT: case MSG_STOP:
        break;
    default:
        framing_errors++;
        send_error(type, seq, ERR_BAD_TYPE, type);
        return;
    }
    if (!session_open) {
        send_error(type, seq, ERR_NO_SESSION, 0);
        return;
    }
    switch (type) {
    case MSG_SET_LEDS: handle_set_leds(seq, p, len); break;
    case MSG_SET_COILS: handle_set_coils(seq, p, len); break;
    case MSG_READ_MAGS: handle_read_mags(seq, p, len); break;
    case MSG_HEARTBEAT: handle_heartbeat(seq, len); break;
    case MSG_SET_LUT: handle_set_lut(seq, p, len); break;
    case MSG_GET_LUT:
        if (len != 1)
            send_error(type, seq, ERR_BAD_PAYLOAD, len);
        else if (p[0] >= N_LEDS)
            send_error(type, seq, ERR_BAD_VALUE, 0);
        else
            send_lut(seq, p[0]);
        break;
    case MSG_STOP:
        if (len != 0) {
            send_error(type, seq, ERR_BAD_PAYLOAD, len);
            break;
        }
        all_off();
        session_open = 0;
        send_ack(type, seq);
        break;
    }
}

/* -------------------------------------------------------------- receive */
enum { RX_SYNC0, RX_SYNC1, RX_LEN, RX_TYPE, RX_SEQ, RX_PAYLOAD, RX_CRC0, RX_CRC1, RX_DISCARD };
static uint8_t rx_state = RX_SYNC0;
static uint8_t rx_len, rx_type, rx_seq, rx_pos, rx_count;
static uint8_t rx_payload[FRAME_MAX_PAYLOAD];
static uint16_t rx_crc;
static uint8_t rx_crc_lo;
static uint32_t rx_last_byte_ms;

static void rx_byte(uint8_t c)
{
    rx_last_byte_ms = millis();
    rx_count++;
    switch (rx_state) {
    case RX_SYNC0:
        if (c == FRAME_SYNC0) {
            rx_state = RX_SYNC1;
            rx_count = 1;
        }
        break;
    case RX_SYNC1:
        rx_state = (c == FRAME_SYNC1) ? RX_LEN : (c == FRAME_SYNC0 ? RX_SYNC1 : RX_SYNC0);
        break;
    case RX_LEN:
        if (c > FRAME_MAX_PAYLOAD) {
            framing_errors++;
            send_error(0, 0, ERR_BAD_LENGTH, c);
            rx_state = RX_DISCARD;      /* the rest of it, until the line is idle */
            break;
        }
        rx_len = c;
        rx_crc = crc16_update(0xFFFF, c);
        rx_state = RX_TYPE;
        break;
    case RX_TYPE:
        rx_type = c;
        rx_crc = crc16_update(rx_crc, c);
        rx_state = RX_SEQ;
        break;
    case RX_SEQ:
        rx_seq = c;
        rx_crc = crc16_update(rx_crc, c);
        rx_pos = 0;
        rx_state = rx_len ? RX_PAYLOAD : RX_CRC0;
        break;
    case RX_PAYLOAD:
        rx_payload[rx_pos++] = c;
        rx_crc = crc16_update(rx_crc, c);
        if (rx_pos == rx_len)
            rx_state = RX_CRC0;
        break;
    case RX_CRC0:
        rx_crc_lo = c;
        rx_state = RX_CRC1;
        break;
    case RX_CRC1:
        rx_state = RX_SYNC0;
        if ((((uint16_t)c << 8) | rx_crc_lo) != rx_crc) {
            crc_errors++;
            send_error(rx_type, rx_seq, ERR_BAD_CRC, 0);
            break;
        }
        dispatch(rx_type, rx_seq, rx_payload, rx_len);
        break;
    case RX_DISCARD:
        break;
    }
}

static void rx_poll_timeout(uint32_t now)
{
    if (rx_state == RX_SYNC0 || now - rx_last_byte_ms <= INTERBYTE_TIMEOUT_MS)
        return;
    if (rx_state != RX_DISCARD && rx_state != RX_SYNC1) {
        framing_errors++;
        send_error(rx_state > RX_TYPE ? rx_type : 0, rx_state > RX_SEQ ? rx_seq : 0,
                   ERR_TRUNCATED, rx_count);
    }
    rx_state = RX_SYNC0;
}

/* ----------------------------------------------------------------- main */
int main(void)
{
    COIL_ENABLE_PORT &= ~_BV(COIL_ENABLE_BIT);
    COIL_ENABLE_DDR |= _BV(COIL_ENABLE_BIT);
    MUX_RESET_PORT |= _BV(MUX_RESET_BIT);       /* released (RESET is active low) */
    MUX_RESET_DDR |= _BV(MUX_RESET_BIT);
    pwm_init();
    clock_init();
    uart_init();
    twi_init();
    sei();
    wdt_enable(WDTO_250MS);

    lut_load();
    leds_off();
    dacs_probe();
    mags_probe(0x3F);
    mag_next_probe_ms = millis() + 1000;

    for (;;) {
        wdt_reset();
        int16_t c;
        uint8_t n = 0;
        while (n++ < 64 && (c = uart_getc()) >= 0)
            rx_byte((uint8_t)c);
        if (uart_rx_overflowed()) {
            framing_errors++;
            send_error(0, 0, ERR_RX_OVERFLOW, 0);
        }
        uint32_t now = millis();
        rx_poll_timeout(now);

        if (session_open && now - last_rx_ms > link_timeout_ms) {
            all_off();
            session_open = 0;
            link_lost_latched = 1;
            send_error(0, 0, ERR_LINK_LOST, 0);
        }
        if (session_open && mag_period_ms && (int32_t)(now - mag_next_ms) >= 0) {
            uint8_t r[PAYLOAD_MAG_REPORT];
            mags_sweep(r);
            send_frame(MSG_MAG_REPORT, r, sizeof(r), 1);
            mag_next_ms += mag_period_ms;
            if ((int32_t)(now - mag_next_ms) > (int32_t)mag_period_ms)
                mag_next_ms = now + mag_period_ms;   /* fell behind: skip, don't burst */
        }
        if ((int32_t)(now - mag_next_probe_ms) >= 0) {
            mag_next_probe_ms = now + 1000;
            if ((mag_present & 0x3F) != 0x3F)
                mags_probe((uint8_t)~mag_present & 0x3F);
        }
        /* Idle until the next interrupt (Timer0 every 128 us, UART, ...); the
         * sei-sleep pair is atomic, so a byte arriving here is not missed. */
        set_sleep_mode(SLEEP_MODE_IDLE);
        cli();
        if (!uart_rx_pending()) {
            sleep_enable();
            sei();
            sleep_cpu();
            sleep_disable();
        }
        sei();
    }
}
