"""Training windows cut from driving logs: ego history, local map, future, skill and teacher labels.

A window is anchored at a time t0 of a logged session, in the layout of ``coach.features``,
resampled at 10 Hz: the history is the 4 s up to and including t0, the future the 4 s after it.
Everything is in the car's frame at t0 (x forward, y left):

- ``history`` [H, 12]: position x, y; heading relative to t0 as cos and sin; vx, vy and yaw rate;
  steer, throttle and brake; the offset from the racing line and the speed over its, at the
  car's station.
- ``map`` [4, P, 3] with ``map_mask`` [4, P]: the left edge, centre line, right edge and racing
  line as polylines of P points from ``MAP_BEHIND_M`` behind the car's station to
  ``MAP_AHEAD_M`` ahead of it, each point its position and the racing line's speed at its
  station (the mask marks points that exist; here all do, the layout of
  MTR's polyline encoders).
- ``future`` [F, 2]: positions after t0.
- ``skill`` [9]: computed offline from the whole window (history and future): steering
  smoothness (RMS of the steering rate, rad/s), mean distance from the racing line (m), mean
  speed over the racing line's at the same stations, the share of time out of bounds (two or
  more wheels off), and the student's habitual errors: the oracle's immediate score of each
  category (``coach.oracle``, replayed on the log's states) averaged over the window's decisions.
- ``labels`` [5]: the instructions spoken in the future horizon (t0, t0 + 4 s], one per category
  of ``coach.instructions.CATEGORIES``; ``labelled`` says whether the session had a teacher at all
  (an uncoached session's windows are unlabelled, not "no instruction").
- ``applicable`` [5] and ``scores`` [5]: the categories the teacher judged wrong within the
  applicable horizon after t0, whether it spoke or not, and each one's highest score there
  (``coach.targets``, from the log's ``/coach/scores``); ``scored`` says whether the log held
  the teacher's scores.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coach.features import (FUTURE_S, HISTORY_FEATURES, HISTORY_S, MAP_FEATURES, MAP_POINTS,
                            RATE_HZ, SKILL_FEATURES, history_features, line_errors, local_map,
                            to_frame)
from coach.instructions import CATEGORIES, INDEX
from coach.targets import APPLICABLE_S, horizon_scores
from sim.logs.reader import RunLog
from sim.logs.schema import TOPIC_CONTROLS, TOPIC_INSTRUCTION, TOPIC_SCORES, TOPIC_STATE
from tracks.geometry import Track
from tracks.racing_line import RacingLine

@dataclass
class Windows:
    """A batch of windows (arrays over windows first).

    Attributes:
      history: [N, H, 12] ego history in the car's frame at t0 (``HISTORY_FEATURES``).
      map: [N, 4, P, 3] polylines in the car's frame at t0 (``POLYLINES``, points of
        ``MAP_FEATURES``).
      map_mask: [N, 4, P] True where a polyline point exists.
      future: [N, F, 2] future positions in the car's frame at t0.
      skill: [N, 9] skill vector (``SKILL_FEATURES``).
      labels: [N, 5] instructions in the future horizon (``CATEGORIES``), 0 or 1.
      labelled: [N] True where the session had a teacher.
      t0_s: [N] anchor times.
      lap: [N] lap under way at t0.
      driver: [N] the session's driver (its profile or name).
      applicable: [N, 5] the categories whose teacher's score reached
        ``coach.targets.APPLICABLE_SCORE`` in the applicable horizon, 0 or 1.
      scores: [N, 5] each category's highest teacher's score in that horizon.
      scored: [N] True where the session's log held its teacher's scores.
    """

    history: np.ndarray
    map: np.ndarray
    map_mask: np.ndarray
    future: np.ndarray
    skill: np.ndarray
    labels: np.ndarray
    labelled: np.ndarray
    t0_s: np.ndarray
    lap: np.ndarray
    driver: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="U64"))
    applicable: np.ndarray | None = None
    scores: np.ndarray | None = None
    scored: np.ndarray | None = None

    def __post_init__(self) -> None:
        # a batch made without its teacher's scores has no applicable label
        n = self.count
        if self.applicable is None:
            self.applicable = np.zeros((n, len(CATEGORIES)))
        if self.scores is None:
            self.scores = np.zeros((n, len(CATEGORIES)))
        if self.scored is None:
            self.scored = np.zeros(n, dtype=bool)

    @property
    def count(self) -> int:
        return int(self.history.shape[0])

    def validate(self) -> Windows:
        """The batch itself; inconsistent shapes or non-finite values are a ``ValueError``."""
        n = self.count
        h, f = int(round(HISTORY_S * RATE_HZ)), int(round(FUTURE_S * RATE_HZ))
        shapes = {"history": (n, h, len(HISTORY_FEATURES)),
                  "map": (n, 4, MAP_POINTS, len(MAP_FEATURES)),
                  "map_mask": (n, 4, MAP_POINTS), "future": (n, f, 2),
                  "skill": (n, len(SKILL_FEATURES)), "labels": (n, len(CATEGORIES)),
                  "labelled": (n,), "t0_s": (n,), "lap": (n,), "driver": (n,),
                  "applicable": (n, len(CATEGORIES)), "scores": (n, len(CATEGORIES)),
                  "scored": (n,)}
        for name, shape in shapes.items():
            value = getattr(self, name)
            if value.shape != shape:
                raise ValueError(f"windows: {name} has shape {value.shape}, expected {shape}")
        for name in ("history", "map", "future", "skill", "labels", "t0_s", "applicable",
                     "scores"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"windows: {name} holds non-finite values")
        return self

    @staticmethod
    def concatenate(parts: list[Windows]) -> Windows:
        names = [f for f in Windows.__dataclass_fields__]
        return Windows(**{k: np.concatenate([getattr(p, k) for p in parts]) for k in names})


def cut_windows(log: RunLog, track: Track, line: RacingLine, stride_s: float = 1.0,
                driver: str | None = None, applicable_s: float = APPLICABLE_S) -> Windows:
    """Every window of ``log`` whose history and future lie inside the session, anchored every
    ``stride_s``; ``line`` is the session's racing line, ``applicable_s`` the horizon of the
    applicable label (``coach.targets``).
    Samples after a run diverged are not used."""
    state = log.topics.get(TOPIC_STATE)
    controls = log.topics.get(TOPIC_CONTROLS)
    if state is None or controls is None or len(state["t"]) < 2:
        raise ValueError(f"{log.path}: no vehicle state and controls to cut windows from")
    valid = state["valid"].astype(bool) if "valid" in state else np.ones(len(state["t"]), bool)
    t_all = state["t"][valid]
    h_n, f_n = int(round(HISTORY_S * RATE_HZ)), int(round(FUTURE_S * RATE_HZ))
    dt = 1.0 / RATE_HZ
    first, last = t_all[0] + (h_n - 1) * dt, t_all[-1] - f_n * dt
    t0 = np.arange(first, last + 1e-9, stride_s)
    name = driver or log.metadata.get("driver", "unknown")
    if t0.size == 0:
        return _empty(name)
    # 10 Hz grid per window: [N, H + F]
    offsets = np.arange(-(h_n - 1), f_n + 1) * dt
    grid = t0[:, None] + offsets[None, :]
    length = track.length_m

    state = {k: v[valid] for k, v in state.items() if len(v) == len(valid)}

    def at(cols, name):
        return np.interp(grid, cols["t"], cols[name])

    yaw_g = np.interp(grid, t_all, np.unwrap(state["yaw"]))
    x_g, y_g = at(state, "x"), at(state, "y")
    # stations unwrapped before interpolating (the lap wraps at the start line)
    s_unwrapped = np.concatenate([[0.0], np.cumsum((np.diff(state["s"]) + length / 2)
                                                   % length - length / 2)]) + state["s"][0]
    s_g = np.mod(np.interp(grid, t_all, s_unwrapped), length)
    h = slice(0, h_n)
    i0 = h_n - 1  # t0's column
    n_g, v_g = at(state, "n"), at(state, "vx")
    offset_g, speed_over_g = line_errors(line, length, s_g, n_g, v_g)
    history = history_features(x_g[:, h], y_g[:, h], yaw_g[:, h], v_g[:, h],
                               at(state, "vy")[:, h], at(state, "yaw_rate")[:, h],
                               at(controls, "steer")[:, h], at(controls, "throttle")[:, h],
                               at(controls, "brake")[:, h], offset_g[:, h], speed_over_g[:, h])
    x0, y0, yaw0 = x_g[:, i0:i0 + 1], y_g[:, i0:i0 + 1], yaw_g[:, i0:i0 + 1]
    future = to_frame(x_g[:, h_n:], y_g[:, h_n:], x0, y0, yaw0)
    # the map around the car's station at t0
    polylines, polyline_mask = local_map(track, line, s_g[:, i0], x0, y0, yaw0)

    # skill over the whole window
    steer = at(controls, "steer")
    steer_rate = np.diff(steer, axis=1) / dt
    line_v = v_g - speed_over_g
    off = np.interp(grid, t_all, (state["wheels_off"] >= 2).astype(float)) >= 0.5
    skill = np.concatenate([np.stack([np.sqrt(np.mean(steer_rate ** 2, axis=1)),
                                      np.mean(np.abs(offset_g), axis=1),
                                      np.mean(v_g / np.maximum(line_v, 1.0), axis=1),
                                      np.mean(off, axis=1)], axis=1),
                            _habits(state, controls, line, length, grid[:, 0], grid[:, -1])],
                           axis=1)

    # teacher labels in the future horizon
    spoken = log.topics.get(TOPIC_INSTRUCTION)
    coached = log.metadata.get("coach", "none") not in ("", "none")
    labels = horizon_labels(t0, spoken["t"], [INDEX[str(c)] for c in spoken["category"]]) \
        if spoken is not None else np.zeros((t0.size, len(CATEGORIES)))
    # what the teacher judged wrong, spoken or not (``coach.targets``)
    judged = log.topics.get(TOPIC_SCORES)
    if judged is not None:
        scores, applicable = horizon_scores(t0, judged["t"], judged["scores"], applicable_s)
    else:
        scores = applicable = np.zeros((t0.size, len(CATEGORIES)))
    lap = np.floor(np.interp(t0, t_all, state["lap"])).astype(int)
    return Windows(history=history, map=polylines, map_mask=polyline_mask,
                   future=future, skill=skill, labels=labels,
                   labelled=np.full(t0.size, coached or spoken is not None), t0_s=t0, lap=lap,
                   driver=np.full(t0.size, name, dtype="U64"), applicable=applicable,
                   scores=scores, scored=np.full(t0.size, judged is not None)).validate()


def _habits(state: dict, controls: dict, line: RacingLine, length_m: float, start_s: np.ndarray,
            end_s: np.ndarray) -> np.ndarray:
    """The oracle's immediate score of each category (an oracle of gamma 0 replayed on the
    session's states, ``coach.oracle.judge_states``) averaged over its decisions in [start,
    end] of each window [windows, categories]."""
    from coach.oracle import judge_states

    t = state["t"]
    oracle = judge_states(line, length_m, t, state["s"], state["n"], state["vx"], state["vy"],
                          state["yaw_rate"], np.interp(t, controls["t"], controls["throttle"]),
                          np.interp(t, controls["t"], controls["brake"]))
    judged = oracle.take_judgements()
    times = np.array([j.t_s for j in judged])
    scores = np.array([j.scores for j in judged]).reshape(times.size, len(CATEGORIES))
    sums = np.vstack([np.zeros(len(CATEGORIES)), np.cumsum(scores, axis=0)])
    lo = np.searchsorted(times, start_s - 1e-9, side="left")
    hi = np.searchsorted(times, end_s + 1e-9, side="right")
    return (sums[hi] - sums[lo]) / np.maximum(hi - lo, 1)[:, None]


def horizon_labels(t0_s: np.ndarray, times, categories, horizon_s: float = FUTURE_S
                   ) -> np.ndarray:
    """Labels [windows, 5] of windows anchored at ``t0_s``: each category (an index of
    ``CATEGORIES``) said at ``times`` in (t0, t0 + horizon]."""
    t0 = np.asarray(t0_s, dtype=float)
    labels = np.zeros((t0.size, len(CATEGORIES)))
    for t, k in zip(np.asarray(times, dtype=float), np.asarray(categories, dtype=int)):
        labels[(t > t0) & (t <= t0 + horizon_s + 1e-9), k] = 1.0
    return labels


def _empty(driver: str) -> Windows:
    h_n, f_n = int(round(HISTORY_S * RATE_HZ)), int(round(FUTURE_S * RATE_HZ))
    return Windows(history=np.zeros((0, h_n, len(HISTORY_FEATURES))),
                   map=np.zeros((0, 4, MAP_POINTS, len(MAP_FEATURES))),
                   map_mask=np.zeros((0, 4, MAP_POINTS), bool),
                   future=np.zeros((0, f_n, 2)), skill=np.zeros((0, len(SKILL_FEATURES))),
                   labels=np.zeros((0, len(CATEGORIES))), labelled=np.zeros(0, bool),
                   t0_s=np.zeros(0), lap=np.zeros(0, int), driver=np.zeros(0, dtype="U64"),
                   applicable=np.zeros((0, len(CATEGORIES))),
                   scores=np.zeros((0, len(CATEGORIES))), scored=np.zeros(0, bool))
