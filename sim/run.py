"""Driving sessions: a driver in the loop with a batch of cars, sampled at 50 Hz, recorded as MCAP.

Each control period the driver sees an ``Observation`` (car state and track position), returns
controls, and the cars step; every sample goes to the in-memory result and, when log paths are
given, to one MCAP log per car, flushed (a chunk ended) every second of simulation so a killed
run keeps all but its last second. A car whose run diverges logs its first invalid sample and an
invalid /lap record, then nothing more.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from sim.cars import Cars, CarState, Controls
from sim.driver import Driver, Observation
from sim.laps import LapEvent, LapTimer, TrackPosition
from sim.logs.scene import frame_transform_columns, scene_update
from sim.logs.schema import (TOPIC_CONTROLS, TOPIC_LAP, TOPIC_SCENE, TOPIC_STATE, TOPIC_TF,
                             dependency_versions, software_version)
from sim.logs.writer import LogWriter
from sim.world import World
from tracks.tum_csv import tum_csv_text

FLUSH_SAMPLES = 50
SCENE_POINTS = 2000
STATE_FIELDS = ("x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "yaw_rate", "speed")


@dataclass
class RunResult:
    """A session's samples and laps, per car.

    Attributes:
      samples: field -> [samples, cars] array (state, track position, controls, ax, ay).
      laps: completed laps, all cars, in time order.
      valid: [cars] False where a car's run diverged.
      log_paths: the MCAP logs written, one per car (empty if none).
    """

    samples: dict[str, np.ndarray]
    laps: list[LapEvent]
    valid: np.ndarray
    log_paths: list[Path] = field(default_factory=list)


def _sample_columns(state: CarState, pos: TrackPosition, controls: Controls, ax, ay) -> dict:
    cols = {name: getattr(state, name) for name in STATE_FIELDS}
    cols.update(t=state.t, s=pos.s, n=pos.n, lap=pos.lap, wheels_off=pos.wheels_off,
                distance=pos.distance, ax=ax, ay=ay, gear=state.gear, engine_rpm=state.engine_rpm,
                steer=state.steer, steer_cmd=controls.steer_rad, throttle=controls.throttle,
                brake=controls.brake, valid=state.valid)
    for k in range(4):
        cols[f"wheel_load_{k}"] = state.wheel_load_n[:, k]
        cols[f"kappa_{k}"] = state.kappa[:, k]
        cols[f"alpha_{k}"] = state.alpha[:, k]
    cols["quat"] = state.quat
    return cols


class _Logs:
    """One MCAP writer per car, fed in blocks of samples."""

    def __init__(self, world: World, paths: list[Path], driver: str, seed: int,
                 extra: dict[str, str], attachments: dict[str, tuple[str, bytes]],
                 per_car: list[dict[str, str]] | None = None,
                 lap_phases: Sequence[str] = ()) -> None:
        self.lap_phases = tuple(lap_phases)
        track_csv = tum_csv_text(world.track).encode()
        self.writers = []
        shared = {"track": world.track.name, "vehicle": world.params.name,
                  "vehicle_digest": world.params.digest, "driver": driver, "coach": "none",
                  "seed": str(seed), "software_version": software_version(),
                  "dependencies": dependency_versions(),
                  "timestep_s": repr(world.config.timestep_s)}
        for car, path in enumerate(paths):
            meta = dict(shared)
            meta.update(extra)
            if per_car is not None:
                meta.update(per_car[car])
            files = {"track.csv": ("text/csv", track_csv), **attachments}
            self.writers.append(LogWriter(path, meta, files))
        left, right = world.track.edges()
        # a scene of a few thousand points per line: enough to draw, small enough that a killed
        # run's first chunk is state, not scenery
        thin = max(1, int(np.ceil(left.shape[0] / SCENE_POINTS)))
        left, right = left[::thin], right[::thin]
        s = world.track.s_m[::thin]
        lines = {"left": np.column_stack([left, world.track.elevation(s)]),
                 "right": np.column_stack([right, world.track.elevation(s)]),
                 "centre": np.column_stack([world.track.position(s), world.track.elevation(s)])}
        c = world.params.chassis
        scene = scene_update(0, lines, (c.length_m, c.width_m, c.height_m),
                             car_origin_height_m=c.height_m / 2 - c.cg_height_m)
        for w in self.writers:
            w.write(TOPIC_SCENE, 0, scene)
        self.pending: list[dict] = []
        self.queued: list[tuple[int, str, int, dict]] = []  # (car, topic, t_ns, message)
        self.alive = np.ones(len(self.writers), dtype=bool)

    def add(self, cols: dict) -> None:
        """Queue one sample; a car's log ends with its first invalid sample and a /lap record
        that marks the unfinished lap invalid."""
        cols = dict(cols, _keep=self.alive.copy())
        ended = self.alive & ~cols["valid"].astype(bool)
        self.alive &= ~ended
        self.pending.append(cols)
        if np.any(ended):
            self.flush()
            for car in np.flatnonzero(ended):
                self.writers[car].write(TOPIC_LAP, int(round(cols["t"][car] * 1e9)),
                                        self._lap_record(int(cols["lap"][car]), float("nan"),
                                                         float("nan"), False))
        if len(self.pending) >= FLUSH_SAMPLES:
            self.flush()

    def flush(self) -> None:
        if not self.pending:
            self._write_queued(set(range(len(self.writers))))
            return
        # np.array of equal-shape rows is np.stack at a third of its cost (a block a second)
        block = {k: np.array([p[k] for p in self.pending]) for k in self.pending[0]}
        self.pending = []
        t_ns = np.round(block["t"] * 1e9).astype(np.int64)
        for car, w in enumerate(self.writers):
            keep = block["_keep"][:, car]
            if not np.any(keep):
                continue
            rows = {k: v[keep] for k, v in block.items()}
            self._write_block(w, rows, t_ns[keep], car)
            self._write_queued({car})
            # every flush ends a chunk: a killed run keeps all but its last second
            w.flush()
        self._write_queued(set(range(len(self.writers))))

    def _write_queued(self, cars: set[int]) -> None:
        """Write the queued messages of ``cars`` to their logs."""
        if not self.queued:
            return
        left = []
        for car, topic, t_ns, payload in self.queued:
            if car in cars:
                self.writers[car].write(topic, t_ns, payload)
            else:
                left.append((car, topic, t_ns, payload))
        self.queued = left

    def _write_block(self, w: LogWriter, block: dict, t_ns: np.ndarray, car: int) -> None:
        """Write one car's column of a block of samples to its log."""
        t = t_ns[:, car]
        state = {k: block[k][:, car] for k in (
            "t", *STATE_FIELDS, "ax", "ay", "s", "n", "lap", "wheels_off", "gear",
            "engine_rpm", "distance", "valid")}
        for name in ("wheel_load", "kappa", "alpha"):
            state[name] = np.stack([block[f"{name}_{k}"][:, car] for k in range(4)], 1)
        w.write_many(TOPIC_STATE, t, state)
        w.write_many(TOPIC_CONTROLS, t, {
            "t": block["t"][:, car], "steer": block["steer"][:, car],
            "throttle": block["throttle"][:, car], "brake": block["brake"][:, car],
            "gear": block["gear"][:, car]})
        w.write_many(TOPIC_TF, t, frame_transform_columns(
            t, block["x"][:, car], block["y"][:, car], block["z"][:, car], block["quat"][:, car]))

    def message(self, car: int, topic: str, t_s: float, payload: dict) -> None:
        """A message of the driver's own (an instruction, a teacher's scores) in car ``car``'s
        log, written with the block of samples it came with (a teacher's scores come ten times
        a second: a chunk ended for each would be most of the log)."""
        if self.alive[car]:
            self.queued.append((car, topic, int(round(t_s * 1e9)), payload))

    def _lap_record(self, lap: int, lap_time: float, out_of_bounds: float, valid: bool) -> dict:
        record = {"lap": lap, "lap_time": lap_time, "out_of_bounds_fraction": out_of_bounds,
                  "valid": valid}
        if lap < len(self.lap_phases):
            record["phase"] = self.lap_phases[lap]
        return record

    def lap(self, event: LapEvent) -> None:
        self.flush()
        self.writers[event.car].write(TOPIC_LAP, int(round(event.t * 1e9)), self._lap_record(
            event.lap, event.lap_time, event.out_of_bounds_fraction, event.valid))

    def close(self, ok: bool) -> None:
        self.flush()
        for w in self.writers:
            if ok:
                w.close()
            else:  # a failed run keeps its .partial, readable up to its last chunk
                w.__exit__(RuntimeError, None, None)


