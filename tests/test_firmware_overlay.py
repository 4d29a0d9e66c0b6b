"""The pycubed_adcs firmware overlay (boards/pycubed/firmware/): the staged frozen set is the
whole flight code, its data file stays on the drive, and the CircuitPython modules the overlay
turns off to make room in flash are ones the flight code never imports."""
import ast
import os
import re
import subprocess

import pytest

from ground import firmware_stage as FS
from tests.twin import flightlint

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FW = os.path.join(REPO, "boards", "pycubed", "firmware")


def test_staged_frozen_set_is_the_whole_flight_code(tmp_path):
    """...but the fallback modules the image has no use for: the pure-Python SHA-256
    (adcs/sha256_soft.py) while adcs_frozen.mk turns hashlib on; --with-fallbacks (the QEMU
    image's benchmarks) keeps it."""
    out = str(tmp_path / "frozen")
    files = FS.stage(out)
    want = {"adcs/" + f for f in os.listdir(os.path.join(REPO, "firmware", "lib", "adcs")) if f.endswith(".py")}
    want |= {f for f in os.listdir(os.path.join(REPO, "boards", "pycubed")) if f.endswith(".py")}
    want.add("adcs_main.py")
    assert FS.not_frozen() == ["sha256_soft.py"]
    assert set(files) == want - {"adcs/sha256_soft.py"}
    assert set(FS.stage(str(tmp_path / "all"), fallbacks=True)) == want
    assert not os.path.exists(os.path.join(out, "adcs", "igrf14.txt"))     # read from /lib/adcs on the drive
    with open(os.path.join(REPO, "firmware", "code.py")) as a, open(os.path.join(out, "adcs_main.py")) as b:
        assert a.read() == b.read()
    # the drive's code.py for this firmware imports the frozen adcs_main and runs it
    tree = ast.parse(open(os.path.join(FW, "code_frozen.py")).read())
    assert any(isinstance(n, ast.Import) and n.names[0].name == "adcs_main" for n in tree.body)
    # staging twice starts from scratch (no stale module survives)
    open(os.path.join(out, "stale.py"), "w").close()
    FS.stage(out)
    assert not os.path.exists(os.path.join(out, "stale.py"))


def _disabled_modules():
    names = []
    for line in open(os.path.join(FW, "adcs_frozen.mk")):
        m = re.match(r"\s*CIRCUITPY_([A-Z0-9_]+)\s*=\s*0\s*$", line)
        if m:
            names.append(m.group(1).lower())
    return names


def test_overlay_turns_off_only_modules_the_flight_code_does_not_import():
    off = _disabled_modules()
    assert "audiomp3" in off and "msgpack" in off and len(off) >= 10
    used = set()
    for rel in flightlint.flight_files():
        for node in ast.walk(ast.parse(open(os.path.join(REPO, rel)).read())):
            if isinstance(node, ast.Import):
                used |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                used.add(node.module.split(".")[0])
    assert {"board", "busio", "ulab"} <= used
    assert not (set(off) & used), sorted(set(off) & used)


def test_overlay_turns_hashlib_on_and_the_flight_uses_circuitpythons_api(tmp_path):
    """hashlib is on in pycubed_adcs (telecommand MAC in C); adcs/sha256.py calls it the way
    CircuitPython's binding is spelt (hashlib.new(name), update, digest), and falls back to its
    pure-Python engine without it."""
    on = [ln.split("=")[1].strip() for ln in open(os.path.join(FW, "adcs_frozen.mk"))
          if re.match(r"\s*CIRCUITPY_HASHLIB\s*=", ln)]
    assert on == ["1"]
    src = open(os.path.join(REPO, "firmware", "lib", "adcs", "sha256.py")).read()
    # the lint allows it only guarded, so the stock image (no hashlib) still runs the code
    assert flightlint.lint_file(os.path.join(REPO, "firmware", "lib", "adcs", "sha256.py")) == []
    assert "try:\n    import hashlib as _hashlib\nexcept ImportError:" in src
    assert 'getattr(h, "new", None)' in src and 'f("sha256")' in src and ".update(" in src and ".digest()" in src
    bare = tmp_path / "bare.py"
    bare.write_text("import hashlib\n")
    assert "guard it with try/except ImportError" in flightlint.lint_file(str(bare))[0]


def test_build_script_refuses_a_folder_that_is_not_circuitpython(tmp_path):
    r = subprocess.run(["bash", os.path.join(FW, "build.sh"), str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 2
    assert "not a CircuitPython checkout" in r.stderr
    assert not os.listdir(tmp_path)                 # nothing written
