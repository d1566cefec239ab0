"""Data-set folders, what the coach trains on: window shards and the manifest, written atomically, read back checked.

A data set is a folder: ``manifest.json`` (what it is: the configuration that made it and that
configuration's hash, the window layout it was cut in, the software version, and per shard its
seed, drivers and window count) and one shard file per shard. A shard ``shard-NNNNN.npz`` holds
the arrays of one ``coach.windows.Windows`` batch plus a format version. Both are written whole
(``tracks.files``), so a killed job leaves either the whole file or none of it. A set cut in
another window layout than this software's is refused by name: the coach could not read it.
Making data sets (driving the sessions) is ``study.experiment.dataset``'s.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import zipfile
from pathlib import Path

import numpy as np

from coach.features import layout, layout_difference
from coach.targets import APPLICABLE_S, record_difference, target_records
from coach.windows import Windows
from sim.logs.schema import software_version
from tracks.files import atomic_output, atomic_write_text, read_json

MANIFEST = "manifest.json"
DATASET_FORMAT = 1
# 2: the applicable label, the teacher's scores and whether the log held them (``coach.targets``)
SHARD_FORMAT = 2


class ShardError(ValueError):
    """A shard that cannot be read; ``str()`` names the file and what is wrong."""


# a complete shard's name (a temporary being written starts with a dot: not a shard)
SHARD_GLOB = "shard-[0-9][0-9][0-9][0-9][0-9].npz"


def shard_path(directory: str | Path, index: int) -> Path:
    return Path(directory) / f"shard-{index:05d}.npz"


def write_shard(windows: Windows, directory: str | Path, index: int) -> Path:
    """Write ``windows`` as shard ``index`` of ``directory`` (atomically); returns its path."""
    windows.validate()
    path = shard_path(directory, index)
    arrays = {f.name: getattr(windows, f.name) for f in dataclasses.fields(Windows)}
    with atomic_output(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, format=np.array(SHARD_FORMAT), **arrays)
    return path


def read_shard(path: str | Path) -> Windows:
    """A shard's windows; a missing, truncated or foreign file is a ``ShardError`` naming it."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            version = int(data["format"]) if "format" in data else None
            if version != SHARD_FORMAT:
                raise ShardError(f"{path}: format: {version!r}, expected {SHARD_FORMAT}")
            fields = [f.name for f in dataclasses.fields(Windows)]
            missing = [k for k in fields if k not in data]
            if missing:
                raise ShardError(f"{path}: {missing[0]}: missing")
            windows = Windows(**{k: data[k] for k in fields})
    except ShardError:
        raise
    except FileNotFoundError:
        raise ShardError(f"{path}: no such shard") from None
    except (zipfile.BadZipFile, EOFError, OSError, KeyError, ValueError) as exc:
        raise ShardError(f"{path}: not a readable shard ({exc.__class__.__name__})") from None
    try:
        return windows.validate()
    except ValueError as exc:
        raise ShardError(f"{path}: {exc}") from None


def list_shards(directory: str | Path) -> list[Path]:
    """The complete shards of ``directory`` in index order (temporaries are not shards)."""
    return sorted(Path(directory).glob(SHARD_GLOB))


class DatasetError(ValueError):
    """A data-set folder or configuration that cannot be used; ``str()`` names it."""


def new_manifest(config: dict, config_digest: str) -> dict:
    """The manifest of a data set made by ``config`` (no shards yet)."""
    return {"format": DATASET_FORMAT, "config": config, "config_digest": config_digest,
            "software_version": software_version(), "schema": layout(),
            "targets": target_records(config.get("applicable_s", APPLICABLE_S)), "shards": {}}


def read_manifest(directory: str | Path) -> dict:
    """A data set's manifest; a missing or unreadable one, or one cut in another window layout
    than this software's (the coach could not read it), is a ``DatasetError`` naming it."""
    path = Path(directory) / MANIFEST
    manifest = read_json(path, DatasetError, "no manifest (not a data set)")
    differs = layout_difference(manifest.get("schema") if isinstance(manifest, dict) else None)
    if differs:
        raise DatasetError(f"{path}: schema.{differs}")
    return manifest


def dataset_targets(directories: list[str | Path]) -> dict:
    """The targets table the data sets share (``coach.targets.target_records``); a set without
    one, or one whose horizons differ from the first's, is a ``DatasetError`` naming it."""
    first = None
    for d in directories:
        path = Path(d) / MANIFEST
        held = read_manifest(d).get("targets")
        if not isinstance(held, dict):
            raise DatasetError(f"{path}: targets: missing (made before data sets kept the "
                               "applicable label; make it again)")
        if first is None:
            first = held
            continue
        differs = record_difference(held, first)
        if differs:
            raise DatasetError(f"{path}: targets.{differs} (the first data set's)")
    return first or {}


def write_manifest(directory: str | Path, manifest: dict) -> None:
    atomic_write_text(Path(directory) / MANIFEST,
                      json.dumps(manifest, indent=1, sort_keys=True) + "\n")


def manifest_digest(directories: list[str | Path]) -> str:
    """One hash of the data sets' manifests (what a checkpoint was trained on)."""
    h = hashlib.sha256()
    for d in directories:
        h.update((Path(d) / MANIFEST).read_bytes())
    return h.hexdigest()[:16]


def session_logs(directories: list[str | Path]) -> dict[str, Path]:
    """The kept session log of each driver of the data sets (``study.experiment.dataset``), by
    driver name; sets made before logs were kept have none."""
    out = {}
    for d in directories:
        for entry in read_manifest(d)["shards"].values():
            for name, rel in (entry.get("logs") or {}).items():
                if (Path(d) / rel).exists():
                    out[name] = Path(d) / rel
    return out


def load_dataset(directory: str | Path) -> Windows:
    """Every shard of a data set, concatenated."""
    manifest = read_manifest(directory)
    paths = [shard_path(directory, int(k)) for k in sorted(manifest["shards"], key=int)]
    return Windows.concatenate([read_shard(p) for p in paths])


def load_windows(directories: list[str | Path]) -> Windows:
    """The windows of one or more data sets (a teaching set and non-interactive sets)."""
    return Windows.concatenate([load_dataset(d) for d in directories])
