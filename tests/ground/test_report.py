"""`adcs report` on a real short mission and a real tiny Monte Carlo, checked in a headless browser.

The mission (quick phases, 800 s) goes through DETUMBLE, MAG_CAL (60 samples 10 s apart) and
into the calibrating filter, so every section has data. The browser is Debian's chromium driven by
selenium through Debian's chromedriver (installed by `make browser-deps`, which `make test`
runs); the page must load from file:// with no console error, every embedded image must decode,
no resource may come from outside the page, and the screenshot must show a rendered page.
"""
import base64
import io
import json
import os
import re
import shlex
import shutil

import numpy as np
import pytest

from ground import cli
from ground import report as R

MISSION = ["mission", "--quick", "--set", "fine_max_s=900", "--duration-s", "800", "--seed", "1",
           "--no-progress"]
CAMPAIGN = ["montecarlo", "--runs", "2", "--seed", "7", "--duration-s", "60", "--workers", "1",
            "--set", "start_mode=DIODE_CAL"]


@pytest.fixture(scope="module")
def mission_dir(tmp_path_factory):
    d = str(tmp_path_factory.mktemp("rep") / "mission")
    assert cli.main(MISSION + ["--out", d]) == 0
    return d


@pytest.fixture(scope="module")
def campaign_dir(tmp_path_factory):
    d = str(tmp_path_factory.mktemp("rep") / "mc")
    assert cli.main(CAMPAIGN + ["--out", d]) == 0
    return d


def _imgs(text):
    return re.findall(r'<img alt="[^"]*" src="data:image/png;base64,([A-Za-z0-9+/=]+)">', text)


def _assert_self_contained(text):
    # no reference to anything outside the page: every src/href is a data: URI or an #anchor
    for attr, val in re.findall(r'\b(src|href)="([^"]*)"', text):
        assert val.startswith("data:") or val.startswith("#"), (attr, val)
    assert "<script" not in text and "http://" not in text and "https://" not in text
    for b in _imgs(text):
        png = base64.b64decode(b)
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 2000


def test_mission_report_sections_and_values(mission_dir, capsys):
    assert cli.main(["report", mission_dir]) == 0
    path = os.path.join(mission_dir, "report.html")
    assert "mission report: %s" % os.path.abspath(path) in capsys.readouterr().out
    text = open(path, encoding="utf-8").read()
    _assert_self_contained(text)
    s = json.load(open(os.path.join(mission_dir, "summary.json")))
    for h in ("Phase timeline", "Attitude error", "Rate and gyro-bias error", "Calibration convergence",
              "Table 5.4 (this run)", "Summary", "Re-fly this mission"):
        assert ">%s</h2>" % h in text, h
    # timeline, attitude, rate/bias, calibration: four plots, none of them "nothing to plot"
    assert len(_imgs(text)) == 4 and "nothing to plot" not in text
    for e in s["timeline"]:
        assert ">%s<" % e["mode"] in text
    assert [e["mode"] for e in s["timeline"]][:3] == ["DETUMBLE", "MAG_CAL", "DIODE_CAL"]
    # Table 5.4 row values are the summary's
    assert "%.2f → %.2f" % (s["field_err_deg_initial"], s["field_err_deg_final"]) in text
    assert "%.2f → %.2f" % (s["att_err_deg_first"], s["att_err_deg_final"]) in text
    assert s["truth_cal"]["diode_C"] and len(s["truth_cal"]["mag_params"]) == 6


