"""adafruit_bus_device (built into the pycubed_v05 CircuitPython build) stand-in."""
