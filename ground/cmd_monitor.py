"""`adcs monitor [--port P] [--data-port P] [--record LOG.jsonl] [--plot PNG]`: watch a board live.

Opens the board's REPL port (and its data port when there is one: the binary beacons, see
``ground/monitor.py`` for what travels where), shows the ADCS status and events as an updating
view (``rich``): mode, rates, attitude sigma, calibration state, free heap, faults, the last
beacon decoded with the flight's versioned dictionary; records everything received, raw and
decoded, as JSON lines (``--record``, default ``out/monitor/<time>.jsonl``) for ``adcs plot``.
A reset or replug is survived: the ports are reopened and the gap is marked in view and record.
Garbage and truncated lines are shown and recorded as such.

Keys: Ctrl-C interrupts code.py on the board (sends 0x03), Ctrl-D soft-reboots it (0x04),
Ctrl-] or q quits.  ``adcs repl`` is the raw passthrough.
"""
import argparse
import os
import sys
import threading
import time

from ground import boardfind, monitor
from ground import validate as V

NAME = "monitor"
HELP = "live view of the ADCS on a board's REPL (+ data port beacons), recorded as JSON lines"

KEY_QUIT = ("\x1d", "q")


def add_arguments(p):
    p.add_argument("--port", help="REPL serial port (default: the single board found)")
    p.add_argument("--data-port", help="data serial port carrying the beacons (default: the board's, if it has one)")
    p.add_argument("--no-data", action="store_true", help="do not open the data port")
    p.add_argument("--record", metavar="LOG.jsonl", help="record file (default out/monitor/<UTC time>.jsonl)")
    p.add_argument("--plain", action="store_true", help="print one line per record instead of the live view "
                                                         "(the default when stdout is not a terminal)")
    p.add_argument("--duration-s", dest="duration", type=float, default=None, metavar="S",
                   help="stop after this many seconds")
    p.add_argument("--duration", dest="duration", action=V.Deprecated, new="--duration-s", convert=float,
                   help=argparse.SUPPRESS)
    p.add_argument("--plot", metavar="PNG", help="when done, draw the recorded run (as adcs plot)")
    p.add_argument("--baud", type=int, default=115200, help="baud rate (USB CDC ignores it; default 115200)")


def _fmt(v, f="%s"):
    return "-" if v is None else f % v


def flags_text(f):
    names = ("sun", "lit", "magcal", "diodecal", "pos", "gyro", "mag", "sunread", "coils")
    return " ".join(n for i, n in enumerate(names) if f & (1 << i)) or "-"


