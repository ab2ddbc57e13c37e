"""Live operation on a vehicle: readers for the sensors' own streams (the Water Linked DVL's
TCP JSON lines, RDI PD0 bytes through :class:`seaspline._core.Pd0Stream`), each message
stamped with its monotonic receive time beside its own sensor time."""
