"""Trajectory data sets: sessions of proxy students (and the expert) driven, logged and cut into window shards.

A data set is a folder: ``manifest.json`` (what it is: its configuration and that
configuration's hash, the window schema, the software version, and per shard its seed, drivers
and window count) and one shard file per shard (``study.shards``). Shard ``k`` is one session of
``students`` students sampled from the proxy population with seed ``(seed, k)`` driving
``laps`` laps together (batched), taught by the oracle in a teaching set or by nobody; in a
non-interactive set, shard 0 also holds ``expert_laps`` laps of the expert (who drives the same
lap every time: one session of it, not one per shard). Every session is logged as MCAP in a
scratch folder, read back and cut into windows. A shard is
deterministic per ``(seed, k)``. Shards are written atomically and the manifest after each one,
so a killed job resumes where it stopped: shards already there are kept, none is written twice;
a folder that holds another data set's manifest is refused, never overwritten.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from coach.features import layout
from study.shards import list_shards, shard_path, write_shard
from study.windows import Windows, cut_windows

MANIFEST = "manifest.json"
DATASET_FORMAT = 1


class DatasetError(ValueError):
    """A data-set folder or configuration that cannot be used; ``str()`` names it."""


@dataclass(frozen=True)
class DatasetConfig:
    """What a data set holds.

    Attributes:
      track: bundled track name or track file.
      vehicle: bundled vehicle name or parameter file.
      shards: number of shards (sessions).
      students: students per shard, driving together.
      laps: laps per session.
      seed: the data set's seed; shard k's students and noise come from (seed, k).
      coach: ``none`` (non-interactive data) or ``oracle`` (teaching data, labelled).
      stride_s: interval between window anchors.
      gamma: the oracle's weight of habit against the moment.
      expert_laps: laps of the expert in shard 0 of a non-interactive set (0: none).
    """

    track: str = "thunderhill_west"
    vehicle: str = "lc500"
    shards: int = 10
    students: int = 4
    laps: int = 3
    seed: int = 0
    coach: str = "none"
    stride_s: float = 1.0
    gamma: float = 0.0
    expert_laps: int = 0

    def validate(self) -> DatasetConfig:
        checks = {"shards": self.shards >= 1, "students": 1 <= self.students <= 64,
                  "laps": 1 <= self.laps <= 50, "coach": self.coach in ("none", "oracle"),
                  "stride_s": 0.1 <= self.stride_s <= 60.0, "gamma": 0.0 <= self.gamma <= 1.0,
                  "expert_laps": 0 <= self.expert_laps <= 50 and not (
                      self.expert_laps and self.coach != "none")}
        for name, ok in checks.items():
            if not ok:
                raise DatasetError(f"data set: {name} = {getattr(self, name)!r} is out of range")
        return self

    def digest(self) -> str:
        blob = json.dumps(dataclasses.asdict(self), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


def _software_version() -> str:
    from sim.logs.schema import software_version

    return software_version()


def _new_manifest(cfg: DatasetConfig) -> dict:
    return {"format": DATASET_FORMAT, "config": dataclasses.asdict(cfg),
            "config_digest": cfg.digest(), "software_version": _software_version(),
            "schema": layout(),
            "shards": {}}


def read_manifest(directory: str | Path) -> dict:
    """A data set's manifest; a missing or unreadable one, or one cut in another window layout
    than this software's (the coach could not read it), is a ``DatasetError`` naming it."""
    path = Path(directory) / MANIFEST
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DatasetError(f"{path}: no manifest (not a data set)") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: unreadable manifest ({exc.__class__.__name__})") from None
    held = manifest.get("schema") if isinstance(manifest, dict) else None
    for key, value in layout().items():
        if not isinstance(held, dict) or held.get(key) != value:
            got = held.get(key) if isinstance(held, dict) else None
            raise DatasetError(f"{path}: schema.{key} is {got!r}, this software's is {value!r}")
    return manifest


