/*
 * testbed_sim: runs the compiled testbed firmware (an ATmega328P .elf) in
 * simavr with the light box's I2C parts modelled as TWI slaves:
 *   TCA9548A switch at 0x70 (channels take effect at STOP, RESET on D4),
 *   six LIS3MDL (face k on channel k, 0x1C or 0x1E) with settable fields,
 *   three MCP4725 DACs (0x60, 0x61, 0x62) on the upstream bus.
 * The UART is a pseudo-terminal; the host talks to it as to a real Uno.  Everything observable is printed on stdout, one line per
 * event, each starting with '@' and carrying the simulated time t in CPU
 * cycles (16 MHz):
 *   @READY pty=PATH f_cpu=16000000
 *   @LED t= rx= n=a/256,...     PWM on-time of D6 D11 D10 D9 D5 D3 (+X -X +Y -Y +Z -Z)
 *   @PWM t= pin=D6 mode=... prescale=N period=CYCLES  (timer set-up, on change)
 *   @DAC t= rx= axis=X addr=0x60 code=C pd=P ee_code=E ee_pd=Q
 *   @EN t= rx= coil_enable=0|1  (D7)
 *   @STATS t= ...  (on STATUS)
 *   @WARN t= text
 * rx is the cycle at which the last byte from the host entered the UART.
 * Commands on stdin, one per line:
 *   FIELD k bx by bz    field at sensor k in its own axes, microtesla
 *   UNPLUG k / PLUG k   remove / restore sensor k
 *   STATUS              print every output now
 *   QUIT                save the EEPROM (--eeprom) and exit (also on EOF)
 * Options: --speed S (simulated seconds per wall second, 0 = unthrottled),
 *   --mag-addr k=0x1E, --no-mag k, --no-dac a, --dac-eeprom CODE,
 *   --eeprom FILE (ATmega EEPROM image, loaded at start and saved at exit).
 *
 * Timing: simavr 1.6 clocks every TWI byte as 9 us whatever TWBR says, so bus
 * transactions here are about 2.5x faster than at 400 kHz on the bench.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"
#include "sim_cycle_timers.h"
#include "avr_twi.h"
#include "avr_uart.h"
#include "avr_ioport.h"
#include "avr_eeprom.h"
#include <pty.h>
#include <termios.h>

#define F_CPU 16000000UL

/* ATmega328P data-space addresses (datasheet, register summary). */
#define R_DDRB 0x24
#define R_PORTB 0x25
#define R_DDRD 0x2A
#define R_PORTD 0x2B
#define R_TCCR0A 0x44
#define R_TCCR0B 0x45
#define R_OCR0A 0x47
#define R_OCR0B 0x48
#define R_TCCR1A 0x80
#define R_TCCR1B 0x81
#define R_OCR1AL 0x88
#define R_OCR1AH 0x89
#define R_OCR1BL 0x8A
#define R_OCR1BH 0x8B
#define R_TCCR2A 0xB0
#define R_TCCR2B 0xB1
#define R_OCR2A 0xB3
#define R_OCR2B 0xB4

static avr_t *avr;
static avr_irq_t *twi_in;
static uint64_t last_rx_cycle;
static unsigned long long slept_cycles;

#define emit(...) do { printf(__VA_ARGS__); fflush(stdout); } while (0)
#define T ((unsigned long long)avr->cycle)

/* ------------------------------------------------------------ TCA9548A */
static uint8_t mux_ctrl, mux_pending;
static unsigned long mux_writes;

/* ------------------------------------------------------------- LIS3MDL */
#define NMAG 6
typedef struct {
    int present;
    uint8_t addr;
    uint8_t reg[0x40];
    uint8_t ptr, autoinc, first, reading;
    double field_uT[3];
    int pending_update;
    unsigned long reads, samples, bad_writes;
} lis3mdl_t;
static lis3mdl_t mag[NMAG];

static const uint8_t lis_writable[] = {0x20, 0x21, 0x22, 0x23, 0x24, 0x30, 0x32, 0x33, 0x05, 0x06, 0x07,
                                       0x08, 0x09, 0x0A};

