"""Survey simulator: truth terrain (:mod:`.terrain`), the a-priori map (:mod:`.prior`), the
DVL (:mod:`.dvl`), navigation (:mod:`.navigation`), built-in sites (:mod:`.sites`).
``simulate_dive`` (:mod:`.dive`) writes a dive folder with ``truth/``."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from seaspline.sim.dive import SimConfig, simulate_dive


def __getattr__(name: str) -> Any:
    # Loaded on first use, so that importing seaspline.sim.sites (the command line does, for
    # its site names) does not load scipy with the terrain generator.
    if name in ("SimConfig", "simulate_dive"):
        from seaspline.sim import dive

        return getattr(dive, name)
    raise AttributeError(f"module 'seaspline.sim' has no attribute {name!r}")


__all__ = ["SimConfig", "simulate_dive"]
