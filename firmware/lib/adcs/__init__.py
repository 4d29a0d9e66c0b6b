# PyCubed ADCS flight software (CircuitPython + ulab 6.5.3, float32).
#
# Modules are imported directly (``import adcs.quat``, ``from adcs.sqrkf import
# SqrtKF``); this package file deliberately imports nothing, so that importing
# one module does not pay the heap for the others.
#
# Conventions (boards/README.md): scalar-first quaternions mapping body ->
# inertial, ``v_N = Q(q) v_B``; SI-ish units (uT, rad/s, km, A m^2).
pass
