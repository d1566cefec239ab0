"""Logged sessions replayed through a trained coach at the rate it decides: the words it would have spoken beside the oracle's that the log holds, and the per-category offsets that make its mix of words the oracle's.

A data set keeps each session's log (``study.experiment.dataset``). Replayed, every 10 Hz tick of
a session is one window (``coach.windows.cut_windows`` at a stride of 0.1 s, the layout the coach
decides on in the loop); the odds of the coach's calibrated probabilities at each tick, weighed
by ``exp(offset)`` per category, go through the oracle's speaking rule (``coach.speaking``) with
the passenger-seat rule of the loop (``coach.instructions.Seat``: no word to a car that slides or
is at its limit). The rule sets how often it speaks; the offsets, which of its categories it
speaks. Where the logs hold the oracle's judgements (``/coach/scores``), the comparison also
says how many of the coach's words name the category the oracle judged the most urgent at that
moment, its accuracy as ``study.analysis.teacher_accuracy`` measures it in the loop. Ranked by
probability alone the coach says the category it is surest of, which for a
category said every few seconds (accelerate) is nearly always that one, where the oracle says
the most urgent. ``fit_offsets`` moves each offset by the log of the oracle's share of words over
the coach's until the two mixes agree, on the validation drivers' sessions (never the test
drivers'). ``fit_rule`` also picks the bar's step: a coach's odds spread over orders of magnitude
where the oracle's judged errors stay about 1, so at the oracle's step its bar lags its scores
and its words bunch at the minimum gap (on the shipped coach's validation sessions, a median
interval of 2.0 s against the oracle's 2.8 at the same rate); the step whose median interval is
nearest the oracle's is kept.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from coach.ceiling import most_urgent, words_right
from coach.instructions import CATEGORIES, INDEX, Seat
from coach.model import odds
from coach.speaking import SpeakingBar, SpeakingSettings

REPLAY_STRIDE_S = 0.1  # the coach decides at 10 Hz in the loop (``coach.online``)
OFFSET_LIMIT = 4.0  # no offset is below minus this (a category the oracle never says stays rare)
FIT_ROUNDS = 80
FIT_STEP = 0.2
FIT_TOLERANCE = 0.005  # the largest gap between the two mixes (shares) that ends the fit
BAR_STEPS = (0.3, 0.45, 0.6, 0.8, 1.0, 1.2, 1.5, 1.8, 2.2, 2.7)  # tried in order by ``fit_rule``


@dataclass
class Replay:
    """One session replayed: the coach's calibrated probabilities at each tick and what the
    oracle said in it.

    Attributes:
      driver: the session's driver.
      t_s: [T] the ticks.
      probabilities: [T, 5] the coach's calibrated probabilities (``CATEGORIES``).
      quiet: [T] ticks at which the car slides or is at its limit (no word may go to it).
      oracle_t_s: [W] when the oracle spoke, within the ticks' span.
      oracle_category: [W] what it said (indices of ``CATEGORIES``).
      judged_t_s: [D] the oracle's decisions the log holds (``/coach/scores``; none in a log
        written before it was logged).
      judged_category: [D] the category it judged the most urgent at each (-1: no error).
    """

    driver: str
    t_s: np.ndarray
    probabilities: np.ndarray
    quiet: np.ndarray
    oracle_t_s: np.ndarray
    oracle_category: np.ndarray
    judged_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    judged_category: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))


def replay_session(ckpt, log_path: str | Path, track, line, driver: str | None = None) -> Replay:
    """A session log replayed through checkpoint ``ckpt`` at 10 Hz."""
    from coach.model import predict
    from coach.windows import cut_windows
    from sim.logs.reader import read_log
    from sim.logs.schema import TOPIC_INSTRUCTION, TOPIC_SCORES

    log = read_log(log_path)
    w = cut_windows(log, track, line, stride_s=REPLAY_STRIDE_S, driver=driver)
    probs, _, _ = predict(ckpt.net, ckpt.norm, w.history, w.map, w.map_mask, ckpt.class_weights)
    # what the passenger seat feels at each tick, from the window's last sample (its own car)
    from coach.features import HISTORY_FEATURES

    col = {name: HISTORY_FEATURES.index(name) for name in ("vx_mps", "vy_mps", "yaw_rate_radps")}
    last = w.history[:, -1]
    seat = Seat()
    quiet = np.array([bool(seat.hands_full(t, last[i:i + 1, col["vx_mps"]],
                                           last[i:i + 1, col["vy_mps"]],
                                           last[i:i + 1, col["yaw_rate_radps"]])[0])
                      for i, t in enumerate(w.t0_s)], dtype=bool)
    said = log.topics.get(TOPIC_INSTRUCTION, {})
    t_said = np.asarray(said.get("t", np.zeros(0)), dtype=float)
    cats = np.array([INDEX[str(c)] for c in said.get("category", [])], dtype=int)
    inside = (t_said >= w.t0_s[0] - 1e-9) & (t_said <= w.t0_s[-1] + 1e-9) if w.count else \
        np.zeros(t_said.size, bool)
    judged = log.topics.get(TOPIC_SCORES)
    judged_t, judged_k = np.zeros(0), np.zeros(0, dtype=int)
    if judged is not None:
        judged_t = np.asarray(judged["t"], dtype=float)
        judged_k = most_urgent(np.nan_to_num(np.asarray(judged["scores"], dtype=float)))
    return Replay(str(driver or log.metadata.get("driver", "unknown")), np.asarray(w.t0_s),
                  probs, quiet, t_said[inside], cats[inside], judged_t, judged_k)


def speak(replays: list[Replay], offsets: np.ndarray, settings: SpeakingSettings
          ) -> list[tuple[np.ndarray, np.ndarray]]:
    """The words (times, category indices) the coach speaks over each replayed session with
    per-category ``offsets`` (``coach.online.Coach.choose``'s rule). The sessions run side by
    side as the cars of one batch, tick by tick from each one's first window (their clocks
    differ by a constant, which the rule never sees: it only compares times of one car)."""
    n = len(replays)
    length = max((r.t_s.size for r in replays), default=0)
    weigh = np.exp(np.asarray(offsets, dtype=float))[None, :]
    top = np.zeros((length, n))
    best = np.zeros((length, n), dtype=int)
    quiet = np.ones((length, n), dtype=bool)  # a session that has ended hears nothing
    for j, r in enumerate(replays):
        scores = odds(r.probabilities) * weigh
        best[:r.t_s.size, j] = np.argmax(scores, axis=1)
        top[:r.t_s.size, j] = scores[np.arange(r.t_s.size), best[:r.t_s.size, j]]
        quiet[:r.t_s.size, j] = r.quiet
    bar = SpeakingBar(n, settings)
    times: list[list[float]] = [[] for _ in range(n)]
    said: list[list[int]] = [[] for _ in range(n)]
    for k in range(length):
        # the batch's clock: ticks from each session's first
        for j in bar.speak(k * REPLAY_STRIDE_S, 0.0 if k == 0 else REPLAY_STRIDE_S, top[k],
                           quiet[k]):
            times[j].append(float(replays[j].t_s[k]))
            said[j].append(int(best[k, j]))
    return [(np.array(a), np.array(b, dtype=int)) for a, b in zip(times, said)]


@dataclass
class Comparison:
    """The coach's words against the oracle's over replayed sessions."""

    words: int
    oracle_words: int
    mix: list[float]  # the coach's share of words per category (``CATEGORIES``)
    oracle_mix: list[float]
    median_interval_s: float
    oracle_median_interval_s: float
    sessions: int
    # the share of its words that name the oracle's judgement at that moment (the latest
    # logged decision at or before the word; ``study.analysis.teacher_accuracy`` in the loop),
    # NaN where the logs hold no judgements
    right: float = float("nan")

    def to_dict(self) -> dict:
        return {"sessions": self.sessions, "words": self.words, "oracle_words": self.oracle_words,
                "mix": dict(zip(CATEGORIES, self.mix)),
                "oracle_mix": dict(zip(CATEGORIES, self.oracle_mix)),
                "median_interval_s": self.median_interval_s,
                "oracle_median_interval_s": self.oracle_median_interval_s,
                "right": self.right if np.isfinite(self.right) else None}


def _right(replays: list[Replay], spoken: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """The share of the words ``spoken`` over ``replays`` whose category is the oracle's logged
    judgement at that moment (NaN where no replay holds judgements)."""
    words = right = 0
    for r, (t, k) in zip(replays, spoken):
        if r.judged_t_s.size == 0:
            continue
        right += words_right(t, k, r.judged_t_s, r.judged_category)
        words += int(t.size)
    return right / words if words else float("nan")


def _shares(categories: list[np.ndarray]) -> np.ndarray:
    counts = np.bincount(np.concatenate(categories).astype(int) if categories else
                         np.zeros(0, int), minlength=len(CATEGORIES)).astype(float)
    return counts / max(counts.sum(), 1.0)


def _median_gap(times: list[np.ndarray]) -> float:
    gaps = np.concatenate([np.diff(t) for t in times if t.size > 1] or [np.zeros(0)])
    return float(np.median(gaps)) if gaps.size else float("nan")


def compare(replays: list[Replay], offsets: np.ndarray, settings: SpeakingSettings
            ) -> Comparison:
    """The coach's mix of words and median interval beside the oracle's, over ``replays``."""
    spoken = speak(replays, offsets, settings)
    return Comparison(int(sum(c.size for _, c in spoken)),
                      int(sum(r.oracle_category.size for r in replays)),
                      _shares([c for _, c in spoken]).tolist(),
                      _shares([r.oracle_category for r in replays]).tolist(),
                      _median_gap([t for t, _ in spoken]),
                      _median_gap([r.oracle_t_s for r in replays]), len(replays),
                      _right(replays, spoken))


def fit_offsets(replays: list[Replay], settings: SpeakingSettings) -> tuple[np.ndarray, Comparison]:
    """Per-category offsets [5] that make the coach's mix of words over ``replays`` the oracle's,
    and the comparison they give. Each round moves every offset by ``FIT_STEP`` of the log
    of the oracle's share over the coach's (the whole log overshoots: the rule speaks one
    category at a time, so a raised one takes words from all the others), the largest at 0
    and none below ``-OFFSET_LIMIT``; the offsets of the round whose largest gap between the
    mixes is least are kept."""
    if not replays:
        raise ValueError("rule fit: no replayed sessions")
    target = _shares([r.oracle_category for r in replays])
    offsets = np.zeros(len(CATEGORIES))
    floor = 1.0 / max(sum(r.oracle_category.size for r in replays), 1)
    best, best_gap = offsets.copy(), np.inf
    for _ in range(FIT_ROUNDS):
        mix = np.asarray(compare(replays, offsets, settings).mix)
        gap = float(np.max(np.abs(mix - target)))
        if gap < best_gap:
            best, best_gap = offsets.copy(), gap
        if gap <= FIT_TOLERANCE:
            break
        offsets = offsets + FIT_STEP * np.log((target + floor) / (mix + floor))
        # only their differences rank the categories (the bar follows the scale of the scores)
        offsets = np.clip(offsets - offsets.max(), -OFFSET_LIMIT, 0.0)
    return best, compare(replays, best, settings)


def fit_rule(replays: list[Replay], base: SpeakingSettings
             ) -> tuple[SpeakingSettings, np.ndarray, Comparison]:
    """The rule ``base`` with the bar step of ``BAR_STEPS`` whose median interval over
    ``replays`` is nearest the oracle's (the median interval grows with the step: the steps are
    tried in order until it reaches the oracle's), with the offsets fitted at that step, and the
    comparison they give."""
    best = None
    for step in BAR_STEPS:
        rule = replace(base, bar_step=step)
        offsets, got = fit_offsets(replays, rule)
        gap = abs(got.median_interval_s - got.oracle_median_interval_s)
        if best is None or gap < best[0]:
            best = (gap, rule, offsets, got)
        if got.median_interval_s >= got.oracle_median_interval_s:
            break
    return best[1], best[2], best[3]
