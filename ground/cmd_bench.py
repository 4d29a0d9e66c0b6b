"""`adcs bench`: print the flight-software figures (device heap from the twin's
accountant, desktop time per step, and instructions per flight cycle on a Cortex-M4F from
the ports/qemu build: `--only cycles`, needs `make device-qemu`). Each benchmark is a module
`ground/benchmarks/bench_<topic>.py` with `TITLE` and `run(args)`; they run in
name order and print their own tables."""
import importlib
import pkgutil
import time

NAME = "bench"
HELP = "flight-software benchmarks: device-heap peaks, desktop time per step, Cortex-M4F instructions per cycle"


def add_arguments(parser):
    parser.add_argument("--only", default=None, help="run only benchmarks whose name contains this")
    parser.add_argument("--repeat", type=int, default=20, help="timed repetitions per figure (default 20)")


def run(args):
    from ground import benchmarks
    from ground import validate as V

    V.number("--repeat", args.repeat, lo=1, integer=True)
    every = sorted(i.name for i in pkgutil.iter_modules(benchmarks.__path__) if i.name.startswith("bench_"))
    names = [n for n in every if args.only in n] if args.only else every
    if not names:
        raise V.UsageError("--only %s: matches no benchmark (ground/benchmarks: %s)"
                           % (args.only, ", ".join(n[len("bench_"):] for n in every)))
    for name in names:
        mod = importlib.import_module("ground.benchmarks." + name)
        print("\n== %s (%s)" % (mod.TITLE, name))
        t0 = time.perf_counter()
        mod.run(args)
        print("   [%s took %.1f s]" % (name, time.perf_counter() - t0))
    return 0
