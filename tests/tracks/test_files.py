"""Files written whole or not at all: a failed write leaves the old file and no temporary; the cache folder follows the environment."""

from __future__ import annotations

import stat
from pathlib import Path

import pytest

from tracks.files import atomic_output, atomic_write_text, cache_root


def test_a_write_replaces_the_file_whole_with_the_mode_open_would_give(tmp_path: Path) -> None:
    path = tmp_path / "deep" / "folder" / "table.md"
    atomic_write_text(path, "old\n")
    atomic_write_text(path, "new\n")
    assert path.read_text() == "new\n"
    plain = tmp_path / "plain.md"
    plain.write_text("x")
    assert stat.S_IMODE(path.stat().st_mode) == stat.S_IMODE(plain.stat().st_mode)
    plain.unlink()
    assert sorted(p.name for p in path.parent.iterdir()) == ["table.md"]


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "shard-00000.npz"
    path.write_bytes(b"whole")
    with pytest.raises(RuntimeError):
        with atomic_output(path) as tmp:
            assert tmp.parent == path.parent and tmp.suffix == ".npz"
            tmp.write_bytes(b"half")
            raise RuntimeError("killed")
    assert path.read_bytes() == b"whole"
    assert [p.name for p in tmp_path.iterdir()] == ["shard-00000.npz"]


def test_the_cache_is_the_environments_and_absolute(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("TRACKCOACH_CACHE", "relative/cache")
    assert cache_root() == tmp_path / "relative" / "cache"
    monkeypatch.delenv("TRACKCOACH_CACHE")
    monkeypatch.setenv("HOME", str(tmp_path))
    assert cache_root() == tmp_path / ".cache" / "trackcoach"


def test_a_json_record_that_is_missing_or_damaged_is_named(tmp_path: Path) -> None:
    from tracks.files import read_json

    path = tmp_path / "manifest.json"
    with pytest.raises(KeyError, match="manifest.json: no manifest"):
        read_json(path, KeyError, "no manifest")
    path.write_text('{"a": ')
    with pytest.raises(ValueError, match=r"manifest.json: unreadable \(JSONDecodeError\)"):
        read_json(path, ValueError)
    path.write_text('{"a": 1}')
    assert read_json(path, ValueError) == {"a": 1}
