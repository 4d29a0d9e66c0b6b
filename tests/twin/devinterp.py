"""The device interpreter for tests (boards/micropython/, built by ``make device``, which
``make test`` runs first).  A device-side test must run in CI: when the build is missing it fails
there (CI=true) and skips elsewhere with the command that builds it."""
import os

import pytest

from boards.micropython import interp


def device_exe(frozen=False):
    """Path of the built adcs32 (or adcs32f) interpreter; fail in CI, skip locally, if absent."""
    exe = interp.exe(frozen=frozen)
    if exe is None:
        msg = "device interpreter not built (%s): %s" % (
            "micropython-frozen" if frozen else "micropython", interp.BUILD_HINT)
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    return exe
