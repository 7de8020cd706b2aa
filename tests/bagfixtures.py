"""Bags written with rosbags' own writers, message by message, for the reader tests."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

KINDS = ("ros1", "ros2-sqlite3", "ros2-mcap", "mcap")


class BagFixture:
    """Collects (topic, type, time, message) and writes them as any bag kind."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.ros1 = kind == "ros1"
        ts = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        if self.ros1:
            ts.register(
                get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
            )
        self.ts = ts
        self.T = ts.types
        self.items: list[tuple[str, str, int, Any]] = []
        self.seq = 0

    def stamp(self, t: float) -> Any:
        ns = round(t * 1e9)
        return self.T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)

    def header(self, t: float, frame: str) -> Any:
        self.seq += 1
        if self.ros1:
            return self.T["std_msgs/msg/Header"](seq=self.seq, stamp=self.stamp(t), frame_id=frame)
        return self.T["std_msgs/msg/Header"](stamp=self.stamp(t), frame_id=frame)

    def quat(self, yaw: float) -> Any:
        return self.T["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))
        )

    def add(self, topic: str, msgtype: str, t: float, msg: Any) -> None:
        self.items.append((topic, msgtype, round(t * 1e9), msg))

    def odom(
        self,
        topic: str,
        t: float,
        x: float,
        y: float,
        yaw: float,
        v: float = 0.0,
        w: float = 0.0,
        child: str = "base_link",
    ) -> None:
        T = self.T
        pose = T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=self.quat(yaw)
            ),
            covariance=np.zeros(36),
        )
        V = T["geometry_msgs/msg/Vector3"]
        twist = T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=V(x=v, y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=w)),
            covariance=np.zeros(36),
        )
        self.add(
            topic,
            "nav_msgs/msg/Odometry",
            t,
            T["nav_msgs/msg/Odometry"](
                header=self.header(t, "odom"), child_frame_id=child, pose=pose, twist=twist
            ),
        )

    def scan(
        self,
        topic: str,
        t: float,
        ranges: np.ndarray,
        a0: float,
        da: float,
        rmin: float = 0.1,
        rmax: float = 10.0,
        frame: str = "laser",
    ) -> None:
        n = len(ranges)
        msg = self.T["sensor_msgs/msg/LaserScan"](
            header=self.header(t, frame),
            angle_min=a0,
            angle_max=a0 + da * (n - 1),
            angle_increment=da,
            time_increment=0.0,
            scan_time=0.1,
            range_min=rmin,
            range_max=rmax,
            ranges=np.asarray(ranges, np.float32),
            intensities=np.zeros(0, np.float32),
        )
        self.add(topic, "sensor_msgs/msg/LaserScan", t, msg)

    def tf(self, topic: str, t: float, edges: list[tuple[str, str, tuple[float, float, float], Any]]) -> None:
        T = self.T
        trs = [
            T["geometry_msgs/msg/TransformStamped"](
                header=self.header(t, parent),
                child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]), rotation=q
                ),
            )
            for parent, child, xyz, q in edges
        ]
        self.add(topic, "tf2_msgs/msg/TFMessage", t, T["tf2_msgs/msg/TFMessage"](transforms=trs))

    def write(self, path: Path) -> Path:
        ser = self.ts.serialize_ros1 if self.ros1 else self.ts.serialize_cdr
        if self.ros1:
            w: Any = Ros1Writer(path)
        else:
            plugin = StoragePlugin.SQLITE3 if self.kind == "ros2-sqlite3" else StoragePlugin.MCAP
            w = Ros2Writer(
                path if self.kind != "mcap" else path.with_suffix(".d"), version=9, storage_plugin=plugin
            )
        conns: dict[str, Any] = {}
        with w:
            for topic, msgtype, t_ns, msg in sorted(self.items, key=lambda e: e[2]):
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, msgtype, typestore=self.ts)
                w.write(conns[topic], t_ns, ser(msg, msgtype))
        if self.kind == "mcap":
            (f,) = path.with_suffix(".d").glob("*.mcap")
            f.rename(path)
        return path


def suffix(kind: str) -> str:
    return {"ros1": "x.bag", "ros2-sqlite3": "x_db", "ros2-mcap": "x_mcapdir", "mcap": "x.mcap"}[kind]


def pose_stamped(b: BagFixture, topic: str, t: float, x: float, y: float, yaw: float) -> None:
    T = b.T
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=b.quat(yaw)
    )
    b.add(
        topic,
        "geometry_msgs/msg/PoseStamped",
        t,
        T["geometry_msgs/msg/PoseStamped"](header=b.header(t, "map"), pose=pose),
    )


def twist_stamped(b: BagFixture, topic: str, t: float, v: float, w: float) -> None:
    T = b.T
    V = T["geometry_msgs/msg/Vector3"]
    tw = T["geometry_msgs/msg/Twist"](linear=V(x=v, y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=w))
    b.add(
        topic,
        "geometry_msgs/msg/TwistStamped",
        t,
        T["geometry_msgs/msg/TwistStamped"](header=b.header(t, "base_link"), twist=tw),
    )


def occupancy_grid(
    b: BagFixture, topic: str, t: float, cells: np.ndarray, resolution: float, origin: tuple[float, float]
) -> None:
    T = b.T
    h, w = cells.shape
    info = T["nav_msgs/msg/MapMetaData"](
        map_load_time=b.stamp(t),
        resolution=resolution,
        width=w,
        height=h,
        origin=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=origin[0], y=origin[1], z=0.0), orientation=b.quat(0.0)
        ),
    )
    msg = T["nav_msgs/msg/OccupancyGrid"](
        header=b.header(t, "map"), info=info, data=cells.astype(np.int8).reshape(-1)
    )
    b.add(topic, "nav_msgs/msg/OccupancyGrid", t, msg)


def joint_state(b: BagFixture, topic: str, t: float, names: list[str], positions: list[float]) -> None:
    T = b.T
    msg = T["sensor_msgs/msg/JointState"](
        header=b.header(t, ""),
        name=names,
        position=np.asarray(positions, dtype=np.float64),
        velocity=np.zeros(0),
        effort=np.zeros(0),
    )
    b.add(topic, "sensor_msgs/msg/JointState", t, msg)


def pose_with_covariance_stamped(b: BagFixture, topic: str, t: float, x: float, y: float, yaw: float) -> None:
    """What nav2's amcl publishes on /amcl_pose."""
    T = b.T
    pose = T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=b.quat(yaw)),
        covariance=np.eye(6).reshape(-1) * 0.01,
    )
    b.add(topic, "geometry_msgs/msg/PoseWithCovarianceStamped", t,
          T["geometry_msgs/msg/PoseWithCovarianceStamped"](header=b.header(t, "map"), pose=pose))