def render(session, ports):
    """The live view (a rich renderable)."""
    from rich.console import Group
    from rich.panel import Panel
    from rich.table import Table
    from rich.text import Text
    st = session.status or {}
    bc = (session.beacon or {}).get("beacon") or {}
    conn = "  ".join("%s %s %s" % (k, v, "connected" if session.connected.get(k) else "WAITING (gap)")
                     for k, v in ports.items())
    head = Text("adcs monitor  %s  up %.0fs" % (conn, time.time() - session.t0), style="bold")
    t = Table.grid(padding=(0, 2))
    for _ in range(4):
        t.add_column()
    t.add_row("mode", Text(_fmt(st.get("mode") or bc.get("mode_name")), style="bold cyan"),
              "time in mode", _fmt(st.get("mode_t", bc.get("mode_time_s")), "%ss"))
    t.add_row("rate", _fmt(st.get("rate", bc.get("rate_deg_s")), "%.3f deg/s"),
              "|B|", _fmt(st.get("B"), "%.1f uT"))
    t.add_row("sigma att", _fmt(bc.get("sigma_att_deg", st.get("sig_att")), "%.3f deg"),
              "sigma bias", _fmt(bc.get("sigma_bias_deg_s"), "%.2e deg/s"))
    cal = "mag %s/%s" % (_fmt(st.get("mag_n", bc.get("magcal_samples"))), _fmt(st.get("mag_target")))
    if bc:
        f = bc.get("flags", 0)
        cal += "  magcal %s  diodecal %s  tries %s  C %.3f" % (
            "ok" if f & 4 else "no", "ok" if f & 8 else "no", bc.get("magcal_tries"), bc.get("diode_C_mean", 0.0))
    t.add_row("calibration", cal, "sun/lit", "%s/%s" % (_fmt(st.get("sun")), _fmt(st.get("lit"))))
    t.add_row("free heap", _fmt(bc.get("mem_free", st.get("free")), "%s B"),
              "faults / MemoryError", "%s / %s" % (_fmt(st.get("faults", bc.get("faults"))),
                                                    _fmt(st.get("mem_errors", bc.get("mem_errors")))))
    if bc:
        t.add_row("beacon", "seq %s  cycle %s  t %s s" % (bc.get("seq"), bc.get("cycle"), bc.get("t_s")),
                  "cycle / slips / read err", "%s ms / %s / %s" % (bc.get("cycle_ms"), bc.get("slips"),
                                                                  bc.get("read_errors")))
        q = bc.get("q_est") or []
        t.add_row("q_est", " ".join("%+.4f" % x for x in q), "flags", flags_text(bc.get("flags", 0)))
    ev = Table.grid()
    ev.add_column()
    for e in session.events[-8:]:
        ev.add_row(Text("[%s] %s" % (e.get("t_board"), e.get("text")),
                        style="yellow" if "mode_to" in e else ("red" if "SAFE" in e.get("text", "") or
                                                               "Error" in e.get("text", "") else "")))
    other = Table.grid()
    other.add_column()
    style = {"garbage": "red", "truncated": "magenta", "bad_frame": "red", "gap": "bold red", "board": "dim"}
    for r in session.board_lines[-6:]:
        what = r.get("text") or r.get("why") or r.get("device") or ""
        if r["kind"] == "gap":
            what = ("gap %s: %s" % (r.get("what"), r.get("why") or "%.1f s, reconnected to %s" % (
                r.get("gap_s", 0), r.get("device"))))
        other.add_row(Text("%s %s: %s" % (r["port"], r["kind"], what[:120]), style=style.get(r["kind"], "")))
    c = session.counts
    counts = Text("status %d  events %d  beacons %d  garbage %d  truncated %d  bad frames %d  gaps %d"
                  % (c["status"], c["event"], c["beacon"], c["garbage"], c["truncated"], c["bad_frame"],
                     c["gap"] // 2 + c["gap"] % 2), style="dim")
    keys = Text("Ctrl-C interrupt code.py   Ctrl-D soft reboot   Ctrl-] or q quit", style="dim")
    return Group(head, Panel(t, title="ADCS"), Panel(ev, title="events"), Panel(other, title="board / link"),
                 counts, keys)


def plain_line(rec):
    k = rec["kind"]
    if k == "status":
        return "%s [%d] %s t=%ds rate=%.3f sig_att=%.3f mag=%d/%d free=%d faults=%d" % (
            k, rec["t_board"], rec["mode"], rec["mode_t"], rec["rate"], rec["sig_att"],
            rec["mag_n"], rec["mag_target"], rec["free"], rec["faults"])
    if k == "beacon":
        b = rec["beacon"]
        return "beacon seq=%d %s cycle=%d rate=%.3f sigma_att=%.3f mem_free=%d" % (
            b["seq"], b["mode_name"], b["cycle"], b["rate_deg_s"], b["sigma_att_deg"], b["mem_free"])
    if k == "event":
        return "event %s" % rec["text"]
    return "%s %s" % (k, rec.get("text") or rec.get("why") or rec.get("device") or rec.get("what") or "")


class Keys:
    """Keyboard in cbreak mode (Ctrl-C still a signal): Ctrl-C -> 0x03, Ctrl-D -> 0x04, quit."""

    def __init__(self, send, stop):
        self.send = send
        self.stop = stop
        self.old = None

    def __enter__(self):
        import signal
        self._old_sig = None
        if sys.stdin.isatty():
            # at a terminal Ctrl-C is for the board; q or Ctrl-] quits.  Otherwise (a pipe, a test)
            # Ctrl-C keeps its meaning and stops the monitor.
            try:
                self._old_sig = signal.signal(signal.SIGINT, lambda *a: self.send(b"\x03"))
            except ValueError:       # not the main thread
                pass
            import termios
            import tty
            fd = sys.stdin.fileno()
            self.old = termios.tcgetattr(fd)
            tty.setcbreak(fd)
            threading.Thread(target=self._read, daemon=True).start()
        return self

    def _read(self):
        while not self.stop.is_set():
            ch = os.read(sys.stdin.fileno(), 1).decode("latin-1")
            if ch in KEY_QUIT:
                self.stop.set()
            elif ch == "\x04":
                self.send(b"\x04")

    def __exit__(self, *exc):
        import signal
        if self._old_sig is not None:
            signal.signal(signal.SIGINT, self._old_sig)
        if self.old is not None:
            import termios
            termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, self.old)
        return False


def resolve_ports(args):
    """(repl port, data port or None, serial number) from the options or the single board."""
    if args.port:
        data = args.data_port
        sn = None
        if data is None and not args.no_data:
            try:
                b = boardfind.pick_board(port=args.port)
                data, sn = b.data_port, b.serial
            except boardfind.BoardError:
                pass
        return args.port, (None if args.no_data else data), sn
    b = boardfind.pick_board(need="repl")
    return b.repl_port, (None if args.no_data else (args.data_port or b.data_port)), b.serial


def _resolver(which, port, sn):
    """After a replug the port may come back under another name: find it by USB serial number."""
    if not sn:
        return None

    def resolve():
        if os.path.exists(port):
            return port
        try:
            for b in boardfind.find_boards():
                if b.serial == sn:
                    return b.repl_port if which == "repl" else b.data_port
        except Exception:  # noqa: BLE001 - keep retrying
            return None
        return None
    return resolve


def run(args, stop=None, until=None):
    try:
        repl, data, sn = resolve_ports(args)
    except boardfind.BoardError as e:
        print("adcs monitor: %s" % e)
        return 2
    record = args.record
    if not record:
        os.makedirs(os.path.join("out", "monitor"), exist_ok=True)
        record = os.path.join("out", "monitor", time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()) + ".jsonl")
    else:
        d = os.path.dirname(os.path.abspath(record))
        if not os.path.isdir(d):
            print("adcs monitor: --record %s: folder %s does not exist" % (record, d))
            return 2
    import queue
    q = queue.Queue()
    session = monitor.Session(record)
    links = [monitor.Link("repl", repl, q, resolve=_resolver("repl", repl, sn), baud=args.baud).start()]
    ports = {"repl": repl}
    if data:
        links.append(monitor.Link("data", data, q, resolve=_resolver("data", data, sn), baud=args.baud).start())
        ports["data"] = data
    stop = stop or threading.Event()
    t_end = None if args.duration is None else time.monotonic() + args.duration

    def done(s):
        return (t_end is not None and time.monotonic() >= t_end) or (until is not None and until(s))
    plain = args.plain or not sys.stdout.isatty()
    for name, p in ports.items():
        if os.name == "posix" and not os.path.exists(p):
            print("adcs monitor: %s port %s is not there (yet): waiting for it" % (name, p), flush=True)
    print("adcs monitor: REPL %s%s, recording to %s" % (repl, ", data %s" % data if data else " (no data port: "
                                                        "no beacons)", record), flush=True)
    try:
        with Keys(links[0].write, stop):
            if plain:
                session.listeners.append(lambda r: print(plain_line(r), flush=True))
                monitor.run_links(links, session, until=done, stop=stop)
            else:
                from rich.live import Live
                with Live(render(session, ports), refresh_per_second=4, screen=False) as live:
                    last = [0.0]

                    def tick():
                        if time.monotonic() - last[0] > 0.25:
                            last[0] = time.monotonic()
                            live.update(render(session, ports))
                    monitor.run_links(links, session, until=done, stop=stop, on_tick=tick)
    finally:
        for lk in links:
            lk.stop()
        session.close()
    c = session.counts
    print("adcs monitor: %d status lines, %d events, %d beacons, %d garbage, %d truncated, %d bad frames; "
          "record %s" % (c["status"], c["event"], c["beacon"], c["garbage"], c["truncated"], c["bad_frame"], record))
    if args.plot:
        from ground import cmd_plot
        return cmd_plot.plot(record, args.plot)
    return 0