static void lis_reset(lis3mdl_t *m)
{
    memset(m->reg, 0, sizeof(m->reg));
    m->reg[0x0F] = 0x3D;   /* WHO_AM_I */
    m->reg[0x21] = 0x00;
    m->reg[0x22] = 0x03;   /* CTRL_REG3 default: power-down (MD = 11) */
    m->reg[0x30] = 0xE8;   /* INT_CFG default */
}

static double lis_lsb_per_gauss(const lis3mdl_t *m)
{
    static const double s[4] = {6842, 3421, 2281, 1711};   /* datasheet Table 3 */
    return s[(m->reg[0x21] >> 5) & 3];
}

static double lis_odr_hz(const lis3mdl_t *m)
{
    static const double d[8] = {0.625, 1.25, 2.5, 5, 10, 20, 40, 80};
    static const double fast[4] = {1000, 560, 300, 155};    /* by OM: LP, MP, HP, UHP */
    uint8_t r1 = m->reg[0x20];
    if (r1 & 0x02)
        return fast[(r1 >> 5) & 3];
    return d[(r1 >> 2) & 7];
}

static void lis_store_sample(lis3mdl_t *m)
{
    double s = lis_lsb_per_gauss(m);
    for (int i = 0; i < 3; i++) {
        double c = round(m->field_uT[i] / 100.0 * s);   /* 1 gauss = 100 uT */
        if (c > 32767) c = 32767;
        if (c < -32768) c = -32768;
        int16_t v = (int16_t)c;
        if (m->reg[0x23] & 0x02) {        /* BLE: big-endian */
            m->reg[0x28 + 2 * i] = (uint8_t)(v >> 8);
            m->reg[0x29 + 2 * i] = (uint8_t)v;
        } else {
            m->reg[0x28 + 2 * i] = (uint8_t)v;
            m->reg[0x29 + 2 * i] = (uint8_t)(v >> 8);
        }
    }
    if (m->reg[0x27] & 0x08)
        m->reg[0x27] |= 0xF0;             /* overrun: previous sample unread */
    m->reg[0x27] |= 0x0F;
    m->samples++;
}

static avr_cycle_count_t lis_odr_tick(avr_t *a, avr_cycle_count_t when, void *param)
{
    lis3mdl_t *m = param;
    if (m->present && (m->reg[0x22] & 0x03) == 0) {       /* continuous conversion */
        if (m->reading && (m->reg[0x24] & 0x40))
            m->pending_update = 1;                         /* BDU: after this read */
        else
            lis_store_sample(m);
    }
    double odr = lis_odr_hz(m);
    return when + (avr_cycle_count_t)(F_CPU / odr);
}

/* ------------------------------------------------------------- MCP4725 */
#define NDAC 3
typedef struct {
    int present;
    uint8_t addr;
    uint16_t code, ee_code;
    uint8_t pd, ee_pd;
    uint8_t buf[3], n, rd;
    uint64_t busy_until;
    unsigned long writes, ee_writes;
} mcp4725_t;
static mcp4725_t dac[NDAC];
static const char axis_name[NDAC] = {'X', 'Y', 'Z'};

static void dac_report(int a)
{
    emit("@DAC t=%llu rx=%llu axis=%c addr=0x%02X code=%u pd=%u ee_code=%u ee_pd=%u\n", T,
         (unsigned long long)last_rx_cycle, axis_name[a], dac[a].addr, dac[a].code, dac[a].pd,
         dac[a].ee_code, dac[a].ee_pd);
}

