"""Python driver of ``testbed_sim`` (boards/testbed/sim/): the real testbed
firmware image running in simavr with the light box's I2C parts modelled.

    with TestbedSim() as sim:                  # builds with `make testbed-fw` if needed
        link = TestbedLink(sim.pty)            # the firmware's UART
        sim.set_field(3, (20.0, -5.0, 40.0))   # microtesla at magnetometer 3
        ev = sim.wait_for("LED", lambda e: e["n"][0] == (128, 256))

Every ``@`` line the harness prints becomes an event dict: ``kind``, ``t``
(simulated CPU cycles), and its other fields (``n`` for LED on-times as
(numerator, denominator) pairs, integers for the rest).  ``sim_seconds(t)``
converts cycles to seconds of simulated time.
"""
from __future__ import annotations

import collections
import os
import re
import subprocess
import threading
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BUILD = os.path.join(REPO, "build", "testbed")
FIRMWARE_ELF = os.path.join(BUILD, "testbed.elf")
HARNESS = os.path.join(BUILD, "testbed_sim")
F_CPU = 16_000_000


def sim_seconds(cycles: int) -> float:
    return cycles / F_CPU


def ensure_built() -> None:
    """Run `make testbed-fw` (a no-op when up to date; installs the Debian
    toolchain when missing).  Raises RuntimeError with make's output on failure."""
    import fcntl
    os.makedirs(BUILD, exist_ok=True)
    with open(os.path.join(BUILD, ".build.lock"), "w") as lock:   # one build at a time (pytest -n 2)
        fcntl.flock(lock, fcntl.LOCK_EX)
        r = subprocess.run(["make", "-s", "-C", REPO, "testbed-fw"], capture_output=True, text=True)
    if r.returncode != 0 or not (os.path.exists(FIRMWARE_ELF) and os.path.exists(HARNESS)):
        raise RuntimeError("`make testbed-fw` failed; it builds the testbed firmware with gcc-avr and the "
                           "simavr harness (Debian: gcc-avr avr-libc simavr libsimavr-dev libelf-dev):\n"
                           + r.stdout[-3000:] + r.stderr[-3000:])


_FIELD = re.compile(r"(\w+)=(\S+)")


def _parse(line: str) -> dict | None:
    if not line.startswith("@"):
        return None
    head, _, rest = line[1:].partition(" ")
    ev = {"kind": head}
    if head == "WARN":
        m = re.match(r"t=(\d+) (.*)", rest)
        if m:
            ev["t"] = int(m.group(1))
            ev["text"] = m.group(2)
        return ev
    for k, v in _FIELD.findall(rest):
        if k == "n":
            ev[k] = [tuple(int(x) for x in pair.split("/")) for pair in v.split(",")]
        else:
            try:
                ev[k] = int(v, 0)
            except ValueError:
                ev[k] = v
    return ev


class TestbedSim:
    __test__ = False

    def __init__(self, args=(), speed: float = 1.0, build: bool = True, ready_timeout: float = 30.0):
        if build:
            ensure_built()
        cmd = [HARNESS, FIRMWARE_ELF, "--speed", str(speed), *map(str, args)]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, bufsize=1)
        self.events: list[dict] = []
        self.lines: collections.deque = collections.deque(maxlen=2000)   # raw output, for error messages
        self._dac: dict = {}
        self._cv = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        ready = self.wait_for("READY", timeout=ready_timeout, since=0)
        self.pty = ready["pty"]

    def _read(self):
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            ev = _parse(line)
            with self._cv:
                self.lines.append(line)
                if ev:
                    self.events.append(ev)
                    if ev["kind"] == "DAC":
                        self._dac[ev["axis"]] = ev["code"]
                self._cv.notify_all()
        with self._cv:
            self.events.append({"kind": "EOF"})
            self._cv.notify_all()

    # ------------------------------------------------------------ queries
    def mark(self) -> int:
        """Index to pass as `since` to look only at later events."""
        with self._cv:
            return len(self.events)

    def wait_for(self, kind: str, pred=None, timeout: float = 30.0, since: int = 0) -> dict:
        deadline = time.monotonic() + timeout
        i = since
        with self._cv:
            while True:
                while i < len(self.events):
                    ev = self.events[i]
                    i += 1
                    if ev["kind"] == "EOF":
                        raise RuntimeError("testbed_sim exited:\n" + "\n".join(list(self.lines)[-30:]))
                    if ev["kind"] == kind and (pred is None or pred(ev)):
                        return ev
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no @{kind} event matching within {timeout} s; last lines:\n"
                                       + "\n".join(list(self.lines)[-15:]))
                self._cv.wait(left)

    def latest(self, kind: str, pred=None) -> dict | None:
        with self._cv:
            for ev in reversed(self.events):
                if ev["kind"] == kind and (pred is None or pred(ev)):
                    return ev
        return None

    def of_kind(self, kind: str, since: int = 0) -> list[dict]:
        with self._cv:
            return [e for e in self.events[since:] if e["kind"] == kind]

    def now_cycles(self) -> int:
        """Simulated time now (asks the harness for a STATUS line)."""
        return self.status()["t"]

    def sleep_sim(self, seconds: float, timeout: float = 120.0) -> int:
        """Wait until `seconds` of simulated time have passed (the simulation
        may run slower than the wall clock on a loaded machine)."""
        target = self.now_cycles() + int(seconds * F_CPU)
        deadline = time.monotonic() + timeout
        while True:
            now = self.now_cycles()
            if now >= target:
                return now
            if time.monotonic() > deadline:
                raise TimeoutError(f"simulated time did not advance {seconds} s within {timeout} s")
            time.sleep(min(0.05, (target - now) / F_CPU))

    def status(self) -> dict:
        m = self.mark()
        self.command("STATUS")
        return self.wait_for("STATS", since=m)

    def leds(self) -> list[tuple]:
        ev = self.latest("LED")
        return ev["n"] if ev else None

    def dac_codes(self) -> dict:
        """Latest code written to each DAC, {"X": code, ...}."""
        with self._cv:
            return dict(self._dac)

    # ------------------------------------------------------------ control
    def command(self, line: str):
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def set_field(self, k: int, b_uT):
        bx, by, bz = (float(v) for v in b_uT)
        self.command(f"FIELD {k} {bx!r} {by!r} {bz!r}")

    def close(self):
        if self.proc.poll() is None:
            try:
                self.command("QUIT")
                self.proc.stdin.close()
            except (BrokenPipeError, OSError):
                pass
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(timeout=2)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
