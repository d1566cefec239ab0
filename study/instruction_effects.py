"""What each instruction changed: a coached population run against the uncoached run of the same students and seed.

The same student with the same seed drives the same until it first hears something; from then on
the two sessions differ by what it was told and by what that led to. What one instruction changed
is measured as a difference in differences: over the stretch of road after it, how the coached
session's driving moved from its own driving of the same stretch the lap before, less how the
uncoached session's moved over the same two laps (its practice alone). The differences the two
sessions have built up by then, instruction upon instruction, cancel out:

- the lateral offset over ``OFFSET_STRETCH_M`` (after the student's latency): after ``stay_left``
  it should move left, after ``stay_right`` right;
- the braking point within ``BRAKE_STRETCH_M``: after ``brake`` it should come earlier;
- speed and throttle over the stretch, for the other categories.

Instructions on a session's first lap (no lap before) are not counted.

It reads both runs' MCAP logs (``study.population``'s folders) and nothing else.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coach.instructions import CATEGORIES
from sim.recording import TOPIC_CONTROLS, TOPIC_INSTRUCTION, TOPIC_STATE, read_log

OFFSET_STRETCH_M = (20.0, 150.0)  # from the instruction's station: its latency, then its reach
BRAKE_STRETCH_M = 200.0  # the braking point looked for this far after an instruction
BRAKE_ON = 0.1  # pedal share that counts as braking
GRID_M = 2.0


class EffectsError(ValueError):
    """Two runs that are not the same population coached and not; ``str()`` names the file."""


@dataclass(frozen=True)
class CategoryEffect:
    """The coached session against the uncoached one after one category's instructions.

    Attributes:
      category: the instruction.
      count: instructions compared (both sessions drove the stretch after it, this lap and
        the lap before).
      offset_change_m: mean move of the lateral offset over the stretch, coached less
        uncoached (positive: left).
      share_left: share of instructions after which it moved left on average.
      speed_change_mps: mean change of speed over the stretch.
      throttle_change: mean change of the throttle pedal over the stretch.
      brake_earlier_m: mean distance the braking point moved earlier, coached less uncoached
        (positive: earlier), over
        ``brake_count`` instructions after which both sessions braked.
      brake_count: instructions with a braking point in both sessions.
      share_earlier: share of those after which it braked earlier.
    """

    category: str
    count: int
    offset_change_m: float
    share_left: float
    speed_change_mps: float
    throttle_change: float
    brake_earlier_m: float
    brake_count: int
    share_earlier: float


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
    ``study.population.PopulationConfig`` as a dict) without a coach; an ``EffectsError``
    naming the file otherwise."""
    path = Path(uncoached_dir) / "population.json"
    try:
        held = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise EffectsError(f"{path}: unreadable ({exc.__class__.__name__})") from None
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


def compare(coached: dict, coached_dir: str | Path, uncoached_dir: str | Path,
            length_m: float) -> list[CategoryEffect]:
    """Per category, what the coached run's instructions (its configuration ``coached``, its
    folder ``coached_dir``) changed against the uncoached run in ``uncoached_dir``."""
    coached_dir, uncoached_dir = Path(coached_dir), Path(uncoached_dir)
    check_against(coached, uncoached_dir)
    rows: dict[str, list[tuple]] = {c: [] for c in CATEGORIES}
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
            lo, hi = d0 + OFFSET_STRETCH_M[0], d0 + OFFSET_STRETCH_M[1]
            if hi > end or d0 - length_m < start:
                continue  # no stretch after it, or no lap before it
            grid = np.arange(lo, hi, GRID_M)
            diff = {}
            for key, sa, sb in (("n", st_a, st_b), ("vx", st_a, st_b),
                                ("throttle", ctl_a, ctl_b)):
                # each session's change over its own lap before, the coached less the uncoached
                moved = [np.interp(grid, d, x[key]) - np.interp(grid - length_m, d, x[key])
                         for d, x in ((d_a, sa), (d_b, sb))]
                diff[key] = float(np.mean(moved[0] - moved[1]))
            earlier = []
            brake_grid = np.arange(d0, min(d0 + BRAKE_STRETCH_M, end), 1.0)
            for d, ctl in ((d_a, ctl_a), (d_b, ctl_b)):
                onset = []
                for back in (0.0, length_m):
                    on = np.interp(brake_grid - back, d, ctl["brake"]) > BRAKE_ON
                    onset.append(float(brake_grid[np.argmax(on)]) if on.any() else np.nan)
                earlier.append(onset[1] - onset[0])  # positive: earlier than the lap before
            rows[str(category)].append((diff["n"], diff["vx"], diff["throttle"],
                                        earlier[0] - earlier[1]))
    out = []
    for category in CATEGORIES:
        r = np.array(rows[category], dtype=float).reshape(-1, 4)
        braked = r[np.isfinite(r[:, 3]), 3]
        mean = lambda x: float(np.mean(x)) if x.size else float("nan")  # noqa: E731
        out.append(CategoryEffect(category, int(r.shape[0]), mean(r[:, 0]), mean(r[:, 0] > 0),
                                  mean(r[:, 1]), mean(r[:, 2]), mean(braked), int(braked.size),
                                  mean(braked > 0)))
    return out


def effect_lines(effects: list[CategoryEffect], uncoached_dir: str | Path) -> list[str]:
    """The Markdown section of ``population.md`` for the comparison."""
    lines = ["## Against the uncoached run", "",
             f"The same students and seed uncoached: `{uncoached_dir}`. After each instruction "
             f"(laps 1 on), over the stretch {OFFSET_STRETCH_M[0]:.0f} to "
             f"{OFFSET_STRETCH_M[1]:.0f} m on (the braking point within "
             f"{BRAKE_STRETCH_M:.0f} m): how the coached session's driving moved from its own "
             "the lap before, less how the uncoached session's moved over the same laps.", "",
             "| instruction | compared | offset move, m (left +) | moved left | speed change, "
             "m/s | throttle change | braking point earlier, m | braked earlier |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for e in effects:
        if not e.count:
            lines.append(f"| {e.category} | 0 | | | | | | |")
            continue
        braking = (f"{e.brake_earlier_m:+.1f} (of {e.brake_count}) | {e.share_earlier:.0%}"
                   if e.brake_count else "(no braking point in both) |")
        lines.append(f"| {e.category} | {e.count} | {e.offset_change_m:+.2f} | "
                     f"{e.share_left:.0%} | {e.speed_change_mps:+.2f} | "
                     f"{e.throttle_change:+.3f} | {braking} |")
    lines.append("")
    return lines
