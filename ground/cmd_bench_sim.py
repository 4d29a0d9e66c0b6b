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
    import argparse

    from ground import validate as V

    parser.add_argument("--duration-s", dest="duration_s", type=float, default=5600.0, metavar="S",
                        help="simulated seconds per figure (default 5600 ~ 1 orbit)")
    parser.add_argument("--duration", dest="duration_s", action=V.Deprecated, new="--duration-s", convert=float,
                        help=argparse.SUPPRESS)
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


def check(args):
    from ground import validate as V

    V.seed("--seed", args.seed)
    V.number("--duration-s", args.duration_s, lo=0.0, lo_open=True, unit="s")
    sc = V.scenario(args.scenario)
    dt = sc["attitude"]["dt_s"]
    k = round(args.duration_s / dt)
    if k < 1 or abs(k * dt - args.duration_s) > 1e-9 * max(1.0, args.duration_s):
        raise V.UsageError("--duration-s %g: must be a positive multiple of attitude.dt_s = %g s (scenario %s)"
                           % (args.duration_s, dt, sc["_source"]))
    return sc


def run(args):
    sc = check(args)
    pinned = _one_core()
    print("scenario %s, dt %.3g s, EGM2008 %dx%d + Harris-Priester + SRP + Sun/Moon, IGRF-14, all torques on%s"
          % (sc["meta"]["name"], sc["attitude"]["dt_s"], sc["orbit"]["forces"]["gravity_degree"],
             sc["orbit"]["forces"]["gravity_order"], ", pinned to one core" if pinned else ""))
    sa, _ = _run(sc, args.seed, args.duration_s, albedo=False)
    print("(a) orbit + attitude + IGRF + sensors logged every 0.1 s step: %8.0f x real time" % sa)
    sb, sim = _run(sc, args.seed, args.duration_s, albedo=True)
    am = sim.albedo_model
    desc = "none (sim/albedo.py missing)" if am is None else getattr(am, "source", type(am).__name__)
    print("(b) (a) + albedo, 6 diodes at %.0f Hz [grid: %s]: %8.0f x real time"
          % (sc["sensors"]["sun"]["rate_hz"], desc, sb))
    st = _twin(sc, args.seed, min(args.duration_s, 600.0))
    print("    twin-style: step(0.1) + read_sensors() per step (no albedo): %8.0f x real time" % st)
    if not args.no_bsk:
        _basilisk(min(args.duration_s, 5668.0))
    return 0


def _basilisk(dur):
    """Basilisk in the same run, through whichever Python has the `bsk` wheel:
    $ADCS_BSK_PYTHON, else this interpreter. Offline, so only set-ups that need no
    downloaded support data: point-mass gravity + centred-dipole field +
    magnetometer, RK4 at 0.1 s (a lighter load than (a)); and (b) its albedo
    module on a 1 deg x 1 deg average-albedo planet with six coarse sun sensors at 5 Hz."""
    import subprocess
    import sys
    import tempfile

    py = os.environ.get("ADCS_BSK_PYTHON") or sys.executable
    probe = subprocess.run([py, "-c", "import Basilisk"], capture_output=True)
    if probe.returncode != 0:
        print("    Basilisk: not installed (not a dependency). To compare: python3 -m venv /tmp/bsk && "
              "/tmp/bsk/bin/pip install bsk, then ADCS_BSK_PYTHON=/tmp/bsk/bin/python adcs bench-sim")
        return
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as f:
        f.write(_BSK_SCRIPT)
    out = subprocess.run(["taskset", "-c", "0", py, f.name, str(dur)], capture_output=True, text=True)
    os.unlink(f.name)
    vals = dict(line.split(" ", 1) for line in out.stdout.splitlines() if line.startswith("BSK_"))
    print("    Basilisk (a') point-mass gravity + dipole field + magnetometer, RK4 0.1 s: %s x real time"
          % vals.get("BSK_A", "failed: " + out.stderr[-300:]))
    print("    Basilisk (b') (a') + albedo module, 1x1 deg grid, 6 CSS at 5 Hz:         %s x real time"
          % vals.get("BSK_B", vals.get("BSK_B_ERR", "failed")))


