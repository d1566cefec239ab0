"""Layer 0: track geometry, track files, Thunderhill West from survey data, terrain and surface."""
