"""Survey simulator: truth terrain (:mod:`.terrain`), the a-priori map (:mod:`.prior`), the
DVL (:mod:`.dvl`), navigation (:mod:`.navigation`), built-in sites (:mod:`.sites`).
``simulate_dive`` (:mod:`.dive`) writes a dive folder with ``truth/``."""

from seaspline.sim.dive import SimConfig, simulate_dive

__all__ = ["SimConfig", "simulate_dive"]
