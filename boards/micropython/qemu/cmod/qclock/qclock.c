// qclock: a clock that counts guest instructions, for the cycle-time benchmark
// (boards/micropython/qemu/README.md, ground/benchmarks/bench_cycles.py).
//
// QEMU runs this image with `-icount shift=0`: the virtual clock advances exactly 1 ns per
// executed guest instruction.  The MPS2's CMSDK APB timer 0 (0x40000000) is clocked from the
// 25 MHz SYSCLK, i.e. one timer tick per 40 virtual ns = 40 instructions.  The 32-bit down
// counter is extended to 64 bits here (it wraps after 2^32 ticks = 171.8 G instructions; reads
// are far more frequent).  qclock.spin(n) executes a loop of exactly 2 instructions per
// iteration, so a measured slope of 2 instructions per iteration validates the conversion.
//
// Also: __wrap_mp_semihosting_init enables the Cortex-M4F FPU (CPACR CP10/CP11 full access)
// before the port's _start continues; see micropython.mk.
#include <stdint.h>

#include "py/runtime.h"
#include "py/obj.h"

#define QCLOCK_TIMER_BASE   (0x40000000u)
#define QCLOCK_TIMER_CTRL   (*(volatile uint32_t *)(QCLOCK_TIMER_BASE + 0x0))
#define QCLOCK_TIMER_VALUE  (*(volatile uint32_t *)(QCLOCK_TIMER_BASE + 0x4))
#define QCLOCK_TIMER_RELOAD (*(volatile uint32_t *)(QCLOCK_TIMER_BASE + 0x8))
#define QCLOCK_TICK_NS      (40)     // 1 / 25 MHz
#define SCB_CPACR           (*(volatile uint32_t *)0xE000ED88u)

void __real_mp_semihosting_init(void);
void __wrap_mp_semihosting_init(void);
void __wrap_mp_semihosting_init(void) {
    SCB_CPACR |= (0xFu << 20);       // CP10, CP11: full access
    __asm volatile ("dsb\n\tisb" ::: "memory");
    __real_mp_semihosting_init();
}

static uint32_t qclock_last;
static uint64_t qclock_acc;
static int qclock_started;

static uint64_t qclock_ticks_u64(void) {
    if (!qclock_started) {
        QCLOCK_TIMER_CTRL = 0;
        QCLOCK_TIMER_RELOAD = 0xffffffffu;
        QCLOCK_TIMER_VALUE = 0xffffffffu;
        QCLOCK_TIMER_CTRL = 1;       // enable, no interrupt
        qclock_last = 0xffffffffu;
        qclock_acc = 0;
        qclock_started = 1;
    }
    uint32_t v = QCLOCK_TIMER_VALUE;
    qclock_acc += (uint32_t)(qclock_last - v);     // down counter, modulo 2^32
    qclock_last = v;
    return qclock_acc;
}

// qclock.ticks() -> int: 25 MHz timer ticks since the first call
static mp_obj_t qclock_ticks(void) {
    return mp_obj_new_int_from_ull(qclock_ticks_u64());
}
static MP_DEFINE_CONST_FUN_OBJ_0(qclock_ticks_obj, qclock_ticks);

// qclock.ns() -> int: virtual nanoseconds (= guest instructions under -icount shift=0)
static mp_obj_t qclock_ns(void) {
    return mp_obj_new_int_from_ull(qclock_ticks_u64() * QCLOCK_TICK_NS);
}
static MP_DEFINE_CONST_FUN_OBJ_0(qclock_ns_obj, qclock_ns);

// qclock.spin(n): a loop of exactly 2 instructions (subs, bne) per iteration, n >= 1
static mp_obj_t qclock_spin(mp_obj_t n_in) {
    mp_int_t n = mp_obj_get_int(n_in);
    if (n < 1) {
        mp_raise_ValueError(MP_ERROR_TEXT("spin count must be >= 1"));
    }
    uint32_t k = (uint32_t)n;
    __asm volatile (
        "1: subs %0, %0, #1\n\t"
        "bne 1b\n\t"
        : "+r" (k) : : "cc");
    return mp_const_none;
}
static MP_DEFINE_CONST_FUN_OBJ_1(qclock_spin_obj, qclock_spin);

static const mp_rom_map_elem_t qclock_module_globals_table[] = {
    { MP_ROM_QSTR(MP_QSTR___name__), MP_ROM_QSTR(MP_QSTR_qclock) },
    { MP_ROM_QSTR(MP_QSTR_ticks), MP_ROM_PTR(&qclock_ticks_obj) },
    { MP_ROM_QSTR(MP_QSTR_ns), MP_ROM_PTR(&qclock_ns_obj) },
    { MP_ROM_QSTR(MP_QSTR_spin), MP_ROM_PTR(&qclock_spin_obj) },
    { MP_ROM_QSTR(MP_QSTR_TICK_NS), MP_ROM_INT(QCLOCK_TICK_NS) },
};
static MP_DEFINE_CONST_DICT(qclock_module_globals, qclock_module_globals_table);

const mp_obj_module_t qclock_user_cmodule = {
    .base = { &mp_type_module },
    .globals = (mp_obj_dict_t *)&qclock_module_globals,
};

MP_REGISTER_MODULE(MP_QSTR_qclock, qclock_user_cmodule);
