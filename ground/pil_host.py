"""Processor-in-the-loop host (`adcs pil`): the truth simulator serving the PIL link
(boards/link/README.md) to the flight code running on the device interpreter or a real PyCubed.

    from ground.pil_host import run_pil
    res = run_pil(duration_s=1200, config={...}, form="py", heap=400 * 1024)   # device interpreter
    res = run_pil(..., port="/dev/ttyACM1")                                     # a PyCubed's data port

The host side of every exchange: a REQ frame from the flight (the actuator state and the
``wait_until`` target) is applied to the twin board (boards/twin/adcs_board.py, which owns the
simulator stepping and the sensor reads; reused, not copied), the simulation is stepped to the
target, and the sensors are sampled and sent back as a SENS frame with the request's sequence
number; the end of the mission is an END frame.  Each TLM frame (the flight outputs of a cycle) is
recorded next to the truth of that instant, and the mission is summarised with
boards/twin/mission.py's ``summarize``.  Desktop (CPython) side.
"""
import json
import os
import select
import shutil
import struct
import subprocess
import tempfile
import threading
import time
import types

import numpy as np

from boards.link import link_protocol as P

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LINK_DIR = os.path.join(REPO, "boards", "link")


class FdStream:
    """A pipe pair (read fd, write fd) with usb_cdc/pyserial read semantics: ``readinto`` returns
    what arrives within ``timeout_s`` (0 when nothing did, or the other end closed)."""

    def __init__(self, rfd, wfd, timeout_s=10.0):
        self.rfd, self.wfd, self.timeout_s = rfd, wfd, float(timeout_s)

    def readinto(self, mv):
        r, _, _ = select.select([self.rfd], [], [], self.timeout_s)
        if not r:
            return 0
        data = os.read(self.rfd, len(mv))
        mv[: len(data)] = data
        return len(data)

    def write(self, b):
        mv = memoryview(b)
        while len(mv):
            mv = mv[os.write(self.wfd, mv):]


class SerialStream:
    """A PyCubed's USB data port through pyserial."""

    def __init__(self, port, timeout_s=10.0, baudrate=115200):
        import serial

        self.ser = serial.Serial(port, baudrate=baudrate, timeout=timeout_s)

    def readinto(self, mv):
        return self.ser.readinto(mv) or 0

    def write(self, b):
        self.ser.write(bytes(b))

    def close(self):
        self.ser.close()


# ---------------------------------------------------------------- the device interpreter

def make_pil_drive(form, root):
    """A CIRCUITPY-like drive (boards/micropython/interp.make_drive) plus the link board and the
    PIL entry point, compiled to .mpy like the replay harness."""
    from boards.micropython import interp

    interp.make_drive(form, root)
    interp._mpy(os.path.join(LINK_DIR, "adcs_board.py"), os.path.join(root, "link_board.mpy"))
    interp._mpy(os.path.join(LINK_DIR, "link_protocol.py"), os.path.join(root, "link_protocol.mpy"))
    shutil.copyfile(os.path.join(LINK_DIR, "pil_main.py"), os.path.join(root, "pil_main.py"))
    return root


