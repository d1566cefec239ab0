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


def replica_words(log_path: str | Path, line, track_length_m: float,
                  phase_s: float = REPLICA_PHASE_S, start_bar: float = REPLICA_START_BAR,
                  gamma: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The words (times, category indices) a replica oracle (``phase_s`` later, its bar
    starting at ``start_bar``, habit weighed by ``gamma`` as the session's oracle) says on the
    states a session log holds: the samples the oracle saw, from the first ``phase_s`` after
    the log's start."""
    from coach.oracle import OracleSettings, OracleTeacher
    from sim.logs.reader import read_log
    from sim.logs.schema import TOPIC_CONTROLS, TOPIC_STATE

    log = read_log(log_path, topics=[TOPIC_STATE, TOPIC_CONTROLS])
    st, ct = log.topics[TOPIC_STATE], log.topics[TOPIC_CONTROLS]
    valid = st["valid"].astype(bool) if "valid" in st else np.ones(len(st["t"]), bool)
    t = st["t"]
    keep = valid & (t >= t[0] + phase_s - 1e-9)
    replica = OracleTeacher(line, track_length_m, 1, OracleSettings(gamma=gamma,
                                                                   start_bar=start_bar))
    cols = [np.asarray(a, dtype=float)[keep] for a in
            (t, st["s"], st["n"], st["vx"], st["yaw_rate"], ct["throttle"], ct["brake"], st["vy"])]
    times, said = [], []
    for i in range(cols[0].size):
        for ins in replica.observe(cols[0][i], cols[1][i:i + 1], cols[2][i:i + 1],
                                   cols[3][i:i + 1], cols[4][i:i + 1], cols[5][i:i + 1],
                                   cols[6][i:i + 1], cols[7][i:i + 1]):
            times.append(ins.t_s)
            said.append(INDEX[ins.category])
    return np.array(times), np.array(said, dtype=int)
