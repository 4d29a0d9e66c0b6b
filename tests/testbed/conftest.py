"""Fixtures for the testbed tests: the real firmware image in simavr.

`make test` builds it first (the testbed-fw target); run alone, the first
fixture use runs `make testbed-fw`, which installs Debian's gcc-avr, avr-libc
and simavr when they are missing.  These tests are never skipped: without the
toolchain they fail, naming what `make testbed-fw` could not do.
"""
import pytest

from ground.hitl_link import TestbedLink
from ground.hitl_sim import TestbedSim, ensure_built


@pytest.fixture(scope="session")
def built():
    ensure_built()


@pytest.fixture(scope="module")
def sim(built):
    s = TestbedSim(build=False)
    yield s
    s.close()


@pytest.fixture
def link(sim):
    """A fresh session (HELLO resets every output) kept alive by heartbeats."""
    lk = TestbedLink(sim.pty, reply_timeout=20.0)
    lk.hello(link_timeout_ms=1000)
    lk.start_heartbeat(0.05)
    yield lk
    lk.close()
