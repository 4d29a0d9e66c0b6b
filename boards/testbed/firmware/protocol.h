/*
 * Testbed serial protocol, version 1.0 -- the single statement of its numbers
 * on the firmware side.  The host side (ground/hitl_protocol.py) has the same
 * constants; tests/testbed/test_protocol_constants.py checks the two agree.
 * The protocol is documented as tables in boards/testbed/README.md.
 *
 * Frame (all multi-byte fields little-endian):
 *   0xA5 0x5A LEN TYPE SEQ PAYLOAD[LEN] CRC_L CRC_H
 *   CRC = CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection,
 *   xorout 0; check("123456789") = 0x29B1) over LEN, TYPE, SEQ, PAYLOAD.
 */
#ifndef TESTBED_PROTOCOL_H
#define TESTBED_PROTOCOL_H

#define PROTO_MAJOR 1
#define PROTO_MINOR 0

#define FW_MAJOR 1
#define FW_MINOR 0
#define FW_PATCH 0

#define FRAME_SYNC0 0xA5
#define FRAME_SYNC1 0x5A
#define FRAME_MAX_PAYLOAD 48
#define FRAME_OVERHEAD 7          /* sync x2, len, type, seq, crc x2 */

/* Receiver timing, milliseconds. */
#define INTERBYTE_TIMEOUT_MS 10   /* a frame whose bytes stop for this long is truncated */
#define LINK_TIMEOUT_DEFAULT_MS 500
#define LINK_TIMEOUT_MIN_MS 100
#define LINK_TIMEOUT_MAX_MS 10000
#define MAG_PERIOD_MIN_MS 20
#define MAG_PERIOD_MAX_MS 1000

/* Host -> firmware. */
#define MSG_HELLO      0x01  /* u8 major, u8 minor, u16 link_timeout_ms (0 = default) */
#define MSG_SET_LEDS   0x02  /* 6 x u16 level, linear irradiance, 65535 = full */
#define MSG_SET_COILS  0x03  /* 3 x i16 DAC code offset from midscale, -2048..2047 */
#define MSG_READ_MAGS  0x04  /* u16 period_ms: 0 = one report now (stops a stream), else 20..1000 */
#define MSG_HEARTBEAT  0x05  /* empty */
#define MSG_SET_LUT    0x06  /* u8 led, 17 x u16 duty breakpoints (non-decreasing) */
#define MSG_GET_LUT    0x07  /* u8 led */
#define MSG_STOP       0x08  /* empty: all outputs off, session closed */

/* Firmware -> host. */
#define MSG_ACK           0x80  /* u8 ref_type, u8 ref_seq */
#define MSG_HELLO_REPLY   0x81
#define MSG_MAG_REPORT    0x84
#define MSG_HEARTBEAT_REPLY 0x85
#define MSG_LUT_REPLY     0x87  /* u8 ref_seq, u8 led, 17 x u16 */
#define MSG_ERROR         0x8F  /* u8 ref_type (0 = header unreadable), u8 ref_seq, u8 code, u8 detail */

#define ERR_BAD_CRC      1
#define ERR_BAD_LENGTH   2   /* LEN > FRAME_MAX_PAYLOAD; detail = LEN */
#define ERR_TRUNCATED    3   /* bytes stopped mid-frame; detail = bytes received */
#define ERR_BAD_TYPE     4   /* detail = type */
#define ERR_BAD_PAYLOAD  5   /* payload length wrong for the type; detail = LEN */
#define ERR_VERSION      6   /* detail = firmware PROTO_MAJOR */
#define ERR_NO_SESSION   7
#define ERR_BAD_VALUE    8   /* detail = index of the offending field */
#define ERR_DEVICE       9   /* detail = 0x10 + magnetometer, 0x20 + coil axis */
#define ERR_LINK_LOST   10   /* unsolicited, ref_type 0 */
#define ERR_RX_OVERFLOW 11   /* receive buffer overflowed, bytes were lost */

/* HEARTBEAT_REPLY state bits (its counters count from the last HELLO). */
#define ST_SESSION     0x01
#define ST_COILS_ON    0x02
#define ST_STREAMING   0x04
#define ST_LINK_LOST   0x08  /* latched from a link loss until the next HELLO */
#define ST_LUT_EEPROM  0x10  /* LED tables came from EEPROM (else the defaults) */

#define N_LEDS 6
#define N_MAGS 6
#define N_AXES 3
#define LUT_POINTS 17

#define PAYLOAD_HELLO_REPLY 16
#define PAYLOAD_MAG_REPORT 44
#define PAYLOAD_HEARTBEAT_REPLY 18

#endif
