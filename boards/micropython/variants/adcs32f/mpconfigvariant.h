// Unix-port variant "adcs32f": adcs32 with the flight code frozen in, as the pycubed_adcs
// CircuitPython firmware freezes it (boards/pycubed/firmware/).  Same configuration as adcs32.
#include "../adcs32/mpconfigvariant.h"
