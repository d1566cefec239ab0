"""The study runner: every subject's session driven and logged under ``DIR/logs/``, in parallel over the cores, resumable.

The subjects of one group are driven together as a batch of cars (a chunk, at most
``MAX_BATCH`` cars: a batch shares one simulation, one compiled solver and, coached, one network
call per tick), the chunks spread over worker processes or Ray tasks (``study.parallel``). Each
subject's random streams come from (the study's seed, its number), so how the subjects are
chunked does not change what anyone drives. Each subject's session is one MCAP log,
``logs/subject_NNN.mcap``, its ``trackcoach.run`` metadata naming the subject, its group, its
condition and its profile, each ``/lap`` message the lap's phase. A chunk's logs appear only
when it has finished (until then they are ``.partial``), so a killed study, run again on the same
folder, drives the chunks whose logs are missing and keeps the rest. The folder holds the study
file as read (``study.toml``) and its digest (``study.json``); a folder of another study is
refused.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

from study.protocol import COACHED_PHASE, StudyConfig, StudyError, subjects

LOGS = "logs"
STUDY_COPY = "study.toml"
STATE = "study.json"
MAX_BATCH = 8  # cars driven together in one process
LAP_ALLOWANCE_S = 240.0  # simulated time allowed per lap before a session is cut


@dataclass(frozen=True)
class Chunk:
    """Subjects of one group driven together."""

    group: str
    condition: str
    ids: tuple[int, ...]


def log_path(directory: str | Path, subject: int) -> Path:
    return Path(directory) / LOGS / f"subject_{subject:03d}.mcap"


def chunks(cfg: StudyConfig, workers: int) -> list[Chunk]:
    """The study's batches: each group split into at most ``MAX_BATCH`` cars a chunk, and into
    its share of the workers (a group of half the subjects gets half the cores); largest first."""
    people = subjects(cfg)
    out = []
    for g in cfg.groups:
        ids = [s.id for s in people if s.group == g.name]
        share = max(1, round(workers * g.subjects / cfg.subjects))
        parts = min(len(ids), max(math.ceil(len(ids) / MAX_BATCH), share))
        out += [Chunk(g.name, g.condition, tuple(ids[k::parts])) for k in range(parts)]
    return sorted(out, key=lambda c: -len(c.ids))


def pending(cfg: StudyConfig, directory: str | Path, workers: int) -> list[Chunk]:
    """The chunks with a log still missing."""
    return [c for c in chunks(cfg, workers)
            if not all(log_path(directory, i).exists() for i in c.ids)]


def prepare(cfg: StudyConfig, directory: str | Path) -> None:
    """Make ``directory`` this study's folder, or check that it is; another study's folder, or
    one with logs of an unknown run, is a ``StudyError`` naming it."""
    directory = Path(directory)
    state = directory / STATE
    if state.exists():
        try:
            held = json.loads(state.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise StudyError(f"{state}: unreadable ({exc.__class__.__name__})") from None
        if held.get("digest") != cfg.digest():
            raise StudyError(f"{state}: holds another study ({held.get('name')!r}, digest "
                             f"{held.get('digest')}); use another folder")
        return
    logs = directory / LOGS
    if logs.exists() and any(logs.iterdir()):
        raise StudyError(f"{logs}: holds logs of an unknown run; use another folder")
    logs.mkdir(parents=True, exist_ok=True)
    (directory / STUDY_COPY).write_text(cfg.source, encoding="utf-8")
    held = {"name": cfg.name, "digest": cfg.digest(), "config": asdict(cfg) | {"source": None}}
    tmp = state.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(held, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, state)


class PhaseGate:
    """A teacher heard only in the coached phase: it watches every sample (its history stays
    whole), and what it says to a car outside that car's coached laps is dropped."""

    def __init__(self, teacher, first_lap: int, end_lap: int) -> None:
        self.teacher, self.first, self.end = teacher, first_lap, end_lap

    def watch(self, obs, throttle, brake):
        said = self.teacher.watch(obs, throttle, brake)
        lap = obs.position.lap
        return [ins for ins in said if self.first <= int(lap[ins.car]) < self.end]


