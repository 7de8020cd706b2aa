"""Read a ROS 1 bag (format 2.0) by walking its chunks in file order, as ``rosbag reindex`` does.

rosbags needs the bag's index; this reader does not, so it can read bags whose index is
wrong (old writers declared wrong index-data lengths) or missing (a file cut short). It
reports what it had to work around and, for a cut file, how much it could not read.
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import lz4.frame

from pipeline.errors import BadInputError

MAGIC = b"#ROSBAG V2.0\n"
OP_MSG_DATA, OP_BAG_HEADER, OP_INDEX_DATA, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 2, 3, 4, 5, 6, 7


class Truncated(Exception):
    """The file ends inside a record."""


@dataclass
class Ros1Connection:
    id: int
    topic: str
    msgtype: str  # as written in the bag, e.g. sensor_msgs/LaserScan
    msgdef: str
    md5sum: str
    count: int = 0


@dataclass
class ChunkWalk:
    """What the walk found: connections, and the problems it met."""

    connections: dict[int, Ros1Connection] = field(default_factory=dict)
    chunks_read: int = 0
    chunk_count: int | None = None
    problems: list[str] = field(default_factory=list)
    truncated: str | None = None
    messages_lost_in_cut_chunk: bool = False


def _fields(buf: bytes | memoryview, where: str) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    i, n = 0, len(buf)
    while i < n:
        if i + 4 > n:
            raise ValueError(f"{where}: header field length runs past the header")
        (ln,) = struct.unpack_from("<I", buf, i)
        i += 4
        if i + ln > n:
            raise ValueError(f"{where}: header field runs past the header")
        kv = bytes(buf[i : i + ln])
        i += ln
        k, sep, v = kv.partition(b"=")
        if not sep:
            raise ValueError(f"{where}: header field without '='")
        out[k.decode("ascii", "replace")] = v
    return out


def _u32(v: bytes) -> int:
    return int.from_bytes(v[:4], "little")


def _records(
    buf: bytes | memoryview, start: int, where: str
) -> Iterator[tuple[int, dict[str, bytes], int, int]]:
    """(offset, header fields, data offset, data length) for each record from ``start``."""
    pos, n = start, len(buf)
    while pos < n:
        if pos + 4 > n:
            raise Truncated(f"{where}: record header length at byte {pos} cut short")
        (hl,) = struct.unpack_from("<I", buf, pos)
        if pos + 4 + hl + 4 > n:
            raise Truncated(f"{where}: record header at byte {pos} cut short")
        hdr = _fields(buf[pos + 4 : pos + 4 + hl], f"{where}: record at byte {pos}")
        (dl,) = struct.unpack_from("<I", buf, pos + 4 + hl)
        data = pos + 8 + hl
        op = hdr.get("op", b"\x00")[0]
        if op == OP_INDEX_DATA and "count" in hdr:
            # Index data version 1 holds 12-byte entries; some writers declared other lengths.
            dl = 12 * _u32(hdr["count"])
        if data + dl > n:
            yield pos, hdr, data, -1
            return
        yield pos, hdr, data, dl
        pos = data + dl


def _connection(hdr: dict[str, bytes], data: bytes | memoryview, where: str) -> Ros1Connection:
    inner = _fields(data, where)
    return Ros1Connection(
        id=_u32(hdr["conn"]),
        topic=hdr.get("topic", inner.get("topic", b"")).decode(),
        msgtype=inner.get("type", b"").decode(),
        msgdef=inner.get("message_definition", b"").decode(),
        md5sum=inner.get("md5sum", b"").decode(),
    )


def walk_chunks(path: Path, walk: ChunkWalk) -> Iterator[tuple[Ros1Connection, int, bytes]]:
    """Yield (connection, time in ns, raw message) in file order; fill ``walk`` as it goes."""
    with open(path, "rb") as f:
        buf = f.read()  # ROS 1 bags read this way are old, small fixtures; the index path streams
    if not buf.startswith(MAGIC):
        raise BadInputError(path, "byte 0", "expected '#ROSBAG V2.0' at the start of a ROS 1 bag")
    try:
        for _pos, hdr, data, dl in _records(buf, len(MAGIC), "bag"):
            op = hdr.get("op", b"\x00")[0]
            if op == OP_BAG_HEADER:
                walk.chunk_count = _u32(hdr.get("chunk_count", b"\0\0\0\0"))
                continue
            if dl < 0:
                if op == OP_CHUNK:
                    yield from _cut_chunk(buf, hdr, data, walk)
                raise Truncated(f"record at byte {_pos} (op {op}) extends past the end of the file")
            if op == OP_CONNECTION:
                conn = _connection(hdr, buf[data : data + dl], f"connection at byte {_pos}")
                walk.connections.setdefault(conn.id, conn)
            elif op == OP_CHUNK:
                yield from _chunk_messages(buf, hdr, data, dl, walk, f"chunk at byte {_pos}")
                walk.chunks_read += 1
    except Truncated as err:
        walk.truncated = str(err)
    except (ValueError, KeyError, OSError, EOFError) as err:
        walk.truncated = f"unreadable record: {err}"


def _decompress(hdr: dict[str, bytes], raw: bytes | memoryview, where: str) -> bytes:
    comp = hdr.get("compression", b"none").decode()
    if comp == "none":
        return bytes(raw)
    if comp == "bz2":
        return bz2.decompress(raw)
    if comp == "lz4":
        return bytes(lz4.frame.decompress(bytes(raw)))
    raise ValueError(f"{where}: compression {comp!r} is not supported")


def _chunk_messages(
    buf: bytes, hdr: dict[str, bytes], data: int, dl: int, walk: ChunkWalk, where: str
) -> Iterator[tuple[Ros1Connection, int, bytes]]:
    inner = _decompress(hdr, memoryview(buf)[data : data + dl], where)
    yield from _inner(inner, walk, where)


def _inner(inner: bytes, walk: ChunkWalk, where: str) -> Iterator[tuple[Ros1Connection, int, bytes]]:
    for pos, h, d, n in _records(inner, 0, where):
        if n < 0:
            raise Truncated(f"{where}: record at byte {pos} inside the chunk cut short")
        op = h.get("op", b"\x00")[0]
        if op == OP_CONNECTION:
            conn = _connection(h, inner[d : d + n], f"{where}: connection")
            walk.connections.setdefault(conn.id, conn)
        elif op == OP_MSG_DATA:
            cid = _u32(h["conn"])
            known = walk.connections.get(cid)
            if known is None:
                raise ValueError(f"{where}: message at byte {pos} names unknown connection {cid}")
            conn = known
            t = h["time"]
            t_ns = _u32(t[:4]) * 1_000_000_000 + _u32(t[4:8])
            conn.count += 1
            yield conn, t_ns, inner[d : d + n]


def _cut_chunk(
    buf: bytes, hdr: dict[str, bytes], data: int, walk: ChunkWalk
) -> Iterator[tuple[Ros1Connection, int, bytes]]:
    """The messages that survive in a chunk the end of the file cut through."""
    walk.messages_lost_in_cut_chunk = True
    if hdr.get("compression", b"none") != b"none":
        return
    try:
        yield from _inner(buf[data:], walk, "cut chunk")
    except Truncated:
        return
