"""`python -m boards.twin.run` (make twin-run) and running pure-Python flight modules
under the real MicroPython 1.29 interpreter."""

import os
import subprocess
import sys
import textwrap

import pytest

from tests.twin.mpy import FIRMWARE_LIB, REPO, run_micropython


def twin_run(tmp_path, code, *args):
    script = tmp_path / "script.py"
    script.write_text(textwrap.dedent(code))
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    return subprocess.run([sys.executable, "-m", "boards.twin.run", *args, str(script)], cwd=REPO,
                          capture_output=True, text=True, timeout=120, env=env)


def test_twin_run_puts_shim_and_firmware_lib_on_the_path(tmp_path):
    p = twin_run(tmp_path, """
        import gc, time, sys
        from ulab import numpy as np
        import board, busio, microcontroller, supervisor
        import adcs
        a = np.linspace(0, 1, 5)
        t0 = time.monotonic_ns()
        time.sleep(10)
        print(np.sum(a), (time.monotonic_ns() - t0) // 10**9, gc.mem_free() > 0, board.board_id)
        print(adcs.__file__.replace("\\\\", "/").endswith("firmware/lib/adcs/__init__.py"))
    """, "--clock", "sim")
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["2.5", "10", "True", "pycubed_v05", "True"]


def test_twin_run_reset_and_heap_limit(tmp_path):
    p = twin_run(tmp_path, """
        import microcontroller
        print("before")
        microcontroller.reset()
        print("after")
    """)
    assert p.returncode == 3 and p.stdout.split() == ["before"]
    assert "would restart" in p.stderr
    p = twin_run(tmp_path, """
        from ulab import numpy as np
        a = np.zeros((66, 66))
    """, "--heap-limit", "10000", "--heap-report")
    assert p.returncode != 0 and "MemoryError" in p.stderr
    p = twin_run(tmp_path, """
        from ulab import numpy as np
        q, r = np.linalg.qr(np.ones((66, 33)))
    """, "--heap-report")
    assert p.returncode == 0, p.stderr
    assert "largest single 17472 B" in p.stderr


