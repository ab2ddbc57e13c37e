"""File formats: dive folders, DEM rasters, PD0 logs, result folders, filter files, and
atomic writes (nothing half-written on failure). Formats: docs/formats.md."""
