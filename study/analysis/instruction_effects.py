"""What each instruction changed: a coached population run against the uncoached run of the same students and seed.

The same student with the same seed drives the same until it first hears something; from then on
the two sessions differ by what it was told and by what that led to. What one instruction changed
is measured as a difference in differences: how the coached session's driving moved from its own
driving of the same road the lap before the instruction, less how the uncoached session's moved
over the same laps (its practice alone). The differences the two sessions have built up by then,
instruction upon instruction, cancel out. Each is measured twice, as a student acts on an
instruction twice: at once, on the stretch after it (``NOW_STRETCH_M``), and the next lap, on
the road about where it was heard (``NEXT_STRETCH_M``, what it remembered):

- the lateral offset: after ``stay_left`` it should move left, after ``stay_right`` right;
- the braking point (the first braking within ``BRAKE_STRETCH_M`` after the instruction, and
  the next lap within ``NEXT_BRAKE_STRETCH_M`` of it): after ``brake`` it should come earlier;
- speed over the stretch after it, for the other categories.

The moves are medians (a lap with an off in either session moves the offset by metres, whatever
was said), with the share of instructions after which the move went one way. Instructions on a
session's first lap (no lap before) are not counted. The lateral words are also pooled
(``THEIR_WAY``: stay_left's moves as they are, stay_right's with their sign turned, so that up is
the way the word asked): a student moves by its own uncertainty, a few centimetres once practice
has narrowed it, and a move is measured against its own lap before, which its exploration varies
by about as much, so one category over a few students says little on its own.

It reads both runs' MCAP logs (``study.experiment.population``'s folders) and nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coach.instructions import CATEGORIES
from sim.logs.reader import read_log
from sim.logs.schema import TOPIC_CONTROLS, TOPIC_INSTRUCTION, TOPIC_STATE
from tracks.files import read_json

NOW_STRETCH_M = (20.0, 150.0)  # from the instruction's station: its latency, then its reach
NEXT_STRETCH_M = (-50.0, 100.0)  # the next lap, about the instruction's station
BRAKE_STRETCH_M = (0.0, 200.0)  # where a braking point is looked for after an instruction
NEXT_BRAKE_STRETCH_M = (-150.0, 50.0)  # and the next lap, about its station
BRAKE_ON = 0.1  # pedal share that counts as braking
GRID_M = 2.0
THEIR_WAY = "stay_left/right, their way"  # the pooled row of the lateral words


class EffectsError(ValueError):
    """Two runs that are not the same population coached and not; ``str()`` names the file."""


@dataclass(frozen=True)
class Move:
    """One measure's coached-less-uncoached moves after one category's instructions.

    Attributes:
      count: instructions it was measured after.
      median: the median move.
      share_up: share of them after which it moved up (left, faster, earlier).
    """

    count: int
    median: float
    share_up: float

    @classmethod
    def of(cls, values) -> Move:
        v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
        if not v.size:
            return cls(0, float("nan"), float("nan"))
        return cls(int(v.size), float(np.median(v)), float(np.mean(v > 0)))


@dataclass(frozen=True)
class CategoryEffect:
    """The coached session against the uncoached one after one category's instructions.

    Attributes:
      category: the instruction.
      count: instructions compared (both sessions drove the stretch after it, this lap and
        the lap before).
      offset_now, offset_next: lateral offset (m, positive left) over the stretch after it,
        and the next lap about where it was heard.
      speed_now: speed (m/s) over the stretch after it.
      brake_now, brake_next: braking point (m, positive earlier) after it, and the next lap.
    """

    category: str
    count: int
    offset_now: Move
    offset_next: Move
    speed_now: Move
    brake_now: Move
    brake_next: Move


def _session(path: Path):
    log = read_log(path)
    st, ctl = log.topics.get(TOPIC_STATE), log.topics.get(TOPIC_CONTROLS)
    if st is None or ctl is None:
        raise EffectsError(f"{path}: no {TOPIC_STATE} or {TOPIC_CONTROLS} messages")
    return log, st, ctl


def _progress(st, length_m: float) -> np.ndarray:
    """Distance driven along the laps (lap number times the lap plus the station), made
    non-decreasing (a car that backs up a little does not unwind the grid)."""
    return np.maximum.accumulate(st["lap"] * length_m + st["s"])


def check_against(coached: dict, uncoached_dir: str | Path) -> dict:
    """The uncoached run's configuration, if it is ``coached``'s population (a
    ``study.experiment.population.PopulationConfig`` as a dict) without a coach; an ``EffectsError``
    naming the file otherwise."""
    path = Path(uncoached_dir) / "population.json"
    held = read_json(path, EffectsError, "no such file (not a population run's folder)")
    if not isinstance(held, dict):
        raise EffectsError(f"{path}: not a population run's configuration")
    if held.get("coach") != "none":
        raise EffectsError(f"{path}: coach is {held.get('coach')!r}, not none (the run to "
                           "compare with is an uncoached one)")
    same = ("track", "vehicle", "students", "laps", "seed", "skill_low", "skill_high")
    for key in same:
        if held.get(key) != coached.get(key):
            raise EffectsError(f"{path}: {key} is {held.get(key)!r}, the coached run's is "
                               f"{coached.get(key)!r} (not the same population)")
    return held


def _moved(d_a, x_a, d_b, x_b, grid, back_m: float) -> float:
    """Mean over ``grid`` of how the coached session's ``x`` moved from ``back_m`` before,
    less how the uncoached session's moved."""
    moved = [np.mean(np.interp(grid, d, x) - np.interp(grid - back_m, d, x))
             for d, x in ((d_a, x_a), (d_b, x_b))]
    return float(moved[0] - moved[1])


