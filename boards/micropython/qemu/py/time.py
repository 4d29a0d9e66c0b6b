# time: the part of CircuitPython's time module the flight code uses, for the ports/qemu build
# (whose own time module is compiled out: MICROPY_PY_TIME 0).  The clock is qclock: virtual
# nanoseconds of QEMU's -icount clock, i.e. guest instructions (boards/micropython/qemu/README.md).
import qclock


def monotonic_ns():
    return qclock.ns()


def monotonic():
    return qclock.ns() / 1e9


def sleep(seconds):
    # nothing to wait for on the emulator; the synthetic board advances time itself
    if seconds < 0:
        raise ValueError("sleep length must be non-negative")
