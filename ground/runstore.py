"""The per-run store of the campaign commands (``adcs pointing-mc``, ``adcs faults``): OUT/runs.jsonl,
one JSON record per finished run, written as it lands, each with ``key``, the settings that made it
(seed and campaign settings, as the command's ``job_key(job)`` gives them).

    rows, todo = start(path, jobs, job_key, resume)   # the stored runs (resume) and the jobs to fly;
                                                      # the store then holds exactly those rows
    with open(path, "a" if resume else "w") as f:
        f.write(line(record, job, job_key))          # one finished run

A malformed line (a run cut off while written) is skipped with a message and its run is flown
again; a stored run of other settings is a UsageError naming them, before anything is flown or
written, so an interrupted campaign loses only the runs that were in flight.
"""
import json
import os
import sys


def _want(job, job_key):
    return json.loads(json.dumps(job_key(job), default=str))


def line(record, job, job_key):
    return json.dumps(dict(record, key=_want(job, job_key)), default=str) + "\n"


def resumed(path, jobs, job_key):
    """Records of ``path`` that belong to this campaign (run i against jobs[i]), sorted by run."""
    from ground import validate as V

    rows = {}
    if not os.path.exists(path):
        return []
    with open(path) as f:
        for n, text in enumerate(f, 1):
            if not text.strip():
                continue
            try:
                r = json.loads(text)
                i = int(r["run"])
            except (ValueError, KeyError, TypeError):
                print("%s line %d: not a complete run record, skipped (it is flown again)" % (path, n), file=sys.stderr)
                continue
            if not (0 <= i < len(jobs)):
                continue
            want = _want(jobs[i], job_key)
            got = r.pop("key", None)
            if got != want:
                diff = sorted(k for k in want if (got or {}).get(k) != want[k])
                raise V.UsageError("--resume: run %d in %s was flown with other settings (%s); use another --out "
                                   "or drop --resume" % (i, path, ", ".join(diff) or "no settings recorded"))
            rows[i] = r
    return [rows[i] for i in sorted(rows)]


def rewrite(path, rows, jobs, job_key):
    """Keep only the runs that count: a line cut off mid-write is dropped, so the next record is a
    line of its own.  Through a temporary file: an interruption here loses nothing."""
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        for r in rows:
            f.write(line(r, jobs[r["run"]], job_key))
    os.replace(tmp, path)


def start(path, jobs, job_key, resume):
    """-> (rows, todo): with ``resume`` the stored runs of this campaign (the store rewritten to hold
    exactly them) and the jobs still to fly; without, ([], jobs)."""
    if not resume:
        return [], list(jobs)
    rows = resumed(path, jobs, job_key)
    done = {r["run"] for r in rows}
    todo = [j for j in jobs if j["run"] not in done]
    if rows:
        print("resumed %d runs from %s; %d to fly" % (len(rows), path, len(todo)), file=sys.stderr)
    if os.path.exists(path):
        rewrite(path, rows, jobs, job_key)
    return rows, todo
