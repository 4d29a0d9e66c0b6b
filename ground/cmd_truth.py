"""`adcs truth`: run the truth simulator alone (no flight code, coils off) and
write an NPZ log with named SI columns; the format is documented in sim/README.md."""
import os
import time

NAME = "truth"
HELP = "run the truth simulator alone (coils off) and write an NPZ log of truth and every sensor reading"


def add_arguments(parser):
    parser.add_argument("--scenario", default="pycubed_1u",
                        help="scenario file or built-in name (sim/scenarios/*.toml; default pycubed_1u)")
    parser.add_argument("--seed", type=int, default=1, help="random seed (orbit, parameters, noise); default 1")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds (default: one orbit period)")
    parser.add_argument("--out", default="out/truth.npz", help="output NPZ path (default out/truth.npz)")
    parser.add_argument("--log-every", type=float, default=None,
                        help="log interval in s, a multiple of attitude.dt_s (default: every integrator step)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scenario key, e.g. --set orbit.forces.drag=false (TOML value syntax)")


def parse_overrides(items):
    import tomllib

    out = {}
    for it in items:
        if "=" not in it:
            raise SystemExit("--set %r: expected KEY=VALUE" % it)
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = tomllib.loads("v = " + v)["v"]
        except tomllib.TOMLDecodeError:
            out[k.strip()] = v    # bare string
    return out


def run(args):
    from sim import Simulator, load_scenario
    from sim.scenario import ScenarioError

    try:
        sc = load_scenario(args.scenario, parse_overrides(args.set))
        sim = Simulator(sc, seed=args.seed)
    except (ScenarioError, ValueError) as exc:
        print("adcs truth: %s" % exc)
        return 2
    dur = args.duration if args.duration is not None else round(sim.orbit_period_s / sim.dt_s) * sim.dt_s
    if dur <= 0:
        print("adcs truth: --duration must be positive")
        return 2
    dur = round(dur / sim.dt_s) * sim.dt_s
    t0 = time.perf_counter()
    log = sim.run(dur, log_path=args.out, log_every_s=args.log_every)
    wall = time.perf_counter() - t0
    n = len(log["t_s"])
    print("scenario %s, seed %d: %.1f s simulated (%d rows) in %.2f s wall (%.0fx real time)"
          % (sc["meta"]["name"], args.seed, dur, n, wall, dur / wall))
    print("orbit period %.1f s; eclipse %.1f %% of rows; log -> %s (%.1f MB)"
          % (sim.orbit_period_s, 100.0 * float((log["lit_fraction"] < 0.5).mean()), args.out,
             os.path.getsize(args.out) / 1e6))
    return 0
