"""File formats read by haul's skeleton sources (parsing only; the sources live in :mod:`haul.data.sources`)."""
