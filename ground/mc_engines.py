"""Where `adcs montecarlo` flies its runs: a dask.distributed cluster (default: a LocalCluster on
loopback; any cluster with ``--scheduler tcp://HOST:PORT``) or the process pool of before
(``--engine pool``, a fresh spawned process per run).

Both are generators of events for the campaign loop in ground/cmd_montecarlo.py::

    ("result", run_record)      a run finished (or failed: ok False, error says why)
    ("progress", (run, frac))   run ``run`` has done about ``frac`` of its time (every 0.5 s)
    ("tick", None)              at least every 0.5 s, to redraw the bar

so the results store (runs_partial.jsonl) is written run by run by the caller whatever the engine.

**Determinism.** A run's numbers depend only on its job (seed, set-up): the dask workers fly
runs one after another in the same process (``threads_per_worker=1``, and a per-process lock
for clusters started with more threads), which gives the same numbers as a fresh process per
run (tests/ground/test_montecarlo_dask.py checks 1 and 2 workers and the pool against each other).

**Lost workers.** A worker that dies loses the batch it was flying; the scheduler gives it to
another worker (up to ``distributed.scheduler.allowed-failures`` deaths, default 3, then the
runs are recorded as failed with the reason and ``--resume`` flies them again).

**Batches.** ``--batch N`` runs per task (default 1: a 3-orbit run is ~1 min, far above dask's
per-task overhead of ~1 ms); larger batches suit many very short runs.
"""
import os
import queue as queue_mod
import threading
import time

PROGRESS_TOPIC = "adcs-montecarlo-progress"
# for the LocalCluster's workers; for workers started by hand, the same through the environment:
# DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False dask worker tcp://HOST:8786 --nthreads 1
WORKER_CONFIG = {"distributed.worker.profile.enabled": False}
_RUN_LOCK = threading.Lock()         # one run at a time per process (shim, heap accountant, gc)


def _died(job, why):
    return {"run": job["run"], "seed": job["seed"], "ok": False, "error": why, "wall_s": 0.0}


# ------------------------------------------------------------------------------ process pool
def pool_events(jobs, workers):
    """The process pool: spawned processes, one run each (max_tasks_per_child=1); progress
    through a multiprocessing manager queue."""
    import concurrent.futures as cf
    import multiprocessing as mp

    from ground.cmd_montecarlo import one_run

    ctx = mp.get_context("spawn")
    manager = ctx.Manager()
    q = manager.Queue()
    with manager, cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, max_tasks_per_child=1) as ex:
        futs = {ex.submit(one_run, dict(j, progress_queue=q)): j for j in jobs}
        pending = set(futs)
        while pending:
            finished, pending = cf.wait(pending, timeout=0.5, return_when=cf.FIRST_COMPLETED)
            yield from _drain(q)
            for fu in finished:
                try:
                    r = fu.result()
                except BaseException as e:  # noqa: BLE001 - a worker process that died
                    r = _died(futs[fu], "worker died: %s %s" % (type(e).__name__, e))
                yield "result", r
            yield "tick", None


def _drain(q):
    while True:
        try:
            msg = q.get_nowait()
        except (queue_mod.Empty, EOFError, OSError):
            return
        yield "progress", msg


# ------------------------------------------------------------------------------ dask
class _EventQueue:
    """A worker-side progress sink with the queue interface one_run uses: dask events."""

    def __init__(self, worker):
        self.worker = worker

    def put(self, msg):
        try:
            self.worker.log_event(PROGRESS_TOPIC, list(msg))
        except Exception:  # noqa: BLE001 - progress must never fail a run
            pass


def run_batch(batch):
    """Dask task: fly the runs of ``batch`` (job dicts) in this worker process, one at a time."""
    from distributed import get_worker

    from ground.cmd_montecarlo import one_run

    try:
        sink = _EventQueue(get_worker())
    except ValueError:
        sink = None
    out = []
    for job in batch:
        with _RUN_LOCK:
            out.append(one_run(dict(job, progress_queue=sink)))
    return out


def cluster_info(client):
    """Workers and threads of the cluster a client is connected to."""
    w = client.scheduler_info().get("workers", {})
    return len(w), sum(int(v.get("nthreads", 1)) for v in w.values())


def dask_events(jobs, workers, scheduler=None, batch=1, log=None):
    """Fly the jobs on a dask.distributed cluster: ``scheduler`` (tcp://HOST:PORT) or a
    LocalCluster of ``workers`` single-threaded worker processes on loopback."""
    import logging

    from distributed import Client, LocalCluster, as_completed

    import dask

    cluster = None
    if scheduler:
        client = Client(scheduler, timeout="30s")
    else:
        # the worker's statistical profiler samples the running thread's stack every 10 ms, a cost
        # on a CPU-bound Python flight loop; the workers get this config from the nanny
        with dask.config.set(WORKER_CONFIG):
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, memory_limit=0, silence_logs=logging.ERROR)
        client = Client(cluster)
    try:
        nw, nt = cluster_info(client)
        if log:
            log("dask: %s, %d workers, %d threads, %d tasks of up to %d runs" % (
                scheduler or "LocalCluster on 127.0.0.1", nw, nt, -(-len(jobs) // max(1, int(batch))),
                max(1, int(batch))))
        progress = queue_mod.Queue()
        client.subscribe_topic(PROGRESS_TOPIC, lambda ev: progress.put(tuple(ev[1])))
        size = max(1, int(batch))
        batches = [jobs[i:i + size] for i in range(0, len(jobs), size)]
        futs = {}
        for b in batches:
            key = "adcs-montecarlo-runs-%d-%d-%s" % (b[0]["run"], b[-1]["run"], os.urandom(4).hex())
            futs[client.submit(run_batch, b, key=key, pure=False)] = b
        ac = as_completed(list(futs))
        left = len(futs)
        while left:
            ready = ac.next_batch(block=False) if ac.has_ready() else []
            yield from _drain(progress)
            for fu in ready:
                left -= 1
                b = futs[fu]
                try:
                    rs = fu.result()
                except BaseException as e:  # noqa: BLE001 - KilledWorker after too many deaths, ...
                    rs = [_died(j, "dask task failed: %s %s" % (type(e).__name__, e)) for j in b]
                for r in rs:
                    yield "result", r
            yield "tick", None
            if not ready:
                time.sleep(0.2)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
