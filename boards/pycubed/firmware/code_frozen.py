# CIRCUITPY/code.py for the pycubed_adcs firmware, whose flight code is frozen in
# (boards/pycubed/firmware/README.md): firmware/code.py is frozen as adcs_main
# (a frozen module named "code" would be this file importing itself).
import adcs_main

adcs_main.main()
