# Unix-port variant "adcs32" (see mpconfigvariant.h and boards/micropython/README.md).
# 32-bit pointers and words, as on the SAMD51 (needs Debian's gcc-multilib).
MICROPY_FORCE_32BIT = 1
# IEEE single-precision arithmetic in SSE registers, as the Cortex-M4F's FPU does it; the i386
# default (x87) would keep float32 intermediates in 80-bit registers.  No FMA (no -mfma).
CFLAGS_EXTRA += -msse2 -mfpmath=sse
# Nothing frozen in this variant (adcs32f freezes the flight code).
FROZEN_MANIFEST =
# Unix-only modules the board does not have and that need host libraries.
MICROPY_PY_BTREE = 0
MICROPY_PY_FFI = 0
MICROPY_PY_SOCKET = 0
MICROPY_PY_THREAD = 0
MICROPY_PY_SSL = 0
MICROPY_PY_TERMIOS = 0
MICROPY_USE_READLINE = 0
MICROPY_VFS_FAT = 0
MICROPY_VFS_LFS1 = 0
MICROPY_VFS_LFS2 = 0