class Device:
    """The device interpreter running firmware/code.py with the link board; its REPL (stdout and
    stderr) goes to ``repl_path``, and also, live, to ``repl_live`` (a binary file, e.g. the pty
    board's REPL) when given; ``data_fd``: a pipe end that becomes the flight's ``usb_cdc.data``
    (its beacons), else the flight has no data channel."""

    def __init__(self, cfg_dict, form="py", heap=400 * 1024, timeout_s=10.0, flight_timeout_s=30.0,
                 repl_live=None, data_fd=None):
        from boards.micropython import interp

        exe = interp.require(frozen=(form == "frozen"))
        self.tmp = tempfile.mkdtemp(prefix="adcs_pil_")
        drive = make_pil_drive(form, os.path.join(self.tmp, "drive"))
        cfg_path = os.path.join(self.tmp, "config.json")
        with open(cfg_path, "w") as f:
            json.dump(cfg_dict, f)
        h2f_r, h2f_w = os.pipe()
        f2h_r, f2h_w = os.pipe()
        self.repl_path = os.path.join(self.tmp, "repl.txt")
        self.repl = open(self.repl_path, "w")
        env = dict(os.environ)
        env.pop("MICROPYPATH", None)
        cmd = [exe, "-X", "heapsize=%d" % int(heap), os.path.join(drive, "pil_main.py"),
               "/dev/fd/%d" % h2f_r, "/dev/fd/%d" % f2h_w, drive, form, cfg_path, str(flight_timeout_s)]
        fds = (h2f_r, f2h_w)
        if data_fd is not None:
            cmd.append("/dev/fd/%d" % data_fd)
            fds += (data_fd,)
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stderr=subprocess.STDOUT, pass_fds=fds, env=env,
                                     stdout=self.repl if repl_live is None else subprocess.PIPE)
        os.close(h2f_r)
        os.close(f2h_w)
        self._tee = None
        if repl_live is not None:
            self._tee = threading.Thread(target=self._tee_repl, args=(self.proc.stdout, repl_live), daemon=True)
            self._tee.start()
        self.stream = FdStream(f2h_r, h2f_w, timeout_s)
        self._fds = (f2h_r, h2f_w)

    def _tee_repl(self, src, live):
        # the REPL to the file (parsed at the end) and, as it comes, to ``live``
        while True:
            b = os.read(src.fileno(), 4096)
            if not b:
                break
            self.repl.write(b.decode("utf-8", "replace"))
            try:
                live.write(b)
                live.flush()
            except (OSError, ValueError):
                pass
        self.repl.flush()

    def alive(self):
        return self.proc.poll() is None

    def finish(self, timeout=60):
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if self._tee is not None:
            self._tee.join(10)
        for fd in self._fds:
            try:
                os.close(fd)
            except OSError:
                pass
        self.repl.close()
        with open(self.repl_path) as f:
            text = f.read()
        shutil.rmtree(self.tmp, ignore_errors=True)
        status = {"status": "crashed", "cycles": 0, "link_errors": None, "mem_free": None, "errors": {}}
        for line in text.splitlines():
            p = line.split()
            if len(p) == 5 and p[0] == "PIL":
                status.update(status=p[1], cycles=int(p[2]), link_errors=int(p[3]), mem_free=int(p[4]))
            elif p and p[0] == "PIL_ERRORS":
                status["errors"] = {k: int(v) for k, v in (x.split("=") for x in p[1:])}
        status["returncode"] = self.proc.returncode
        return status, text


# ---------------------------------------------------------------- the server

class Recorder:
    """Truth + flight outputs, one row per TLM frame (boards/twin/mission.py FIELDS, NaN where the
    link does not carry the value)."""

    def __init__(self, sim, n_rows):
        from boards.twin.mission import FIELDS

        self.sim = sim
        self.n = 0
        self.data = {k: np.full((n_rows,) + s, np.nan) for k, s in FIELDS.items()}
        self.timeline = []
        self.last = None
        self.t0_ns = None

    def row(self, tlm, sens):
        (cycle, mode, ready, mem_errors, faults, read_errors, link_errors, mem_free,
         q0, q1, q2, q3, b0, b1, b2, m0, m1, m2, sig) = tlm
        if self.n >= len(self.data["t_s"]):
            for k, v in self.data.items():
                self.data[k] = np.concatenate([v, np.full_like(v, np.nan)], axis=0)
        tr = self.sim.truth()
        if self.t0_ns is None:
            self.t0_ns = int(tr.t_ns)
        d, i = self.data, self.n
        d["t_s"][i] = (int(tr.t_ns) - self.t0_ns) / 1e9
        d["mode"][i] = mode
        d["est_ready"][i] = ready
        d["mem_free"][i] = mem_free
        d["sigma_att_deg"][i] = sig
        d["q_est"][i] = (q0, q1, q2, q3)
        d["bias_est"][i] = (b0, b1, b2)
        d["dipole_cmd"][i] = (m0, m1, m2)
        d["q_true"][i] = tr.q
        d["bias_true"][i] = tr.gyro_bias_rad_s
        d["omega_true"][i] = tr.omega_rad_s
        d["lit_true"][i] = tr.lit_fraction
        d["B_body_true"][i] = tr.B_body_uT
        d["sun_body_true"][i] = tr.sun_body
        d["albedo_true"][i] = tr.albedo
        d["dipole_true"][i] = tr.dipole_Am2
        if sens is not None:
            d["gyro"][i], d["mag_raw"][i], d["sun_raw"][i] = sens[2:5], sens[5:8], sens[8:14]
        d["C_est"][i] = d["alpha_est"][i] = d["eps_est"][i] = 0.0       # not on the link
        if not self.timeline or self.timeline[-1][1] != int(mode):
            self.timeline.append((int(tr.t_ns), int(mode)))
        self.last = dict(cycle=cycle, mode=int(mode), mem_errors=mem_errors, faults=faults,
                         read_errors=read_errors, link_errors=link_errors)
        self.n += 1

    def arrays(self):
        return {k: v[: self.n].copy() for k, v in self.data.items()}