_BSK_SCRIPT = r'''
import sys, time
import numpy as np
from Basilisk.simulation import spacecraft, magneticFieldCenteredDipole, magnetometer, albedo, coarseSunSensor, eclipse
from Basilisk.utilities import SimulationBaseClass, macros, simIncludeGravBody, orbitalMotion
from Basilisk.architecture import messaging

def build(with_albedo, dt=0.1, dur=600.0):
    sim = SimulationBaseClass.SimBaseClass()
    proc = sim.CreateNewProcess("p")
    proc.addTask(sim.CreateNewTask("t", macros.sec2nano(dt)))
    proc.addTask(sim.CreateNewTask("a5", macros.sec2nano(0.2)))
    sc = spacecraft.Spacecraft()
    sc.hub.mHub = 1.5
    sc.hub.IHubPntBc_B = [[0.0043, 0, 0], [0, 0.0049, 0], [0, 0, 0.0035]]
    grav = simIncludeGravBody.gravBodyFactory()
    earth = grav.createEarth(); earth.isCentralBody = True
    grav.addBodiesTo(sc)
    oe = orbitalMotion.ClassicElements()
    oe.a = 6878e3; oe.e = 0.001; oe.i = 51.6 * macros.D2R; oe.Omega = 0.1; oe.omega = 0.2; oe.f = 0.3
    r, v = orbitalMotion.elem2rv(earth.mu, oe)
    sc.hub.r_CN_NInit = r; sc.hub.v_CN_NInit = v
    sc.hub.omega_BN_BInit = [[0.01], [-0.02], [0.03]]
    sim.AddModelToTask("t", sc)
    mag = magneticFieldCenteredDipole.MagneticFieldCenteredDipole()
    mag.g10 = -30926.00e-9 * 0.5; mag.g11 = -2318.00e-9; mag.h11 = 5817.00e-9; mag.planetRadius = 6371.2e3
    mag.addSpacecraftToModel(sc.scStateOutMsg)
    sim.AddModelToTask("t", mag)
    tam = magnetometer.Magnetometer()
    tam.stateInMsg.subscribeTo(sc.scStateOutMsg)
    tam.magInMsg.subscribeTo(mag.envOutMsgs[0])
    tam.senNoiseStd = [3e-7] * 3
    sim.AddModelToTask("t", tam)
    if with_albedo:
        sunMsg = messaging.SpicePlanetStateMsg().write(messaging.SpicePlanetStateMsgPayload(PositionVector=[1.496e11, 0, 0], PlanetName="sun"))
        earthMsg = messaging.SpicePlanetStateMsg().write(messaging.SpicePlanetStateMsgPayload(PositionVector=[0, 0, 0], PlanetName="earth", J20002Pfix=np.eye(3).tolist()))
        alb = albedo.Albedo()
        alb.spacecraftStateInMsg.subscribeTo(sc.scStateOutMsg)
        alb.sunPositionInMsg.subscribeTo(sunMsg)
        alb.addPlanetandAlbedoAverageModel(earthMsg, 0.3, 180, 360)
        normals = [[1,0,0],[-1,0,0],[0,1,0],[0,-1,0],[0,0,1],[0,0,-1]]
        css = []
        for n in normals:
            cfg = albedo.instConfig_t(); cfg.fov = 80. * macros.D2R; cfg.nHat_B = n; cfg.r_IB_B = [0, 0, 0]
            alb.addInstrumentConfig(cfg)
        sim.AddModelToTask("a5", alb)
        for j, n in enumerate(normals):
            c = coarseSunSensor.CoarseSunSensor()
            c.fov = 80. * macros.D2R; c.scaleFactor = 1.0; c.nHat_B = n
            c.stateInMsg.subscribeTo(sc.scStateOutMsg); c.sunInMsg.subscribeTo(sunMsg)
            c.albedoInMsg.subscribeTo(alb.albOutMsgs[j])
            sim.AddModelToTask("a5", c); css.append(c)
    rec = tam.tamDataOutMsg.recorder(macros.sec2nano(1.0))
    sim.AddModelToTask("t", rec)
    sim.InitializeSimulation()
    sim.ConfigureStopTime(macros.sec2nano(dur))
    t0 = time.perf_counter(); sim.ExecuteSimulation(); w = time.perf_counter() - t0
    return dur / w

dur = float(sys.argv[1]) if len(sys.argv) > 1 else 600.0
a = build(False, dur=dur)
print("BSK_A %.0f" % a)
try:
    b = build(True, dur=min(dur, 120.0))
    print("BSK_B %.0f" % b)
except Exception as exc:
    print("BSK_B_ERR %s" % exc)
'''

