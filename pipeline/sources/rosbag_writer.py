"""Write a log's canonical streams as a ROS 1 bag, a ROS 2 bag (sqlite3 or mcap) or a bare MCAP.

Topics: ``/odom`` (nav_msgs/Odometry, odom -> base_link), ``/scan`` (sensor_msgs/LaserScan,
frame ``laser``), ``/tf_static`` (base_link -> laser: the mount), ``/cmd_vel``
(geometry_msgs/Twist), ``/ground_truth`` (nav_msgs/Odometry, frame ``map``) and ``/map``
(nav_msgs/OccupancyGrid). The readers find all of them again by type and name.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from pipeline.errors import BadInputError
from pipeline.geometry import quaternion_from_yaw
from pipeline.types import LogData

BAG_KINDS = ("ros1", "ros2-sqlite3", "ros2-mcap", "mcap")


def _typestore(ros1: bool) -> Typestore:
    if not ros1:
        return get_typestore(Stores.ROS2_HUMBLE)
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    return ts


class _Msgs:
    """Builds messages of one typestore (ROS 1 headers carry ``seq``)."""

    def __init__(self, ts: Typestore, ros1: bool) -> None:
        self.ts, self.ros1 = ts, ros1
        self.T = ts.types
        self.seq = 0

    def time(self, t: float) -> Any:
        ns = round(t * 1e9)
        return self.T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def header(self, t: float, frame: str) -> Any:
        H = self.T["std_msgs/msg/Header"]
        if self.ros1:
            self.seq += 1
            return H(seq=self.seq, stamp=self.time(t), frame_id=frame)
        return H(stamp=self.time(t), frame_id=frame)

    def vec(self, x: float, y: float, z: float) -> Any:
        return self.T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    def quat(self, theta: float) -> Any:
        qx, qy, qz, qw = (float(v) for v in quaternion_from_yaw(theta))
        return self.T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)

    def odometry(
        self, t: float, x: float, y: float, th: float, v: float, w: float, frame: str, child: str
    ) -> Any:
        T = self.T
        pose = T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=self.quat(th)
            ),
            covariance=np.zeros(36),
        )
        twist = T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=self.vec(v, 0.0, 0.0), angular=self.vec(0.0, 0.0, w)),
            covariance=np.zeros(36),
        )
        return T["nav_msgs/msg/Odometry"](
            header=self.header(t, frame), child_frame_id=child, pose=pose, twist=twist
        )

    def scan(self, t: float, ranges: np.ndarray, a0: float, da: float, rmin: float, rmax: float) -> Any:
        n = ranges.shape[0]
        return self.T["sensor_msgs/msg/LaserScan"](
            header=self.header(t, "laser"),
            angle_min=a0,
            angle_max=a0 + da * (n - 1),
            angle_increment=da,
            time_increment=0.0,
            scan_time=0.0,
            range_min=rmin,
            range_max=rmax,
            ranges=np.ascontiguousarray(ranges, dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32),
        )

    def tf_static(self, t: float, mount: tuple[float, float, float]) -> Any:
        T = self.T
        tr = T["geometry_msgs/msg/TransformStamped"](
            header=self.header(t, "base_link"),
            child_frame_id="laser",
            transform=T["geometry_msgs/msg/Transform"](
                translation=self.vec(mount[0], mount[1], 0.0), rotation=self.quat(mount[2])
            ),
        )
        return T["tf2_msgs/msg/TFMessage"](transforms=[tr])

    def twist(self, v: float, w: float) -> Any:
        return self.T["geometry_msgs/msg/Twist"](linear=self.vec(v, 0.0, 0.0), angular=self.vec(0.0, 0.0, w))

    def occupancy_grid(self, t: float, data: LogData) -> Any:
        T = self.T
        g = data.map
        assert g is not None
        cells = (
            np.where(np.isfinite(g.occupancy), np.round(g.occupancy * 100), -1).astype(np.int8).reshape(-1)
        )
        info = T["nav_msgs/msg/MapMetaData"](
            map_load_time=self.time(t),
            resolution=g.resolution,
            width=g.width,
            height=g.height,
            origin=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=g.origin[0], y=g.origin[1], z=0.0),
                orientation=self.quat(g.origin[2]),
            ),
        )
        return T["nav_msgs/msg/OccupancyGrid"](header=self.header(t, "map"), info=info, data=cells)


def _events(data: LogData, m: _Msgs) -> Iterator[tuple[float, str, Any]]:
    """(time, topic, message) for every message, in time order."""
    ev: list[tuple[float, int, str, int]] = []
    o = data.odometry
    ev += [(float(t), 1, "/odom", i) for i, t in enumerate(o.t)]
    s = data.scans
    if s is not None:
        ev += [(float(t), 2, "/scan", i) for i, t in enumerate(s.t)]
    r = data.reference
    if r is not None:
        ev += [(float(t), 3, "/ground_truth", i) for i, t in enumerate(r.t)]
    c = data.cmd_vel
    if c is not None:
        ev += [(float(t), 4, "/cmd_vel", i) for i, t in enumerate(c.t)]
    ev.sort()
    t0 = ev[0][0] if ev else 0.0
    if s is not None:
        yield t0, "/tf_static", m.tf_static(t0, s.mount)
    if data.map is not None:
        yield t0, "/map", m.occupancy_grid(t0, data)
    v = o.v if o.v is not None else np.full(len(o), np.nan)
    w = o.w if o.w is not None else np.full(len(o), np.nan)
    da = float(s.angles[1] - s.angles[0]) if s is not None and s.n_beams > 1 else 0.0
    for t, _, topic, i in ev:
        if topic == "/odom":
            yield t, topic, m.odometry(t, o.x[i], o.y[i], o.theta[i], v[i], w[i], "odom", "base_link")
        elif topic == "/scan":
            assert s is not None
            yield t, topic, m.scan(t, s.ranges[i], float(s.angles[0]), da, s.range_min, s.range_max)
        elif topic == "/ground_truth":
            assert r is not None
            yield t, topic, m.odometry(t, r.x[i], r.y[i], r.theta[i], math.nan, math.nan, "map", "base_link")
        else:
            assert c is not None
            yield t, topic, m.twist(c.v[i], c.w[i])


TYPES = {
    "/odom": "nav_msgs/msg/Odometry",
    "/scan": "sensor_msgs/msg/LaserScan",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/ground_truth": "nav_msgs/msg/Odometry",
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/map": "nav_msgs/msg/OccupancyGrid",
}


def write_bag(data: LogData, path: Path, kind: str) -> None:
    """Write ``data`` to ``path`` as one of :data:`BAG_KINDS`; the path must not exist."""
    if kind not in BAG_KINDS:
        raise BadInputError(
            path, f"--format {kind}", f"unknown bag kind; expected one of {', '.join(BAG_KINDS)}"
        )
    if data.scans is not None and data.scans.n_beams > 1:
        inc = np.diff(data.scans.angles)
        if not np.allclose(inc, inc[0], atol=1e-9):
            raise BadInputError(path, None, "beam angles are not evenly spaced: a LaserScan cannot hold them")
    if path.exists():
        raise BadInputError(path, None, "already exists; refusing to overwrite")
    ros1 = kind == "ros1"
    ts = _typestore(ros1)
    m = _Msgs(ts, ros1)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
    try:
        target = tmpdir / ("bag.bag" if ros1 else "bag")
        if ros1:
            writer: Any = Ros1Writer(target)
        else:
            plugin = StoragePlugin.SQLITE3 if kind == "ros2-sqlite3" else StoragePlugin.MCAP
            writer = Ros2Writer(target, version=9, storage_plugin=plugin)
        conns: dict[str, Any] = {}
        serialize = ts.serialize_ros1 if ros1 else ts.serialize_cdr
        with writer:
            for t, topic, msg in _events(data, m):
                if topic not in conns:
                    extra = {"latching": 1} if ros1 and topic in ("/tf_static", "/map") else {}
                    conns[topic] = writer.add_connection(topic, TYPES[topic], typestore=ts, **extra)
                writer.write(conns[topic], round(t * 1e9), serialize(msg, TYPES[topic]))
        if kind == "mcap":
            (mcap_file,) = target.glob("*.mcap")
            os.replace(mcap_file, path)
        else:
            os.replace(target, path)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