class Server:
    """Answers the flight's requests from the twin board ``board`` (boards/twin/adcs_board.Board)."""

    def __init__(self, stream, board, rec):
        self.link = P.Link(stream)
        self.board = board
        self.rec = rec
        self.sens = None            # the values of the last SENS frame
        self.ended = False
        self.n_req = 0
        self._g = np.zeros(3)
        self._m = np.zeros(3)
        self._s = np.zeros(6)
        self._p = np.zeros(3)
        self._zeros = (0.0,) * 15

    def _sample(self):
        b = self.board
        ok = 0
        ok |= P.OK_GYRO if b.read_gyro(self._g) else 0
        ok |= P.OK_MAG if b.read_mag(self._m) else 0
        ok |= P.OK_SUN if b.read_sun(self._s) else 0
        ok |= P.OK_POS if b.read_position(self._p) else 0
        return (int(b.time_ns()), ok) + tuple(self._g) + tuple(self._m) + tuple(self._s) + tuple(self._p)

    def answer(self, seq, req):
        from boards.twin.adcs_board import MissionComplete

        flags, d0, d1, d2, target = req
        b = self.board
        # the flight's coil calls since the last request, in its order (the twin board resamples the
        # sensors after a coil call, as the flight's own calls make it do in `adcs mission`)
        off, st = flags & P.F_OFF, flags & P.F_SET
        if off and not (st and flags & P.F_OFF_LAST):
            b.coils_off()
        if st:
            b.set_dipole([d0, d1, d2])
        if off and st and flags & P.F_OFF_LAST:
            b.coils_off()
        if flags & P.F_WAIT:
            try:
                b.wait_until(target)
            except MissionComplete:
                self.ended = True
                self.link.send(P.encode(self.link.tx, P.END, seq, 0))
                return
        if flags & P.F_SAMPLE:
            self.sens = self._sample()
            self.link.send(P.encode(self.link.tx, P.SENS, seq, *self.sens))
        else:
            self.link.send(P.encode(self.link.tx, P.SENS, seq, int(b.time_ns()), 0, *self._zeros))

    def serve(self, alive=lambda: True, max_timeouts=3):
        """Until the END frame is sent (and the flight's last TLM taken) or the flight is gone."""
        timeouts = 0
        while True:
            t = self.link.recv()
            if t is None:
                if not alive():
                    return "flight exited"
                if self.ended:
                    return "end"
                if self.link.errors["timeout"] and timeouts >= max_timeouts:
                    return "link timeout"
                timeouts += 1
                continue
            timeouts = 0
            if t == P.REQ:
                self.n_req += 1
                self.answer(self.link.rx_seq, self.link.payload())
            elif t == P.TLM:
                self.rec.row(self.link.payload(), self.sens)
            if self.ended and t == P.REQ:
                return "end"


def repl_events(text, t_boot_ns):
    """The flight's events from its REPL lines ``[t] EVT text`` (firmware/lib/adcs/events.py) as
    (t_ns, None, text), the form boards/twin/mission.summarize reads; whole seconds since boot."""
    out = []
    for line in text.splitlines():
        if line.startswith("[") and "] EVT " in line:
            head, _, msg = line.partition("] EVT ")
            try:
                out.append((t_boot_ns + int(head[1:]) * 1000000000, None, msg))
            except ValueError:
                continue
    return out


