"""`adcs truth`: run the truth simulator alone (no flight code, coils off) and
write an NPZ log with named SI columns; the format is documented in sim/README.md."""
import os
import time

NAME = "truth"
HELP = "run the truth simulator alone (coils off) and write an NPZ log of truth and every sensor reading"


def add_arguments(parser):
    from ground import validate as V

    parser.add_argument("--scenario", default="pycubed_1u",
                        help="scenario file or built-in name (sim/scenarios/*.toml; default pycubed_1u)")
    parser.add_argument("--seed", type=int, default=1, help="random seed (orbit, parameters, noise); default 1")
    V.add_length_options(parser, None, "simulated")
    parser.add_argument("--out", default="out/truth.npz", help="output NPZ path (default out/truth.npz)")
    parser.add_argument("--log-every", type=float, default=None, metavar="S",
                        help="log interval in s, a multiple of attitude.dt_s (default: every integrator step)")
    # --set used to be the scenario override here; everywhere else it is the flight config
    V.add_sim_option(parser, old="--set")


def parse_overrides(items):
    """['k=v', ...] -> {k: value} with the shared value syntax (ground/validate.py)."""
    from ground import validate as V

    return V.parse_kv(items, "--sim")


def check(args):
    """Everything `adcs truth` checks before it simulates or writes: -> (scenario, simulator, duration s)."""
    from ground import validate as V
    from sim import Simulator

    V.seed("--seed", args.seed)
    V.length(args)
    if os.path.isdir(args.out) or not args.out.endswith(".npz"):
        raise V.UsageError("--out %s: must be an NPZ file path ending in .npz, not a folder (command line)"
                           % args.out)
    sc = V.scenario(args.scenario, parse_overrides(args.sim))
    dt = sc["attitude"]["dt_s"]
    if args.log_every is not None:
        V.number("--log-every", args.log_every, lo=0.0, lo_open=True, unit="s")
        k = round(args.log_every / dt)
        if k < 1 or abs(k * dt - args.log_every) > 1e-9 * max(1.0, args.log_every):
            raise V.UsageError("--log-every %g: must be a positive multiple of attitude.dt_s = %g s (scenario %s)"
                               % (args.log_every, dt, sc["_source"]))
    try:
        sim = Simulator(sc, seed=args.seed)
    except ValueError as exc:
        raise V.UsageError("scenario %s: %s" % (sc["_source"], exc)) from None
    if args.duration_s is not None:
        dur = args.duration_s
    elif args.orbits is not None:
        dur = args.orbits * sim.orbit_period_s
    else:
        dur = sim.orbit_period_s
    dur = round(dur / dt) * dt
    if dur <= 0:
        raise V.UsageError("duration %g s: shorter than one integrator step attitude.dt_s = %g s" % (dur, dt))
    return sc, sim, dur


def run(args):
    sc, sim, dur = check(args)
    parent = os.path.dirname(os.path.abspath(args.out))
    os.makedirs(parent, exist_ok=True)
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
