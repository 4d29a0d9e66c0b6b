"""Fault injection on the desktop twin: a board wrapper between the flight code and the twin
board (``run_mission(board_wrapper=...)``) that injects one fault class at a time, as the
hardware would present it to the flight code.

    from boards.twin.faults import FaultBoard, Fault, CLASSES
    wrap = lambda board, cfg: FaultBoard(board, Fault("mag_spike", t_s=1200, dur_s=300, seed=3))
    run_mission(..., board_wrapper=wrap)

Every class (``CLASSES``), what the flight code sees (boards/README.md interface: a read returns
False on a bus error and leaves ``out`` alone; boards/pycubed/adcs_board.py catches the OSError of a
NACK or a bus timeout and returns False):

* ``nack_gyro|nack_mag|nack_sun``: the device NACKs: its read returns False, for dur_s;
* ``timeout_gyro|timeout_mag|timeout_sun``: the bus times out: each read takes 0.4 s of board
  time, then returns False (the cycle overruns), for dur_s;
* ``hung_mag``: at t_s the magnetometer read never returns (a bus held low): board time runs on
  inside the read until the watchdog resets the board (or the run ends); the reset clears it;
* ``diode_stuck`` / ``diode_dead`` / ``diode_saturated``: diode j reads its value at the fault
  start / 0 / the TSL2561 clip level (1.3 AM0, its sun_saturated bit set), for dur_s;
* ``mag_spike``: on 20 % of the reads one axis is off by +-(200..800) uT, for dur_s;
* ``mag_stuck_axis``: one axis repeats its value at the fault start, for dur_s;
* ``gyro_dropout``: read_gyro returns False for dur_s;
* ``gyro_bias_jump``: the gyro bias of one axis jumps by 0.3 deg/s at t_s and stays;
* ``coil_fault``: the driver of one axis is dead (that axis gives no dipole), for dur_s;
* ``gps_loss``: no position fix for dur_s;
* ``clock_jump``: board time jumps by ``jump_s`` (default +3600 s, or -30 s) at t_s and stays;
* ``reset`` / ``brownout``: ``microcontroller.reset()`` semantics at t_s, in the middle of a
  random board call of that cycle (a brownout boots into safe mode: firmware/safemode.py);
* ``reset_in_write``: a reset at t_s, and the first write of the store after that boot is torn
  (a prefix of the new copy reaches the file, then the reset): two resets;
* ``drive_full``: every drive write fails (ENOSPC) for dur_s (the store falls back to the NVM),
  and a reset at the middle of the window;
* ``corrupt_cal``: at t_s one byte of the newest calibration copy on the drive is flipped, then
  a reset (the store must detect it and use the older copy);
* ``memory_error``: the heap is full (heap accountant limit at the live size: no allocation, not
  even the view an array read builds on the device, succeeds) for dur_s.

``log`` (a list of dicts) records what was injected and when (board time, s since the start).
Desktop side; never imported by flight code.
"""
import builtins
import errno
import os
import random

CLASSES = ("nack_gyro", "nack_mag", "nack_sun", "timeout_gyro", "timeout_mag", "timeout_sun", "hung_mag",
           "diode_stuck", "diode_dead", "diode_saturated", "mag_spike", "mag_stuck_axis", "gyro_dropout",
           "gyro_bias_jump", "coil_fault", "gps_loss", "clock_jump", "reset", "brownout", "reset_in_write",
           "drive_full", "corrupt_cal", "memory_error")
WINDOWED = ("nack_gyro", "nack_mag", "nack_sun", "timeout_gyro", "timeout_mag", "timeout_sun", "diode_stuck",
            "diode_dead", "diode_saturated", "mag_stuck_axis", "gyro_dropout", "coil_fault", "gps_loss")
RESET_CLASSES = ("hung_mag", "reset", "brownout", "reset_in_write", "drive_full", "corrupt_cal")
NS = 1000000000
SUN_CLIP = 1.3


class Fault:
    def __init__(self, kind, t_s, dur_s=300.0, seed=0, **params):
        if kind not in CLASSES:
            raise ValueError("unknown fault class %r (one of %s)" % (kind, ", ".join(CLASSES)))
        self.kind = kind
        self.t_s = float(t_s)
        self.dur_s = float(dur_s)
        self.rng = random.Random(seed)
        self.axis = params.get("axis", self.rng.randrange(3))
        self.diode = params.get("diode", self.rng.randrange(6))
        self.jump_s = params.get("jump_s", self.rng.choice((3600.0, -30.0)))
        self.params = params


class _Torn(Exception):
    pass


