"""Flight-code tests run on the strict twin: shim + firmware/lib at the front of sys.path.

Fixtures for flight-code tests:

* ``sim_clock``: a simulated ``boards.twin.shimpath.Clock`` (t = 0 at power-on) with
  ``time.monotonic_ns/monotonic/sleep/time`` patched to follow it for the test.
* ``i2c_fakes``: the ``busio`` module with every fake device detached after the test
  (attach with ``i2c_fakes.attach_i2c(board.SCL, board.SDA, i2c_fakes.RegisterDevice(0x68))``).
* ``heap_limit``: call ``heap_limit(nbytes)`` to make ulab allocations raise MemoryError
  once more than ``nbytes`` (beyond what is live now) would be live, for the rest of the test.
* ``drive``: a temporary CIRCUITPY drive (pathlib.Path); device paths such as
  ``/adcs_config.json`` or ``/sd/log.txt`` refer to it during the test.
"""

import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from boards.twin import heap, shimpath  # noqa: E402

shimpath.activate()


@pytest.fixture
def sim_clock():
    clk = shimpath.Clock(simulated=True)
    with shimpath.patched_time(clk):
        yield clk


@pytest.fixture
def i2c_fakes():
    import busio
    busio.detach_all()
    yield busio
    busio.detach_all()


@pytest.fixture
def heap_limit():
    old = heap.set_limit(None)
    heap.set_limit(old)
    yield lambda nbytes: heap.set_limit(heap.live_bytes() + int(nbytes))
    heap.set_limit(old)


@pytest.fixture
def drive(tmp_path):
    root = tmp_path / "CIRCUITPY"
    root.mkdir()
    with shimpath.circuitpy_drive(str(root)):
        yield root
