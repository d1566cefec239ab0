"""Fast reads of chosen numeric fields of a finished log's topics, for the viewer's open time.

A replay or a study's outcomes need a dozen numbers per message of a session's 67,000 states
and as many controls. This module finds the wanted topics' messages through the log's index
(``sim.logs.index``: only the chunks that hold them are decompressed) and decodes them by
``read_log``'s own path (``reader.decode_topic``) with only the wanted fields: a JSON topic in
one msgspec call into structs of those fields, a protobuf topic as arrays straight from its
messages' bytes.

A log without a usable summary (a killed run's ``.partial``, a cut copy) falls back to
``read_log``, which reads it up to its last complete chunk.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import zstandard

from sim.logs.index import indexed_topics
from sim.logs.reader import (decode_topic, finished_schema_version, open_log, read_log,
                             wanted_fields)
from sim.logs.schema import LOG_TIME_COLUMN, LogFileError


def read_numeric(path: str | Path, wanted: Mapping[str, Sequence[str]]
                 ) -> dict[str, dict[str, np.ndarray]]:
    """topic -> field -> float64 array (JSON null as NaN) plus ``log_time_ns``, for each wanted
    topic that has messages, in log-time order (ties in write order), as ``read_log`` gives.

    Raises:
      LogFileError: the file is missing, not MCAP, corrupt, of a schema version this reader
        does not know, or a wanted field is absent.
    """
    path = Path(path)
    with open_log(path) as file:
        data = file.read()
    try:
        found = indexed_topics(data, wanted)
    except (ValueError, struct.error, zstandard.ZstdError) as error:
        raise LogFileError(path, f"corrupt MCAP log: {error}") from None
    if found is None:
        return _via_read_log(path, wanted)
    finished_schema_version(path, data)
    out = {}
    for topic, item in found.items():
        columns = decode_topic(path, topic, item.channel.message_encoding, item.schema,
                               item.messages, fields=list(wanted[topic]))
        columns[LOG_TIME_COLUMN] = item.log_time_ns
        out[topic] = columns
    return out


def _via_read_log(path: Path, wanted: Mapping[str, Sequence[str]]
                  ) -> dict[str, dict[str, np.ndarray]]:
    log = read_log(path, topics=list(wanted))
    out = {}
    for topic, fields in wanted.items():
        columns = log.topics.get(topic)
        if columns is not None:
            out[topic] = wanted_fields(path, topic, columns, fields)
            out[topic][LOG_TIME_COLUMN] = columns[LOG_TIME_COLUMN]
    return out
