"""How right a teacher's words were: each word held against the oracle's judgement at the same moment, replayed on the session's logged states; and where a condition's training effect lies on the dose-response of the oracle's accuracy controls.

An oracle replayed on a log (every sample the session's teacher saw, in order) judges the car at
each of its 10 Hz decisions, speaking or not (``coach.ceiling.replay_oracle``). A word is
right where the latest judgement at or before it names the same category with a positive score
(the oracle sees that error then). The oracle's own words are all right by construction (the
replay is faithful, ``coach.ceiling``); the oracle at accuracy a keeps its category with
probability a, so about a of its words are; a trained coach's share is what it learnt to say.
The controls' training effects against their measured accuracy give a line, bootstrapped over
subjects; its band at the coach's measured accuracy is where the coach's effect must lie if its
effect is its information.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coach.instructions import INDEX


def word_accuracy(log_path: str | Path, line, track_length_m: float, gamma: float = 0.0
                  ) -> tuple[int, int]:
    """(words, right) of a session log: its words on ``/coach/instruction``, and how many the
    oracle (habit weighed by ``gamma``), replayed on its states, judged the same at that
    moment."""
    from coach.ceiling import replay_oracle, words_right
    from sim.logs.reader import read_log
    from sim.logs.schema import TOPIC_INSTRUCTION

    said = read_log(log_path, topics=[TOPIC_INSTRUCTION]).topics.get(TOPIC_INSTRUCTION, {})
    word_t = np.asarray(said.get("t", np.zeros(0)), dtype=float)
    if word_t.size == 0:
        return 0, 0
    word_k = np.array([INDEX[str(c)] for c in said["category"]], dtype=int)
    replay = replay_oracle(log_path, line, track_length_m, gamma=gamma)
    return int(word_t.size), words_right(word_t, word_k, replay.decision_t_s, replay.decision_k)


def _one(job) -> tuple[int, int]:
    return word_accuracy(*job)


def words_right(paths: list[Path], line, track_length_m: float, gamma: float = 0.0,
                workers: int | None = None) -> list[tuple[int, int]]:
    """``word_accuracy`` of each log, over ``workers`` processes (the cores by default)."""
    import os
    from concurrent.futures import ProcessPoolExecutor

    jobs = [(p, line, track_length_m, gamma) for p in paths]
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    if workers == 1:
        return [_one(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(_one, jobs))


@dataclass
class DoseResponse:
    """The controls' training effects against their measured accuracy, and what the line
    predicts at another accuracy.

    Attributes:
      accuracy: the accuracy the line is read at.
      predicted: the line's training effect there (mean over subjects).
      ci_low, ci_high: its 95% band, bootstrapped over subjects.
      slope: the line's change of training effect per unit of accuracy.
      n: subjects.
    """

    accuracy: float
    predicted: float
    ci_low: float
    ci_high: float
    slope: float
    n: int


def dose_response(effects: np.ndarray, accuracies: np.ndarray, at: float, seed: int = 0,
                  draws: int = 4000) -> DoseResponse:
    """The least-squares line of the controls' mean training effects (``effects`` [subjects,
    conditions], paired differences) on their ``accuracies`` [conditions], read at ``at``,
    with a percentile bootstrap band over subjects."""
    effects = np.asarray(effects, dtype=float)
    x = np.asarray(accuracies, dtype=float)
    ok = np.all(np.isfinite(effects), axis=1)
    effects = effects[ok]
    if effects.shape[0] < 2 or np.unique(x).size < 2:
        return DoseResponse(float(at), float("nan"), float("nan"), float("nan"), float("nan"),
                            int(effects.shape[0]))

    def line(means: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # means [draws, conditions]
        xc = x - x.mean()
        slope = (means - means.mean(axis=1, keepdims=True)) @ xc / (xc @ xc)
        return slope, means.mean(axis=1) + slope * (at - x.mean())

    slope, value = line(effects.mean(axis=0)[None])
    rng = np.random.default_rng([seed, 29])
    pick = rng.integers(0, effects.shape[0], size=(draws, effects.shape[0]))
    _, boot = line(effects[pick].mean(axis=1))
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return DoseResponse(float(at), float(value[0]), float(lo), float(hi), float(slope[0]),
                        int(effects.shape[0]))
