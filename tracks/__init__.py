"""Layer 0: track geometry, track files, Thunderhill West from survey data, terrain and surface, the racing-line record and file, outputs written whole."""