def test_twin_run_rejects_missing_script():
    p = subprocess.run([sys.executable, "-m", "boards.twin.run", "no/such/file.py"], cwd=REPO,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "no such script" in p.stderr


def test_micropython_helper_runs_code_and_reports_failures():
    assert run_micropython("print(1 << 40, 7 // 2)").split() == ["1099511627776", "3"]
    with pytest.raises(AssertionError, match="ZeroDivisionError"):
        run_micropython("1 // 0")
    with pytest.raises(AssertionError, match="ImportError"):
        run_micropython("from ulab import numpy")   # this interpreter has no ulab


TELEMETRY_PROBE = """
import adcs.telemetry as t
print(t.dictionary_hash())
print(t.beacon_format())
print(len(t.beacon_names()))
"""


def test_telemetry_module_runs_identically_under_micropython():
    """A pure-Python flight module (struct, ints, strings) gives the same results on
    MicroPython 1.29 as on CPython."""
    if not os.path.exists(os.path.join(FIRMWARE_LIB, "adcs", "telemetry.py")):
        pytest.skip("firmware/lib/adcs/telemetry.py not present")
    mp = run_micropython(TELEMETRY_PROBE, path=[FIRMWARE_LIB]).split()
    cp = subprocess.run([sys.executable, "-c", TELEMETRY_PROBE], capture_output=True, text=True, timeout=60,
                        env=dict(os.environ, PYTHONPATH=FIRMWARE_LIB))
    assert cp.returncode == 0, cp.stderr
    assert mp == cp.stdout.split()


def test_twin_run_drive_holds_device_paths(tmp_path):
    drive = tmp_path / "drive"
    drive.mkdir()
    p = twin_run(tmp_path, """
        import os
        with open("/boot_out.txt", "w") as f:
            f.write("twin")
        print(sorted(os.listdir("/")))
    """, "--drive", str(drive))
    assert p.returncode == 0, p.stderr
    assert (drive / "boot_out.txt").read_text() == "twin"
    p = twin_run(tmp_path, """
        import os
        print("code.py" in os.listdir("/"), os.stat("/lib/adcs/__init__.py")[6] > 0)
    """)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["True", "True"]      # default drive: a copy of firmware/


SHIM = os.path.join(REPO, "boards", "twin", "shim")

DRIVER_PROBE = """
import board, busio
from i2cdev import RegisterDevice, s16
fake = busio.attach_i2c(board.SCL, board.SDA, busio.RegisterDevice(0x68, size=128))
fake.regs[0x00] = 0xD8
fake.regs[0x0C:0x12] = bytes([0x34, 0x12, 0xFE, 0xFF, 0x00, 0x80])
i2c = busio.I2C(board.SCL, board.SDA)
dev = RegisterDevice(i2c, 0x68)
print(hex(dev.read_reg(0x00)))
buf = bytearray(6)
dev.read_into(0x0C, buf, 6)
print(s16(buf[0], buf[1]), s16(buf[2], buf[3]), s16(buf[4], buf[5]))
dev.write_reg(0x7E, 0x11)
print(fake.regs[0x7E], len(fake.log))
fake.fail_next = 1
try:
    dev.read_reg(0x00)
except OSError as e:
    print("OSError", e.args[0])
print(i2c.try_lock())
"""


def test_pycubed_register_driver_runs_under_micropython_on_fake_bus():
    """boards/pycubed/i2cdev.py against the twin's busio register fake: same results on
    MicroPython 1.29 as on CPython (the fakes themselves are MicroPython-compatible)."""
    if not os.path.exists(os.path.join(REPO, "boards", "pycubed", "i2cdev.py")):
        pytest.skip("boards/pycubed/i2cdev.py not present")
    path = [SHIM, os.path.join(REPO, "boards", "pycubed")]
    mp = run_micropython(DRIVER_PROBE, path=path)
    cp = subprocess.run([sys.executable, "-c", DRIVER_PROBE], capture_output=True, text=True, timeout=60,
                        env=dict(os.environ, PYTHONPATH=os.pathsep.join(path)))
    assert cp.returncode == 0, cp.stderr
    assert mp.split() == cp.stdout.split()
    assert mp.split() == ["0xd8", "4660", "-2", "-32768", "17", "5", "OSError", "5", "True"]


CONFIG_PROBE = r"""
import adcs.config as c
d, errs = c.parse_text("cycle_ms = 500\n# comment\nsettle_ms=50  # inline\nbogus line\ndetumble_law = 'bcross'\n")
print(sorted(d.items()))
print(len(errs), errs[0].split(":")[0] if errs else "")
j, jerr = c.parse('{"cycle_ms": 300}', True)
print(j, jerr)
"""


def test_config_parsing_runs_identically_under_micropython():
    if not os.path.exists(os.path.join(FIRMWARE_LIB, "adcs", "config.py")):
        pytest.skip("firmware/lib/adcs/config.py not present")
    code, mp, err = run_micropython(CONFIG_PROBE, path=[FIRMWARE_LIB], check=False)
    cp = subprocess.run([sys.executable, "-c", CONFIG_PROBE], capture_output=True, text=True, timeout=60,
                        env=dict(os.environ, PYTHONPATH=FIRMWARE_LIB))
    assert cp.returncode == 0, cp.stderr
    assert code == 0, err
    assert mp.splitlines() == cp.stdout.splitlines()


def test_twin_run_refuses_modules_the_board_lacks(tmp_path):
    """As on the device, a flight-style script (and firmware/lib) cannot import numpy, typing,
    itertools or desktop packages; CircuitPython modules, the shim and its own modules work."""
    (tmp_path / "helper.py").write_text("VALUE = 7\n")
    for mod in ("numpy", "typing", "itertools", "functools", "sim.orbit", "scipy.linalg"):
        p = twin_run(tmp_path, "import %s\n" % mod)
        assert p.returncode != 0, mod
        assert "no module named '%s' on the board" % mod in p.stderr, (mod, p.stderr)
    p = twin_run(tmp_path, """
        import gc, json, math, os, re, struct, sys, time, collections, random
        from micropython import const
        import board, busio, digitalio, microcontroller, storage, supervisor, watchdog
        from adafruit_bus_device.i2c_device import I2CDevice
        from ulab import numpy as np
        from ulab.scipy import linalg
        import adcs.quat
        import helper
        try:
            import itertools
        except ImportError:
            print("fallback")
        print(helper.VALUE, np.sum(np.ones(3)))
    """)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["fallback", "7", "3.0"]
    p = twin_run(tmp_path, "import numpy\nprint(numpy.float64(1.5))\n", "--desktop-imports")
    assert p.returncode == 0 and p.stdout.strip() == "1.5", p.stderr


GUARD_PROBE = r"""
import os, sys
from boards.twin import shimpath
shimpath.activate()
REPO = shimpath.REPO
g = {"__file__": os.path.join(REPO, "flight_script.py"), "__name__": "flight_script"}
with shimpath.device_imports([REPO]):        # a root that contains the shim and the venv
    exec("from ulab import numpy as np\nimport adcs.quat\nprint(np.sum(np.ones(4)))", g)
    try:
        exec("import numpy", g)
    except ImportError as e:
        print("refused", "numpy" in str(e))
import numpy
print("after", numpy.__name__)
"""


def test_import_guard_with_the_repo_as_root_leaves_shim_and_venv_alone():
    """A script in the repo folder: the shim (backed by numpy) and site-packages live under that
    root too, but only flight code is restricted."""
    p = subprocess.run([sys.executable, "-c", GUARD_PROBE], cwd=REPO, capture_output=True, text=True,
                       timeout=60, env=dict(os.environ, PYTHONPATH=REPO))
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["4.0", "refused", "True", "after", "numpy"]
