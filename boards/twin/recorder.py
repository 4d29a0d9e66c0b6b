"""Record a twin mission's board traffic to a tape, and its flight outputs, for replay on the
device interpreter (boards/micropython/README.md, "Replay").

    from boards.twin.recorder import record_mission
    res = record_mission("out/r/tape.bin", "out/r/twin.out", config={...}, duration_s=1500)

:class:`RecorderBoard` wraps the twin board (boards/twin/adcs_board.py): every call of the board
interface goes through to the twin and is written to the tape (format in boards/replay/
adcs_board.py): each ``read_*`` result with its ok flag (float32 bytes of what the flight's array
holds after the call), ``time_ns``, ``coils_off``, ``set_dipole`` with its command,
``wait_until`` with its target, and the end of the mission.  Its ``on_cycle`` writes the flight
outputs with the same writer the device runs (boards/replay/flight_out.py) and then calls the
mission recorder's hook (``run_mission`` sets it).  Desktop (CPython) side.
"""
import json
import os
import struct

import numpy as np

from boards.twin import shimpath

shimpath.activate()             # boards.replay imports ulab: the shim on CPython
from boards.replay.adcs_board import TAPE_MAGIC  # noqa: E402
from boards.replay.flight_out import FlightOut  # noqa: E402


# Short missions for replay on the device interpreter (tests/twin/test_device_replay.py, adcs bench
# --only device_heap): the real mission's phases with faster magnetometer sampling and shorter caps.
_PHASES = {"fine_exit_deg_s": 2.0, "fine_max_s": 300, "mekf_min_s": 60}
SHORT_MISSIONS = {
    # 24-state calibrating MEKF after the batch magnetometer calibration, through every mode into POINTING
    "24-state": {"config": dict(_PHASES, magcal_sample_s=5, magcal_samples=60, diodecal_min_s=200,
                                diodecal_max_s=400),
                 "duration_s": 1200, "sim_overrides": None},
    # 33-state simultaneous filter from the start of DIODE_CAL (its TRIAD needs the Sun: the orbit is
    # shifted out of the first eclipse; its magnetometer check uses the magcal samples taken meanwhile,
    # 24 one per 5 s), then FINE_DETUMBLE, MEKF and POINTING
    "33-state": {"config": dict(_PHASES, start_mode="DIODE_CAL", diodecal_filter="simultaneous", simcal_min_s=300,
                                diodecal_min_s=200, diodecal_max_s=500, magcal_sample_s=5, magcal_samples=24,
                                detumble_hold_s=10, fine_hold_s=10),
                 "duration_s": 600, "sim_overrides": {"orbit.M_deg_mean": 20.0}},
    # DETUMBLE only, from 30 deg/s in sunlight (the orbit shifted out of the first eclipse), the exit
    # held off: the default non-monotonic law with its field predictor (TRIADs on the raw sensors,
    # the model field's rate, the closed-form solve) on the predicted path for most of the run
    "detumble-dnm": {"config": {"detumble_hold_s": 86400},
                     "duration_s": 300, "sim_overrides": {"orbit.M_deg_mean": 20.0, "attitude.initial": "dispersed"}},
    # the same from 8 deg/s, slow enough for the TRIADs' gyro-bias estimate (adcs.detumble.TriadBias)
    # to solve within the run (from 30 deg/s its normal matrix stays ill-conditioned)
    "detumble-slow": {"config": {"detumble_hold_s": 86400},
                      "duration_s": 300, "sim_overrides": {"orbit.M_deg_mean": 20.0, "attitude.initial": "dispersed",
                                                           "attitude.omega0_min_deg_s": 8.0,
                                                           "attitude.omega0_max_deg_s": 8.0}},
}


def _f32(a, n):
    b = np.asarray(a, dtype=np.float32).reshape(-1)
    if b.size != n:
        raise ValueError("recorder: expected %d values, got %d" % (n, b.size))
    return b.astype("<f4").tobytes()


class RecorderBoard:
    """The twin board with every interface call written to ``tape`` (a file opened 'wb')."""

    def __init__(self, inner, tape, out=None, config=None, meta=None):
        self.inner = inner
        self.tape = tape
        self.out = out              # FlightOut for the twin's own flight outputs, or None
        self.name = getattr(inner, "name", "twin")
        self.n_calls = 0
        self._next_hook = None
        head = {"config": config or {}, "board_name": self.name, "meta": meta or {}}
        tape.write(TAPE_MAGIC)
        tape.write(json.dumps(head, sort_keys=True).encode() + b"\n")

    # the ADCS reads board.on_cycle once at start-up; run_mission assigns its Recorder to it
    @property
    def on_cycle(self):
        return self._on_cycle

    @on_cycle.setter
    def on_cycle(self, hook):
        self._next_hook = hook

    def _on_cycle(self, adcs):
        if self.out is not None:
            self.out.hook(adcs)
        if self._next_hook is not None:
            self._next_hook(adcs)

    def _w(self, tag, payload=b""):
        self.n_calls += 1
        self.tape.write(tag + payload)

    def _reading(self, tag, fn, out, n):
        ok = bool(fn(out))
        self._w(tag, (b"\x01" + _f32(out, n)) if ok else b"\x00")
        return ok

    # -- the interface ----------------------------------------------------------------------
    def time_ns(self):
        t = int(self.inner.time_ns())
        self._w(b"t", struct.pack("<q", t))
        return t

    def read_gyro(self, out):
        return self._reading(b"g", self.inner.read_gyro, out, 3)

    def read_mag(self, out):
        return self._reading(b"m", self.inner.read_mag, out, 3)

    def read_sun(self, out):
        return self._reading(b"s", self.inner.read_sun, out, 6)

    def read_position(self, out):
        return self._reading(b"p", self.inner.read_position, out, 3)

    def set_dipole(self, m):
        self._w(b"d", _f32(m, 3))
        return self.inner.set_dipole(m)

    def coils_off(self):
        self._w(b"c")
        return self.inner.coils_off()

    def wait_until(self, t_ns):
        self._w(b"w", struct.pack("<q", int(t_ns)))
        try:
            return self.inner.wait_until(t_ns)
        except BaseException as e:
            from boards.twin.adcs_board import MissionComplete
            if isinstance(e, MissionComplete):
                self._w(b"E")
            raise

    # -- twin extras, passed through ------------------------------------------------------------
    def mem_free(self):
        return self.inner.mem_free()

    def __getattr__(self, name):        # sim, t0_ns, dipole_cmd, n_reads ... of the twin board
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)


