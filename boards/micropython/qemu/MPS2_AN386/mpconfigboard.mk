# MicroPython ports/qemu board: ARM MPS2 with the AN386 FPGA image (Cortex-M4 with FPU),
# QEMU machine mps2-an386.  Same memory map and peripherals as the port's MPS2_AN385
# (Cortex-M3), plus the single-precision FPU that the PyCubed's SAMD51 (Cortex-M4F) has.
# Used by boards/micropython/qemu/build.sh as BOARD_DIR (the port has no AN386 board in v1.25.0).
QEMU_ARCH = arm
QEMU_MACHINE = mps2-an386

CFLAGS += -mthumb -mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard
CFLAGS += -DQEMU_SOC_MPS2
CFLAGS += -DMICROPY_HW_MCU_NAME='"Cortex-M4F"'

LDSCRIPT = mcu/arm/mps2.ld

SRC_BOARD_O = shared/runtime/gchelper_native.o shared/runtime/gchelper_thumb2.o

# frozen native code (none today) would be built for the M4F
MPY_CROSS_FLAGS += -march=armv7emsp
