"""CircuitPython ``nvm`` stand-in: ``ByteArray`` is the type of ``microcontroller.nvm``."""

import microcontroller as _mc

ByteArray = type(_mc.nvm)
