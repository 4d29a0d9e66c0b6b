/* Hardware layer of the testbed firmware (see hal.h).  Register names and
 * bit meanings are the ATmega328P datasheet's (DS40002061). */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <util/atomic.h>
#include <util/twi.h>

#include "hal.h"

/* ------------------------------------------------------------------ clock */
static volatile uint32_t ms_count;
static volatile uint16_t us_acc;

ISR(TIMER0_OVF_vect)
{
    /* 256 counts of clk/8 at 16 MHz = 128 us. */
    uint16_t us = us_acc + 128;
    if (us >= 1000) {
        us -= 1000;
        ms_count++;
    }
    us_acc = us;
}

void clock_init(void)
{
    /* Timer0 is set up with the PWM (pwm_init); only the interrupt here. */
    TIMSK0 = _BV(TOIE0);
}

uint32_t millis(void)
{
    uint32_t m;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { m = ms_count; }
    return m;
}

/* ------------------------------------------------------------------- UART */
#define RX_SIZE 128   /* powers of two */
#define TX_SIZE 256
static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head, rx_tail, rx_overflow;
static volatile uint8_t tx_buf[TX_SIZE];
static volatile uint8_t tx_head, tx_tail;   /* uint8_t wraps at TX_SIZE = 256 */

ISR(USART_RX_vect)
{
    uint8_t status = UCSR0A;
    uint8_t c = UDR0;
    uint8_t next = (rx_head + 1) & (RX_SIZE - 1);
    if (status & (_BV(FE0) | _BV(DOR0)))
        rx_overflow = 1;            /* framing error or hardware overrun */
    if (next == rx_tail) {
        rx_overflow = 1;
        return;
    }
    rx_buf[rx_head] = c;
    rx_head = next;
}

ISR(USART_UDRE_vect)
{
    if (tx_head == tx_tail) {
        UCSR0B &= ~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = tx_tail + 1;
}

void uart_init(void)
{
    UCSR0A = _BV(U2X0);
    UBRR0 = (F_CPU / (8UL * UART_BAUD)) - 1;   /* 16 at 16 MHz */
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);        /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

int16_t uart_getc(void)
{
    if (rx_head == rx_tail)
        return -1;
    uint8_t c = rx_buf[rx_tail];
    rx_tail = (rx_tail + 1) & (RX_SIZE - 1);
    return c;
}

uint8_t uart_rx_pending(void)
{
    return rx_head != rx_tail;
}

uint8_t uart_rx_overflowed(void)
{
    uint8_t o;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { o = rx_overflow; rx_overflow = 0; }
    return o;
}

uint16_t uart_tx_free(void)
{
    uint8_t used;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { used = (uint8_t)(tx_head - tx_tail); }
    return (TX_SIZE - 1) - used;
}

void uart_putc(uint8_t c)
{
    while (uart_tx_free() == 0)
        ;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        tx_buf[tx_head] = c;
        tx_head = tx_head + 1;
        UCSR0B |= _BV(UDRIE0);
    }
}

void uart_flush(void)
{
    while (uart_tx_free() != TX_SIZE - 1)
        ;
    while (!(UCSR0A & _BV(UDRE0)))
        ;
}

/* -------------------------------------------------------------------- TWI */
#define TWI_TIMEOUT_MS 3   /* >> one byte at 400 kHz (22.5 us) */
#define TWI_OK 0
#define TWI_ERR_TIMEOUT 1
#define TWI_ERR_NACK 2
#define TWI_ERR_STATE 3

void twi_init(void)
{
    TWSR = 0;                                   /* prescaler 1 */
    TWBR = ((F_CPU / TWI_HZ) - 16) / 2;         /* 12 at 16 MHz: 400 kHz */
    TWCR = _BV(TWEN);
}

static void twi_reset(void)
{
    TWCR = 0;
    TWCR = _BV(TWEN);
}

static uint8_t twi_wait(void)
{
    uint32_t t0 = millis();
    while (!(TWCR & _BV(TWINT))) {
        if (millis() - t0 > TWI_TIMEOUT_MS) {
            twi_reset();
            return 0;
        }
    }
    return 1;
}

static void twi_stop(void)
{
    uint32_t t0 = millis();
    TWCR = _BV(TWINT) | _BV(TWSTO) | _BV(TWEN);
    while (TWCR & _BV(TWSTO)) {
        if (millis() - t0 > TWI_TIMEOUT_MS) {
            twi_reset();
            return;
        }
    }
}

static uint8_t twi_start(void)
{
    TWCR = _BV(TWINT) | _BV(TWSTA) | _BV(TWEN);
    if (!twi_wait())
        return TWI_ERR_TIMEOUT;
    uint8_t s = TW_STATUS;
    return (s == TW_START || s == TW_REP_START) ? TWI_OK : TWI_ERR_STATE;
}

/* Send one byte (address or data) and return the status after its ACK bit. */
static uint8_t twi_send(uint8_t b, uint8_t *status)
{
    TWDR = b;
    TWCR = _BV(TWINT) | _BV(TWEN);
    if (!twi_wait())
        return TWI_ERR_TIMEOUT;
    *status = TW_STATUS;
    return TWI_OK;
}

/* SLA+W is acknowledged with TW_MT_SLA_ACK (0x18).  simavr 1.6 (the Debian
 * package the tests use) reports TW_MT_DATA_ACK (0x28) for it instead; both
 * mean "the slave acknowledged", so both are accepted. */