static void dac_write_byte(int a, uint8_t b)
{
    mcp4725_t *d = &dac[a];
    d->buf[d->n++] = b;
    if ((d->buf[0] & 0xC0) == 0x00) {               /* fast mode: C2 C1 = 00 */
        if (d->n == 2) {
            d->pd = (d->buf[0] >> 4) & 3;
            d->code = ((uint16_t)(d->buf[0] & 0x0F) << 8) | d->buf[1];
            d->n = 0;
            d->writes++;
            dac_report(a);
        }
        return;
    }
    uint8_t c = d->buf[0] >> 5;
    if (c != 2 && c != 3) {
        emit("@WARN t=%llu MCP4725 %c reserved command 0x%02X\n", T, axis_name[a], d->buf[0]);
        d->n = 0;
        return;
    }
    if (d->n == 3) {
        d->pd = (d->buf[0] >> 1) & 3;
        d->code = ((uint16_t)d->buf[1] << 4) | (d->buf[2] >> 4);
        d->writes++;
        if (c == 3) {
            if (avr->cycle < d->busy_until)
                emit("@WARN t=%llu MCP4725 %c EEPROM written while busy\n", T, axis_name[a]);
            d->ee_code = d->code;
            d->ee_pd = d->pd;
            d->ee_writes++;
            d->busy_until = avr->cycle + F_CPU / 40;   /* 25 ms (datasheet typ.) */
        }
        d->n = 0;
        dac_report(a);
    }
}

static uint8_t dac_read_byte(int a)
{
    mcp4725_t *d = &dac[a];
    uint8_t r;
    switch (d->rd % 5) {
    case 0: r = (avr->cycle >= d->busy_until ? 0x80 : 0) | 0x40 | (d->pd << 1); break;
    case 1: r = (uint8_t)(d->code >> 4); break;
    case 2: r = (uint8_t)(d->code << 4); break;
    case 3: r = (uint8_t)((d->ee_pd << 5) | (d->ee_code >> 8)); break;
    default: r = (uint8_t)d->ee_code; break;
    }
    d->rd++;
    return r;
}

/* ------------------------------------------------------------------ bus */
/* Selected devices of the current transaction: bit 0 mux, 1..3 DACs, 8..13 mags. */
static uint32_t selected;
static int trace;
static unsigned long conflicts, nacks;

static uint32_t bus_match(uint8_t addr7)
{
    uint32_t s = 0;
    if (addr7 == 0x70)
        s |= 1;
    for (int a = 0; a < NDAC; a++)
        if (dac[a].present && dac[a].addr == addr7)
            s |= 2u << a;
    for (int k = 0; k < NMAG; k++)
        if (mag[k].present && (mux_ctrl & (1 << k)) && mag[k].addr == addr7)
            s |= 0x100u << k;
    return s;
}

static void bus_stop(void)
{
    if (selected & 1)
        mux_ctrl = mux_pending;                 /* TCA9548A: takes effect at STOP */
    for (int k = 0; k < NMAG; k++)
        if (selected & (0x100u << k)) {
            lis3mdl_t *m = &mag[k];
            if (m->reading) {
                m->reading = 0;
                if (m->pending_update) {
                    m->pending_update = 0;
                    lis_store_sample(m);
                }
            }
        }
    selected = 0;
}

