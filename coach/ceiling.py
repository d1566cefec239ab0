"""The ceilings the labels allow: a replica of the oracle, its decisions shifted in phase and its speaking bar started elsewhere, replayed on a session's logged states and scored against the oracle that spoke in it.

The spoken label of a window (the categories the oracle said within the next 4 s) depends on
when the oracle happened to decide and how high its bar happened to be, not only on how the
student drove. A second oracle that judges the same states by the same rules, deciding
``REPLICA_PHASE_S`` later in each tenth of a second and starting its bar at
``REPLICA_START_BAR``, says what the first could as well have said; its labels scored against the
first's with the teacher metrics (``coach.metrics.score``) are what any model that sees the
states can reach on that label. With no shift at all the replica says the very words the
oracle said (the replay is faithful). Its scores at its decisions give the applicable label
(``coach.targets``) the same way: that label's ceiling, which its phase alone moves.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coach.instructions import CATEGORIES, INDEX

REPLICA_PHASE_S = 0.05  # half its decision period: its decisions fall between the oracle's
REPLICA_START_BAR = 0.7  # the oracle starts at 1


def most_urgent(scores) -> np.ndarray:
    """The most urgent category's index at each decision of ``scores`` [decisions,
    categories], -1 where the teacher saw no error."""
    scores = np.asarray(scores, dtype=float).reshape(-1, len(CATEGORIES))
    return np.where(scores.max(axis=1, initial=0.0) > 0.0, scores.argmax(axis=1), -1)


def words_right(word_t_s, word_k, decision_t_s, decision_k) -> int:
    """How many words (times, category indices) name the category the teacher judged the most
    urgent at its latest decision at or before each (``decision_t_s`` ascending)."""
    word_t, word_k = np.asarray(word_t_s, dtype=float), np.asarray(word_k, dtype=int)
    decision_k = np.asarray(decision_k, dtype=int)
    at = np.searchsorted(np.asarray(decision_t_s, dtype=float), word_t + 1e-9) - 1
    return int(((at >= 0) & (decision_k[np.maximum(at, 0)] == word_k)).sum()) \
        if decision_k.size else 0


@dataclass
class OracleReplay:
    """An oracle replayed on a session log's states.

    Attributes:
      word_t_s, word_k: its words: times and category indices.
      decision_t_s: the times of its decisions, spoken or not.
      decision_k: the most urgent category's index at each, -1 where it saw no error.
      scores: [decisions, categories] its weighted scores at each (``/coach/scores``).
    """

    word_t_s: np.ndarray
    word_k: np.ndarray
    decision_t_s: np.ndarray
    decision_k: np.ndarray
    scores: np.ndarray


def replay_oracle(log_path: str | Path, line, track_length_m: float, phase_s: float = 0.0,
                  start_bar: float = 1.0, gamma: float = 0.0) -> OracleReplay:
    """An oracle (its bar starting at ``start_bar``, habit weighed by ``gamma``) replayed on
    the states a session log holds, the samples the session's teacher saw, from the first
    ``phase_s`` after the log's start: its words and its judgement at every decision."""
    from coach.oracle import OracleSettings, judge_states
    from sim.logs.columns import read_numeric
    from sim.logs.schema import TOPIC_CONTROLS, TOPIC_STATE

    # a log ends at its car's first invalid sample (``sim.run``): every sample is one the
    # session's teacher saw
    cols = read_numeric(log_path, {TOPIC_STATE: ["t", "s", "n", "vx", "vy", "yaw_rate"],
                                   TOPIC_CONTROLS: ["throttle", "brake"]})
    st, ct = cols[TOPIC_STATE], cols[TOPIC_CONTROLS]
    keep = st["t"] >= st["t"][0] + phase_s - 1e-9
    t, s, n, vx, vy, r = (st[k][keep] for k in ("t", "s", "n", "vx", "vy", "yaw_rate"))
    oracle = judge_states(line, track_length_m, t, s, n, vx, vy, r, ct["throttle"][keep],
                          ct["brake"][keep], OracleSettings(gamma=gamma, start_bar=start_bar))
    judged = oracle.take_judgements()
    scores = np.array([j.scores for j in judged], dtype=float).reshape(len(judged),
                                                                       len(CATEGORIES))
    words = oracle.spoken
    return OracleReplay(np.array([w.t_s for w in words], dtype=float),
                        np.array([INDEX[w.category] for w in words], dtype=int),
                        np.array([j.t_s for j in judged], dtype=float),
                        most_urgent(scores).astype(int), scores)


def replica(log_path: str | Path, line, track_length_m: float, gamma: float = 0.0
            ) -> OracleReplay:
    """A replica oracle (``REPLICA_PHASE_S`` later, its bar starting at
    ``REPLICA_START_BAR``, habit weighed by ``gamma`` as the session's oracle) on the states a
    session log holds (``replay_oracle``)."""
    return replay_oracle(log_path, line, track_length_m, REPLICA_PHASE_S, REPLICA_START_BAR,
                         gamma)