def run_pil(scenario="pycubed_1u", seed=1, duration_s=None, config=None, sim_overrides=None, form="py",
            heap=400 * 1024, port=None, timeout_s=10.0, orbits=3.0, flight_timeout_s=30.0, stream_wrapper=None,
            repl_live=None, data_fd=None):
    """A closed-loop PIL mission -> dict(summary=..., arrays=..., repl=...).  ``flight_timeout_s``:
    the device side's link timeout; ``stream_wrapper``: ``f(stream) -> stream`` between the host
    and the link (tests inject corruption with it); ``repl_live``, ``data_fd``: see Device (the
    pty board on the device interpreter, boards/twin/pty_pil.py)."""
    from boards.twin import shimpath

    shimpath.activate()
    from adcs import config as fconfig
    from boards.twin.adcs_board import Board
    from boards.twin.mission import MODE_NAMES, summarize
    from sim import Simulator, load_scenario

    sc = load_scenario(scenario, sim_overrides) if sim_overrides else load_scenario(scenario)
    sim = Simulator(sc, seed=int(seed))
    duration_s = float(orbits * sim.orbit_period_s if duration_s is None else duration_s)
    config = dict(config or {})
    config.setdefault("cal_path", "")           # no calibration store on the desktop drive
    cfg = fconfig.Config(config)
    board = Board(sim, duration_s=duration_s)
    rec = Recorder(sim, int(duration_s * 1000 / cfg.cycle_ms) + 2)
    wall0 = time.perf_counter()
    dev = None
    if port is None:
        dev = Device(config, form=form, heap=heap, timeout_s=timeout_s, flight_timeout_s=flight_timeout_s,
                     repl_live=repl_live, data_fd=data_fd)
        stream, alive = dev.stream, dev.alive
    else:
        stream, alive = SerialStream(port, timeout_s), (lambda: True)
    srv = Server(stream if stream_wrapper is None else stream_wrapper(stream), board, rec)
    try:
        ended = srv.serve(alive)
    finally:
        if dev is not None:
            device, repl = dev.finish()
        else:
            stream.close()
            device, repl = {"status": "board", "errors": {}}, ""
    wall = time.perf_counter() - wall0
    arrays = rec.arrays()
    last = rec.last or {}
    t_boot = rec.timeline[0][0] if rec.timeline else board.t0_ns
    adcs = types.SimpleNamespace(
        timeline=rec.timeline, t_boot_ns=t_boot, events=repl_events(repl, t_boot), faults=last.get("faults"),
        mem_errors=last.get("mem_errors"), read_errors=last.get("read_errors"),
        mode_name=MODE_NAMES[last["mode"]] if last else None, magcal=None,
        cal=types.SimpleNamespace(simcal_rms_uT=-1.0, simcal_rejected=False),
        est=types.SimpleNamespace(filter=None))
    summary = summarize(arrays, adcs, sim, cfg)
    mf = arrays["mem_free"]
    summary.update({
        "scenario": sc["meta"]["name"], "seed": int(seed), "duration_s": duration_s,
        "orbit_period_s": float(sim.orbit_period_s), "cycle_ms": int(cfg.cycle_ms),
        "settle_ms": int(cfg.settle_ms), "cycles": int(last.get("cycle", 0)), "ended": ended,
        "wall_s": wall, "config_errors": list(cfg.errors), "config": cfg.as_dict(),
        "target": port or ("device interpreter (%s, heap %d B)" % (form, heap)),
        "heap_device_bytes": int(heap) if port is None else 0,
        "heap_peak_bytes": int(heap - np.min(mf)) if port is None and len(mf) else 0,
        "link": {"requests": srv.n_req, "telemetry": rec.n, "host_errors": dict(srv.link.errors),
                 "flight_errors": device.get("errors", {}), "flight_link_errors": last.get("link_errors")},
        "device": {k: v for k, v in device.items() if k != "errors"},
    })
    return {"summary": summary, "arrays": arrays, "repl": repl}
