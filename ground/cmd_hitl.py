"""`adcs hitl`: the hardware-in-the-loop host loop (ground/hitl_loop.py)."""
import argparse
import json
import os
import sys

from ground import validate as V

NAME = "hitl"
HELP = ("hardware-in-the-loop run: truth simulator -> light-box LEDs and Helmholtz coils, box magnetometers "
        "-> satellite dipole -> dynamics (--port for a real box, --emulate for simavr + emulated box)")


def add_arguments(p):
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--port", help="serial port of the light box's Arduino (e.g. /dev/ttyACM0)")
    g.add_argument("--emulate", action="store_true",
                   help="run the firmware in simavr with an emulated box and a B-dot stand-in satellite")
    p.add_argument("--duration-s", dest="duration", type=float, default=60.0, metavar="S",
                   help="simulated seconds (default 60)")
    p.add_argument("--duration", dest="duration", action=V.Deprecated, new="--duration-s", convert=float,
                   help=argparse.SUPPRESS)
    p.add_argument("--dt", type=float, default=0.2, help="loop period, simulated seconds (default 0.2)")
    p.add_argument("--time-scale", type=float, default=1.0,
                   help="simulated seconds per wall second (default 1 = real time; 0 = as fast as the link allows)")
    p.add_argument("--flight", action="store_true",
                   help="with --emulate: fly the unchanged flight code (firmware/code.py on the twin's shim) in the "
                        "box instead of the B-dot stand-in")
    p.add_argument("--scenario", default="pycubed_1u")
    p.add_argument("--sim", action="append", default=[], metavar="KEY=VALUE",
                   help="override one scenario key (repeatable), e.g. --sim attitude.initial=tumbling")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--led-cal", help="JSON: lux_full (6), am0_lux, optional tables (6 x 17)")
    p.add_argument("--coil-cal", help="JSON: uT_per_code (3)")
    p.add_argument("--field", choices=("reproduce", "cancel"), default="reproduce",
                   help="Helmholtz coils reproduce the simulated body-frame field (default) or cancel the lab field")
    p.add_argument("--link-timeout-ms", type=int, default=1000)
    p.add_argument("--reconnects", type=int, default=3)
    p.add_argument("--out", default="out/hitl")
    p.add_argument("--no-progress", action="store_true")


def _fail(msg):
    print(f"adcs hitl: {msg}", file=sys.stderr)
    return 2


def run(args):
    import numpy as np

    from ground.hitl_link import LinkError, ProtocolVersionError, TestbedLink
    from ground.hitl_loop import CoilCalibration, HitlLoop, LedCalibration

    if not args.duration > 0 or not args.dt > 0:
        return _fail(f"--duration-s {args.duration} and --dt {args.dt} must be positive")
    if args.time_scale < 0:
        return _fail(f"--time-scale {args.time_scale} must be >= 0")
    if args.port and "://" not in args.port and not os.path.exists(args.port):
        return _fail(f"--port {args.port}: no such serial port (is the light box's Arduino plugged in?)")
    try:
        led = LedCalibration.load(args.led_cal) if args.led_cal else LedCalibration()
        coil = CoilCalibration()
        if args.coil_cal:
            with open(args.coil_cal) as f:
                c = np.asarray(json.load(f)["uT_per_code"], float)
            if c.shape != (3,) or np.any(c == 0):
                return _fail(f"{args.coil_cal}: uT_per_code must be three non-zero numbers")
            coil.uT_per_code = c
    except (OSError, ValueError, KeyError) as e:
        return _fail(f"calibration file: {e}")

    if args.flight and not args.emulate:
        return _fail("--flight needs --emulate (with a real box the flight code runs on the PyCubed itself)")
    from ground.cmd_mission import _parse_sets
    from sim import Simulator, load_scenario
    try:
        over = _parse_sets(args.sim, "--sim", typed=True)
        sc = load_scenario(args.scenario, over) if over else load_scenario(args.scenario)
    except (OSError, ValueError, KeyError) as e:
        return _fail(f"scenario: {e}")
    sim = Simulator(sc, seed=args.seed)

    tsim = None
    after = None
    if args.emulate:
        from ground.hitl_box import EmulatedBox, SatelliteStandIn
        from ground.hitl_sim import TestbedSim
        tsim = TestbedSim()
        box = EmulatedBox(tsim, uT_per_code=coil.uT_per_code)
        sat = SatelliteStandIn(box)
        box.push_fields()

        def after_standin(loop, codes):
            want = {a: 2048 + int(c) for a, c in zip("XYZ", codes)}
            tsim.wait_for("EN", lambda e: e["coil_enable"] == 1, timeout=30)
            for a, code in want.items():
                if tsim.dac_codes().get(a) != code:
                    tsim.wait_for("DAC", lambda e, a=a, code=code: e["axis"] == a and e["code"] == code, timeout=30)
            sat.update(loop.dt)
            tsim.sleep_sim(0.015)       # one 80 Hz magnetometer sample

        if args.flight:
            from ground.hitl_flight import box_after_actuate
            after = box_after_actuate(tsim)
        else:
            after = after_standin

        def connect():
            return TestbedLink(tsim.pty, reply_timeout=20.0)
    else:
        def connect():
            return TestbedLink(args.port)

    loop = HitlLoop(connect, sim, led, coil, dt_s=args.dt, time_scale=args.time_scale,
                    link_timeout_ms=args.link_timeout_ms, reconnects=args.reconnects, after_actuate=after,
                    field_mode=args.field)
    if args.emulate:
        loop.true_dipole = lambda: box.sat_dipole.copy()
    os.makedirs(args.out, exist_ok=True)
    summary = {"status": "not started"}
    try:
        if args.flight:
            from ground.hitl_flight import run_flight_in_box
            board, lines, status = run_flight_in_box(loop, box, args.duration, progress=not args.no_progress)
            with open(os.path.join(args.out, "flight_log.txt"), "w") as f:
                f.write("\n".join(map(str, lines)) + "\n")
            summary = {"status": status, "steps": len(loop.log["t_s"]), "events": loop.events,
                       "flight_reads": board.n_reads}
        else:
            summary = loop.run(args.duration, progress=not args.no_progress)
    except ProtocolVersionError as e:
        return _fail(str(e))
    except (LinkError, OSError) as e:
        summary = {"status": f"stopped: {e}", "events": loop.events}
    finally:
        loop.save(os.path.join(args.out, "hitl.npz"), summary)
        with open(os.path.join(args.out, "summary.json"), "w") as f:
            json.dump(summary, f, indent=1, default=str)
        if tsim:
            tsim.close()
    L = loop.log
    print(f"hitl: {summary['status']}, {summary.get('steps', 0)} steps of {args.dt} s")
    if L["dipole_est_Am2"] and args.emulate:
        err = np.asarray(L["dipole_est_Am2"]) - np.asarray(L["dipole_true_Am2"])
        print(f"  dipole estimate error rms {np.sqrt(np.mean(err ** 2)):.2e} A m^2")
    if L["omega_rad_s"]:
        w = np.linalg.norm(np.asarray(L["omega_rad_s"]), axis=1)
        print(f"  |omega| {w[0]:.4f} -> {w[-1]:.4f} rad/s")
    print(f"  log: {os.path.join(args.out, 'hitl.npz')}")
    return 0 if summary["status"] == "completed" else 1
