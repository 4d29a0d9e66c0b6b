# Import-only ulab stand-in for the MicroPython unix port (boards/twin/mpy_import.py).
# It lets flight-module top levels execute and nothing more: every attribute is one
# inert object that can be called, indexed and attributed.  On the device ulab is in
# firmware and costs no heap; this costs a few hundred bytes, counted in the baseline.