class FaultBoard:
    """The twin board with one Fault injected (see the module text).  Every other attribute is
    the inner board's."""

    def __init__(self, inner, fault, drive=None):
        self._b = inner
        self.f = fault
        self.drive = drive if drive is not None else getattr(inner, "twin_drive", None)
        self.log = []
        self._held = None
        self._reset_call = None        # the board call (count) at which the reset fires
        self._calls = 0
        self._done = False             # a one-shot fault has been injected
        self._tear_armed = False
        self._heap_old = None
        self._real_open = None

    def __getattr__(self, name):
        return getattr(self._b, name)

    # -- time -------------------------------------------------------------------------
    def _t_s(self):
        return (self._b.time_ns() - self._b.t0_ns) / 1e9

    def _active(self):
        t = self._t_s()
        return self.f.t_s <= t < self.f.t_s + self.f.dur_s

    def _note(self, what, **kw):
        d = {"t_s": round(self._t_s(), 3), "what": what}
        d.update(kw)
        self.log.append(d)

    def _tick(self):
        # called at every board call: the one-shot faults and the window edges
        self._calls += 1
        f = self.f
        k = f.kind
        t = self._t_s()
        if not self.log and k in WINDOWED and f.t_s <= t < f.t_s + f.dur_s:
            self._note("window start", dur_s=f.dur_s)
        if k == "memory_error":
            from boards.twin import heap
            if self._active() and self._heap_old is None:
                self._heap_old = [heap.set_limit(heap.live_bytes()), True]
                self._note("heap limit")
            elif not self._active() and self._heap_old is not None and self._heap_old[1]:
                heap.set_limit(self._heap_old[0])
                self._heap_old[1] = False
                self._note("heap limit lifted")
        if k == "drive_full":
            if self._active() and self._real_open is None:
                self._fill_drive(True)
            elif not self._active() and self._real_open is not None and self._real_open is not False:
                self._fill_drive(False)
        if self._done or t < f.t_s:
            return
        if k in ("reset", "brownout", "reset_in_write", "corrupt_cal") or (
                k == "drive_full" and t >= f.t_s + f.dur_s / 2):
            if self._reset_call is None:
                self._reset_call = self._calls + f.rng.randrange(0, 7)    # somewhere in this cycle
            if self._calls >= self._reset_call:
                self._done = True
                if k == "corrupt_cal":
                    self._corrupt_cal()
                if k == "reset_in_write":
                    self._arm_tear()
                self._reset("brownout" if k == "brownout" else "reset")

    def _reset(self, kind):
        import microcontroller
        self._note(kind)
        e = microcontroller.TwinReset("injected %s" % kind)
        microcontroller.cpu.reset_reason = microcontroller.ResetReason.SOFTWARE
        if kind == "brownout":
            e.twin_brownout = True
        raise e

    # -- store faults (files under the drive folder) ----------------------------------------
    def _drive_file(self, path):
        return self.drive is not None and os.path.abspath(str(path)).startswith(os.path.abspath(self.drive))

    def _fill_drive(self, on):
        if on:
            real = self._real_open = builtins.open
            me = self

            def full_open(path, mode="r", *a, **k):
                p = path
                from boards.twin import shimpath
                if me.drive is not None:
                    p = shimpath.drive_path(path, me.drive)
                if ("w" in mode or "a" in mode) and me._drive_file(p):
                    me._note("ENOSPC", path=str(path))
                    raise OSError(errno.ENOSPC, "No space left on device")
                return real(path, mode, *a, **k)
            builtins.open = full_open
            self._note("drive full")
        else:
            builtins.open = self._real_open
            self._real_open = False
            self._note("drive has room again")

    def _arm_tear(self):
        # the first store write of the next boot: a prefix of the copy, then the reset
        real = builtins.open
        me = self

        class TornFile:
            def __init__(self, f, path):
                self.f = f
                self.path = path

            def write(self, b):
                n = max(1, len(b) // 2)
                self.f.write(b[:n])
                self.f.close()
                builtins.open = real
                import microcontroller
                me._note("torn write", path=str(self.path), wrote=n, of=len(b))
                microcontroller.cpu.reset_reason = microcontroller.ResetReason.SOFTWARE
                raise microcontroller.TwinReset("injected reset in the middle of a store write")

            def __enter__(self):
                return self

            def __exit__(self, *a):
                self.f.close()
                return False

            def close(self):
                self.f.close()

        def tearing_open(path, mode="r", *a, **k):
            f = real(path, mode, *a, **k)
            if "w" in mode and "b" in mode and str(path).rsplit("/", 1)[-1].startswith("adcs_"):
                return TornFile(f, path)
            return f
        builtins.open = tearing_open

    def _corrupt_cal(self):
        from adcs import persist
        if self.drive is None:
            return
        best = None
        for tag in ("a", "b"):
            p = os.path.join(self.drive, "adcs_cal." + tag)
            if os.path.exists(p):
                with open(p, "rb") as fh:
                    seq = persist.decode(fh.read())[0]
                if best is None or seq > best[0]:
                    best = (seq, p)
        if best is None:
            self._note("no calibration record to corrupt")
            return
        with open(best[1], "rb") as fh:
            b = bytearray(fh.read())
        i = self.f.rng.randrange(len(b))
        b[i] ^= 1 << self.f.rng.randrange(8)
        with open(best[1], "wb") as fh:
            fh.write(b)
        self._note("corrupted", path=best[1], byte=i)

    # -- the interface ----------------------------------------------------------------
    def time_ns(self):
        self._tick()
        t = self._b.time_ns()
        if self.f.kind == "clock_jump" and (t - self._b.t0_ns) / 1e9 >= self.f.t_s:
            if not self._done:
                self._done = True
                self._note("clock jump", jump_s=self.f.jump_s)
            t += int(self.f.jump_s * NS)
        return t

    def wait_until(self, t_ns):
        if self.f.kind == "clock_jump" and self._done:
            t_ns -= int(self.f.jump_s * NS)          # the flight's time is offset, the simulator's is not
        self._tick()
        return self._b.wait_until(t_ns)

    def _stall(self, seconds):
        self._b.twin_idle(seconds)

    def read_gyro(self, out):
        self._tick()
        k = self.f.kind
        if self._active() and k in ("nack_gyro", "gyro_dropout"):
            return False
        if self._active() and k == "timeout_gyro":
            self._stall(0.4)
            return False
        ok = self._b.read_gyro(out)
        if k == "gyro_bias_jump" and self._t_s() >= self.f.t_s:
            if not self._done:
                self._done = True
                self._note("bias jump", axis=self.f.axis)
            out[self.f.axis] = float(out[self.f.axis]) + 0.3 * 3.141592653589793 / 180.0
        return ok

    def read_mag(self, out):
        self._tick()
        k = self.f.kind
        act = self._active()
        if act and k == "nack_mag":
            return False
        if act and k == "timeout_mag":
            self._stall(0.4)
            return False
        if k == "hung_mag" and self._t_s() >= self.f.t_s and not self._done:
            self._done = True                    # once: the reset re-initialises the bus
            self._note("hung read")
            while True:                          # never returns: the watchdog (or the end) decides
                self._stall(1.0)
        ok = self._b.read_mag(out)
        if act and k == "mag_spike" and self.f.rng.random() < 0.2:
            if not self._done:
                self._done = True
                self._note("first spike")
            a = self.f.rng.randrange(3)
            out[a] = float(out[a]) + self.f.rng.choice((-1, 1)) * self.f.rng.uniform(200.0, 800.0)
        if k == "mag_stuck_axis":
            if act:
                if self._held is None:
                    self._held = float(out[self.f.axis])
                out[self.f.axis] = self._held
            else:
                self._held = None
        return ok

    def read_sun(self, out):
        self._tick()
        k = self.f.kind
        act = self._active()
        if act and k == "nack_sun":
            return False
        if act and k == "timeout_sun":
            self._stall(0.4)
            return False
        ok = self._b.read_sun(out)
        j = self.f.diode
        if act and k == "diode_dead":
            out[j] = 0.0
        elif act and k == "diode_saturated":
            out[j] = SUN_CLIP
            self._b.sun_saturated |= 1 << j
        elif k == "diode_stuck":
            if act:
                if self._held is None:
                    self._held = float(out[j])
                out[j] = self._held
            else:
                self._held = None
        return ok

    @property
    def sun_saturated(self):
        return self._b.sun_saturated

    def read_position(self, out):
        self._tick()
        if self._active() and self.f.kind == "gps_loss":
            return False
        return self._b.read_position(out)

    def set_dipole(self, m):
        self._tick()
        if self._active() and self.f.kind == "coil_fault":
            m2 = [float(m[i]) for i in range(3)]
            m2[self.f.axis] = 0.0
            return self._b.set_dipole(m2)
        return self._b.set_dipole(m)

    def coils_off(self):
        self._tick()
        return self._b.coils_off()

    def twin_idle(self, seconds):
        return self._b.twin_idle(seconds)

    @property
    def on_cycle(self):
        # the runner's recorder runs outside the flight's heap (a full heap is the flight's fault)
        hook = self._b.on_cycle
        if hook is None or self.f.kind != "memory_error":
            return hook

        def lifted(adcs):
            from boards.twin import heap
            old = heap.set_limit(None)
            try:
                hook(adcs)
            finally:
                heap.set_limit(old)
        return lifted

    @on_cycle.setter
    def on_cycle(self, hook):
        self._b.on_cycle = hook

    def finish(self):
        # undo process-wide patches (heap limit, open) at the end of the run
        if self._heap_old and self._heap_old[1]:
            from boards.twin import heap
            heap.set_limit(self._heap_old[0])
            self._heap_old[1] = False
        if self._real_open:
            builtins.open = self._real_open