def _write_manifest(directory: Path, manifest: dict) -> None:
    path = directory / MANIFEST
    tmp = path.with_name(f".{MANIFEST}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def build_shard(cfg: DatasetConfig, index: int, directory: str | Path) -> dict:
    """Drive shard ``index``'s session, cut its windows and write the shard; returns its
    manifest entry. Deterministic per (cfg.seed, index)."""
    from drivers.human import HumanDriver, sample_population
    from tracks.racing_line import read_raceline_csv, shipped_path
    from sim.logs.reader import read_log
    from sim.run import drive
    from sim.world import build_world
    from study.coaching import CoachedDriver, teacher_for
    from tracks.catalog import load_track
    from vehicles.params import load_vehicle

    track, params = load_track(cfg.track), load_vehicle(cfg.vehicle)
    line_path = shipped_path(track.name, params.name)
    if not line_path.exists():
        raise DatasetError(f"{cfg.track}: no shipped racing line for {params.name} "
                           "(solve one with trackcoach raceline)")
    line = read_raceline_csv(line_path)
    profiles = sample_population(cfg.students, seed=cfg.seed * 100_003 + index)
    world = build_world(track, params)
    students = HumanDriver(track, line, params, profiles, seed=cfg.seed * 100_003 + index,
                           control_dt_s=world.config.control_dt_s)
    teacher = teacher_for(cfg.coach, track, line, cfg.students, gamma=cfg.gamma)
    driver = CoachedDriver(students, teacher)
    parts = []
    with tempfile.TemporaryDirectory(prefix="trackcoach-shard-") as scratch:
        logs = [Path(scratch) / f"car{car:02d}.mcap" for car in range(cfg.students)]
        drive(world, driver, cfg.laps * 240.0, n_cars=cfg.students, log_paths=logs,
              laps=cfg.laps, seed=cfg.seed * 100_003 + index,
              metadata={"coach": cfg.coach}, attachments={
                  "raceline.csv": ("text/csv", line_path.read_bytes())})
        for car, path in enumerate(logs):
            if not path.exists():  # a diverged run keeps its .partial: what it drove counts
                path = path.with_name(path.name + ".partial")
            log = read_log(path)
            parts.append(cut_windows(log, track, line, stride_s=cfg.stride_s,
                                     driver=profiles[car].name))
        drivers = [p.name for p in profiles]
        if cfg.expert_laps and index == 0:
            from drivers.expert import ExpertDriver

            path = Path(scratch) / "expert.mcap"
            drive(build_world(track, params), ExpertDriver(track, line, params),
                  cfg.expert_laps * 120.0, log_paths=[path], laps=cfg.expert_laps,
                  seed=cfg.seed, attachments={
                      "raceline.csv": ("text/csv", line_path.read_bytes())})
            parts.append(cut_windows(read_log(path), track, line, stride_s=cfg.stride_s,
                                     driver="expert"))
            drivers.append("expert")
    windows = Windows.concatenate(parts)
    write_shard(windows, directory, index)
    return {"windows": windows.count, "seed": [cfg.seed, index],
            "drivers": drivers,
            "labelled": int(windows.labelled.sum())}


def _build(args, queue=None) -> tuple[int, dict]:
    cfg, index, directory = args
    return index, build_shard(cfg, index, directory)


def generate(cfg: DatasetConfig, directory: str | Path, workers: int | None = None,
             progress=None, backend: str = "process") -> dict:
    """Build every shard of ``cfg`` missing from ``directory`` (``workers`` processes, the
    cores by default; ``backend`` ``process`` or ``ray``) and return the manifest."""
    from study.parallel import BACKENDS, BackendError, run_jobs

    if backend not in BACKENDS:
        raise DatasetError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    cfg.validate()
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    if (directory / MANIFEST).exists():
        manifest = read_manifest(directory)
        if manifest.get("config_digest") != cfg.digest():
            raise DatasetError(f"{directory / MANIFEST}: holds another data set "
                               f"({manifest.get('config')}); use another folder")
    else:
        if list_shards(directory):
            raise DatasetError(f"{directory}: holds shards but no manifest; use another folder")
        manifest = _new_manifest(cfg)
        _write_manifest(directory, manifest)
    done = {int(k) for k in manifest["shards"] if shard_path(directory, int(k)).exists()}
    todo = [k for k in range(cfg.shards) if k not in done]
    workers = workers or os.cpu_count() or 1
    jobs = [(cfg, k, directory) for k in todo]
    try:
        for index, entry in run_jobs(_build, jobs, workers, backend):
            manifest["shards"][str(index)] = entry
            _write_manifest(directory, manifest)
            if progress is not None:
                progress(index, entry)
    except BackendError as exc:
        raise DatasetError(str(exc)) from None
    manifest["windows"] = int(sum(e["windows"] for e in manifest["shards"].values()))
    _write_manifest(directory, manifest)
    return manifest


def load_dataset(directory: str | Path) -> Windows:
    """Every shard of a data set, concatenated."""
    from study.shards import read_shard

    manifest = read_manifest(directory)
    paths = [shard_path(directory, int(k)) for k in sorted(manifest["shards"], key=int)]
    return Windows.concatenate([read_shard(p) for p in paths])

