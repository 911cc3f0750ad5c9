"""Simulation: scenarios, continuous-time truth, ideal IMU, true sensor errors, GNSS and odometer."""

from vanpos.sim.dataset import SimulatedDataset, read_dataset, simulate, write_dataset
from vanpos.grades import PRESETS, ImuGrade
from vanpos.sim.imu_errors import ImuErrors
from vanpos.sim.scenario import BUILTIN, Scenario, load_scenario, parse_scenario

__all__ = ["BUILTIN", "PRESETS", "ImuErrors", "ImuGrade", "Scenario", "SimulatedDataset", "load_scenario",
           "parse_scenario", "read_dataset", "simulate", "write_dataset"]
