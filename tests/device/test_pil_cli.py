"""`adcs pil` on the command line (ground/cmd_pil.py): a short mission on the device interpreter
prints the `adcs mission`-style report plus the link counts and writes its files; bad input is one
line and exit status 2, before anything runs."""
import json

from ground import cli
from tests.twin.devinterp import device_exe


def test_pil_cli_short_mission(tmp_path, capsys):
    device_exe()
    out = tmp_path / "pil"
    rc = cli.main(["pil", "--duration-s", "40", "--no-progress", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "PIL target: device interpreter (py" in text and "ended: end" in text
    assert "Phase timeline" in text and "DETUMBLE" in text and "MAG_CAL" in text
    assert "link: 121 requests, 40 telemetry frames; host-side errors none; flight-side errors none" in text
    s = json.loads((out / "summary.json").read_text())
    assert s["cycles"] == 40 and s["faults"] == 0 and s["mem_errors"] == 0
    assert (out / "mission.npz").exists() and "PIL end 40 0" in (out / "repl.txt").read_text()


def test_pil_cli_bad_input(tmp_path, capsys):
    for args, words in ((["--heap-kib", "4"], "--heap-kib 4"), (["--timeout-s", "0"], "--timeout-s 0"),
                        (["--port", str(tmp_path / "nope")], "no such device"),
                        (["--form", "exe"], "invalid choice")):
        try:
            rc = cli.main(["pil", "--duration-s", "5", "--out", str(tmp_path / "o")] + args)
        except SystemExit as e:      # argparse's own refusal (choices)
            rc = e.code
        err = capsys.readouterr().err
        assert rc == 2 and words in err, (args, rc, err)
        assert not (tmp_path / "o").exists()