def drive(world: World, driver: Driver, duration_s: float, *, n_cars: int = 1,
          cars: Cars | None = None, log_paths: list[Path] | None = None, seed: int = 0,
          stop: Callable[[Observation], np.ndarray] | None = None,
          metadata: dict[str, str] | None = None, laps: int | None = None,
          attachments: dict[str, tuple[str, bytes]] | None = None,
          car_metadata: list[dict[str, str]] | None = None,
          lap_phases: Sequence[str] | None = None) -> RunResult:
    """Run ``driver`` for ``duration_s`` of simulation (or until ``stop`` is true for every car,
    or every car has completed ``laps`` laps) and return the samples; log if paths are given,
    each car's with ``metadata`` and its own entry of ``car_metadata``, each ``/lap`` message
    with its lap's entry of ``lap_phases`` (a study's phase) where given."""
    cars = cars if cars is not None else Cars(world, n_cars)
    n = cars.n
    timer = LapTimer(world.track, n)
    dt = world.config.control_dt_s
    if log_paths and car_metadata is not None and len(car_metadata) != len(log_paths):
        raise ValueError(f"{len(car_metadata)} car metadata records for {len(log_paths)} logs")
    logs = _Logs(world, [Path(p) for p in log_paths], driver.name, seed, metadata or {},
                 attachments or {}, car_metadata, lap_phases or ()) if log_paths else None
    rows: list[dict] = []
    events: list[LapEvent] = []
    ok = False
    try:
        state = cars.state()
        pos, _ = timer.update(state.t, np.column_stack([state.x, state.y]), state.patch_xy,
                              state.valid)
        v_prev = None
        for _ in range(int(math.ceil(duration_s / dt - 1e-9))):
            obs = Observation(state, pos)
            controls = driver.act(obs)
            for car, topic, t_msg, payload in driver.messages():
                if logs:
                    logs.message(car, topic, t_msg, payload)
            cars.set_controls(controls)
            ax, ay, v_prev = _body_acceleration(state, v_prev, dt)
            cols = _sample_columns(state, pos, controls, ax, ay)
            rows.append(cols)
            if logs:
                logs.add(cols)
            cars.step()
            state = cars.state()
            pos, lap_events = timer.update(state.t, np.column_stack([state.x, state.y]),
                                           state.patch_xy, state.valid)
            for ev in lap_events:
                events.append(ev)
                if logs:
                    logs.lap(ev)
            if stop is not None and np.all(stop(Observation(state, pos)) | ~state.valid):
                break
            if laps is not None and np.all((pos.lap >= laps) | ~state.valid):
                break
        # the state the last step reached, so a log ends where the run ended
        ax, ay, _ = _body_acceleration(state, v_prev, dt)
        cols = _sample_columns(state, pos, cars.controls, ax, ay)
        rows.append(cols)
        if logs:
            logs.add(cols)
        ok = True
    finally:
        if logs:
            logs.close(ok)
    samples = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    return RunResult(samples=samples, laps=events, valid=cars.valid.copy(),
                     log_paths=[Path(p) for p in log_paths] if log_paths else [])


def _body_acceleration(state: CarState, v_prev: np.ndarray | None, dt: float):
    """(ax, ay, world velocity): body-frame acceleration over the last period, from the change
    of the horizontal world-frame velocity (zero at the first sample)."""
    c, s = np.cos(state.yaw), np.sin(state.yaw)
    v_world = np.column_stack([c * state.vx - s * state.vy, s * state.vx + c * state.vy])
    if v_prev is None:
        return np.zeros(state.t.size), np.zeros(state.t.size), v_world
    a = (v_world - v_prev) / dt
    return c * a[:, 0] + s * a[:, 1], -s * a[:, 0] + c * a[:, 1], v_world
