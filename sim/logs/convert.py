"""A finished log rewritten in another encoding: its metadata, attachments and every message carried over, nothing left under the new name on failure.

A topic that keeps its encoding is copied byte for byte (JSON); one that changes it is written
from the columns ``read_log`` gives, so it reads back the same, field by field (a JSON null is
NaN either way). Each topic's messages keep their log times and their order.
"""

from __future__ import annotations

from pathlib import Path

from sim.logs.reader import read_log
from sim.logs.schema import LOG_TIME_COLUMN, LogFileError
from sim.logs.writer import ENCODINGS, LogWriter

# the most messages handed to the writer at once: a topic's columns are cut so that a chunk's
# worth of rows is encoded at a time, not a whole session's
_BLOCK = 5_000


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
    try:
        writer = LogWriter(dest, log.metadata, attachments, encoding=encoding)
    except (TypeError, ValueError) as error:  # its metadata: nothing is written yet
        raise LogFileError(source, str(error)) from None
    try:
        with writer as out:
            for topic, columns in log.topics.items():
                times = columns[LOG_TIME_COLUMN]
                target = "protobuf" if out.is_protobuf(topic) else "json"
                if target != log.encodings[topic]:
                    fields = {k: v for k, v in columns.items() if k != LOG_TIME_COLUMN}
                    for start in range(0, len(times), _BLOCK):
                        block = slice(start, start + _BLOCK)
                        try:
                            out.write_many(topic, times[block],
                                           {k: v[block] for k, v in fields.items()})
                        except (TypeError, ValueError) as error:
                            raise LogFileError(source, f"topic {topic}: {error}") from None
                else:
                    for t, data in zip(times.tolist(), log.raw[topic]):
                        out.write_encoded(topic, t, data)
                written[topic] = (len(times), target)
    except BaseException:
        dest.with_name(dest.name + ".partial").unlink(missing_ok=True)
        raise
    return written
