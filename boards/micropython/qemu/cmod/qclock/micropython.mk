# qclock: instruction clock and FPU start-up for the ports/qemu MPS2_AN386 build
# (boards/micropython/qemu/README.md).
QCLOCK_MOD_DIR := $(USERMOD_DIR)
SRC_USERMOD_C += $(QCLOCK_MOD_DIR)/qclock.c
# The port's startup code (mcu/arm/startup.c) never enables the FPU: the first hard-float
# instruction would fault.  _start calls mp_semihosting_init() first, so qclock.c wraps it
# to switch the FPU on before anything else runs (the vendored sources stay unmodified).
LDFLAGS += -Wl,--wrap=mp_semihosting_init
