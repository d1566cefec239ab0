"""Where tracks come from: the bundled tracks in ``assets/tracks`` and track files given by path.

A bundled track is a TOML description (name, attribution, friction, smoothing) next to its TUM
CSV. A track can also be named by the path of such a TOML file or of a bare TUM CSV.
"""

from __future__ import annotations

import json
import tomllib
from importlib import resources
from pathlib import Path

from tracks.errors import TrackFileError
from tracks.geometry import DEFAULT_MU_OFFTRACK, DEFAULT_MU_TRACK, Track
from tracks.files import atomic_write_text
from tracks.tum_csv import DEFAULT_SMOOTHING_WAVELENGTH_M, read_tum_csv, write_tum_csv



def bundled_dir() -> Path:
    return Path(str(resources.files("assets"))) / "tracks"


def list_tracks() -> list[str]:
    """Names of the bundled tracks, sorted."""
    return sorted(p.stem for p in bundled_dir().glob("*.toml"))


def _number(path: Path, meta: dict, key: str, default: float, lo: float, hi: float) -> float:
    value = meta.get(key, default)
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not lo <= value <= hi:
        raise TrackFileError(path, f"must be a number in [{lo:g}, {hi:g}], got {value!r}", field=key)
    return float(value)


def read_track_toml(path: str | Path) -> Track:
    """Load a track from its TOML description (and the CSV it names)."""
    path = Path(path)
    try:
        meta = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise TrackFileError(path, "file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise TrackFileError(path, f"not valid TOML: {exc}") from None
    for key in ("name", "source", "csv"):
        if not isinstance(meta.get(key), str) or not meta[key]:
            raise TrackFileError(path, "missing or not a string", field=key)
    return read_tum_csv(
        path.parent / meta["csv"], name=meta["name"], source=meta["source"],
        smoothing_wavelength_m=_number(path, meta, "smoothing_wavelength_m",
                                       DEFAULT_SMOOTHING_WAVELENGTH_M, 0.0, 1000.0),
        mu_track=_number(path, meta, "mu_track", DEFAULT_MU_TRACK, 0.05, 2.0),
        mu_offtrack=_number(path, meta, "mu_offtrack", DEFAULT_MU_OFFTRACK, 0.05, 2.0))


def load_track(name_or_path: str | Path) -> Track:
    """A bundled track by name, or a track file (``.toml`` description or TUM ``.csv``) by path."""
    text = str(name_or_path)
    if text in list_tracks():
        return read_track_toml(bundled_dir() / f"{text}.toml")
    path = Path(text)
    if path.suffix == ".toml":
        return read_track_toml(path)
    if path.suffix == ".csv":
        return read_tum_csv(path)
    raise TrackFileError(path, f"unknown track; bundled tracks are {', '.join(list_tracks())}, or "
                         "give the path of a .toml or TUM .csv file")


def write_track(track: Track, out_dir: str | Path, **extra: float | str) -> Path:
    """Write ``track`` as ``NAME.csv`` plus ``NAME.toml`` in ``out_dir``; returns the TOML path."""
    out_dir = Path(out_dir)
    csv_path = out_dir / f"{track.name}.csv"
    write_tum_csv(track, csv_path)
    meta: dict[str, float | str] = {
        "name": track.name, "source": track.source, "csv": csv_path.name,
        "mu_track": track.mu_track, "mu_offtrack": track.mu_offtrack,
        # the stations written are already smooth: reading them back must not smooth again
        "smoothing_wavelength_m": 0.0, **extra}
    lines = [f"{k} = {json.dumps(v)}" for k, v in meta.items()]
    toml_path = out_dir / f"{track.name}.toml"
    atomic_write_text(toml_path, "\n".join(lines) + "\n")
    return toml_path
