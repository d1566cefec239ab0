"""A finished log's messages found through its chunk and message indexes: each topic's messages as one buffer and their offsets, in log-time order.

The mcap library's readers build a Python record per message (about 10 us each; a 12-lap
session log holds some 200,000 on its three high-rate topics). A finished log written by
``mcap.writer.Writer`` carries, in its summary, a chunk index (where each chunk starts, and
where each channel's message index for that chunk is); each message index lists (log time,
offset in the chunk's decompressed records) per message. This module decompresses each chunk
once, checks it against its CRC, joins the records of all chunks into one buffer, and gives
each wanted topic its messages' start and end offsets in that buffer, sorted by log time (ties
in write order, as the mcap reader's log-time order gives them): the decoders then read the
messages without one Python object per message.

A log whose index does not serve (a killed run's ``.partial`` or a cut copy, which have no
summary; one written by another tool without message indexes, or with lz4 chunks) gets
``None``: the caller reads it with the mcap library's reader instead. A chunk's CRC is checked
where the writer gave one (a zero CRC means none).
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np
import zstandard
from mcap.reader import SeekingReader
from mcap.records import Channel, Schema

_CHUNK_OPCODE = 0x06
_MESSAGE_INDEX_OPCODE = 0x07
_MESSAGE_OPCODE = 0x05
# a message record: opcode u8, length u64, channel u16, sequence u32, log time u64, publish u64
_MESSAGE_DATA_OFFSET = 1 + 8 + 2 + 4 + 8 + 8
_CHUNK_HEAD = struct.Struct("<BQQQQII")  # opcode, length, start, end time, size, crc, name len
_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, length, channel, bytes of entries
_COMPRESSIONS = ("zstd", "")  # what this module decompresses; others are left to mcap's reader


@dataclass(frozen=True, eq=False)
class Messages:
    """One topic's messages as slices of one buffer, in order.

    Attributes:
      buffer: bytes that hold the messages.
      starts: int64 offset of each message's first byte in ``buffer``.
      ends: int64 offset one past each message's last byte.
    """

    buffer: bytes
    starts: np.ndarray
    ends: np.ndarray

    @classmethod
    def of(cls, items: Sequence[bytes]) -> Messages:
        """The messages given one by one (a log read record by record), joined."""
        lengths = np.fromiter(map(len, items), dtype=np.int64, count=len(items))
        ends = np.cumsum(lengths)
        return cls(b"".join(items), ends - lengths, ends)

    def __len__(self) -> int:
        return len(self.starts)

    def items(self) -> list[bytes]:
        """Each message's bytes."""
        buffer = self.buffer
        return [buffer[a:b] for a, b in zip(self.starts.tolist(), self.ends.tolist())]

    def take(self, order: np.ndarray) -> Messages:
        """The messages in the order of the indices ``order``."""
        return Messages(self.buffer, self.starts[order], self.ends[order])


@dataclass(frozen=True, eq=False)
class TopicMessages:
    """One topic of a finished log, found through its index.

    Attributes:
      channel: the topic's channel record.
      schema: its schema record (None for a schemaless channel).
      messages: its messages in log-time order (ties in write order).
      log_time_ns: int64 log time of each message.
    """

    channel: Channel
    schema: Schema | None
    messages: Messages
    log_time_ns: np.ndarray


