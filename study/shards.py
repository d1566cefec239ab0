"""Data-set shards: one compressed numpy file of windows per shard, written atomically, read back checked.

A shard ``shard-NNNNN.npz`` holds the arrays of one ``study.windows.Windows`` batch plus a format
version. It is written to a temporary name beside it and renamed into place, so a killed job
leaves either the whole shard or none of it (a stray temporary is not a shard and is ignored).
"""

from __future__ import annotations

import dataclasses
import os
import zipfile
from pathlib import Path

import numpy as np

from study.windows import Windows

SHARD_FORMAT = 1


class ShardError(ValueError):
    """A shard that cannot be read; ``str()`` names the file and what is wrong."""


def shard_path(directory: str | Path, index: int) -> Path:
    return Path(directory) / f"shard-{index:05d}.npz"


def write_shard(windows: Windows, directory: str | Path, index: int) -> Path:
    """Write ``windows`` as shard ``index`` of ``directory`` (atomically); returns its path."""
    windows.validate()
    path = shard_path(directory, index)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    arrays = {f.name: getattr(windows, f.name) for f in dataclasses.fields(Windows)}
    with open(tmp, "wb") as f:
        np.savez_compressed(f, format=np.array(SHARD_FORMAT), **arrays)
    os.replace(tmp, path)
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
    return sorted(Path(directory).glob("shard-[0-9][0-9][0-9][0-9][0-9].npz"))
