# Test-only ulab stand-in for the MicroPython unix port (tests/firmware/test_igrf_robust.py):
# numpy.zeros / ones give plain float arrays that can be indexed and assigned, enough for the
# IGRF coefficient loader and constructor to run for real (parsing, checks, exceptions) under
# MicroPython, which has no ulab.  Not a ulab: no arithmetic.