static uint8_t twi_address_write(uint8_t addr)
{
    uint8_t s, e = twi_send((uint8_t)(addr << 1) | TW_WRITE, &s);
    if (e)
        return e;
    return (s == TW_MT_SLA_ACK || s == TW_MT_DATA_ACK) ? TWI_OK : TWI_ERR_NACK;
}

static uint8_t twi_write_bytes(const uint8_t *data, uint8_t n)
{
    for (uint8_t i = 0; i < n; i++) {
        uint8_t s, e = twi_send(data[i], &s);
        if (e)
            return e;
        if (s != TW_MT_DATA_ACK)
            return TWI_ERR_NACK;
    }
    return TWI_OK;
}

static uint8_t twi_read_bytes(uint8_t addr, uint8_t *data, uint8_t n)
{
    uint8_t s, e = twi_send((uint8_t)(addr << 1) | TW_READ, &s);
    if (e)
        return e;
    if (s != TW_MR_SLA_ACK)
        return TWI_ERR_NACK;
    for (uint8_t i = 0; i < n; i++) {
        uint8_t last = (i + 1 == n);
        TWCR = _BV(TWINT) | _BV(TWEN) | (last ? 0 : _BV(TWEA));
        if (!twi_wait())
            return TWI_ERR_TIMEOUT;
        s = TW_STATUS;
        if (s != (last ? TW_MR_DATA_NACK : TW_MR_DATA_ACK))
            return TWI_ERR_STATE;
        data[i] = TWDR;
    }
    return TWI_OK;
}

uint8_t twi_write(uint8_t addr, const uint8_t *data, uint8_t n)
{
    uint8_t e = twi_start();
    if (!e)
        e = twi_address_write(addr);
    if (!e)
        e = twi_write_bytes(data, n);
    if (e != TWI_ERR_TIMEOUT)
        twi_stop();
    return e;
}

uint8_t twi_read(uint8_t addr, uint8_t *data, uint8_t n)
{
    uint8_t e = twi_start();
    if (!e)
        e = twi_read_bytes(addr, data, n);
    if (e != TWI_ERR_TIMEOUT)
        twi_stop();
    return e;
}

uint8_t twi_write_read(uint8_t addr, uint8_t reg, uint8_t *data, uint8_t n)
{
    uint8_t e = twi_start();
    if (!e)
        e = twi_address_write(addr);
    if (!e)
        e = twi_write_bytes(&reg, 1);
    if (!e)
        e = twi_start();                     /* repeated START */
    if (!e)
        e = twi_read_bytes(addr, data, n);
    if (e != TWI_ERR_TIMEOUT)
        twi_stop();
    return e;
}

/* -------------------------------------------------------------------- PWM */
void pwm_init(void)
{
    /* Pins low and outputs before any timer drives them. */
    PORTD &= ~(_BV(PD3) | _BV(PD5) | _BV(PD6));
    PORTB &= ~(_BV(PB1) | _BV(PB2) | _BV(PB3));
    DDRD |= _BV(PD3) | _BV(PD5) | _BV(PD6);
    DDRB |= _BV(PB1) | _BV(PB2) | _BV(PB3);
    /* Timer0: fast PWM, TOP 0xFF (WGM02:0 = 011), clk/8.  Compare outputs off. */
    TCCR0A = _BV(WGM01) | _BV(WGM00);
    TCCR0B = _BV(CS01);
    /* Timer1: fast PWM 8-bit (WGM13:0 = 0101), clk/8. */
    TCCR1A = _BV(WGM10);
    TCCR1B = _BV(WGM12) | _BV(CS11);
    /* Timer2: fast PWM, TOP 0xFF (WGM22:0 = 011), clk/8. */
    TCCR2A = _BV(WGM21) | _BV(WGM20);
    TCCR2B = _BV(CS21);
    for (uint8_t k = 0; k < 6; k++)
        pwm_set(k, 0);
}

/* Connect (COMx1 = 1, non-inverting) or disconnect one compare output. */
#define PWM_CASE(k, TCCRA, COMBIT, OCR, PORT, PIN)              \
    case k:                                                     \
        if (n == 0) {                                           \
            TCCRA &= ~(_BV(COMBIT) | _BV(COMBIT - 1));          \
            PORT &= ~_BV(PIN);                                  \
        } else {                                                \
            OCR = (uint8_t)(n - 1);                             \
            TCCRA |= _BV(COMBIT);                               \
        }                                                       \
        break;

void pwm_set(uint8_t led, uint16_t n)
{
    if (n > 256)
        n = 256;
    switch (led) {
        PWM_CASE(0, TCCR0A, COM0A1, OCR0A, PORTD, PD6)   /* +X  D6  */
        PWM_CASE(1, TCCR2A, COM2A1, OCR2A, PORTB, PB3)   /* -X  D11 */
        PWM_CASE(2, TCCR1A, COM1B1, OCR1B, PORTB, PB2)   /* +Y  D10 */
        PWM_CASE(3, TCCR1A, COM1A1, OCR1A, PORTB, PB1)   /* -Y  D9  */
        PWM_CASE(4, TCCR0A, COM0B1, OCR0B, PORTD, PD5)   /* +Z  D5  */
        PWM_CASE(5, TCCR2A, COM2B1, OCR2B, PORTD, PD3)   /* -Z  D3  */
    }
}