static void twi_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    avr_twi_msg_irq_t v;
    v.u.v = value;
    uint8_t msg = v.u.twi.msg;
    if (trace)
        emit("@TWI t=%llu msg=0x%02X addr=0x%02X data=0x%02X sel=0x%X\n", T, msg, v.u.twi.addr,
             v.u.twi.data, selected);
    if (msg & TWI_COND_STOP)
        bus_stop();
    if (msg & TWI_COND_START) {
        if (selected)
            bus_stop();                          /* repeated START ends the phase */
        uint8_t addr7 = v.u.twi.addr >> 1, rd = v.u.twi.addr & 1;
        selected = bus_match(addr7);
        if (!selected) {
            nacks++;
            return;
        }
        for (int a = 0; a < NDAC; a++)
            if (selected & (2u << a)) {
                dac[a].n = 0;
                dac[a].rd = 0;
            }
        for (int k = 0; k < NMAG; k++)
            if (selected & (0x100u << k)) {
                mag[k].first = !rd;
                mag[k].reading = rd;
                if (rd)
                    mag[k].reads++;
            }
        avr_raise_irq(twi_in, avr_twi_irq_msg(TWI_COND_ACK, v.u.twi.addr, 1));
        return;
    }
    if (!selected)
        return;
    if (msg & TWI_COND_WRITE) {
        uint8_t b = v.u.twi.data;
        if (selected & 1) {
            mux_pending = b;
            mux_writes++;
        }
        for (int a = 0; a < NDAC; a++)
            if (selected & (2u << a))
                dac_write_byte(a, b);
        for (int k = 0; k < NMAG; k++)
            if (selected & (0x100u << k)) {
                lis3mdl_t *m = &mag[k];
                if (m->first) {                  /* sub-address */
                    m->ptr = b & 0x7F;
                    m->autoinc = b & 0x80;
                    m->first = 0;
                } else {
                    int ok = 0;
                    for (size_t i = 0; i < sizeof(lis_writable); i++)
                        ok |= lis_writable[i] == m->ptr;
                    if (ok && m->ptr < sizeof(m->reg)) {
                        m->reg[m->ptr] = b;
                        if (m->ptr == 0x20) {        /* new ODR: restart the sample clock */
                            avr_cycle_timer_cancel(avr, lis_odr_tick, m);
                            avr_cycle_timer_register(avr, (avr_cycle_count_t)(F_CPU / lis_odr_hz(m)),
                                                     lis_odr_tick, m);
                        }
                    } else {
                        m->bad_writes++;
                        emit("@WARN t=%llu LIS3MDL %d write to read-only 0x%02X\n", T, k, m->ptr);
                    }
                    if (m->autoinc)
                        m->ptr = (m->ptr + 1) & 0x3F;
                }
            }
        avr_raise_irq(twi_in, avr_twi_irq_msg(TWI_COND_ACK, v.u.twi.addr, 1));
    }
    if (msg & TWI_COND_READ) {
        uint8_t data = 0xFF;                     /* open drain: wired AND */
        int n = 0;
        if (selected & 1) {
            data &= mux_ctrl;
            n++;
        }
        for (int a = 0; a < NDAC; a++)
            if (selected & (2u << a)) {
                data &= dac_read_byte(a);
                n++;
            }
        for (int k = 0; k < NMAG; k++)
            if (selected & (0x100u << k)) {
                lis3mdl_t *m = &mag[k];
                uint8_t r = m->reg[m->ptr & 0x3F];
                if (m->ptr == 0x2D)
                    m->reg[0x27] = 0;            /* data read out: STATUS_REG clears */
                data &= r;
                if (m->autoinc)
                    m->ptr = (m->ptr + 1) & 0x3F;
                n++;
            }
        if (n > 1) {
            conflicts++;
            emit("@WARN t=%llu bus conflict: %d devices answered a read (mux=0x%02X)\n", T, n, mux_ctrl);
        }
        avr_raise_irq(twi_in, avr_twi_irq_msg(TWI_COND_READ, v.u.twi.addr, data));
    }
}

static void twi_status_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    if (trace)
        emit("@TWS t=%llu status=0x%02X\n", T, value);
}

/* ----------------------------------------------------------- pin watch */
static void mux_reset_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    if (!value)
        mux_ctrl = mux_pending = 0;              /* RESET low clears the switch */
}

typedef struct {
    const char *pin;
    uint8_t tccra, tccrb, ocr, ocrh, com_shift, ddr, port, bit;
    int timer;
} pwm_pin_t;
/* Thesis order +X -X +Y -Y +Z -Z on D6 D11 D10 D9 D5 D3. */
static const pwm_pin_t pins[6] = {
    {"D6", R_TCCR0A, R_TCCR0B, R_OCR0A, 0, 6, R_DDRD, R_PORTD, 6, 0},
    {"D11", R_TCCR2A, R_TCCR2B, R_OCR2A, 0, 6, R_DDRB, R_PORTB, 3, 2},
    {"D10", R_TCCR1A, R_TCCR1B, R_OCR1BL, R_OCR1BH, 4, R_DDRB, R_PORTB, 2, 1},
    {"D9", R_TCCR1A, R_TCCR1B, R_OCR1AL, R_OCR1AH, 6, R_DDRB, R_PORTB, 1, 1},
    {"D5", R_TCCR0A, R_TCCR0B, R_OCR0B, 0, 4, R_DDRD, R_PORTD, 5, 0},
    {"D3", R_TCCR2A, R_TCCR2B, R_OCR2B, 0, 4, R_DDRD, R_PORTD, 3, 2},
};

