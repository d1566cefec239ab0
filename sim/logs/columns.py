"""Fast reads of chosen numeric fields of a finished log's topics, for the viewer's open time.

``read_log`` walks every record through the mcap library and decodes every message into Python
objects: about 12 s for a 12-lap session log (67,000 states and as many controls). A replay needs
a dozen numbers per message, so this module takes the summary's chunk index and each chunk's
message index (written by ``mcap.writer.Writer``), slices the wanted channels' messages out of the
decompressed chunks by their indexed offsets, and decodes each topic in one msgspec call into
structs of only the wanted fields: under a second for the same log. A protobuf topic's messages
are sliced out the same way and decoded as ``read_log`` decodes them (``reader.decode_topic``).

A log without a usable summary (a killed run's ``.partial``, a cut copy) falls back to
``read_log``, which reads it up to its last complete chunk.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path

import msgspec
import numpy as np
import zstandard
from mcap.reader import SeekingReader

from sim.logs.reader import decode_topic, open_log, read_log
from sim.logs.schema import LOG_TIME_COLUMN, LogFileError

_CHUNK_OPCODE = 0x06
_MESSAGE_INDEX_OPCODE = 0x07
_MESSAGE_OPCODE = 0x05
# a message record: opcode u8, length u64, channel u16, sequence u32, log time u64, publish u64
_MESSAGE_DATA_OFFSET = 1 + 8 + 2 + 4 + 8 + 8


def read_numeric(path: str | Path, wanted: Mapping[str, Sequence[str]]
                 ) -> dict[str, dict[str, np.ndarray]]:
    """topic -> field -> float64 array (JSON null as NaN) plus ``log_time_ns``, for each wanted
    topic that has messages, in log-time order (ties in write order), as ``read_log`` gives.

    Raises:
      LogFileError: the file is missing, not MCAP, corrupt, or a wanted field is absent.
    """
    path = Path(path)
    with open_log(path) as file:
        data = file.read()
    raw = _indexed_messages(path, data, wanted)
    if raw is None:
        return _via_read_log(path, wanted)
    out = {}
    for topic, (payload, times, schema) in raw.items():
        fields = list(wanted[topic])
        if isinstance(payload, list):  # protobuf: read_log's decoding, the wanted fields kept
            columns = decode_topic(path, topic, "protobuf", schema, payload)
            out[topic] = _wanted(path, topic, columns, fields, times)
            continue
        struct_type = msgspec.defstruct("Row", [(name, float | None) for name in fields])
        try:
            rows = msgspec.json.decode(payload, type=list[struct_type])
        except msgspec.ValidationError as error:
            raise LogFileError(path, f"topic {topic}: {error}") from None
        except msgspec.DecodeError as error:
            raise LogFileError(path, f"topic {topic}: a message is not valid JSON: "
                                     f"{error}") from None
        table = np.array([msgspec.structs.astuple(row) for row in rows], dtype=np.float64)
        table = table.reshape(len(rows), len(fields))
        columns = {name: table[:, k].copy() for k, name in enumerate(fields)}
        columns[LOG_TIME_COLUMN] = times
        out[topic] = columns
    return out


def _via_read_log(path: Path, wanted: Mapping[str, Sequence[str]]
                  ) -> dict[str, dict[str, np.ndarray]]:
    log = read_log(path, topics=list(wanted))
    out = {}
    for topic, fields in wanted.items():
        columns = log.topics.get(topic)
        if columns is not None:
            out[topic] = _wanted(path, topic, columns, fields, columns[LOG_TIME_COLUMN])
    return out


def _wanted(path: Path, topic: str, columns: Mapping[str, np.ndarray], fields: Sequence[str],
            times: np.ndarray) -> dict[str, np.ndarray]:
    """The wanted fields of a topic's decoded columns as float64, and its log times."""
    missing = [name for name in fields if name not in columns]
    if missing:
        raise LogFileError(path, f"topic {topic}: messages lack field {missing[0]!r}")
    out = {name: np.asarray(columns[name], dtype=np.float64) for name in fields}
    out[LOG_TIME_COLUMN] = times
    return out


