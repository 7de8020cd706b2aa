"""Decode ``sensor_msgs/LaserScan`` and ``nav_msgs/Odometry`` straight from their bytes
(ROS 1 or little-endian CDR): the two messages a log has most of.

A scan is mostly one float array, so reading the handful of header fields with ``struct``
and viewing the ranges with ``numpy.frombuffer`` is several times faster than a generic
deserializer; an Odometry is a fixed run of doubles after two strings. Anything this
decoder does not expect raises ``ValueError`` (or ``struct.error`` for short input); the
caller then falls back to rosbags' deserializer, which is the reference (the tests compare
the two).
"""

from __future__ import annotations

import struct
from typing import NamedTuple

import numpy as np

_SEVEN_F32 = struct.Struct("<7f")
_U32 = struct.Struct("<I")
_I32U32 = struct.Struct("<iI")
_U32x3 = struct.Struct("<III")


class RawScan(NamedTuple):
    sec: int
    nanosec: int
    frame_id: str
    angle_min: float
    angle_max: float
    angle_increment: float
    time_increment: float
    scan_time: float
    range_min: float
    range_max: float
    ranges: np.ndarray  # float32, a read-only view of the message bytes


def _string(buf: bytes | memoryview, pos: int, *, cdr: bool) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if pos + n > len(buf):
        raise ValueError("string runs past the message")
    raw = bytes(buf[pos : pos + n])
    pos += n
    if cdr:
        raw = raw.rstrip(b"\0")  # CDR strings carry their terminating NUL in the length
    return raw.decode("utf-8", "replace"), pos


def _floats(buf: bytes | memoryview, pos: int) -> tuple[np.ndarray, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    end = pos + 4 * n
    if end > len(buf):
        raise ValueError("float sequence runs past the message")
    return np.frombuffer(buf, dtype="<f4", count=n, offset=pos), end


def decode_cdr(raw: bytes | memoryview) -> RawScan:
    """A little-endian CDR LaserScan (ROS 2, MCAP)."""
    if len(raw) < 4 or raw[0] != 0 or raw[1] != 1:
        raise ValueError("not little-endian plain CDR")
    body = memoryview(raw)[4:]  # alignment counts from after the encapsulation header
    sec, nanosec = _I32U32.unpack_from(body, 0)
    frame, pos = _string(body, 8, cdr=True)
    pos = (pos + 3) & ~3
    f = _SEVEN_F32.unpack_from(body, pos)
    pos += 28
    ranges, pos = _floats(body, pos)
    _intensities, pos = _floats(body, (pos + 3) & ~3)
    return RawScan(sec, nanosec, frame, f[0], f[1], f[2], f[3], f[4], f[5], f[6], ranges)


def decode_ros1(raw: bytes | memoryview) -> RawScan:
    """A ROS 1 LaserScan."""
    _seq, sec, nanosec = _U32x3.unpack_from(raw, 0)
    frame, pos = _string(raw, 12, cdr=False)
    f = _SEVEN_F32.unpack_from(raw, pos)
    pos += 28
    ranges, pos = _floats(raw, pos)
    _intensities, pos = _floats(raw, pos)
    if pos != len(raw):
        raise ValueError("trailing bytes after the intensities")
    return RawScan(sec, nanosec, frame, f[0], f[1], f[2], f[3], f[4], f[5], f[6], ranges)


class RawOdometry(NamedTuple):
    sec: int
    nanosec: int
    frame_id: str
    child_frame_id: str
    x: float
    y: float
    qx: float
    qy: float
    qz: float
    qw: float
    v: float
    w: float


_POSE = struct.Struct("<7d")  # position xyz, orientation xyzw
_TWIST = struct.Struct("<6d")  # linear xyz, angular xyz
_COV = 36 * 8


def _odometry(
    buf: bytes | memoryview, pos: int, sec: int, nanosec: int, frame: str, child: str
) -> RawOdometry:
    """The pose and twist doubles from ``pos`` on, the two covariances skipped."""
    p = _POSE.unpack_from(buf, pos)
    pos += 56 + _COV
    tw = _TWIST.unpack_from(buf, pos)
    if pos + 48 + _COV != len(buf):
        raise ValueError("unexpected Odometry length")
    return RawOdometry(sec, nanosec, frame, child, p[0], p[1], p[3], p[4], p[5], p[6], tw[0], tw[5])


def decode_odometry_cdr(raw: bytes | memoryview) -> RawOdometry:
    """A little-endian CDR ``nav_msgs/Odometry``."""
    if len(raw) < 4 or raw[0] != 0 or raw[1] != 1:
        raise ValueError("not little-endian plain CDR")
    body = memoryview(raw)[4:]
    sec, nanosec = _I32U32.unpack_from(body, 0)
    frame, pos = _string(body, 8, cdr=True)
    child, pos = _string(body, (pos + 3) & ~3, cdr=True)
    return _odometry(body, (pos + 7) & ~7, sec, nanosec, frame, child)


def decode_odometry_ros1(raw: bytes | memoryview) -> RawOdometry:
    """A ROS 1 ``nav_msgs/Odometry``."""
    _seq, sec, nanosec = _U32x3.unpack_from(raw, 0)
    frame, pos = _string(raw, 12, cdr=False)
    child, pos = _string(raw, pos, cdr=False)
    return _odometry(raw, pos, sec, nanosec, frame, child)


class ScanLayout:
    """Where the fields sit in one topic's scans, learnt from a scan that decoded.

    Scans of one topic almost always share their length, frame and beam geometry: then the
    stamp and the ranges sit at the same offsets, and a scan is read with one comparison,
    one ``unpack_from`` and one ``frombuffer``. ``match`` returns None when a scan differs.
    """

    __slots__ = ("_key", "_key_end", "_key_start", "_length", "_n", "_ranges_off", "_stamp", "_stamp_off")

    def __init__(self, raw: bytes | memoryview, *, cdr: bool) -> None:
        base = 4 if cdr else 0
        self._stamp_off = base + (0 if cdr else 4)
        self._stamp = _I32U32 if cdr else struct.Struct("<II")
        self._key_start = base + (8 if cdr else 12)
        (flen,) = _U32.unpack_from(raw, self._key_start)
        geom = self._key_start + 4 + flen
        if cdr:
            geom = base + ((geom - base + 3) & ~3)
        self._ranges_off = geom + 28 + 4
        (self._n,) = _U32.unpack_from(raw, geom + 28)
        self._key_end = geom + 32  # frame id, geometry and the beam count
        self._key = bytes(raw[self._key_start : self._key_end])
        self._length = len(raw)

    def match(self, raw: bytes | memoryview) -> tuple[int, int, np.ndarray] | None:
        if len(raw) != self._length or raw[self._key_start : self._key_end] != self._key:
            return None
        sec, nanosec = self._stamp.unpack_from(raw, self._stamp_off)
        return sec, nanosec, np.frombuffer(raw, dtype="<f4", count=self._n, offset=self._ranges_off)
