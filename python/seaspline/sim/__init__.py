"""Survey simulator: truth terrain, vehicle, DVL, navigation and the a-priori DEM
(issue 4). ``simulate_dive`` writes a dive folder with ``truth/``."""

from seaspline.sim.survey import SimConfig, simulate_dive

__all__ = ["SimConfig", "simulate_dive"]