def indexed_topics(data: bytes, topics: Collection[str] | None = None
                   ) -> dict[str, TopicMessages] | None:
    """topic -> its messages, for each of ``topics`` (all where None) that has messages in the
    finished log ``data``; None where the log's index does not serve (no readable summary, no
    chunk index, a chunk without message indexes, a compression other than zstd or none, a
    topic on channels of different encodings or schemas): the caller reads those otherwise.

    Raises:
      ValueError, struct.error, zstandard.ZstdError: a chunk or index that does not check out
        (a damaged file, as opposed to a cut one, which has no summary).
    """
    try:
        summary = SeekingReader(io.BytesIO(data), validate_crcs=True).get_summary()
    except Exception:  # noqa: BLE001 - no readable summary: the record-by-record reader decides
        return None
    if summary is None or not summary.chunk_indexes:
        return None
    if any(index.compression not in _COMPRESSIONS or not index.message_index_offsets
           for index in summary.chunk_indexes):
        return None
    wanted = {cid: channel for cid, channel in summary.channels.items()
              if topics is None or channel.topic in topics}
    by_topic: dict[str, list[int]] = {}
    for cid, channel in wanted.items():
        by_topic.setdefault(channel.topic, []).append(cid)
    for cids in by_topic.values():
        if len({(wanted[c].message_encoding, wanted[c].schema_id) for c in cids}) > 1:
            return None
    # per chunk only what must be: decompress, check, and take its message indexes; the
    # offsets are then handled for all chunks at once in one buffer
    blocks: list[bytes] = []
    # channel -> [entries, 3]: log time, offset in the joined buffer, end of its chunk there
    found: dict[int, list[np.ndarray]] = {cid: [] for cid in wanted}
    decompressor = zstandard.ZstdDecompressor()
    base = 0
    for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        present = [cid for cid in wanted if cid in index.message_index_offsets]
        if not present:
            continue
        records = _chunk_records(data, index.chunk_start_offset, decompressor)
        for cid in present:
            entries = _message_index(data, index.message_index_offsets[cid], cid)
            if len(entries) and int(entries[:, 1].max()) + _MESSAGE_DATA_OFFSET > len(records):
                raise ValueError("a message index points outside its chunk's messages")
            placed = np.empty((len(entries), 3), dtype=np.int64)
            placed[:, :2] = entries
            placed[:, 1] += base
            placed[:, 2] = base + len(records)
            found[cid].append(placed)
        blocks.append(records)
        base += len(records)
    whole = b"".join(blocks)
    view = np.frombuffer(whole, dtype=np.uint8)
    out = {}
    for topic, cids in by_topic.items():
        parts = [(cid, part) for cid in cids for part in found[cid]]
        if not parts:
            continue
        entries = np.concatenate([part for _, part in parts])
        owner = np.concatenate([np.full(len(part), cid) for cid, part in parts])
        # log time, then write order (the chunks are in file order, and so is the buffer)
        order = np.lexsort((entries[:, 1], entries[:, 0]))
        entries, owner = entries[order], owner[order]
        offsets = entries[:, 1]
        if np.any(view[offsets] != _MESSAGE_OPCODE):
            raise ValueError("a message index points at a record that is not a message")
        lengths = view[offsets[:, None] + np.arange(1, 9)].copy().view("<u8").ravel()
        if np.any(lengths < _MESSAGE_DATA_OFFSET - 9) or np.any(lengths > len(whole)):
            raise ValueError("a message record's length does not fit its chunk")
        ends = offsets + 9 + lengths.astype(np.int64)
        if np.any(ends > entries[:, 2]):
            raise ValueError("a message runs past its chunk")
        channel_ids = view[offsets[:, None] + np.arange(9, 11)].copy().view("<u2").ravel()
        if np.any(channel_ids != owner):
            raise ValueError("a message index points at another channel's message")
        channel = wanted[cids[0]]
        messages = Messages(whole, offsets + _MESSAGE_DATA_OFFSET, ends)
        out[topic] = TopicMessages(channel, summary.schemas.get(channel.schema_id), messages,
                                   entries[:, 0])
    return out


def _chunk_records(data: bytes, start: int, decompressor) -> bytes:
    """The records of the chunk record at ``start``, decompressed and checked against its CRC."""
    opcode, _length, _t0, _t1, size, crc, name_len = _CHUNK_HEAD.unpack_from(data, start)
    if opcode != _CHUNK_OPCODE:
        raise ValueError(f"no chunk record at offset {start}")
    pos = start + _CHUNK_HEAD.size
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
    opcode, _length, cid, nbytes = _MESSAGE_INDEX_HEAD.unpack_from(data, offset)
    if opcode != _MESSAGE_INDEX_OPCODE or cid != channel_id or nbytes % 16:
        raise ValueError(f"no message index of channel {channel_id} at offset {offset}")
    return np.frombuffer(data, dtype="<u8", count=nbytes // 8,
                         offset=offset + _MESSAGE_INDEX_HEAD.size).reshape(-1, 2)
