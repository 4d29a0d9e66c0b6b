"""`adcs montecarlo` on dask.distributed: a real LocalCluster on loopback, the same numbers as
the process pool for any worker count, and a worker killed mid-campaign (the campaign completes
with identical results)."""
import json
import os
import signal
import threading
import time

import pytest

from ground import cli

distributed = pytest.importorskip("distributed")

TINY = ["--runs", "3", "--seed", "11", "--duration-s", "40", "--set", "start_mode=DIODE_CAL", "--no-plots"]
VOLATILE = ("wall_s", "ms_per_cycle")


def _runs(out):
    with open(os.path.join(out, "runs.json")) as f:
        return json.load(f)


def _numbers(runs):
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in runs]


@pytest.fixture(scope="module")
def pool_reference(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("mc_pool"))
    assert cli.main(["montecarlo", "--engine", "pool", "--workers", "2", "--out", out] + TINY) == 0
    runs = _runs(out)
    assert [r["run"] for r in runs] == [0, 1, 2] and all(r["ok"] for r in runs)
    return runs


def test_localcluster_one_worker_same_numbers_as_the_pool(pool_reference, tmp_path, capsys):
    # one worker flies the four runs one after another in the same process: no state leaks
    out = str(tmp_path / "mc")
    assert cli.main(["montecarlo", "--workers", "1", "--out", out] + TINY) == 0
    assert "LocalCluster on 127.0.0.1, 1 workers" in capsys.readouterr().err
    assert _numbers(_runs(out)) == _numbers(pool_reference)
    with open(os.path.join(out, "table.json")) as f:
        meta = json.load(f)["meta"]
    assert meta["engine"] == "dask" and meta["workers"] == 1
    with open(os.path.join(out, "runs_partial.jsonl")) as f:       # the store, written run by run
        assert sorted(json.loads(line)["run"] for line in f if line.strip()) == [0, 1, 2]


def test_worker_killed_mid_campaign_completes_with_identical_results(pool_reference, tmp_path):
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                       dashboard_address=None, memory_limit=0)
    watcher = distributed.Client(cluster)
    killed = {}

    def kill_one_busy_worker():
        t_end = time.time() + 240
        while time.time() < t_end and not killed:
            busy = {w: ts for w, ts in watcher.processing().items() if ts}
            if busy:
                time.sleep(1.5)                                   # well inside a run
                busy = {w: ts for w, ts in watcher.processing().items() if ts}
                if busy:
                    addr = sorted(busy)[0]
                    pid = watcher.run(os.getpid, workers=[addr])[addr]
                    killed.update(addr=addr, pid=pid, tasks=list(busy[addr]))
                    os.kill(pid, signal.SIGKILL)
                    return
            time.sleep(0.2)

    th = threading.Thread(target=kill_one_busy_worker, daemon=True)
    try:
        th.start()
        out = str(tmp_path / "mc")
        rc = cli.main(["montecarlo", "--scheduler", cluster.scheduler_address, "--out", out] + TINY)
        th.join(timeout=10)
    finally:
        watcher.close()
        cluster.close()
    assert killed and killed["tasks"], "no worker was killed while flying a run"
    assert rc == 0
    runs = _runs(out)
    assert all(r["ok"] for r in runs), [r.get("error") for r in runs]
    assert _numbers(runs) == _numbers(pool_reference)


def test_bad_scheduler_address_is_refused(tmp_path, capsys):
    assert cli.main(["montecarlo", "--scheduler", "localhost:8786", "--out", str(tmp_path / "x")] + TINY) == 2
    assert "tcp://HOST:PORT" in capsys.readouterr().err
    assert cli.main(["montecarlo", "--engine", "pool", "--scheduler", "tcp://127.0.0.1:8786",
                     "--out", str(tmp_path / "y")] + TINY) == 2
    assert cli.main(["montecarlo", "--keep-runs", "0,5", "--out", str(tmp_path / "z")] + TINY) == 2
    assert "--keep-runs 0,5: '5' is not a run of --runs 3" in capsys.readouterr().err
    assert not any(os.path.exists(tmp_path / d) for d in ("x", "y", "z"))
