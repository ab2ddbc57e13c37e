"""The simulated clock's epoch, shared by every simulated sensor.

The simulated vehicle's parts stamp their messages with simulated seconds ``t_s`` from
:data:`EPOCH_S`: the DVL's ``time_of_validity`` (:mod:`seaspline.live.sim_waterlinked`) and the
autopilot's SYSTEM_TIME (:mod:`seaspline.live.sim_ardusub`).
"""

from __future__ import annotations

#: 2026-01-01T00:00:00Z, the simulated clock's epoch.
EPOCH_S = 1767225600.0
