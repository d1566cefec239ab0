"""What the coach's teacher head learns: the spoken label (the paper's), the applicable label, or the teacher's scores as soft targets; and the record of each that data sets and checkpoints keep.

- ``spoken``: the categories the teacher said within ``FUTURE_S`` (4 s) after a window's anchor,
  the paper's label. When the oracle happened to decide and how high its bar happened to be
  decide it as much as the student's driving does (``coach.ceiling`` measures how much).
- ``applicable``: the categories whose score (``/coach/scores``, the teacher's judgement at each
  of its decisions, spoken or not) reached ``APPLICABLE_SCORE`` within ``applicable_s`` after the
  anchor (a data set's field): what the teacher judged wrong, whether or not it spoke.
- soft targets: for the applicable label, each category's highest score in that horizon over
  ``APPLICABLE_SCORE``, at most 1, in place of its 0 or 1.

A window's spoken label exists where its session had a teacher (``labelled``), its applicable
label where the session's log holds the teacher's scores (``scored``).
"""

from __future__ import annotations

import numpy as np

from coach.features import FUTURE_S

TARGETS = ("spoken", "applicable")
# a score of about 1 is a clear error (``coach.oracle``); the oracle's bar, which starts at 1,
# falls while it is silent and mostly sits between half of that and all of it, so half a clear
# error is one it speaks about as often as not
APPLICABLE_SCORE = 0.5
# the applicable label's horizon by default: a coach deciding now names what is wrong in the
# next second (its words come at least 1.5 s apart, ``coach.speaking``)
APPLICABLE_S = 1.0


def target_records(applicable_s: float) -> dict:
    """The record of both targets of a data set whose applicable label looks ``applicable_s``
    ahead (its manifest's ``targets``)."""
    return {"spoken": {"horizon_s": FUTURE_S},
            "applicable": {"horizon_s": float(applicable_s), "score": APPLICABLE_SCORE}}


def record_difference(held: dict | None, expected: dict) -> str | None:
    """Where a target record (``{"name": ..., "horizon_s": ..., ...}`` or a data set's
    ``targets`` table) differs from ``expected``: ``"KEY is X, expected Y"`` for the first field
    that does, else None."""
    for key, value in expected.items():
        got = held.get(key) if isinstance(held, dict) else None
        if isinstance(value, dict):
            inner = record_difference(got, value)
            if inner:
                return f"{key}.{inner}"
        elif got != value:
            return f"{key} is {got!r}, expected {value!r}"
    return None


def target_arrays(data, target: str, soft: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The labels [windows, categories] of ``target`` and which windows have them [windows]
    (``soft``: the applicable label's scores over ``APPLICABLE_SCORE``, at most 1)."""
    if target == "spoken":
        if soft:
            raise ValueError("targets: soft targets exist for the applicable label only")
        return np.asarray(data.labels, dtype=float), np.asarray(data.labelled, dtype=bool)
    if target == "applicable":
        labels = np.minimum(np.asarray(data.scores, dtype=float) / APPLICABLE_SCORE, 1.0) \
            if soft else np.asarray(data.applicable, dtype=float)
        return labels, np.asarray(data.scored, dtype=bool)
    raise ValueError(f"targets: unknown target {target!r}; known: {', '.join(TARGETS)}")


def horizon_scores(t0_s: np.ndarray, times, scores, horizon_s: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """For windows anchored at ``t0_s``: each category's highest score at the decisions
    ``times`` [D] (their ``scores`` [D, categories]) in (t0, t0 + horizon] (0 where none falls
    there), and the applicable labels (that score at least ``APPLICABLE_SCORE``)."""
    t0 = np.asarray(t0_s, dtype=float)
    times = np.asarray(times, dtype=float)
    scores = np.nan_to_num(np.asarray(scores, dtype=float).reshape(times.size, -1))
    peak = np.zeros((t0.size, scores.shape[1]))
    lo = np.searchsorted(times, t0, side="right")
    hi = np.searchsorted(times, t0 + horizon_s + 1e-9, side="right")
    for i in np.flatnonzero(hi > lo):
        peak[i] = scores[lo[i]:hi[i]].max(axis=0)
    return peak, (peak >= APPLICABLE_SCORE).astype(float)