def _indexed_messages(path: Path, data: bytes, wanted: Mapping[str, Sequence[str]]
                      ) -> dict[str, tuple[bytes, np.ndarray]] | None:
    """topic -> (a JSON array of its messages, or a protobuf topic's list of messages; their
    log times; the topic's schema), or None without an index."""
    try:
        summary = SeekingReader(io.BytesIO(data), validate_crcs=True).get_summary()
    except Exception:  # noqa: BLE001 - no readable summary: the slow reader decides
        return None
    if summary is None or not summary.chunk_indexes:
        return None
    channel_topic = {c.id: c.topic for c in summary.channels.values() if c.topic in wanted}
    encodings = {cid: summary.channels[cid].message_encoding for cid in channel_topic}
    for cid, encoding in encodings.items():
        if encoding not in ("json", "protobuf"):
            raise LogFileError(path, f"topic {channel_topic[cid]}: message encoding "
                                     f"{encoding!r} is not json or protobuf")
    # per chunk only what must be: decompress, check, and take its message indexes; the
    # offsets are then handled for all chunks at once in one buffer
    blocks: list[bytes] = []
    pairs: dict[int, list[np.ndarray]] = {cid: [] for cid in channel_topic}
    decompressor = zstandard.ZstdDecompressor()
    base = 0
    try:
        for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            present = [cid for cid in channel_topic if cid in index.message_index_offsets]
            if not present:
                continue
            records = _chunk_records(data, index.chunk_start_offset, decompressor)
            for cid in present:
                found = _message_index(data, index.message_index_offsets[cid], cid)
                if len(found) and int(found[:, 1].max()) + _MESSAGE_DATA_OFFSET > len(records):
                    raise ValueError("a message index points outside its chunk's messages")
                found = found.astype(np.int64)
                found[:, 1] += base
                pairs[cid].append(found)
            blocks.append(records)
            base += len(records)
        whole = b"".join(blocks)
        view = np.frombuffer(whole, dtype=np.uint8)
        out = {}
        for cid, topic in channel_topic.items():
            if not pairs[cid]:
                continue
            found = np.concatenate(pairs[cid])
            # log time, then write order (the chunks are in file order, and so is the buffer)
            found = found[np.lexsort((found[:, 1], found[:, 0]))]
            offsets = found[:, 1]
            if np.any(view[offsets] != _MESSAGE_OPCODE):
                raise ValueError("a message index points at a record that is not a message")
            lengths = view[offsets[:, None] + np.arange(1, 9)].copy().view("<u8").ravel()
            ends = offsets + 9 + lengths.astype(np.int64)
            if np.any(ends > len(whole)):
                raise ValueError("a message runs past its chunk")
            starts = (offsets + _MESSAGE_DATA_OFFSET).tolist()
            items = [whole[a:b] for a, b in zip(starts, ends.tolist())]
            schema = summary.schemas.get(summary.channels[cid].schema_id)
            payload = items if encodings[cid] == "protobuf" else b"[" + b",".join(items) + b"]"
            out[topic] = (payload, found[:, 0], schema)
    except (ValueError, struct.error, zstandard.ZstdError) as error:
        raise LogFileError(path, f"corrupt MCAP log: {error}") from None
    return out


def _chunk_records(data: bytes, start: int, decompressor) -> bytes:
    """The records of the chunk record at ``start``, decompressed and checked against its CRC."""
    opcode, _length, _t0, _t1, size, crc, name_len = struct.unpack_from("<BQQQQII", data, start)
    if opcode != _CHUNK_OPCODE:
        raise ValueError(f"no chunk record at offset {start}")
    pos = start + struct.calcsize("<BQQQQII")
    compression = bytes(data[pos:pos + name_len]).decode()
    pos += name_len
    (records_len,) = struct.unpack_from("<Q", data, pos)
    pos += 8
    payload = data[pos:pos + records_len]
    if compression == "zstd":
        records = decompressor.decompress(payload, max_output_size=size)
    elif compression == "":
        records = bytes(payload)
    else:
        raise ValueError(f"chunk compression {compression!r} is not read here")
    if len(records) != size or (crc and zlib.crc32(records) != crc):
        raise ValueError(f"chunk at offset {start} fails its size or CRC check")
    return records


def _message_index(data: bytes, offset: int, channel_id: int) -> np.ndarray:
    """[messages, 2] (log time, offset in the chunk's records) of one message-index record."""
    opcode, _length, cid, nbytes = struct.unpack_from("<BQHI", data, offset)
    if opcode != _MESSAGE_INDEX_OPCODE or cid != channel_id or nbytes % 16:
        raise ValueError(f"no message index of channel {channel_id} at offset {offset}")
    return np.frombuffer(data, dtype="<u8", count=nbytes // 8,
                         offset=offset + struct.calcsize("<BQHI")).reshape(-1, 2)
