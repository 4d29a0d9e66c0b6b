# CIRCUITPY/boot.py: runs once before code.py.
#
# The flight code writes its configuration atomically (adcs.config.save) and
# needs a writable filesystem, but CircuitPython lets only one side write: the
# USB host or the code.  Default (development): the drive stays writable from
# USB, the code's writes fail gracefully (config.save raises OSError, which the
# caller logs).  Flight: create a file named ``flight`` at the drive root (adcs
# deploy --flight does it); then the code gets write access and the host sees a
# read-only drive.  Delete ``flight`` from the REPL (``import os;
# os.remove('/flight')`` after ``storage.remount('/', readonly=False)``) to go
# back.
#
# USB: the REPL (console) and a second CDC serial channel, usb_cdc.data, which carries the
# binary telemetry beacons (adcs/beacon.py; the ground's adcs monitor reads both).  The host
# sees two serial ports, "CircuitPython CDC control" (REPL) and "CircuitPython CDC2 control"
# (data); the change takes effect when the board re-enumerates after this boot.py.
try:
    import usb_cdc

    usb_cdc.enable(console=True, data=True)
except ImportError:  # not on CircuitPython
    pass

try:
    import os
    import storage

    try:
        os.stat("/flight")
        flight = True
    except OSError:
        flight = False
    if flight:
        storage.remount("/", readonly=False)
except ImportError:  # not on CircuitPython
    pass