/* On-time of one pin in 1/den of a period, from the timer registers per the
 * ATmega328P datasheet (fast PWM: non-inverting duty (OCR+1)/(TOP+1), OCR = 0
 * a one-count spike, OCR = TOP always high; COM = 0: the PORT bit).
 * Returns the period in cycles (0 = not a PWM set-up this harness knows). */
static long pin_state(int k, int *num, int *den, char *mode, size_t mlen)
{
    const pwm_pin_t *p = &pins[k];
    uint8_t *d = avr->data;
    uint8_t a = d[p->tccra], b = d[p->tccrb];
    int com = (a >> p->com_shift) & 3;
    int wgm, top;
    long prescale;
    if (p->timer == 1) {
        wgm = (a & 3) | ((b >> 1) & 0x0C);
        top = (wgm == 5) ? 255 : -1;
    } else {
        wgm = (a & 3) | ((b >> 1) & 0x04);
        top = (wgm == 3) ? 255 : -1;
    }
    static const long ps01[8] = {0, 1, 8, 64, 256, 1024, 0, 0};
    static const long ps2[8] = {0, 1, 8, 32, 64, 128, 256, 1024};
    prescale = (p->timer == 2 ? ps2 : ps01)[b & 7];
    snprintf(mode, mlen, "wgm%d", wgm);
    *den = 256;
    if (!(d[p->ddr] & (1 << p->bit))) {
        *num = 0;                                /* input: the LED driver sees no drive */
        snprintf(mode, mlen, "input");
        return top > 0 ? prescale * (top + 1) : 0;
    }
    if (com == 0 || top < 0 || prescale == 0) {
        *num = (d[p->port] & (1 << p->bit)) ? 256 : 0;
        if (com != 0)
            snprintf(mode, mlen, "unsupported-wgm%d-com%d", wgm, com);
        return top > 0 ? prescale * (top + 1) : 0;
    }
    int ocr = d[p->ocr] | (p->ocrh ? d[p->ocrh] << 8 : 0);
    if (ocr > top)
        ocr = top;
    if (com == 2)
        *num = ocr + 1;
    else if (com == 3)
        *num = top - ocr;
    else
        *num = -1;                               /* toggle: not used by the firmware */
    return prescale * (top + 1);
}

static int last_num[6] = {-2, -2, -2, -2, -2, -2};
static long last_period[6] = {-2, -2, -2, -2, -2, -2};
static char last_mode[6][32];
static int last_en = -1;

static void report_outputs(int force)
{
    int num[6], den[6], changed = force;
    for (int k = 0; k < 6; k++) {
        char mode[32];
        long per = pin_state(k, &num[k], &den[k], mode, sizeof(mode));
        if (num[k] != last_num[k])
            changed = 1;
        if (force || per != last_period[k] || strcmp(mode, last_mode[k])) {
            emit("@PWM t=%llu pin=%s mode=%s period=%ld\n", T, pins[k].pin, mode, per);
            last_period[k] = per;
            snprintf(last_mode[k], sizeof(last_mode[k]), "%s", mode);
        }
        last_num[k] = num[k];
    }
    if (changed)
        emit("@LED t=%llu rx=%llu n=%d/%d,%d/%d,%d/%d,%d/%d,%d/%d,%d/%d\n", T,
             (unsigned long long)last_rx_cycle, num[0], den[0], num[1], den[1], num[2], den[2],
             num[3], den[3], num[4], den[4], num[5], den[5]);
    int en = (avr->data[R_DDRD] & 0x80) && (avr->data[R_PORTD] & 0x80);
    if (force || en != last_en) {
        emit("@EN t=%llu rx=%llu coil_enable=%d\n", T, (unsigned long long)last_rx_cycle, en);
        last_en = en;
    }
    if (force)
        for (int a = 0; a < NDAC; a++)
            if (dac[a].present)
                dac_report(a);
}

/* -------------------------------------------------------- UART <-> pty */
/* The firmware's UART0 on a pseudo-terminal, pumped from the simulation
 * thread itself (no second thread): host bytes wait in rxq until the UART's
 * input FIFO has room (its XON/XOFF IRQs), firmware bytes go straight out. */
