"""A finished log rewritten in another encoding: its metadata, attachments and every message carried over, nothing left under the new name on failure.

A topic that keeps its encoding (JSON, or protobuf under the schema the new log embeds) is
copied byte for byte; any other is written from the columns ``read_log`` gives, so it reads
back the same, field by field (a JSON null is NaN either way; a first-draft protobuf log is
rewritten under the current schema). Each topic's messages keep their log times and their
order, and all go in log-time order across topics.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap.reader import SeekingReader

from sim.logs import proto
from sim.logs.reader import read_log
from sim.logs.schema import LOG_TIME_COLUMN, TOPICS, LogFileError
from sim.logs.writer import ENCODINGS, LogWriter


def convert_log(source: str | Path, dest: str | Path, encoding: str = "protobuf") -> dict:
    """Writes ``source`` as ``dest`` in ``encoding`` (``sim.logs.writer.ENCODINGS``); returns
    topic -> (messages, encoding written).

    Raises:
      LogFileError: ``source`` cannot be read, is not a finished log, lacks the metadata a
        log needs, or a message cannot be written in the new encoding (named by topic); ``dest``
        exists or is ``source``.
      ValueError: ``encoding`` is not one of ``ENCODINGS``.
    """
    if encoding not in ENCODINGS:
        raise ValueError(f"log encoding {encoding!r} is not one of {', '.join(ENCODINGS)}")
    source, dest = Path(source), Path(dest)
    if dest.exists() or dest.resolve() == source.resolve():
        raise LogFileError(dest, "exists: a conversion writes a new file, never over one")
    log = read_log(source)
    if log.truncated:
        raise LogFileError(source, "is not a finished log (a killed run's or a cut copy): it "
                                   "would convert only up to its last complete chunk")
    attachments = {name: (log.attachment_media_types[name], data)
                   for name, data in log.attachments.items()}
    written: dict[str, tuple[int, str]] = {}
    with open(source, "rb") as file:  # finished, so its summary reads
        summary = SeekingReader(file).get_summary()
    embedded = {c.topic: summary.schemas[c.schema_id].data for c in summary.channels.values()
                if c.schema_id in summary.schemas}
    try:
        writer = LogWriter(dest, log.metadata, attachments, encoding=encoding)
    except (TypeError, ValueError) as error:  # its metadata: nothing is written yet
        raise LogFileError(source, str(error)) from None
    try:
        with writer as out:
            # every topic's messages encoded first, then written in log-time order across
            # topics (ties in the source's topic order): each chunk of the converted log spans
            # a stretch of time, as a recorded log's chunks do, so a player seeks without
            # reading them all
            times, messages, rank = [], [], []
            for k, (topic, columns) in enumerate(log.topics.items()):
                target = "protobuf" if out.is_protobuf(topic) else "json"
                # a protobuf topic's bytes are kept only under the very schema the new log
                # embeds: a first-draft log's varint integers would not parse under it
                same = target == log.encodings[topic] and (
                    target == "json" or embedded.get(topic) == proto.schema_data(TOPICS[topic]))
                if not same:
                    fields = {name: v for name, v in columns.items() if name != LOG_TIME_COLUMN}
                    try:
                        encoded = out.encode_many(topic, fields, len(columns[LOG_TIME_COLUMN]))
                    except (TypeError, ValueError) as error:
                        raise LogFileError(source, f"topic {topic}: {error}") from None
                else:
                    encoded = list(log.raw[topic])
                times.append(columns[LOG_TIME_COLUMN])
                messages += [(topic, data) for data in encoded]
                rank.append(np.full(len(encoded), k))
                written[topic] = (len(encoded), target)
            if messages:
                all_times, all_ranks = np.concatenate(times), np.concatenate(rank)
                order = np.lexsort((np.arange(len(all_times)), all_ranks, all_times))
                for index, t in zip(order.tolist(), all_times[order].tolist()):
                    topic, data = messages[index]
                    out.write_encoded(topic, t, data)
    except BaseException:
        dest.with_name(dest.name + ".partial").unlink(missing_ok=True)
        raise
    return written
