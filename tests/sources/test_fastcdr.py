"""The byte-level decoders agree with rosbags' deserializer, field by field."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from pipeline.sources.fastcdr import decode_cdr, decode_odometry_cdr, decode_odometry_ros1, decode_ros1
from tests.bagfixtures import KINDS, BagFixture, suffix
from tests.conftest import dataset


def _check(path: Path) -> int:
    n = 0
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
        for conn, _t, raw in r.messages():
            if conn.msgtype == "sensor_msgs/msg/LaserScan":
                ref = r.deserialize(raw, conn.msgtype)
                fast = decode_cdr(raw) if r.is2 else decode_ros1(raw)
                assert (fast.sec, fast.nanosec, fast.frame_id) == (
                    ref.header.stamp.sec,
                    ref.header.stamp.nanosec,
                    ref.header.frame_id,
                )
                assert fast.angle_min == ref.angle_min and fast.angle_increment == ref.angle_increment
                assert fast.range_min == ref.range_min and fast.range_max == ref.range_max
                np.testing.assert_array_equal(fast.ranges, ref.ranges)
                n += 1
            elif conn.msgtype == "nav_msgs/msg/Odometry":
                ref = r.deserialize(raw, conn.msgtype)
                o = decode_odometry_cdr(raw) if r.is2 else decode_odometry_ros1(raw)
                p = ref.pose.pose
                assert (o.frame_id, o.child_frame_id) == (ref.header.frame_id, ref.child_frame_id)
                assert (o.x, o.y) == (p.position.x, p.position.y)
                assert (o.qx, o.qy, o.qz, o.qw) == (
                    p.orientation.x,
                    p.orientation.y,
                    p.orientation.z,
                    p.orientation.w,
                )
                assert (o.v, o.w) == (ref.twist.twist.linear.x, ref.twist.twist.angular.z)
                n += 1
    return n


@pytest.mark.parametrize("kind", KINDS)
def test_decoders_match_rosbags(kind: str, tmp_path: Path) -> None:
    b = BagFixture(kind)
    rng = np.random.default_rng(0)
    for i, frame in enumerate(["l", "laser", "laser_frame_with_a_long_name", "abc"]):
        b.scan(
            "/scan",
            1.0 + i,
            rng.uniform(0, 10, 7 + i).astype(np.float32),
            -1.0 + i,
            0.01 * (i + 1),
            frame=frame,
        )
        b.odom("/odom", 1.5 + i, 0.1 * i, -0.2 * i, 0.3 * i, v=0.4, w=-0.5, child="base" * (i + 1))
    assert _check(b.write(tmp_path / suffix(kind))) == 8


def test_decoders_match_rosbags_on_a_real_bag() -> None:
    assert _check(dataset("turtlebot4-mac/bags/macfirst_floor_take_2")) == 357 + 920


def test_decoders_refuse_what_they_do_not_know() -> None:
    with pytest.raises(ValueError):
        decode_cdr(b"\x00\x00\x00\x00" + b"\x00" * 64)  # big-endian CDR: rosbags' job
    with pytest.raises(struct.error):
        decode_odometry_cdr(b"\x00\x01\x00\x00" + b"\x00" * 16)  # cut short
