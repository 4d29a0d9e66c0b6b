"""`adcs bench-sim`: truth-simulator speed, in simulated seconds per wall second on
one core: (a) orbit + attitude + IGRF + sensors at 0.1 s steps, (b) the same with
full-resolution Earth albedo for six diodes at 5 Hz. Also the twin-style stepping
rate (step 0.1 s + read_sensors each step) and, if the `bsk` wheel is importable,
Basilisk's figure for a comparable set-up (it is not a dependency)."""
import os
import time

NAME = "bench-sim"
HELP = "truth-simulator speed (simulated s per wall s): (a) no albedo, (b) albedo at 5 Hz; Basilisk if installed"


def add_arguments(parser):
    parser.add_argument("--duration", type=float, default=5600.0, help="simulated seconds per figure (default 5600 ~ 1 orbit)")
    parser.add_argument("--scenario", default="pycubed_1u")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-bsk", action="store_true", help="skip the Basilisk comparison")


def _one_core():
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
        return True
    except (AttributeError, OSError):
        return False


def _run(sc, seed, dur, albedo):
    from sim import Simulator

    model = "auto" if albedo else None
    sim = Simulator(sc, seed=seed, albedo_model=model)
    sim.run(10.0)                               # JIT warm-up, first chunk
    t0 = time.perf_counter()
    sim.run(dur)
    wall = time.perf_counter() - t0
    return dur / wall, sim


def _twin(sc, seed, dur):
    from sim import Simulator

    sim = Simulator(sc, seed=seed, albedo_model=None)
    sim.step(1.0)
    n = int(dur / 0.1)
    t0 = time.perf_counter()
    for _ in range(n):
        sim.step(0.1, (0.0, 0.0, 0.0))
        sim.read_sensors()
    return n * 0.1 / (time.perf_counter() - t0)


def run(args):
    from sim import load_scenario

    pinned = _one_core()
    sc = load_scenario(args.scenario)
    print("scenario %s, dt %.3g s, EGM2008 %dx%d + Harris-Priester + SRP + Sun/Moon, IGRF-14, all torques on%s"
          % (sc["meta"]["name"], sc["attitude"]["dt_s"], sc["orbit"]["forces"]["gravity_degree"],
             sc["orbit"]["forces"]["gravity_order"], ", pinned to one core" if pinned else ""))
    sa, _ = _run(sc, args.seed, args.duration, albedo=False)
    print("(a) orbit + attitude + IGRF + sensors logged every 0.1 s step: %8.0f x real time" % sa)
    sb, sim = _run(sc, args.seed, args.duration, albedo=True)
    am = sim.albedo_model
    desc = "none (sim/albedo.py missing)" if am is None else getattr(am, "source", type(am).__name__)
    print("(b) (a) + albedo, 6 diodes at %.0f Hz [grid: %s]: %8.0f x real time"
          % (sc["sensors"]["sun"]["rate_hz"], desc, sb))
    st = _twin(sc, args.seed, min(args.duration, 600.0))
    print("    twin-style: step(0.1) + read_sensors() per step (no albedo): %8.0f x real time" % st)
    if not args.no_bsk:
        from ground import bench_bsk

        bench_bsk.report(min(args.duration, 5668.0))
    return 0
