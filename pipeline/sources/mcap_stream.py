"""Read an MCAP file record by record from its start, without its summary.

An MCAP file's summary, and the footer that points to it, come last, so a file cut short has
neither, and the readers that seek to them (rosbags, mcap's ``make_reader``) cannot open it.
The data section needs only the record lengths to be walked, so this reader keeps every whole
record before the damage, including the whole messages at the front of a chunk that is itself
cut off: an uncompressed chunk's records are there as written, and a zstd or lz4 chunk is
decompressed as a stream, which gives back every compressed block that arrived whole.

mcap's own ``StreamReader`` is not used because it reads a chunk in one piece (a cut chunk
gives nothing) and its short reads pass unnoticed, which could hand on a cut message.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.errors import BadInputError

MAGIC = b"\x89MCAP0\r\n"
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_FOOTER, OP_DATA_END = 0x03, 0x04, 0x05, 0x06, 0x02, 0x0F
#: opcode + record length
RECORD_HEAD = 9
#: start time, end time, uncompressed size (u64 each), uncompressed crc (u32)
CHUNK_FIXED = 28
#: channel id (u16), sequence (u32), log time, publish time (u64 each)
MESSAGE_FIXED = 22


class Damaged(Exception):
    """A record that is whole but cannot be read."""


@dataclass(frozen=True)
class McapSchema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class McapChannel:
    id: int
    topic: str
    message_encoding: str
    schema: McapSchema | None


@dataclass(frozen=True)
class McapMessage:
    channel: McapChannel
    log_time: int
    data: bytes


@dataclass
class RecordWalk:
    """What the walk read and, for a cut or damaged file, what it could not."""

    #: top-level records read whole (chunks, message indexes, metadata...)
    records_read: int = 0
    chunks_read: int = 0
    messages_read: int = 0
    #: the data section's closing record was read: every message is there
    data_end: bool = False
    #: where the damage is ("byte N"), for the one-line error
    damage_at: str | None = None
    #: what is damaged and what that cost, one entry per damaged place
    problems: list[str] = field(default_factory=list)
    #: chunks that gave no message at all (cut before any whole one, or not decompressible)
    chunks_lost: int = 0
    #: whole messages kept from a cut chunk
    messages_from_cut_chunk: int = 0
    #: messages whose channel record was in a chunk that could not be read
    messages_without_channel: int = 0

    @property
    def damage(self) -> str | None:
        """What is damaged, what that cost and what was read whole; None for a whole file."""
        if not self.problems:
            return None
        parts = list(self.problems)
        if self.messages_without_channel:
            parts.append(f"{self.messages_without_channel} messages lost as their channel was defined "
                         "in a chunk that could not be read")
        parts.append(f"{self.records_read} records read whole ({self.chunks_read} of them chunks), "
                     f"{self.messages_read} messages in all")
        return "; ".join(parts)


def walk_records(path: Path, walk: RecordWalk) -> Iterator[McapMessage]:
    """Yield every whole message in file order; fill ``walk`` as it goes."""
    schemas: dict[int, McapSchema] = {}
    channels: dict[int, McapChannel] = {}
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if f.read(len(MAGIC)) != MAGIC:
            raise BadInputError(path, "byte 0", "expected the MCAP magic (0x89 'MCAP0') at the start")
        pos = len(MAGIC)
        while True:
            head = f.read(RECORD_HEAD)
            if len(head) < RECORD_HEAD:
                walk.damage_at = walk.damage_at or f"byte {pos}"
                walk.problems.append(
                    f"the file ends at byte {size}, "
                    + ("between records" if not head else f"inside the header of the record at byte {pos}")
                    + ", before the data section's end"
                )
                return
            op, length = struct.unpack("<BQ", head)
            # A length past the end of the file is a cut record (or a garbled length): never
            # ask for more than is there.
            available = size - pos - RECORD_HEAD
            body = f.read(min(length, available))
            if length > available:
                if op == OP_CHUNK:
                    walk.damage_at = walk.damage_at or f"chunk at byte {pos}"
                    yield from _cut_chunk(body, length, pos, schemas, channels, walk)
                else:
                    walk.damage_at = walk.damage_at or f"record at byte {pos}"
                    walk.problems.append(
                        f"the file ends at byte {size}, inside the {length}-byte record at byte {pos} "
                        f"(opcode 0x{op:02x})"
                    )
                return
            try:
                if op == OP_CHUNK:
                    chunk = _chunk_parts(body, whole=True)
                    records = _decompress(chunk, whole=True)
                    if chunk.crc and zlib.crc32(records) != chunk.crc:
                        raise Damaged("its records do not match their CRC")
                    yield from _inner(records, schemas, channels, walk, cut=False)
                    walk.chunks_read += 1
                elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                    message = _record(op, body, schemas, channels, walk)
                    if message is not None:
                        walk.messages_read += 1
                        yield message
                elif op in (OP_DATA_END, OP_FOOTER):
                    walk.records_read += 1
                    walk.data_end = True
                    return
            except (Damaged, struct.error, UnicodeDecodeError, ValueError) as err:
                what = "chunk" if op == OP_CHUNK else "record"
                walk.damage_at = walk.damage_at or f"{what} at byte {pos}"
                what += "" if op == OP_CHUNK else f" (opcode 0x{op:02x})"
                walk.problems.append(f"{what} at byte {pos} cannot be read: {err}")
                if op == OP_CHUNK:
                    walk.chunks_lost += 1
                    # its length is intact, so the next record is where it says
                    pos += RECORD_HEAD + length
                    continue
                return
            walk.records_read += 1
            pos += RECORD_HEAD + length


@dataclass(frozen=True)
class ChunkParts:
    """The fields of a chunk record this reader needs."""

    compression: str
    #: log time of its last message, ns
    end: int
    uncompressed_size: int
    #: CRC-32 of the uncompressed records; 0 when the writer did not compute one
    crc: int
    #: the (compressed) records, or of a cut chunk those that arrived
    payload: bytes


def _chunk_parts(body: bytes, *, whole: bool) -> ChunkParts:
    """The fields of a chunk record; of a cut one (``whole=False``), with the records that arrived."""
    _start, end, uncompressed, crc = struct.unpack_from("<QQQI", body, 0)
    (n,) = struct.unpack_from("<I", body, CHUNK_FIXED)
    compression = body[CHUNK_FIXED + 4 : CHUNK_FIXED + 4 + n].decode()
    (records_length,) = struct.unpack_from("<Q", body, CHUNK_FIXED + 4 + n)
    first = CHUNK_FIXED + 4 + n + 8
    if whole and first + records_length > len(body):
        raise Damaged(f"its records take {records_length} bytes, its record length leaves {len(body) - first}")
    return ChunkParts(compression, end, uncompressed, crc, body[first : first + records_length])


def _decompress(chunk: ChunkParts, *, whole: bool) -> bytes:
    """A chunk's records; of a cut chunk (``whole=False``) those in the compressed blocks that
    arrived whole (a zstd block holds up to 128 kB, an lz4 frame block 64 kB by default)."""
    compression, payload = chunk.compression, chunk.payload
    if compression == "":
        return payload
    # zstandard and lz4 come with mcap (its own StreamReader decompresses with them)
    try:
        if compression == "zstd":
            import zstandard

            if whole:
                return zstandard.ZstdDecompressor().decompress(payload, max_output_size=chunk.uncompressed_size)
            return zstandard.ZstdDecompressor().decompressobj().decompress(payload)
        if compression == "lz4":
            import lz4.frame

            if whole:
                return bytes(lz4.frame.decompress(payload))
            return bytes(lz4.frame.LZ4FrameDecompressor().decompress(payload))
    except Exception as err:  # zstandard.ZstdError, lz4's RuntimeError: a damaged stream
        raise Damaged(f"its {compression} data cannot be decompressed ({_first_line(err)})") from err
    raise Damaged(f"compression {compression!r} is not one MCAP defines (zstd, lz4 or none)")


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return f"{type(err).__name__}: {text.splitlines()[0]}" if text else type(err).__name__


def _cut_chunk(
    body: bytes,
    length: int,
    pos: int,
    schemas: dict[int, McapSchema],
    channels: dict[int, McapChannel],
    walk: RecordWalk,
) -> Iterator[McapMessage]:
    """The whole messages at the front of a chunk the end of the file cuts through."""
    where = f"the file ends {len(body)} bytes into the {length}-byte chunk at byte {pos}"
    try:
        chunk = _chunk_parts(body, whole=False)
    except (struct.error, UnicodeDecodeError):
        walk.chunks_lost += 1
        walk.problems.append(f"{where}, inside its header: its messages and anything after it lost")
        return
    kind = chunk.compression or "uncompressed"
    try:
        records = _decompress(chunk, whole=False)
    except Damaged as err:
        records = b""
        kind += f"; {err}"
    before = walk.messages_read
    try:
        yield from _inner(records, schemas, channels, walk, cut=True)
    except (Damaged, struct.error, UnicodeDecodeError, ValueError) as err:
        kind += f"; a record inside cannot be read: {err}"
    kept = walk.messages_read - before
    walk.messages_from_cut_chunk = kept
    if kept == 0:
        walk.chunks_lost += 1
    walk.problems.append(
        f"{where} ({kind}): {kept} whole messages in it before the cut; the rest of it "
        f"(log time up to {chunk.end * 1e-9:.3f} s) and anything after it lost"
    )


def _inner(
    buf: bytes,
    schemas: dict[int, McapSchema],
    channels: dict[int, McapChannel],
    walk: RecordWalk,
    *,
    cut: bool,
) -> Iterator[McapMessage]:
    """The messages of a chunk's records; in a cut chunk, up to the first record cut short."""
    i, n = 0, len(buf)
    while i < n:
        if i + RECORD_HEAD > n:
            if cut:
                return
            raise Damaged(f"record header at byte {i} inside the chunk runs past its end")
        op, length = struct.unpack_from("<BQ", buf, i)
        end = i + RECORD_HEAD + length
        if end > n:
            if cut:
                return
            raise Damaged(f"record at byte {i} inside the chunk runs past its end")
        message = _record(op, buf[i + RECORD_HEAD : end], schemas, channels, walk)
        if message is not None:
            walk.messages_read += 1
            yield message
        i = end


