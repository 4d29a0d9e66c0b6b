/*
 * Register-level constants of the testbed's I2C parts, named as in their
 * datasheets, and the wiring (boards/testbed/README.md, "Wiring").
 *
 *   TCA9548A  TI SCPS207 (8-channel I2C switch)
 *   LIS3MDL   ST DocID024204 (3-axis magnetometer)
 *   MCP4725   Microchip DS22039 (12-bit DAC with EEPROM)
 */
#ifndef TESTBED_DEVICES_H
#define TESTBED_DEVICES_H

/* ---- TCA9548A: one control register, bit k enables downstream channel k. */
#define TCA9548A_ADDR 0x70          /* A2 = A1 = A0 = GND */
#define TCA9548A_NONE 0x00

/* ---- LIS3MDL: one per box face k, on TCA9548A channel k. */
#define LIS3MDL_ADDR_SA1_LOW  0x1C  /* SDO/SA1 to GND */
#define LIS3MDL_ADDR_SA1_HIGH 0x1E  /* SDO/SA1 to VDD (Adafruit breakout default) */

#define LIS3MDL_WHO_AM_I   0x0F
#define LIS3MDL_WHO_AM_I_VALUE 0x3D
#define LIS3MDL_CTRL_REG1  0x20
#define LIS3MDL_CTRL_REG2  0x21
#define LIS3MDL_CTRL_REG3  0x22
#define LIS3MDL_CTRL_REG4  0x23
#define LIS3MDL_CTRL_REG5  0x24
#define LIS3MDL_STATUS_REG 0x27
#define LIS3MDL_OUT_X_L    0x28
#define LIS3MDL_OUT_X_H    0x29
#define LIS3MDL_OUT_Y_L    0x2A
#define LIS3MDL_OUT_Y_H    0x2B
#define LIS3MDL_OUT_Z_L    0x2C
#define LIS3MDL_OUT_Z_H    0x2D
#define LIS3MDL_AUTO_INCREMENT 0x80 /* MSB of the I2C sub-address: multi-byte read */

/* CTRL_REG1: TEMP_EN | OM[1:0] | DO[2:0] | FAST_ODR | ST */
#define LIS3MDL_OM_UHP_XY   (3 << 5)  /* ultra-high-performance X and Y */
#define LIS3MDL_DO_80HZ     (7 << 2)
/* CTRL_REG2: FS[1:0] in bits 6:5 */
#define LIS3MDL_FS_4GAUSS   (0 << 5)
#define LIS3MDL_LSB_PER_GAUSS 6842    /* datasheet Table 3 at +-4 gauss */
/* CTRL_REG3: MD[1:0] */
#define LIS3MDL_MD_CONTINUOUS 0x00
/* CTRL_REG4: OMZ[1:0] in bits 3:2, BLE bit 1 (0 = little-endian data) */
#define LIS3MDL_OMZ_UHP     (3 << 2)
/* CTRL_REG5: FAST_READ bit 7, BDU bit 6 */
#define LIS3MDL_BDU         (1 << 6)
/* STATUS_REG */
#define LIS3MDL_ZYXDA       (1 << 3)
#define LIS3MDL_ZYXOR       (1 << 7)

#define LIS3MDL_CTRL_REG1_VALUE (LIS3MDL_OM_UHP_XY | LIS3MDL_DO_80HZ)
#define LIS3MDL_CTRL_REG2_VALUE LIS3MDL_FS_4GAUSS
#define LIS3MDL_CTRL_REG3_VALUE LIS3MDL_MD_CONTINUOUS
#define LIS3MDL_CTRL_REG4_VALUE LIS3MDL_OMZ_UHP
#define LIS3MDL_CTRL_REG5_VALUE LIS3MDL_BDU
#define LIS3MDL_ODR_HZ 80

/* ---- MCP4725: one per Helmholtz axis, on the upstream bus (not behind the
 * TCA9548A).  X and Y are MCP4725A0 parts (A0 pin low / high), Z is an
 * MCP4725A1 part with A0 low, so the three answer at 0x60, 0x61, 0x62. */
#define MCP4725_ADDR_X 0x60
#define MCP4725_ADDR_Y 0x61
#define MCP4725_ADDR_Z 0x62

/* First byte of a write (datasheet section 6): command bits C2 C1 (C0). */
#define MCP4725_CMD_FAST_WRITE      0x00  /* 0 0 PD1 PD0 D11..D8, then D7..D0 */
#define MCP4725_CMD_WRITE_DAC       0x40  /* 0 1 0 x x PD1 PD0 x, D11..D4, D3..D0 x4 */
#define MCP4725_CMD_WRITE_DAC_EEPROM 0x60 /* 0 1 1 x x PD1 PD0 x, D11..D4, D3..D0 x4 */
#define MCP4725_PD_NORMAL 0x00            /* PD1 PD0 = 00: output on */
/* Read: 5 bytes.  byte0 = RDY/BSY(7) POR(6) x x x PD1 PD0 x,
 * byte1 = D11..D4, byte2 = D3..D0 x4 (DAC register),
 * byte3 = x PD1 PD0 x D11..D8, byte4 = D7..D0 (EEPROM). */
#define MCP4725_RDY 0x80
#define MCP4725_MIDSCALE 2048   /* zero coil current (bipolar amplifier) */
#define MCP4725_EEPROM_WRITE_MAX_MS 50  /* datasheet: 25 ms typ., 50 ms max */

/* ---- Arduino Uno pins (ATmega328P ports). */
/* LEDs in the thesis's order +X -X +Y -Y +Z -Z = D6 D11 D10 D9 D5 D3:
 *   D6  = PD6 = OC0A (Timer0)     D11 = PB3 = OC2A (Timer2)
 *   D10 = PB2 = OC1B (Timer1)     D9  = PB1 = OC1A (Timer1)
 *   D5  = PD5 = OC0B (Timer0)     D3  = PD3 = OC2B (Timer2)        */
#define COIL_ENABLE_DDR  DDRD     /* D7 = PD7: coil amplifiers' enable, high = on */
#define COIL_ENABLE_PORT PORTD
#define COIL_ENABLE_BIT  PD7
#define MUX_RESET_DDR    DDRD     /* D4 = PD4: TCA9548A RESET, active low */
#define MUX_RESET_PORT   PORTD
#define MUX_RESET_BIT    PD4

#endif