def _onset(d, brake, grid) -> float:
    """The first place on ``grid`` where the brake is on (nan: none)."""
    on = np.interp(grid, d, brake) > BRAKE_ON
    return float(grid[np.argmax(on)]) if on.any() else np.nan


def _earlier(d_a, b_a, d_b, b_b, grid, back_m: float) -> float:
    """How much earlier the coached session's braking point on ``grid`` came than ``back_m``
    before, less the uncoached session's."""
    out = []
    for d, b in ((d_a, b_a), (d_b, b_b)):
        then, now = _onset(d, b, grid - back_m), _onset(d, b, grid)
        out.append(then + back_m - now)
    return out[0] - out[1]


def compare(coached: dict, coached_dir: str | Path, uncoached_dir: str | Path,
            length_m: float) -> list[CategoryEffect]:
    """Per category, what the coached run's instructions (its configuration ``coached``, its
    folder ``coached_dir``) changed against the uncoached run in ``uncoached_dir``."""
    coached_dir, uncoached_dir = Path(coached_dir), Path(uncoached_dir)
    check_against(coached, uncoached_dir)
    keys = ("offset_now", "offset_next", "speed_now", "brake_now", "brake_next")
    rows = {c: {k: [] for k in keys} for c in CATEGORIES}
    counts = dict.fromkeys(CATEGORIES, 0)
    lap = length_m
    for student in range(int(coached["students"])):
        name = f"logs/student_{student:03d}.mcap"
        log_a, st_a, ctl_a = _session(coached_dir / name)
        _, st_b, ctl_b = _session(uncoached_dir / name)
        spoken = log_a.topics.get(TOPIC_INSTRUCTION)
        if spoken is None:
            continue
        d_a, d_b = _progress(st_a, length_m), _progress(st_b, length_m)
        end = min(d_a[-1], d_b[-1])
        start = max(d_a[0], d_b[0])
        for t, category in zip(spoken["t"], spoken["category"]):
            d0 = float(d_a[min(np.searchsorted(st_a["t"], t), d_a.size - 1)])
            now = np.arange(d0 + NOW_STRETCH_M[0], d0 + NOW_STRETCH_M[1], GRID_M)
            if now[-1] > end or d0 - lap + min(NEXT_STRETCH_M[0], NEXT_BRAKE_STRETCH_M[0]) < start:
                continue  # no stretch after it, or no lap before it
            r, category = rows[str(category)], str(category)
            counts[category] += 1
            r["offset_now"].append(_moved(d_a, st_a["n"], d_b, st_b["n"], now, lap))
            r["speed_now"].append(_moved(d_a, st_a["vx"], d_b, st_b["vx"], now, lap))
            brake = np.arange(d0 + BRAKE_STRETCH_M[0], min(d0 + BRAKE_STRETCH_M[1], end), 1.0)
            r["brake_now"].append(_earlier(d_a, ctl_a["brake"], d_b, ctl_b["brake"], brake, lap))
            # the next lap against the lap before the instruction: two laps back
            nxt = np.arange(d0 + lap + NEXT_STRETCH_M[0], d0 + lap + NEXT_STRETCH_M[1], GRID_M)
            if nxt[-1] <= end:
                r["offset_next"].append(_moved(d_a, st_a["n"], d_b, st_b["n"], nxt, 2 * lap))
            brake = np.arange(d0 + lap + NEXT_BRAKE_STRETCH_M[0],
                              d0 + lap + NEXT_BRAKE_STRETCH_M[1], 1.0)
            if brake[-1] <= end:
                r["brake_next"].append(_earlier(d_a, ctl_a["brake"], d_b, ctl_b["brake"],
                                                brake, 2 * lap))
    effects = [CategoryEffect(c, counts[c], *(Move.of(rows[c][k]) for k in keys))
               for c in CATEGORIES]
    # the lateral words pooled, each move signed by the way its word asked (left up)
    pooled = {k: rows["stay_left"][k] + [-x for x in rows["stay_right"][k]] for k in keys}
    effects.append(CategoryEffect(THEIR_WAY, counts["stay_left"] + counts["stay_right"],
                                  *(Move.of(pooled[k]) for k in keys)))
    return effects


