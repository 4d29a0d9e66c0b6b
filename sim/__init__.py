"""The truth simulator (desktop Python): orbit, attitude, environment, sensors
and actuators. See sim/README.md.

    from sim import load_scenario, Simulator
    sc = load_scenario("pycubed_1u")
    sim = Simulator(sc, seed=1)
    sim.step(0.1, [0, 0, 0]); s = sim.read_sensors(); tr = sim.truth()
"""
from .scenario import ScenarioError, load_scenario
from .simulator import Simulator, save_log

__all__ = ["load_scenario", "Simulator", "ScenarioError", "save_log"]
