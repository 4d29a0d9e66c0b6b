"""``micropython`` stand-in: only ``const`` (what CircuitPython flight code uses)."""


def const(expr):
    return expr
