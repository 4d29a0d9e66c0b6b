"""adcs deploy against temporary directories standing in for a CIRCUITPY drive."""
import os

from ground import cli


def _run(*argv):
    return cli.main(["deploy"] + list(argv))


def test_refuses_a_plain_directory(tmp_path, capsys):
    d = tmp_path / "notadrive"
    d.mkdir()
    assert _run("--drive", str(d)) == 2
    assert "refusing" in capsys.readouterr().err
    assert os.listdir(d) == []


def test_copies_to_circuitpy_layout(tmp_path):
    d = tmp_path / "CIRCUITPY"
    d.mkdir()
    assert _run("--drive", str(d)) == 0
    for rel in ("code.py", "boot.py", "adcs_config.json", "lib/adcs/app.py", "lib/adcs/config.py",
                "lib/adcs/telemetry.py", "lib/adcs_board.py", "lib/bmx160.py", "lib/drv8830.py",
                "lib/tsl2561.py", "lib/pycubed_def.py", "lib/i2cdev.py", "lib/adcs/igrf14.txt"):
        assert (d / rel).is_file(), rel
    assert not any(p.endswith(".tmp") for _, _, fs in os.walk(d) for p in fs)
    assert not any("__pycache__" in r for r, _, _ in os.walk(d))
    src = os.path.join(os.path.dirname(__file__), "..", "..", "firmware", "lib", "adcs", "app.py")
    assert open(src, "rb").read() == (d / "lib" / "adcs" / "app.py").read_bytes()
    assert not (d / "flight").exists()


def test_keeps_drive_config_unless_asked(tmp_path):
    d = tmp_path / "CIRCUITPY"
    d.mkdir()
    (d / "adcs_config.json").write_text('{"cycle_ms": 200}')
    assert _run("--drive", str(d)) == 0
    assert (d / "adcs_config.json").read_text() == '{"cycle_ms": 200}'
    assert _run("--drive", str(d), "--overwrite-config") == 0
    assert "cycle_ms" in (d / "adcs_config.json").read_text() and "186" in (d / "adcs_config.json").read_text()


def test_boot_out_marker_force_and_flight(tmp_path):
    d = tmp_path / "sdb1"
    d.mkdir()
    (d / "boot_out.txt").write_text("Adafruit CircuitPython 9.2.8 on 2025-05-28; PyCubedv05 with samd51j19\n")
    assert _run("--drive", str(d), "--flight") == 0
    assert (d / "flight").is_file()
    e = tmp_path / "other"
    e.mkdir()
    assert _run("--drive", str(e), "--force", "--dry-run") == 0
    assert os.listdir(e) == []


def test_frozen_firmware_gets_the_stub_and_data_only(tmp_path):
    # a board running the pycubed_adcs firmware has the flight code in flash: the drive gets
    # code.py = the adcs_main stub, boot.py, the config and igrf14.txt, and no flight .py
    d = tmp_path / "CIRCUITPY"
    d.mkdir()
    assert _run("--drive", str(d), "--frozen") == 0
    files = sorted(os.path.relpath(os.path.join(r, f), d) for r, _, fs in os.walk(d) for f in fs)
    assert files == ["adcs_config.json", "boot.py", "code.py", os.path.join("lib", "adcs", "igrf14.txt")]
    assert b"import adcs_main" in (d / "code.py").read_bytes()
