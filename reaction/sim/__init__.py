"""Newton simulation of paired humanoids: the project's single Warp <-> Torch boundary."""

from reaction.sim.paired import HUMANOIDS_PER_WORLD, PairedSimulation, SimConfig, SimState, SimulationInputError, SolverConfig

__all__ = ["HUMANOIDS_PER_WORLD", "PairedSimulation", "SimConfig", "SimState", "SimulationInputError", "SolverConfig"]