def _text(buf: bytes, at: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, at)
    if at + 4 + n > len(buf):
        raise Damaged("a string runs past the end of its record")
    return buf[at + 4 : at + 4 + n].decode(), at + 4 + n


def _record(
    op: int, body: bytes, schemas: dict[int, McapSchema], channels: dict[int, McapChannel], walk: RecordWalk
) -> McapMessage | None:
    """A message record as a message; a schema or channel record remembered; others ignored.

    A message on a channel no record defines is damage, unless a chunk was lost before it:
    writers define each channel once, so that chunk may have held the definition.
    """
    lost_chunk = walk.chunks_lost > 0
    if op == OP_MESSAGE:
        channel_id, _seq, log_time, _publish = struct.unpack_from("<HIQQ", body, 0)
        channel = channels.get(channel_id)
        if channel is None:
            if not lost_chunk:
                raise Damaged(f"a message names channel {channel_id}, which no channel record before it defines")
            walk.messages_without_channel += 1
            return None
        return McapMessage(channel, log_time, body[MESSAGE_FIXED:])
    if op == OP_SCHEMA:
        (sid,) = struct.unpack_from("<H", body, 0)
        name, at = _text(body, 2)
        encoding, at = _text(body, at)
        (n,) = struct.unpack_from("<I", body, at)
        schemas[sid] = McapSchema(sid, name, encoding, body[at + 4 : at + 4 + n])
    elif op == OP_CHANNEL:
        cid, sid = struct.unpack_from("<HH", body, 0)
        topic, at = _text(body, 4)
        encoding, _at = _text(body, at)
        # schema id 0 means "no schema"; an unknown one is not fatal for the channel's messages
        channels[cid] = McapChannel(cid, topic, encoding, schemas.get(sid))
    return None
