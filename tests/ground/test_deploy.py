"""adcs deploy against temporary directories standing in for a CIRCUITPY drive."""
import errno
import json
import os


from ground import cli, cmd_deploy
from tests.ground.boardfakes import install_ports, make_circuitpy


def _run(*argv):
    return cli.main(["deploy"] + list(argv))


def _said(capsys):
    # what deploy printed: its report on stdout, a refusal (exit 2) on stderr
    c = capsys.readouterr()
    return c.out + c.err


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
    assert files == ["adcs_config.json", "adcs_manifest.json", "boot.py", "code.py",
                     os.path.join("lib", "adcs", "igrf14.txt"), "safemode.py"]
    assert b"import adcs_main" in (d / "code.py").read_bytes()


def _files(d):
    return sorted(os.path.relpath(os.path.join(r, f), d).replace(os.sep, "/") for r, _, fs in os.walk(d) for f in fs)


def test_frozen_image_is_detected_from_boot_out(tmp_path, capsys):
    d = make_circuitpy(tmp_path, board_id="pycubed_adcs", name="PyCubed ADCS")
    assert _run("--drive", d) == 0
    out = _said(capsys)
    assert "pycubed_adcs image, deploying its code.py stub" in out
    assert _files(d) == ["adcs_config.json", "adcs_manifest.json", "boot.py", "boot_out.txt", "code.py",
                         "lib/adcs/igrf14.txt", "safemode.py"]
    man = json.load(open(os.path.join(d, "adcs_manifest.json")))
    assert man["form"] == "frozen" and man["board_firmware"] == "frozen"
    assert man["files"]["code.py"] == cmd_deploy.sha256(os.path.join(d, "code.py"))
    assert cmd_deploy.check_manifest(d) == []


def test_stock_image_warns_about_the_heap_and_frozen_is_refused(tmp_path, capsys):
    d = make_circuitpy(tmp_path, version="9.2.8", board_id="pycubed_v05")
    assert _run("--drive", d, "--frozen") == 2
    out = _said(capsys)
    assert "stock image" in out and "make firmware" in out
    assert _files(d) == ["boot_out.txt"]                  # refused before writing anything
    assert _run("--drive", d) == 0
    out = _said(capsys)
    assert "does not fit the board's heap" in out and "adcs flash" in out
    assert "lib/adcs/mekf.py" in _files(d)


def test_frozen_deploy_names_files_that_would_shadow_the_frozen_code(tmp_path, capsys):
    d = make_circuitpy(tmp_path, board_id="pycubed_adcs")
    os.makedirs(os.path.join(d, "adcs"))
    open(os.path.join(d, "bmx160.py"), "w").close()
    assert _run("--drive", d) == 0
    assert "adcs/, bmx160.py on the drive would hide the frozen flight code" in _said(capsys)


def test_config_choice_is_reported(tmp_path, capsys):
    d = make_circuitpy(tmp_path)
    assert _run("--drive", d) == 0
    assert "the drive had none, installed" in _said(capsys)
    assert _run("--drive", d) == 0
    assert "identical to firmware/'s, kept" in _said(capsys)
    with open(os.path.join(d, "adcs_config.json"), "w") as f:
        f.write('{"cycle_ms": 500}')
    assert _run("--drive", d, "--config", "keep") == 0
    assert "kept the drive's own (it differs" in _said(capsys)
    assert open(os.path.join(d, "adcs_config.json")).read() == '{"cycle_ms": 500}'
    assert _run("--drive", d, "--config", "replace") == 0
    assert "replaced the drive's" in _said(capsys)
    assert "cycle_ms" in open(os.path.join(d, "adcs_config.json")).read() and "500" not in open(
        os.path.join(d, "adcs_config.json")).read()


def test_a_corrupted_copy_fails_verification_and_leaves_no_manifest(tmp_path, capsys, monkeypatch):
    d = make_circuitpy(tmp_path)
    assert _run("--drive", d) == 0
    real = cmd_deploy.copy_atomic

    def flaky(src, dst):
        real(src, dst)
        if dst.endswith("quat.py"):
            with open(dst, "ab") as f:
                f.write(b"\x00")                  # a flipped sector on the way to the drive
    monkeypatch.setattr(cmd_deploy, "copy_atomic", flaky)
    assert _run("--drive", d) == 1
    out = _said(capsys)
    assert "verify failed: lib/adcs/quat.py" in out.replace(os.sep, "/")
    assert not os.path.exists(os.path.join(d, "adcs_manifest.json"))
    assert cmd_deploy.check_manifest(d)[0].startswith("no adcs_manifest.json")


def test_an_interrupted_copy_leaves_no_temporary_and_no_manifest(tmp_path, capsys, monkeypatch):
    d = make_circuitpy(tmp_path)
    assert _run("--drive", d) == 0
    real = __import__("shutil").copyfile
    n = [0]

    def unplugged(src, dst, *a, **k):
        n[0] += 1
        if n[0] == 5:
            with open(dst, "wb") as f:
                f.write(b"half")
            raise OSError(errno.EIO, "Input/output error")
        return real(src, dst, *a, **k)
    monkeypatch.setattr(cmd_deploy.shutil, "copyfile", unplugged)
    assert _run("--drive", d) == 1
    assert "deploy again" in _said(capsys)
    assert not any(f.endswith(".tmp") for f in _files(d))
    assert not os.path.exists(os.path.join(d, "adcs_manifest.json"))


def test_read_only_drive_says_flight_mode(tmp_path, capsys, monkeypatch):
    d = make_circuitpy(tmp_path)

    def ro(src, dst):
        raise OSError(errno.EROFS, "Read-only file system", dst)
    monkeypatch.setattr(cmd_deploy, "copy_atomic", ro)
    assert _run("--drive", d) == 1
    assert "flight mode" in _said(capsys)


def test_drive_found_without_the_option(tmp_path, capsys, monkeypatch):
    root = tmp_path / "media"
    root.mkdir()
    monkeypatch.setenv("ADCS_VOLUME_ROOTS", str(root))
    install_ports(monkeypatch, [])
    assert _run() == 2
    assert "no CircuitPython board found" in _said(capsys)
    d = make_circuitpy(root, label="PYCUBED")
    assert _run() == 0
    assert os.path.isfile(os.path.join(d, "adcs_manifest.json"))
    make_circuitpy(root, label="CIRCUITPY")
    assert _run() == 2
    assert "2 boards found" in _said(capsys)


def test_manifest_check_notices_a_changed_file(tmp_path):
    d = make_circuitpy(tmp_path)
    assert _run("--drive", d) == 0
    with open(os.path.join(d, "lib", "adcs", "app.py"), "a") as f:
        f.write("#")
    assert cmd_deploy.check_manifest(d) == ["lib/adcs/app.py changed since the deploy"]