def effect_lines(effects: list[CategoryEffect], uncoached_dir: str | Path) -> list[str]:
    """The Markdown section of ``population.md`` for the comparison."""
    def cell(m: Move) -> str:
        if not m.count:
            return "(none) | "
        return f"{m.median:+.2f} | {m.share_up:.0%}"

    def brake(m: Move) -> str:
        if not m.count:
            return "(no braking point in both) | "
        return f"{m.median:+.1f} (of {m.count}) | {m.share_up:.0%}"

    lines = ["## Against the uncoached run", "",
             f"The same students and seed uncoached: `{uncoached_dir}`. After each instruction "
             "(laps 1 on): how the coached session's driving moved from its own the lap before "
             "the instruction, less how the uncoached session's moved over the same laps; "
             f"at once over the stretch {NOW_STRETCH_M[0]:.0f} to {NOW_STRETCH_M[1]:.0f} m on "
             f"(the braking point within {BRAKE_STRETCH_M[1]:.0f} m), and the next lap from "
             f"{-NEXT_STRETCH_M[0]:.0f} m before to {NEXT_STRETCH_M[1]:.0f} m after where it was "
             f"said (the braking point from {-NEXT_BRAKE_STRETCH_M[0]:.0f} m before to "
             f"{NEXT_BRAKE_STRETCH_M[1]:.0f} m after). Medians, and the share of instructions "
             f"after which the move went that way; in the row '{THEIR_WAY}' the lateral words "
             "pooled, stay_right's moves with their sign turned (up: the way the word asked).",
             "",
             "| instruction | compared | offset move at once, m (left +) | moved left | "
             "offset move next lap, m | moved left | speed change at once, m/s | faster | "
             "braking point earlier at once, m | earlier | braking point earlier next lap, m | "
             "earlier |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for e in effects:
        if not e.count:
            lines.append(f"| {e.category} | 0 |" + " |" * 10)
            continue
        lines.append(f"| {e.category} | {e.count} | {cell(e.offset_now)} | "
                     f"{cell(e.offset_next)} | {cell(e.speed_now)} | {brake(e.brake_now)} | "
                     f"{brake(e.brake_next)} |")
    lines.append("")
    return lines
