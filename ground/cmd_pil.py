"""`adcs pil`: processor-in-the-loop mission.  The flight code (firmware/code.py with the link board,
boards/link/) runs on the device interpreter (`make device`) or on a real PyCubed (--port, its USB
data port); this host runs the truth simulator and serves the link (ground/pil_host.py), then
prints the timeline and summary as `adcs mission` does and saves out/<dir>/mission.npz +
summary.json + repl.txt."""
import json
import os

NAME = "pil"
HELP = "processor-in-the-loop mission: flight code on the device interpreter or a board, over the link"

FORMS = ("py", "mpy", "frozen")


def add_arguments(p):
    from ground import cmd_mission

    cmd_mission.add_arguments(p)
    p.set_defaults(out="out/pil")
    p.add_argument("--form", default="py", choices=FORMS,
                   help="flight code on the device interpreter as .py, .mpy or frozen (default py)")
    p.add_argument("--heap-kib", type=float, default=400.0,
                   help="device interpreter heap, KiB (-X heapsize; default 400: the .py form compiles in it)")
    p.add_argument("--port", default=None,
                   help="a PyCubed's USB data port (e.g. /dev/ttyACM1) instead of the device interpreter")
    p.add_argument("--timeout-s", type=float, default=10.0, help="link read timeout, s (default 10)")


def check(args):
    from ground import cmd_mission
    from ground import validate as V

    cfg, sim_over, duration_s = cmd_mission.check(args)
    if not (16.0 <= args.heap_kib <= 65536.0):
        raise V.UsageError("--heap-kib %g: must be within 16 .. 65536 KiB (command line)" % args.heap_kib)
    if not (0.1 <= args.timeout_s <= 600.0):
        raise V.UsageError("--timeout-s %g: must be within 0.1 .. 600 s (command line)" % args.timeout_s)
    if args.port is not None and not os.path.exists(args.port):
        raise V.UsageError("--port %s: no such device (see `adcs boards`)" % args.port)
    if args.port is None:
        from boards.micropython import interp
        if interp.exe(frozen=(args.form == "frozen")) is None:
            raise V.UsageError("device interpreter not built (%s)" % interp.BUILD_HINT)
    if args.config:
        from boards.twin import shimpath
        shimpath.activate()
        from adcs import config as fconfig
        full = fconfig.load(args.config).as_dict()
        full.update(cfg)
        cfg = full
    return cfg, sim_over, duration_s


def run(args):
    cfg, sim_over, duration_s = check(args)
    from ground.cmd_mission import print_report
    from ground.pil_host import run_pil
    from boards.twin.mission import _json_default
    import numpy as np

    res = run_pil(args.scenario, seed=args.seed, duration_s=duration_s, config=cfg, sim_overrides=sim_over or None,
                  form=args.form, heap=int(args.heap_kib * 1024), port=args.port, timeout_s=args.timeout_s,
                  orbits=args.orbits)
    s = res["summary"]
    if args.verbose:
        print(res["repl"])
    print("PIL target: %s; ended: %s" % (s["target"], s["ended"]))
    print_report(s, out=lambda line: print(line.replace("(twin accountant)", "(device mem_free)")))
    lk = s["link"]
    print("  link: %d requests, %d telemetry frames; host-side errors %s; flight-side errors %s"
          % (lk["requests"], lk["telemetry"], _errs(lk["host_errors"]), _errs(lk["flight_errors"])))
    os.makedirs(args.out, exist_ok=True)
    np.savez_compressed(os.path.join(args.out, "mission.npz"), **res["arrays"])
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        json.dump(s, f, indent=2, default=_json_default)
    with open(os.path.join(args.out, "repl.txt"), "w") as f:
        f.write(res["repl"])
    print("")
    print("wrote %s" % ", ".join(os.path.join(args.out, f) for f in ("mission.npz", "summary.json", "repl.txt")))
    ok = s["ended"] == "end" and not s.get("faults") and s.get("device", {}).get("status") in ("end", "board")
    return 0 if ok else 1


def _errs(d):
    bad = ", ".join("%s %d" % (k, v) for k, v in sorted(d.items()) if v)
    return bad or "none"