static int pty_master = -1, pty_slave = -1;
static char pty_name[128];
static uint8_t rxq[8192];
static size_t rxq_head, rxq_len;
static int uart_full;
static avr_irq_t *uart_in;
static unsigned long pty_tx_dropped, uart_bytes_in, uart_bytes_out;

static void uart_pump(void)
{
    while (!uart_full && rxq_len) {
        uint8_t b = rxq[rxq_head];
        rxq_head = (rxq_head + 1) % sizeof(rxq);
        rxq_len--;
        uart_bytes_in++;
        last_rx_cycle = avr->cycle;
        avr_raise_irq(uart_in, b);          /* may raise XOFF at once */
    }
}

static void uart_out_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    uint8_t b = (uint8_t)value;
    uart_bytes_out++;
    if (write(pty_master, &b, 1) != 1)
        pty_tx_dropped++;                   /* nobody reading: the pty buffer is full */
}

static void uart_xon_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    uart_full = 0;
    uart_pump();
}

static void uart_xoff_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    uart_full = value != 0;
}

static void pty_poll(void)
{
    while (rxq_len < sizeof(rxq)) {
        size_t tail = (rxq_head + rxq_len) % sizeof(rxq);
        size_t room = sizeof(rxq) - rxq_len;
        if (room > sizeof(rxq) - tail)
            room = sizeof(rxq) - tail;
        ssize_t r = read(pty_master, rxq + tail, room);
        if (r <= 0)
            break;
        rxq_len += (size_t)r;
    }
    uart_pump();
}

static void pty_open(void)
{
    if (openpty(&pty_master, &pty_slave, pty_name, NULL, NULL) < 0) {
        fprintf(stderr, "testbed_sim: openpty: %s\n", strerror(errno));
        exit(1);
    }
    struct termios tio;
    tcgetattr(pty_master, &tio);
    cfmakeraw(&tio);
    tcsetattr(pty_master, TCSANOW, &tio);
    tcgetattr(pty_slave, &tio);
    cfmakeraw(&tio);
    tcsetattr(pty_slave, TCSANOW, &tio);
    fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
    /* pty_slave stays open, so the host may close and reopen the port. */
    uint32_t f = 0;                          /* no stdio echo of UART bytes */
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &f);
    f &= ~AVR_UART_FLAG_STDIO;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &f);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), uart_xon_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), uart_xoff_hook,
                            NULL);
}

/* ------------------------------------------------------ stdin, pacing */
static double speed = 1.0;
static struct timespec wall0;
static double pace_wall0;
static avr_cycle_count_t pace_cycle0;
static char *eeprom_path;
static int quit;

static double wall_now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (t.tv_sec - wall0.tv_sec) + 1e-9 * (t.tv_nsec - wall0.tv_nsec);
}

static void command(char *line)
{
    int k;
    double x, y, z;
    if (sscanf(line, "FIELD %d %lf %lf %lf", &k, &x, &y, &z) == 4 && k >= 0 && k < NMAG) {
        mag[k].field_uT[0] = x;
        mag[k].field_uT[1] = y;
        mag[k].field_uT[2] = z;
    } else if (sscanf(line, "UNPLUG %d", &k) == 1 && k >= 0 && k < NMAG) {
        mag[k].present = 0;
    } else if (sscanf(line, "PLUG %d", &k) == 1 && k >= 0 && k < NMAG) {
        if (!mag[k].present) {
            lis_reset(&mag[k]);                  /* a freshly powered sensor */
            mag[k].present = 1;
        }
    } else if (!strncmp(line, "STATUS", 6)) {
        report_outputs(1);
        emit("@STATS t=%llu slept=%llu uart_in=%lu uart_out=%lu pty_tx_dropped=%lu rx_queued=%lu "
             "mux=0x%02X mux_writes=%lu nacks=%lu conflicts=%lu", T, slept_cycles, uart_bytes_in, uart_bytes_out,
             pty_tx_dropped, (unsigned long)rxq_len, mux_ctrl, mux_writes, nacks, conflicts);
        for (int i = 0; i < NMAG; i++)
            emit(" mag%d_reads=%lu mag%d_samples=%lu mag%d_bad_writes=%lu", i, mag[i].reads, i,
                 mag[i].samples, i, mag[i].bad_writes);
        for (int a = 0; a < NDAC; a++)
            emit(" dac%c_writes=%lu dac%c_ee_writes=%lu", axis_name[a], dac[a].writes, axis_name[a],
                 dac[a].ee_writes);
        emit("\n");
    } else if (!strncmp(line, "QUIT", 4)) {
        quit = 1;
    } else if (line[0]) {
        emit("@WARN t=%llu unknown command: %s\n", T, line);
    }
}