def record_mission(tape_path, out_path, scenario="pycubed_1u", seed=1, duration_s=None, config=None,
                   sim_overrides=None, fault=None, **kw):
    """Fly a twin mission (boards/twin/mission.run_mission) with its board recorded: the tape to
    ``tape_path``, the twin's flight outputs to ``out_path``.  ``fault``: None, or a dict (kind,
    t_s, dur_s, seed) of boards/twin/faults.Fault injected between the twin board and the tape, so
    the replay sees what the flight saw.  -> run_mission's result dict."""
    from boards.twin.mission import run_mission

    for p in (tape_path, out_path):
        d = os.path.dirname(os.path.abspath(p))
        os.makedirs(d, exist_ok=True)
    holder = {}
    with open(tape_path, "wb") as tape, open(out_path, "wb") as outf:
        out = FlightOut(outf)

        def wrap(board, cfg):
            if fault:
                from boards.twin.faults import Fault, FaultBoard
                board = FaultBoard(board, Fault(fault["kind"], t_s=float(fault["t_s"]),
                                                dur_s=float(fault.get("dur_s", 300.0)), seed=int(fault.get("seed", 0))))
            rb = RecorderBoard(board, tape, out, config=_jsonable(cfg.as_dict()),
                               meta={"scenario": scenario, "seed": int(seed), "duration_s": duration_s, "fault": fault,
                                     "sim_overrides": sim_overrides or {}})
            holder["board"] = rb
            return rb

        res = run_mission(scenario, seed=seed, duration_s=duration_s, config=config,
                          sim_overrides=sim_overrides, board_wrapper=wrap, **kw)
        out.final(res.get("adcs"))
    res["tape_calls"] = holder["board"].n_calls if holder else 0
    return res


def _jsonable(d):
    out = {}
    for k, v in d.items():
        if isinstance(v, tuple):
            v = list(v)
        out[k] = v
    return out


def record_short_in_subprocess(name, tape_path, out_path, **change):
    """Record ``SHORT_MISSIONS[name]`` (keys of it replaced by ``change``) in a fresh Python
    process (no state left by other code in this one can change the twin's run) -> the
    mission summary (dict)."""
    import subprocess
    import sys

    m = dict(SHORT_MISSIONS[name], **change)
    summ = out_path + ".summary.json"
    spec = json.dumps({"tape": tape_path, "out": out_path, "summary": summ, "mission": m})
    p = subprocess.run([sys.executable, "-m", "boards.twin.recorder", "--json", spec], capture_output=True,
                       text=True, cwd=shimpath.REPO, timeout=3600)
    if p.returncode != 0:
        raise RuntimeError("recording %s failed:\n%s%s" % (name, p.stdout[-3000:], p.stderr[-3000:]))
    with open(summ) as f:
        return json.load(f)


def main(argv=None):
    """python -m boards.twin.recorder NAME TAPE OUT: record SHORT_MISSIONS[NAME]; prints the timeline.
    (--json SPEC: the form record_short_in_subprocess uses.)"""
    import sys

    argv = sys.argv[1:] if argv is None else argv
    if len(argv) == 2 and argv[0] == "--json":
        spec = json.loads(argv[1])
        m, tape, out, summ = spec["mission"], spec["tape"], spec["out"], spec["summary"]
    elif len(argv) == 3 and argv[0] in SHORT_MISSIONS:
        m, tape, out, summ = SHORT_MISSIONS[argv[0]], argv[1], argv[2], None
    else:
        print("usage: python -m boards.twin.recorder {%s} TAPE OUT" % ",".join(SHORT_MISSIONS), file=sys.stderr)
        return 2
    res = record_mission(tape, out, duration_s=m["duration_s"], config=m["config"], sim_overrides=m["sim_overrides"],
                         fault=m.get("fault"))
    s = res["summary"]
    if summ:
        from boards.twin.mission import _json_default
        with open(summ, "w") as f:
            json.dump(s, f, default=_json_default)
    print("recorded %d cycles, %d board calls: %s" % (s["cycles"], res["tape_calls"],
                                                      ", ".join("%s@%.0fs" % (p["mode"], p["t_s"]) for p in s["timeline"])))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
