"""CircuitPython ``board`` stand-in: PyCubed mainboard v05 pin names (pycubed_v05 pins.c)."""

import microcontroller as _mc

board_id = "pycubed_v05"

_p = _mc.pin
SCK = _p.PA13
MOSI = _p.PA12
MISO = _p.PA14
SD_CS = _p.PA27
RELAY_A = _p.PB15
BURN1 = _p.PB31
BURN2 = _p.PA15
DAC0 = _p.PA02
EN_RF = _p.PA04
AIN5 = _p.PA05
BATTERY = _p.PA06
L1PROG = _p.PA07
CHRG = _p.PB08
PA16 = _p.PA16
PA17 = _p.PA17
VBUS_RST = _p.PA18
PA19 = _p.PA19
PA20 = _p.PA20
PA22 = _p.PA22
PB16 = _p.PB16
PB17 = _p.PB17
PB22 = _p.PB22
PB23 = _p.PB23
RF1_RST = _p.PB00
RF1_CS = _p.PB30
RF1_IO4 = _p.PB04
RF1_IO0 = _p.PB05
RF2_IO0 = _p.PB06
RF2_IO4 = _p.PB07
RF2_CS = _p.PB09
RF2_RST = _p.PB14
EN_GPS = _p.PB01
TX = _p.PB02
RX = _p.PB03
TX2 = _p.PA17
RX2 = _p.PA16
SDA = _p.PB12
SCL = _p.PB13
SCL2 = _p.PA16
SDA2 = _p.PA17
WDT_WDI = _p.PA23
NEOPIXEL = _p.PA21

_singletons = {}


def I2C():
    """The board's default I2C bus (SCL, SDA), a singleton."""
    i = _singletons.get("i2c")
    if i is None or getattr(i, "_deinited", False):   # as on the device: a new one after deinit()
        import busio
        i = _singletons["i2c"] = busio.I2C(SCL, SDA)
    return i


def SPI():
    s = _singletons.get("spi")
    if s is None or getattr(s, "_deinited", False):
        import busio
        s = _singletons["spi"] = busio.SPI(SCK, MOSI, MISO)
    return s


def UART():
    if "uart" not in _singletons:
        import busio
        _singletons["uart"] = busio.UART(TX, RX)
    return _singletons["uart"]


del _p
