"""The ceiling the spoken label allows: a replica of the oracle, its decisions shifted in phase and its speaking bar started elsewhere, replayed on a session's logged states and scored against the oracle that spoke in it.

The spoken label of a window (the categories the oracle said within the next 4 s) depends on
when the oracle happened to decide and how high its bar happened to be, not only on how the
student drove. A second oracle that judges the same states by the same rules, deciding
``REPLICA_PHASE_S`` later in each tenth of a second and starting its bar at
``REPLICA_START_BAR``, says what the first could as well have said; its labels scored against the
first's with the teacher metrics (``coach.metrics.score``) are what any model that sees the
states can reach on that label. With no shift at all the replica says the very words the
oracle said (the replay is faithful).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coach.instructions import INDEX

REPLICA_PHASE_S = 0.05  # half its decision period: its decisions fall between the oracle's
REPLICA_START_BAR = 0.7  # the oracle starts at 1


def replay_oracle(log_path: str | Path, line, track_length_m: float, phase_s: float = 0.0,
                  start_bar: float = 1.0, gamma: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """An oracle (its bar starting at ``start_bar``, habit weighed by ``gamma``) replayed on
    the states a session log holds, the samples the session's teacher saw, from the first
    ``phase_s`` after the log's start: its words (times, category indices) and its judgement at
    every decision, spoken or not (times, the most urgent category's index, -1 where it saw no
    error)."""
    from coach.oracle import OracleSettings, OracleTeacher
    from sim.logs.columns import read_numeric
    from sim.logs.schema import TOPIC_CONTROLS, TOPIC_STATE

    # a log ends at its car's first invalid sample (``sim.run``): every sample is one the
    # session's teacher saw
    cols = read_numeric(log_path, {TOPIC_STATE: ["t", "s", "n", "vx", "vy", "yaw_rate"],
                                   TOPIC_CONTROLS: ["throttle", "brake"]})
    st, ct = cols[TOPIC_STATE], cols[TOPIC_CONTROLS]
    keep = st["t"] >= st["t"][0] + phase_s - 1e-9
    t, s, n, vx, vy, r = (st[k][keep] for k in ("t", "s", "n", "vx", "vy", "yaw_rate"))
    throttle, brake = ct["throttle"][keep], ct["brake"][keep]
    oracle = OracleTeacher(line, track_length_m, 1, OracleSettings(gamma=gamma,
                                                                   start_bar=start_bar))
    said_t, said_k, judged_t, judged_k = [], [], [], []
    for i in range(t.size):
        for ins in oracle.observe(t[i], s[i:i + 1], n[i:i + 1], vx[i:i + 1], r[i:i + 1],
                                  throttle[i:i + 1], brake[i:i + 1], vy[i:i + 1]):
            said_t.append(ins.t_s)
            said_k.append(INDEX[ins.category])
        if oracle.judged is not None and (not judged_t or oracle.judged[0] != judged_t[-1]):
            judged_t.append(oracle.judged[0])
            judged_k.append(int(oracle.judged[1][0]) if oracle.judged[2][0] > 0.0 else -1)
    return (np.array(said_t), np.array(said_k, dtype=int), np.array(judged_t),
            np.array(judged_k, dtype=int))


def replica_words(log_path: str | Path, line, track_length_m: float,
                  phase_s: float = REPLICA_PHASE_S, start_bar: float = REPLICA_START_BAR,
                  gamma: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The words (times, category indices) a replica oracle (``phase_s`` later, its bar
    starting at ``start_bar``, habit weighed by ``gamma`` as the session's oracle) says on the
    states a session log holds (``replay_oracle``)."""
    times, cats, _, _ = replay_oracle(log_path, line, track_length_m, phase_s, start_bar, gamma)
    return times, cats
