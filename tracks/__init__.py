"""Layer 0: track geometry, track files, Thunderhill West from survey data, terrain and surface."""

from tracks.catalog import DEFAULT_TRACK, list_tracks, load_track
from tracks.errors import TrackFileError
from tracks.geometry import LocalMap, Track

__all__ = ["DEFAULT_TRACK", "LocalMap", "Track", "TrackFileError", "list_tracks", "load_track"]
