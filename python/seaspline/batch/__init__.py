"""``seaspline batch``: dive archives and parameter sweeps on Dask (docs/batch.md).

:mod:`.archive` finds the dives and builds the settings grid, :mod:`.tasks` runs one (dive,
settings) task on a worker, :mod:`.run` is the client, :mod:`.summary` tabulates the metrics
and :mod:`.merge` fuses the maps of a site."""
