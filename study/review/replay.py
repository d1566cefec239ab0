"""A session log made ready to replay: its laps, the car's pose over time, telemetry by distance, the coach's instructions, and a ghost placed by distance.

What the viewer draws, computed here without a browser so that it can be tested against the log
it came from. Lap ``k`` is the log's states with ``lap == k``; its clock starts where the car
crossed the start/finish line (the first state's time less its distance past the line over its
speed). Telemetry is resampled onto a fixed grid of distance along the centre line, the same
station ``s`` the racing line uses, so laps, a ghost and the racing line compare point by point.
A car that spins runs back along ``s``; a lap's clock at a station is when it first got there.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sim.logs.columns import read_numeric
from sim.logs.reader import RunLog, check_head, open_log, read_log
from sim.logs.schema import (INSTRUCTION_CATEGORIES as CATEGORIES, LOG_TIME_COLUMN, LogFileError, MCAP_MAGIC, TOPIC_CONTROLS, TOPIC_INSTRUCTION, TOPIC_LAP, TOPIC_STATE)

if TYPE_CHECKING:
    from tracks.racing_line import RacingLine
    from tracks.geometry import Track

# Reading a log (``read_session``) imports only numpy and the log readers, so that the viewer can
# read its first log in a second process while it imports the track and 3D stacks; turning the
# columns into a session (``session_from``) imports those.

STATE_FIELDS = ("t", "x", "y", "z", "roll", "pitch", "yaw", "speed", "ax", "ay", "s", "n",
                "lap", "wheels_off")
CONTROL_FIELDS = ("t", "steer", "throttle", "brake")
TRACK_ATTACHMENT = "track.csv"
RACELINE_ATTACHMENT = "raceline.csv"
GRAVITY_MPS2 = 9.80665


class ReplayError(ValueError):
    """A log that cannot be replayed; ``str()`` is one line naming the file and what is wrong."""


@dataclass(frozen=True)
class Lap:
    """One lap of a session.

    Attributes:
      lap: 0-based lap number (the state's ``lap``).
      first_row, end_row: the lap's states are rows ``first_row:end_row``.
      start_t_s: log time at which the car crossed the start/finish line into this lap.
      lap_time_s: the ``/lap`` message's time, or the time driven so far (NaN if not finished).
      finished: a ``/lap`` message closed the lap.
      valid: the ``/lap`` message's ``valid`` (False for an unfinished lap).
      phase: the study phase the ``/lap`` message names ("" if none).
      out_of_bounds_fraction: the ``/lap`` message's fraction of time with two or more wheels off.
    """

    lap: int
    first_row: int
    end_row: int
    start_t_s: float
    lap_time_s: float
    finished: bool
    valid: bool
    phase: str
    out_of_bounds_fraction: float

    def label(self) -> str:
        if not self.finished:
            return f"lap {self.lap} (unfinished)"
        phase = f" {self.phase}" if self.phase else ""
        valid = "" if self.valid else " invalid"
        return f"lap {self.lap} {self.lap_time_s:.2f} s{phase}{valid}"


@dataclass(frozen=True)
class Instructions:
    """The coach's instructions, where and when each was spoken.

    Attributes:
      t_s: [k] log time of each instruction.
      category: [k] its category.
      source: [k] who said it (oracle, model, placebo).
      probability: [k] the probability the source gave that category (NaN if none logged).
      row: [k] the state row at which it was spoken (the car's position then).
    """

    t_s: np.ndarray
    category: np.ndarray
    source: np.ndarray
    probability: np.ndarray
    row: np.ndarray


@dataclass(frozen=True)
class Telemetry:
    """One lap resampled by distance along the centre line.

    Attributes:
      s_m: [m] the station grid.
      t_s: [m] time since the lap's start when the car first reached each station.
      speed_mps, throttle, brake, steer_rad: [m] the channels at those instants.
    """

    s_m: np.ndarray
    t_s: np.ndarray
    speed_mps: np.ndarray
    throttle: np.ndarray
    brake: np.ndarray
    steer_rad: np.ndarray


@dataclass(frozen=True, eq=False)
class Session:
    """One log ready to replay.

    Attributes:
      path: the log file.
      metadata: its ``trackcoach.run`` record.
      track: the track the log carries as its attachment.
      raceline: the racing line it carries (None if it has none).
      states: field -> [rows] float arrays of ``STATE_FIELDS``, 50 Hz.
      controls: field -> [rows] the controls matched to each state row by log time.
      laps: the laps, in order, the unfinished last one included.
      instructions: every instruction in the log.
    """

    path: Path
    metadata: dict[str, str]
    track: Track
    raceline: RacingLine | None
    states: dict[str, np.ndarray]
    controls: dict[str, np.ndarray]
    laps: tuple[Lap, ...]
    instructions: Instructions
    _yaw_unwrapped: np.ndarray = field(repr=False, default=None)
    _stations: dict[int, np.ndarray] = field(repr=False, default_factory=dict)

    def lap(self, lap: int) -> Lap:
        for item in self.laps:
            if item.lap == lap:
                return item
        raise KeyError(f"{self.path}: no lap {lap}")

    def fastest_lap(self) -> Lap:
        """The fastest valid finished lap, else the longest-driven lap."""
        done = [lp for lp in self.laps if lp.finished and lp.valid]
        if done:
            return min(done, key=lambda lp: lp.lap_time_s)
        return max(self.laps, key=lambda lp: lp.end_row - lp.first_row)

    def lap_clock(self, lap: Lap) -> np.ndarray:
        """Seconds since the lap's start at each of its state rows."""
        return self.states["t"][lap.first_row:lap.end_row] - lap.start_t_s

    def row_at(self, lap: Lap, t_lap_s: float) -> int:
        """The state row of ``lap`` at ``t_lap_s`` seconds into it (clamped to the lap)."""
        clock = self.lap_clock(lap)
        k = int(np.searchsorted(clock, t_lap_s, side="right")) - 1
        return lap.first_row + min(max(k, 0), len(clock) - 1)

    def pose(self, row: int) -> tuple[np.ndarray, np.ndarray]:
        """Position (x, y, z) and orientation quaternion (w, x, y, z) of the car at a row."""
        s = self.states
        return (np.array([s["x"][row], s["y"][row], s["z"][row]]),
                quaternion_zyx(s["roll"][row], s["pitch"][row], s["yaw"][row]))

    def station(self, lap: Lap) -> np.ndarray:
        """The farthest station the car had reached at each of the lap's rows (a spin that runs
        back along ``s`` does not count twice); computed once per lap."""
        if lap.lap not in self._stations:
            rows = slice(lap.first_row, lap.end_row)
            self._stations[lap.lap] = np.maximum.accumulate(self.states["s"][rows])
        return self._stations[lap.lap]

    def _arrival(self, lap: Lap, s_m: np.ndarray):
        """Rows ``a``, ``b`` and weight ``w`` of the instants the car first reached stations
        ``s_m`` of ``lap``: a value there is ``(1 - w) * values[a] + w * values[b]``."""
        station = self.station(lap)
        k = np.clip(np.searchsorted(station, s_m), 1, len(station) - 1)
        lo, hi = station[k - 1], station[k]
        gap = np.where(hi > lo, hi - lo, 1.0)
        w = np.where(hi > lo, np.clip((s_m - lo) / gap, 0.0, 1.0), 1.0)
        return lap.first_row + k - 1, lap.first_row + k, w

    def pose_at_station(self, lap: Lap, s_m: float) -> tuple[np.ndarray, np.ndarray, float]:
        """Position, quaternion and lap clock where the car first reached station ``s_m`` of
        ``lap``: how a ghost is placed at the same distance along the lap as the car it runs
        beside."""
        a, b, w = self._arrival(lap, np.array([s_m]))
        a, b, w = int(a[0]), int(b[0]), float(w[0])

        def mix(values):
            return (1 - w) * values[a] + w * values[b]

        s = self.states
        yaw = mix(self._yaw_unwrapped)
        position = np.array([mix(s["x"]), mix(s["y"]), mix(s["z"])])
        clock = mix(s["t"]) - lap.start_t_s
        return position, quaternion_zyx(mix(s["roll"]), mix(s["pitch"]), yaw), clock

    def telemetry(self, lap: Lap, ds_m: float = 2.0) -> Telemetry:
        """The lap's channels on a station grid of ``ds_m`` from the line to where it got to."""
        top = float(min(self.station(lap)[-1], self.track.length_m))
        grid = np.arange(0.0, max(top, ds_m), ds_m)
        a, b, w = self._arrival(lap, grid)

        def mix(values):
            return (1 - w) * values[a] + w * values[b]

        c = self.controls
        return Telemetry(s_m=grid, t_s=mix(self.states["t"]) - lap.start_t_s,
                         speed_mps=mix(self.states["speed"]), throttle=mix(c["throttle"]),
                         brake=mix(c["brake"]), steer_rad=mix(c["steer"]))

    def instructions_in(self, lap: Lap) -> np.ndarray:
        """Indices into ``instructions`` of those spoken during ``lap``."""
        r = self.instructions.row
        return np.flatnonzero((r >= lap.first_row) & (r < lap.end_row))


def reference_clock(line: RacingLine, s_m: np.ndarray) -> np.ndarray:
    """The racing line's planned time since the line at stations ``s_m``."""
    s = np.append(line.s_m, line.s_m[0] + _lap_length(line))
    t = np.append(line.t_s, line.lap_time_s)
    return np.interp(s_m, s, t)


def _lap_length(line: RacingLine) -> float:
    step = float(np.median(np.diff(line.s_m)))
    return float(line.s_m[-1] + step)


def time_delta(lap: Telemetry, reference_s_m: np.ndarray, reference_t_s: np.ndarray
               ) -> np.ndarray:
    """Seconds the lap is behind the reference at each of its stations (negative: ahead)."""
    return lap.t_s - np.interp(lap.s_m, reference_s_m, reference_t_s)


def quaternion_zyx(roll, pitch, yaw) -> np.ndarray:
    """Quaternion (w, x, y, z) of z-y-x Euler angles (yaw, then pitch, then roll)."""
    cr, sr = np.cos(np.multiply(roll, 0.5)), np.sin(np.multiply(roll, 0.5))
    cp, sp = np.cos(np.multiply(pitch, 0.5)), np.sin(np.multiply(pitch, 0.5))
    cy, sy = np.cos(np.multiply(yaw, 0.5)), np.sin(np.multiply(yaw, 0.5))
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


@dataclass(frozen=True, eq=False)
class SessionData:
    """What a replay reads from a log, before it becomes a ``Session``.

    Attributes:
      path: the log.
      numeric: topic -> field -> array of the states and controls (``sim.logs.columns``).
      log: the log's metadata, attachments, laps and instructions.
    """

    path: Path
    numeric: dict[str, dict[str, np.ndarray]]
    log: RunLog


def read_session(path: str | Path) -> SessionData:
    """Reads what a replay needs from a log (light imports: safe in a worker process).

    Raises:
      ReplayError: the file is not a readable log; one line naming it.
    """
    path = Path(path)
    try:
        numeric = read_numeric(path, {TOPIC_STATE: STATE_FIELDS, TOPIC_CONTROLS: CONTROL_FIELDS})
        # the rare topics and the metadata and attachments: a few hundred messages
        log = read_log(path, topics=[TOPIC_LAP, TOPIC_INSTRUCTION])
    except LogFileError as error:
        raise ReplayError(str(error)) from None
    return SessionData(path=path, numeric=numeric, log=log)


def _read_columns(path: Path) -> dict[str, dict[str, np.ndarray]]:
    try:
        return read_numeric(path, {TOPIC_STATE: STATE_FIELDS, TOPIC_CONTROLS: CONTROL_FIELDS})
    except LogFileError as error:
        raise ReplayError(str(error)) from None


class ParallelRead:
    """A log read beside other work: its states and controls (the bulk) in a second process,
    started here, the few laps and instructions by ``result()`` in this one, which meanwhile is
    free to import what it needs (the viewer's track, MuJoCo and 3D stacks). The process is
    forked, so start it before any thread."""

    def __init__(self, path: str | Path) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.path = Path(path)
        self._pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork"))
        self._columns = self._pool.submit(_read_columns, self.path)

    def result(self) -> SessionData:
        try:
            try:
                log = read_log(self.path, topics=[TOPIC_LAP, TOPIC_INSTRUCTION])
            except LogFileError as error:
                raise ReplayError(str(error)) from None
            numeric = self._columns.result()
        finally:
            self._pool.shutdown(cancel_futures=True)
        return SessionData(path=self.path, numeric=numeric, log=log)


def load_session(path: str | Path) -> Session:
    """Reads a log for replay.

    Raises:
      ReplayError: the file is not a readable log, or lacks the states, the track attachment or
        a field the replay needs; one line naming the file and what is missing.
    """
    return session_from(read_session(path))


def session_from(data: SessionData) -> Session:
    """The session of what ``read_session`` read (see ``load_session``)."""
    path, numeric, log = data.path, data.numeric, data.log
    states = numeric.get(TOPIC_STATE)
    if states is None or len(states["t"]) < 2:
        raise ReplayError(f"{path}: {TOPIC_STATE}: no vehicle states to replay")
    for name in ("x", "y", "z", "yaw", "s", "lap"):
        if not np.all(np.isfinite(states[name])):
            # the simulation ends a diverged run; a state row past that is not drawable
            keep = np.all([np.isfinite(states[f]) for f in ("x", "y", "z", "yaw", "s", "lap")],
                          axis=0)
            states = {k: v[keep] for k, v in states.items()}
            break
    controls = _matched_controls(numeric.get(TOPIC_CONTROLS), states)
    track = _attached_track(path, log.attachments, log.metadata)
    raceline = _attached_raceline(path, log.attachments)
    laps = _laps(states, log.topics.get(TOPIC_LAP, {}))
    instructions = _instructions(path, log.topics.get(TOPIC_INSTRUCTION), states)
    return Session(path=path, metadata=dict(log.metadata), track=track, raceline=raceline,
                   states=states, controls=controls, laps=laps, instructions=instructions,
                   _yaw_unwrapped=np.unwrap(states["yaw"]))


def _matched_controls(controls: dict[str, np.ndarray] | None, states: dict[str, np.ndarray]
                      ) -> dict[str, np.ndarray]:
    rows = len(states["t"])
    if controls is None or not len(controls["t"]):
        return {name: np.full(rows, np.nan) for name in CONTROL_FIELDS}
    k = np.searchsorted(controls[LOG_TIME_COLUMN], states[LOG_TIME_COLUMN], side="right") - 1
    k = np.clip(k, 0, len(controls["t"]) - 1)
    return {name: controls[name][k] for name in CONTROL_FIELDS}


def _attached_track(path: Path, attachments: dict[str, bytes], metadata: dict[str, str]) -> Track:
    from tracks.errors import TrackFileError
    from tracks.tum_csv import read_tum_csv

    data = attachments.get(TRACK_ATTACHMENT)
    if data is None:
        raise ReplayError(f"{path}: attachment {TRACK_ATTACHMENT}: missing (a log carries its "
                          "track)")
    label = Path(f"{path}:{TRACK_ATTACHMENT}")
    try:
        # the attachment is the resampled track the car drove: keep its rows exactly
        return read_tum_csv(label, name=metadata.get("track", "track"),
                            source=f"attachment of {path.name}", smoothing_wavelength_m=0.0,
                            text=data.decode("utf-8"))
    except UnicodeDecodeError:
        raise ReplayError(f"{label}: not UTF-8 text") from None
    except TrackFileError as error:
        raise ReplayError(str(error)) from None


def _attached_raceline(path: Path, attachments: dict[str, bytes]) -> RacingLine | None:
    from tracks.racing_line import RacelineError, read_raceline_csv

    data = attachments.get(RACELINE_ATTACHMENT)
    if data is None:
        return None
    try:
        return read_raceline_csv(Path(f"{path}:{RACELINE_ATTACHMENT}"), text=data.decode("utf-8"))
    except UnicodeDecodeError:
        raise ReplayError(f"{path}:{RACELINE_ATTACHMENT}: not UTF-8 text") from None
    except RacelineError as error:
        raise ReplayError(str(error)) from None


def _laps(states: dict[str, np.ndarray], lap_topic: dict[str, np.ndarray]) -> tuple[Lap, ...]:
    lap_column = states["lap"].astype(np.int64)
    # a lap is a run of equal lap numbers; the number only grows
    starts = np.flatnonzero(np.r_[True, lap_column[1:] != lap_column[:-1]])
    ends = np.r_[starts[1:], len(lap_column)]
    closed = {}
    if lap_topic:
        phases = lap_topic.get("phase", np.full(len(lap_topic["lap"]), "", dtype=object))
        for i, number in enumerate(lap_topic["lap"].astype(np.int64)):
            closed[int(number)] = (float(lap_topic["lap_time"][i]), bool(lap_topic["valid"][i]),
                                   str(phases[i] or ""),
                                   float(lap_topic["out_of_bounds_fraction"][i]))
    t, s, speed = states["t"], states["s"], states["speed"]
    laps = []
    for first, end in zip(starts.tolist(), ends.tolist()):
        number = int(lap_column[first])
        # back from the first state to the crossing, at that state's speed
        lead = s[first] / speed[first] if speed[first] > 0.5 and s[first] < 50.0 else 0.0
        start = float(t[first] - lead)
        if number in closed:
            lap_time, valid, phase, oob = closed[number]
            laps.append(Lap(number, first, end, start, lap_time, True, valid, phase, oob))
        else:
            laps.append(Lap(number, first, end, start, float(t[end - 1] - start), False, False,
                            "", float("nan")))
    return tuple(laps)


def _instructions(path: Path, topic: dict[str, np.ndarray] | None,
                  states: dict[str, np.ndarray]) -> Instructions:
    if not topic:
        empty = np.zeros(0)
        return Instructions(empty, empty.astype(object), empty.astype(object), empty,
                            empty.astype(np.int64))
    for name in ("t", "category", "source"):
        if name not in topic:
            raise ReplayError(f"{path}: {TOPIC_INSTRUCTION}: messages lack field {name!r}")
    category = topic["category"].astype(object)
    probability = np.full(len(category), np.nan)
    columns = [topic[f"probabilities.{c}"] for c in CATEGORIES if f"probabilities.{c}" in topic]
    # a source with no probabilities (the oracle, the placebo) logs zeros: none given, not p 0
    given = np.sum(columns, axis=0) > 0 if columns else np.zeros(len(category), bool)
    for i, name in enumerate(category):
        column = topic.get(f"probabilities.{name}")
        if column is not None and given[i]:
            probability[i] = column[i]
    row = np.searchsorted(states[LOG_TIME_COLUMN], topic[LOG_TIME_COLUMN], side="right") - 1
    row = np.clip(row, 0, len(states["t"]) - 1)
    return Instructions(t_s=topic["t"].astype(float), category=category,
                        source=topic["source"].astype(object), probability=probability, row=row)


def describe(session: Session) -> str:
    """One paragraph on a session: driver, coach, laps (for the viewer's side panel)."""
    m = session.metadata
    profile = m.get("driver_profile") or m.get("driver", "?")
    done = [lp for lp in session.laps if lp.finished]
    best = session.fastest_lap()
    parts = [f"**{session.path.name}**", f"track {m.get('track', '?')}, vehicle "
             f"{m.get('vehicle', '?')}", f"driver {profile}", f"coach {m.get('coach', 'none')}",
             f"{len(done)} laps finished, best {best.label()}",
             f"{len(session.instructions.t_s)} instructions"]
    if "subject" in m:
        parts.insert(1, f"subject {m['subject']} ({m.get('group', '?')})")
    return " · ".join(parts)


def metadata_json(session: Session) -> str:
    return json.dumps(session.metadata, indent=1, sort_keys=True)


def check_logs(paths: list[str | Path]) -> list[Path]:
    """The paths as logs to serve, each checked to be a readable file that starts like MCAP.

    Raises:
      LogFileError: one line naming the first path that is not.
    """
    out = []
    for raw in paths:
        path = Path(raw)
        with open_log(path) as file:
            check_head(path, file.read(len(MCAP_MAGIC)), complete=True)
        out.append(path)
    return out
