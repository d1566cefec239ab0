"""Layer 0: track geometry, track files, Thunderhill West from survey data, terrain and surface, the racing-line record and file, outputs written whole."""

# the default track of every command and configuration (a name, so that naming it imports nothing)
DEFAULT_TRACK = "thunderhill_west"

