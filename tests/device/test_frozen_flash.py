"""The frozen flight code fits the PyCubed image's flash (issue 10: "the whole set still fits the
firmware image").  The staged set (ground/firmware_stage.py) is frozen with MicroPython 1.25's
makemanifest and compiled for the Cortex-M4F (ground/benchmarks/bench_frozen_flash.py); the
CircuitPython image measured at d1907c8 (447,256 B of the 488 KiB region) plus the growth of the
frozen code since then must leave room for CIRCUITPY_HASHLIB (mbedtls SHA-256, a few KB) and a
margin.  Needs the QEMU build (`make device-qemu`; `make test` builds it first)."""
import os
import subprocess
import tempfile

import pytest

from ground import firmware_stage
from ground.benchmarks import bench_frozen_flash as B

# measured 2026-12-17: 154,181 B at cf4d9dd (110,691 B at d1907c8): the image about 9.0 KB short of full
MARGIN_B = 6 * 1024


def test_the_frozen_flight_code_leaves_room_in_the_image():
    if not os.path.exists(os.path.join(B.BUILD, "genhdr")):
        pytest.fail("%s missing: build it with `make device-qemu` (make test does)" % B.BUILD)
    with tempfile.TemporaryDirectory() as tmp:
        head = os.path.join(tmp, "head")
        os.makedirs(head)
        staged = os.path.join(head, "staged")
        firmware_stage.stage(staged)
        text, sizes = B.frozen_size(staged, head)
        base = os.path.join(tmp, "base")
        os.makedirs(base)
        try:
            btext, _ = B.frozen_size(B._stage_at(B.IMAGE_COMMIT, base), base)
        except subprocess.CalledProcessError:          # a shallow clone without that commit
            btext = B.IMAGE_COMMIT_FROZEN_B
    assert 50000 < btext < text, (btext, text)         # both really compiled, and the code grew
    used = B.IMAGE_USED_B + (text - btext)
    assert used <= B.REGION_B - MARGIN_B, (
        "the frozen flight code (%d B, %+d B since %s) would fill the image to %d of %d B, less than %d B free"
        % (text, text - btext, B.IMAGE_COMMIT, used, B.REGION_B, MARGIN_B))
