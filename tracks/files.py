"""Files written whole or not at all, JSON records read back with errors naming the file, and the folder where the project caches what it computed.

Every output a reader could mistake for finished (a track, a racing line, a manifest, a shard, a
checkpoint, a report, a compiled solver) is written under a temporary name in its own folder and
renamed into place only once complete: a killed job leaves the old file or none, never half of a
new one. The one exception is the MCAP log, which must stay readable while it grows; its writer
keeps its own ``.partial`` name (``sim.logs.writer``).

This module sits in the lowest layer because the track files, the lowest outputs, need it; every
layer above writes through it.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


def _file_mode() -> int:
    """The mode ``open`` would give a new file (mkstemp makes files private; an output is for
    whoever the user's umask lets read it)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


FILE_MODE = _file_mode()


@contextlib.contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed to ``path`` when the block ends
    cleanly, removed when it raises. The folder is made if missing."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # the temporary keeps the file's suffix: some writers (matplotlib, safetensors) go by it
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` whole or not at all."""
    with atomic_output(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` whole or not at all."""
    atomic_write_bytes(path, text.encode("utf-8"))


def read_json(path: str | Path, error: type[Exception], missing: str = "no such file"):
    """The JSON document at ``path``; ``error`` with one line naming the file if it is missing
    (``missing`` says what that means) or unreadable."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"{path}: {missing}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise error(f"{path}: unreadable ({exc.__class__.__name__})") from None


def cache_root() -> Path:
    """Where computed artefacts (compiled solvers, solved racing lines) are kept between runs:
    ``$TRACKCOACH_CACHE``, else ``~/.cache/trackcoach``; absolute, so a process that changes its
    working folder still finds it."""
    root = os.environ.get("TRACKCOACH_CACHE") or Path.home() / ".cache" / "trackcoach"
    return Path(root).resolve()