def test_mission_refly_command_reproduces_the_mission(mission_dir, tmp_path):
    text = open(R.write_report(mission_dir), encoding="utf-8").read()
    cmd = re.search(r'<pre class="cmd">(adcs mission [^<]*)</pre>', text).group(1)
    argv = shlex.split(cmd.replace("&#x27;", "'").replace("&quot;", '"'))
    assert "--quick" in argv and "fine_max_s=900" in argv
    out = str(tmp_path / "again")
    argv[argv.index("--out") + 1] = out
    assert cli.main(argv[1:] + ["--no-progress"]) == 0
    with np.load(os.path.join(mission_dir, "mission.npz")) as a, np.load(os.path.join(out, "mission.npz")) as b:
        for k in ("q_est", "q_true", "bias_est", "C_est", "mode"):
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_campaign_report_table_cdfs_failures_and_refly(campaign_dir, tmp_path):
    # one more run recorded as the Monte Carlo records a failed one (one_run catches and returns it)
    from ground import cmd_montecarlo as MC

    bad = MC.one_run({"run": 2, "seed": MC.run_seed(7, 2), "filter": "diode-cal", "profile": "thesis-effective",
                      "scenario": "no_such_scenario", "epoch": MC.THESIS_EPOCH, "orbits": 3.0, "duration_s": 90.0,
                      "cycle_ms": 1000, "extra": {"start_mode": "DIODE_CAL"}})
    assert not bad["ok"] and bad["error"]
    d = str(tmp_path / "mc")
    shutil.copytree(campaign_dir, d)
    runs = json.load(open(os.path.join(d, "runs.json")))
    json.dump(runs + [{k: v for k, v in bad.items() if k != "traceback"}], open(os.path.join(d, "runs.json"), "w"))
    path = R.write_report(d)
    text = open(path, encoding="utf-8").read()
    _assert_self_contained(text)
    for h in ("Set-up", "Table 5.4", "Distributions over runs", "Failed runs", "run0: time series"):
        assert ">%s</h2>" % h in text or h in text, h
    tab = json.load(open(os.path.join(d, "table.json")))["table"]
    att = next(r for r in tab["thesis"] if r["row"].startswith("Attitude rad2deg"))
    assert "%.2f (%.2f) → %.2f (%.2f)" % (att["initial"]["mean"], att["initial"]["std"], att["final"]["mean"],
                                          att["final"]["std"]) in text
    # the thesis set-up has no DETUMBLE and these runs reach no POINTING: said, not plotted
    assert "no run had a DETUMBLE phase" in text and "no run reached POINTING" in text
    # the failed run is listed with its error and the command that re-flies it alone
    assert "no_such_scenario" in text
    cmds = re.findall(r"(adcs montecarlo [^<\n]*--only-run (\d+) [^<\n]*)", text)
    assert {k for _c, k in cmds} == {"0", "1", "2"}
    # the re-fly command of run 1 gives run 1's numbers
    cmd = next(c for c, k in cmds if k == "1")
    argv = shlex.split(cmd.replace("&#x27;", "'").replace("&quot;", '"'))
    out = str(tmp_path / "run1")
    argv[argv.index("--out") + 1] = out
    assert cli.main(argv[1:] + ["--no-plots", "--workers", "1"]) == 0
    again = json.load(open(os.path.join(out, "runs.json")))
    assert len(again) == 1 and again[0]["seed"] == runs[1]["seed"]
    for k in ("att_final_deg", "att_rms_all_deg", "field_final_deg", "sun_albrm_final_deg"):
        assert again[0][k] == runs[1][k], k


def test_report_refuses_a_folder_that_is_neither(tmp_path, capsys):
    assert cli.main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "neither a mission folder" in err and str(tmp_path) in err
    assert cli.main(["report", str(tmp_path / "missing")]) == 2
    assert not os.path.exists(tmp_path / "report.html")


# ---------------------------------------------------------------------------- the browser
def _browser():
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if not chromium or not driver:
        msg = ("headless browser not found (chromium %s, chromedriver %s): `make browser-deps` installs Debian's "
               "chromium and chromium-driver" % (chromium, driver))
        if os.environ.get("CI"):
            pytest.fail(msg)        # make test installs them: in CI this must run
        pytest.skip(msg)
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    os.environ.setdefault("SE_OFFLINE", "true")       # never let Selenium Manager look for a driver
    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--window-size=1200,2400", "--hide-scrollbars"):
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(executable_path=driver), options=opts)


def _check_in_browser(drv, path):
    from PIL import Image

    drv.get("file://" + os.path.abspath(path))
    assert drv.execute_script("return document.readyState") == "complete"
    imgs = drv.execute_script("return Array.from(document.images).map(i => [i.complete, i.naturalWidth, "
                              "i.naturalHeight])")
    assert imgs and all(c and w > 300 and h > 100 for c, w, h in imgs), imgs
    res = drv.execute_script("return performance.getEntriesByType('resource').map(e => e.name)")
    assert all(r.startswith("data:") for r in res), res
    errors = [e for e in drv.get_log("browser") if e.get("level") in ("SEVERE", "ERROR")]
    assert errors == [], errors
    png = drv.get_screenshot_as_png()
    im = np.asarray(Image.open(io.BytesIO(png)).convert("L"), float)
    assert im.shape[0] > 1000 and im.shape[1] > 800
    # a rendered page: dark text and plot lines on white, not a blank or single-colour screen
    assert im.std() > 20 and 0.01 < float(np.mean(im < 128)) < 0.5
    return png


def test_reports_render_in_a_headless_browser(mission_dir, campaign_dir, tmp_path):
    paths = [R.write_report(mission_dir), R.write_report(campaign_dir)]
    drv = _browser()
    try:
        for p in paths:
            png = _check_in_browser(drv, p)
            (tmp_path / (os.path.basename(os.path.dirname(p)) + ".png")).write_bytes(png)
    finally:
        drv.quit()