static char inbuf[1024];
static size_t inlen;

static void poll_stdin(void)
{
    for (;;) {
        ssize_t r = read(0, inbuf + inlen, sizeof(inbuf) - 1 - inlen);
        if (r == 0) {
            quit = 1;                            /* the parent went away */
            return;
        }
        if (r < 0)
            return;
        inlen += r;
        inbuf[inlen] = 0;
        char *nl;
        while ((nl = strchr(inbuf, '\n'))) {
            *nl = 0;
            command(inbuf);
            size_t used = nl + 1 - inbuf;
            memmove(inbuf, nl + 1, inlen - used + 1);
            inlen -= used;
        }
        if (inlen == sizeof(inbuf) - 1)
            inlen = 0;
    }
}

/* Every simulated millisecond: outputs, commands, and pacing to wall time. */
static avr_cycle_count_t tick(avr_t *a, avr_cycle_count_t when, void *param)
{
    pty_poll();
    report_outputs(0);
    poll_stdin();
    if (speed > 0) {
        /* Never faster than `speed`; when the host cannot keep up, simulated
         * time falls behind and is not made up later in a burst. */
        double ahead = ((double)avr->cycle - pace_cycle0) / F_CPU / speed - (wall_now() - pace_wall0);
        if (ahead > 0.002)
            usleep((useconds_t)(ahead * 1e6));
        else if (ahead < -0.020) {
            pace_cycle0 = avr->cycle;
            pace_wall0 = wall_now();
        }
    }
    return when + F_CPU / 1000;
}

/* simavr 1.6 marks the TWI vector raise_sticky and so never clears TWINT when
 * the firmware writes a one to it (datasheet 21.9.2: "The TWINT Flag must be
 * cleared by software by writing a logic one to it"); a polled TWI master then
 * reads every status too early.  simavr fixed this after 1.6; this write hook,
 * chained after simavr's own TWCR handler, applies the datasheet rule. */
#define R_TWCR 0xBC
#define TWINT_BIT 7
static void twcr_write_hook(avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
    if (v & (1 << TWINT_BIT))
        a->data[R_TWCR] &= (uint8_t)~(1 << TWINT_BIT);
}

static void no_sleep(avr_t *a, avr_cycle_count_t how_long) { (void)a; slept_cycles += how_long; }

static void eeprom_io(int save)
{
    if (!eeprom_path)
        return;
    static uint8_t ee[1024];
    avr_eeprom_desc_t d = {.ee = ee, .offset = 0, .size = sizeof(ee)};
    if (save) {
        avr_ioctl(avr, AVR_IOCTL_EEPROM_GET, &d);    /* simavr 1.6 returns -1 even on success */
        FILE *f = fopen(eeprom_path, "wb");
        if (f) {
            fwrite(d.ee, 1, sizeof(ee), f);
            fclose(f);
        }
    } else {
        FILE *f = fopen(eeprom_path, "rb");
        if (!f)
            return;
        size_t n = fread(ee, 1, sizeof(ee), f);
        fclose(f);
        if (n == sizeof(ee))
            avr_ioctl(avr, AVR_IOCTL_EEPROM_SET, &d);
    }
}

static void usage(void)
{
    fprintf(stderr, "usage: testbed_sim FIRMWARE.elf [--speed S] [--mag-addr K=0x1E] [--no-mag K] "
                    "[--no-dac A] [--dac-eeprom CODE] [--eeprom FILE]\n");
    exit(2);
}

