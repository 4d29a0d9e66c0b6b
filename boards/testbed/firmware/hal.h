/* Hardware layer of the testbed firmware: millisecond clock, buffered UART,
 * TWI (I2C) master with timeouts, PWM outputs.  ATmega328P at 16 MHz. */
#ifndef TESTBED_HAL_H
#define TESTBED_HAL_H

#include <stdint.h>

/* ---- clock: Timer0 overflow (also the PWM timer of D5/D6), 128 us per tick. */
void clock_init(void);
uint32_t millis(void);

/* ---- UART0 at 115200 8N1 (U2X, UBRR 16: +2.1 %, the Arduino core's setting). */
#define UART_BAUD 115200UL
void uart_init(void);
int16_t uart_getc(void);             /* -1 when empty */
uint8_t uart_rx_pending(void);       /* call with interrupts off before sleeping */
uint8_t uart_rx_overflowed(void);    /* returns and clears the overflow flag */
uint16_t uart_tx_free(void);
void uart_putc(uint8_t c);           /* waits for room */
void uart_flush(void);               /* waits until everything is on the wire */

/* ---- TWI master, 400 kHz.  Every call returns 0 on success, else a nonzero
 * error (no ACK, bus error, timeout); a timeout resets the TWI unit. */
#define TWI_HZ 400000UL
void twi_init(void);
uint8_t twi_write(uint8_t addr, const uint8_t *data, uint8_t n);
uint8_t twi_read(uint8_t addr, uint8_t *data, uint8_t n);
uint8_t twi_write_read(uint8_t addr, uint8_t reg, uint8_t *data, uint8_t n);

/* ---- PWM: the six LED outputs, 8-bit fast PWM at F_CPU/8/256 = 7812.5 Hz on
 * all three timers.  n = 0..256 is the on-time in 1/256 of a period: 0 disconnects
 * the compare output and holds the pin low (fast PWM with OCR = 0 would still
 * emit a one-count pulse), 256 is OCR = 255 (always high). */
void pwm_init(void);
void pwm_set(uint8_t led, uint16_t n);

#endif