def _spec(condition: str, checkpoint: str) -> str:
    return f"{condition}:{checkpoint}" if condition in ("model", "placebo") else condition


def drive_chunk(job, queue=None) -> tuple[int, ...]:
    """Drive one chunk of the study and log each subject's session (a ``study.parallel`` job:
    (config, chunk, folder))."""
    cfg, chunk, directory = job
    from drivers.human import HumanDriver
    from tracks.racing_line import read_raceline_csv, shipped_path
    from sim.run import drive
    from sim.world import build_world
    from study.coaching import CoachedDriver, teacher_for
    from study.population import Counting
    from tracks.catalog import load_track
    from vehicles.params import load_vehicle

    track, params = load_track(cfg.track), load_vehicle(cfg.vehicle)
    line_path = shipped_path(track.name, params.name)
    line = read_raceline_csv(line_path)
    people = {s.id: s for s in subjects(cfg)}
    group = cfg.group(chunk.group)
    profiles = [people[i].profile for i in chunk.ids]
    world = build_world(track, params)
    students = HumanDriver(track, line, params, profiles, seed=cfg.seed,
                           control_dt_s=world.config.control_dt_s, student_ids=list(chunk.ids))
    if group.condition in ("model", "placebo"):
        import torch

        # a worker a core: the network's second thread would take the other worker's core
        torch.set_num_threads(1)
    teacher = teacher_for(_spec(group.condition, group.checkpoint), track, line, len(chunk.ids),
                          gamma=group.gamma, seed=[cfg.seed, 23, *chunk.ids])
    if teacher is not None:
        teacher = PhaseGate(teacher, *cfg.coached_laps())
    driver = Counting(CoachedDriver(students, teacher),
                      None if queue is None else queue.put)
    meta = {"coach": group.condition, "study": cfg.name, "study_digest": cfg.digest(),
            "study_seed": str(cfg.seed), "coached_phase": COACHED_PHASE}
    if group.checkpoint:
        meta["checkpoint"] = group.checkpoint
    drive(world, driver, cfg.laps * LAP_ALLOWANCE_S, n_cars=len(chunk.ids),
          log_paths=[log_path(directory, i) for i in chunk.ids], laps=cfg.laps, seed=cfg.seed,
          metadata=meta, lap_phases=cfg.phase_of_lap(),
          car_metadata=[{"subject": str(i), "group": chunk.group, "condition": chunk.condition,
                         "driver_profile": people[i].profile.name,
                         "profile": json.dumps(asdict(people[i].profile), sort_keys=True)}
                        for i in chunk.ids],
          attachments={"raceline.csv": ("text/csv", line_path.read_bytes())})
    return chunk.ids


def run_study(cfg: StudyConfig, directory: str | Path, workers: int | None = None,
              backend: str = "process", progress=None) -> list[Path]:
    """Drive every subject whose log is missing (over ``workers`` cores, all by default) and
    return all the study's logs; ``progress(k)`` is called as laps complete."""
    from study.parallel import run_jobs

    directory = Path(directory)
    prepare(cfg, directory)
    workers = max(1, workers or os.cpu_count() or 1)
    missing = pending(cfg, directory, workers)
    if progress is not None:
        done = sum(len(c.ids) for c in chunks(cfg, workers)) - sum(len(c.ids) for c in missing)
        progress(done * cfg.laps)
    jobs = [(cfg, c, str(directory)) for c in missing]
    for ids in run_jobs(drive_chunk, jobs, workers, backend, progress):
        if progress is not None and backend == "ray":
            progress(len(ids) * cfg.laps)
    return [log_path(directory, s.id) for s in subjects(cfg)]

