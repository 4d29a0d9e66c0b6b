"""Host side of the ports/qemu Cortex-M4F build: boot the image in QEMU under instruction
counting and run code on it over the raw REPL of the emulated UART (README.md in this folder).

    from boards.micropython.qemu import host
    r = host.call("cycle", "MEKF")      # -> dict printed by the frozen qdrive.main (QRESULT line)
    out = host.run("print(1 + 1)")      # -> stdout text of any snippet

Each call boots a fresh emulator (about a second), so runs never share heap state.
"""
import json
import os
import select
import shutil
import subprocess
import time

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
# the image `make device-qemu` builds; ADCS_QEMU_ELF selects another build (e.g. a different heap:
# QEMU_HEAP_KIB=1024 boards/micropython/qemu/build.sh build/qemu-heap1m)
ELF = os.environ.get("ADCS_QEMU_ELF") or os.path.join(REPO, "build", "qemu", "firmware.elf")
MACHINE = "mps2-an386"
ICOUNT = "shift=0"            # virtual clock: 1 ns per guest instruction


class DeviceError(RuntimeError):
    """The code raised on the device (message = its traceback) or the emulator misbehaved."""


def qemu_command(elf=ELF):
    exe = shutil.which("qemu-system-arm")
    if exe is None:
        raise DeviceError("qemu-system-arm not found: run `make device-qemu` (it installs it)")
    if not os.path.isfile(elf):
        raise DeviceError("%s not found: run `make device-qemu`" % elf)
    return [exe, "-machine", MACHINE, "-display", "none", "-monitor", "null", "-semihosting",
            "-icount", ICOUNT, "-serial", "stdio", "-kernel", elf]


class _Session:
    def __init__(self, elf, timeout):
        self.p = subprocess.Popen(qemu_command(elf), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, bufsize=0)
        self.deadline = time.monotonic() + timeout
        self.buf = b""

    def write(self, data):
        self.p.stdin.write(data)
        self.p.stdin.flush()

    def read_until(self, token):
        fd = self.p.stdout.fileno()
        while token not in self.buf:
            left = self.deadline - time.monotonic()
            if left <= 0:
                raise DeviceError("timeout waiting for %r; got %r" % (token, self.buf[-400:]))
            r, _, _ = select.select([fd], [], [], min(left, 1.0))
            if r:
                chunk = os.read(fd, 65536)
                if not chunk:
                    err = self.p.stderr.read().decode(errors="replace")
                    raise DeviceError("emulator exited (rc %s): %s; output %r"
                                      % (self.p.poll(), err.strip(), self.buf[-400:]))
                self.buf += chunk
        i = self.buf.index(token)
        out, self.buf = self.buf[:i], self.buf[i + len(token):]
        return out

    def close(self):
        if self.p.poll() is None:
            self.p.kill()
        self.p.wait()
        for f in (self.p.stdin, self.p.stdout, self.p.stderr):
            f.close()


def run(code, elf=ELF, timeout=600):
    """Execute ``code`` on a freshly booted image via the raw REPL -> its stdout (str)."""
    s = _Session(elf, timeout)
    try:
        s.read_until(b">>> ")                       # booted: friendly REPL prompt
        s.write(b"\x01")                            # Ctrl-A: raw REPL
        s.read_until(b"raw REPL; CTRL-B to exit\r\n>")
        data = code.encode()
        for i in range(0, len(data), 256):
            s.write(data[i:i + 256])
        s.write(b"\x04")                            # Ctrl-D: execute
        s.read_until(b"OK")
        out = s.read_until(b"\x04")
        err = s.read_until(b"\x04")
        if err.strip():
            raise DeviceError(err.decode(errors="replace").strip())
        return out.decode(errors="replace")
    finally:
        s.close()


def call(what, arg=None, elf=ELF, timeout=600, **kw):
    """qdrive.main(what, arg, **kw) on the device -> the dict of its QRESULT line."""
    args = ", ".join([repr(what), repr(arg)] + ["%s=%r" % kv for kv in sorted(kw.items())])
    out = run("import qdrive\nqdrive.main(%s)\n" % args, elf=elf, timeout=timeout)
    for line in out.splitlines():
        if line.startswith("QRESULT "):
            return json.loads(line[len("QRESULT "):])
    raise DeviceError("no QRESULT line in the device output: %r" % out[-800:])