int main(int argc, char **argv)
{
    const char *fw = NULL;
    int dac_ee = 0;
    uint8_t mag_addr[NMAG], mag_on[NMAG], dac_on[NDAC];
    for (int k = 0; k < NMAG; k++) {
        mag_addr[k] = 0x1C;
        mag_on[k] = 1;
    }
    for (int a = 0; a < NDAC; a++)
        dac_on[a] = 1;
    for (int i = 1; i < argc; i++) {
        int k;
        unsigned int v;
        if (!strcmp(argv[i], "--speed") && i + 1 < argc)
            speed = atof(argv[++i]);
        else if (!strcmp(argv[i], "--mag-addr") && i + 1 < argc && sscanf(argv[++i], "%d=%x", &k, &v) == 2
                 && k >= 0 && k < NMAG && (v == 0x1C || v == 0x1E))
            mag_addr[k] = v;
        else if (!strcmp(argv[i], "--no-mag") && i + 1 < argc && (k = atoi(argv[++i])) >= 0 && k < NMAG)
            mag_on[k] = 0;
        else if (!strcmp(argv[i], "--no-dac") && i + 1 < argc && (k = atoi(argv[++i])) >= 0 && k < NDAC)
            dac_on[k] = 0;
        else if (!strcmp(argv[i], "--dac-eeprom") && i + 1 < argc)
            dac_ee = atoi(argv[++i]) & 0xFFF;
        else if (!strcmp(argv[i], "--eeprom") && i + 1 < argc)
            eeprom_path = argv[++i];
        else if (argv[i][0] != '-' && !fw)
            fw = argv[i];
        else
            usage();
    }
    if (!fw)
        usage();

    elf_firmware_t f;
    memset(&f, 0, sizeof(f));
    if (elf_read_firmware(fw, &f) != 0) {
        fprintf(stderr, "testbed_sim: cannot read %s\n", fw);
        return 1;
    }
    strcpy(f.mmcu, "atmega328p");
    f.frequency = F_CPU;
    avr = avr_make_mcu_by_name(f.mmcu);
    if (!avr) {
        fprintf(stderr, "testbed_sim: simavr has no atmega328p\n");
        return 1;
    }
    avr_init(avr);
    avr->log = LOG_WARNING;
    avr_load_firmware(avr, &f);
    avr->sleep = no_sleep;               /* pacing is done by tick() */
    eeprom_io(0);

    for (int k = 0; k < NMAG; k++) {
        lis_reset(&mag[k]);
        mag[k].present = mag_on[k];
        mag[k].addr = mag_addr[k];
        avr_cycle_timer_register(avr, F_CPU / 80 + 997 * k, lis_odr_tick, &mag[k]);
    }
    static const uint8_t dac_addrs[NDAC] = {0x60, 0x61, 0x62};
    for (int a = 0; a < NDAC; a++) {
        dac[a].present = dac_on[a];
        dac[a].addr = dac_addrs[a];
        dac[a].ee_code = dac[a].code = dac_ee;   /* power-on: DAC loads its EEPROM */
    }

    avr_register_io_write(avr, R_TWCR, twcr_write_hook, NULL);
    twi_in = avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), twi_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_STATUS), twi_status_hook,
                            NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 4), mux_reset_hook, NULL);

    pty_open();

    trace = getenv("TESTBED_SIM_TRACE") != NULL;
    if (getenv("TESTBED_SIM_SIMAVR_TRACE"))
        avr->log = LOG_TRACE;
    fcntl(0, F_SETFL, fcntl(0, F_GETFL) | O_NONBLOCK);
    clock_gettime(CLOCK_MONOTONIC, &wall0);
    avr_cycle_timer_register(avr, F_CPU / 1000, tick, NULL);
    emit("@READY pty=%s f_cpu=%lu\n", pty_name, F_CPU);

    while (!quit) {
        int state = avr_run(avr);
        if (state == cpu_Done || state == cpu_Crashed) {
            emit("@WARN t=%llu cpu stopped (state %d)\n", T, state);
            break;
        }
    }
    eeprom_io(1);
    emit("@EXIT t=%llu\n", T);
    return 0;
}
