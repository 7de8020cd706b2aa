"""ROS 1 bags, ROS 2 bags (sqlite3 or mcap storage) and bare ``.mcap``/``.db3`` files.

Everything is read through rosbags' ``AnyReader``. A ROS 1 bag whose index rosbags cannot
read is walked chunk by chunk instead (:mod:`pipeline.sources.ros1_chunks`), and an MCAP file
(bare, or a ROS 2 bag's) whose summary it cannot read is walked record by record
(:mod:`pipeline.sources.mcap_stream`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.msg import normalize_msgtype

from pipeline.errors import AmbiguousTopicError, BadInputError
from pipeline.sources.base import LogInfo, ReadOptions, ReadReport, StreamInfo
from pipeline.sources.builder import BeamGeometry, LogBuilder, Where, where_text
from pipeline.sources.fastcdr import (
    RawOdometry,
    RawScan,
    ScanLayout,
    decode_cdr,
    decode_odometry_cdr,
    decode_odometry_ros1,
    decode_ros1,
)
from pipeline.sources.mcap_stream import RecordWalk, walk_records
from pipeline.sources.ros1_chunks import ChunkWalk, walk_chunks
from pipeline.sources.tf import TransformTree, planar, transform_matrix
from pipeline.types import GridMap

LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
REFERENCE_TYPES = (ODOMETRY, POSE_STAMPED, POSE_COV_STAMPED)
#: Topic names taken as ground truth without being asked (Stage, Gazebo and common habits).
REFERENCE_NAMES = ("/ground_truth", "/base_pose_ground_truth", "/groundtruth", "/reference", "/gt_pose")


@dataclass
class Conn:
    topic: str
    msgtype: str
    count: int


class _Bag:
    """Raw messages from a bag, whichever way it has to be read.

    rosbags first; when it cannot open the file, a ROS 1 bag is walked chunk by chunk and
    an MCAP file is streamed record by record, so that a bad index costs nothing and a
    cut file costs only what is missing (``damage`` says what that is).
    """

    def __init__(self, path: Path, *, skip_bad: bool) -> None:
        self.path = path
        self.skip_bad = skip_bad
        self.read_by = "rosbags"
        self.walk: ChunkWalk | None = None
        self.index_problem: str | None = None
        self.damage: str | None = None
        #: where the damage is (e.g. "byte 902205"), when the reader can say
        self.damage_at: str | None = None
        self.mcap_walk: RecordWalk | None = None
        self.reader: AnyReader | None = None
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self._mcap: Path | None = None
        self._ts = get_typestore(Stores.ROS2_HUMBLE)
        try:
            self.reader = AnyReader([path], default_typestore=self._ts)
            self.reader.open()
        except Exception as err:  # rosbags raises AssertionError, ReaderError, sqlite errors...
            self.reader = None
            self.index_problem = _describe(err)
            if _is_ros1(path):
                self._open_by_chunks()
                return
            mcap_file = _mcap_file(path)
            if mcap_file is None:
                meta = path / "metadata.yaml"
                if isinstance(err, UnicodeDecodeError) and meta.is_file():
                    raise BadInputError(meta, f"byte {err.start}", "not UTF-8 text; expected the ROS 2 bag's "
                                        "YAML metadata (rewrite it with `ros2 bag reindex`)") from err
                raise BadInputError(path, None, f"cannot open as a bag: {_describe(err)}") from err
            self._open_mcap_stream(mcap_file)
            return
        self.connections = [Conn(c.topic, c.msgtype, c.msgcount) for c in self.reader.connections]
        self.start_ns, self.end_ns = self.reader.start_time, self.reader.end_time

    def _open_by_chunks(self) -> None:
        self.read_by = "chunk walk"
        walk = ChunkWalk()
        ros1 = get_typestore(Stores.ROS1_NOETIC)
        t0 = t1 = None
        for _conn, t, _raw in walk_chunks(self.path, walk):
            t0 = t if t0 is None else t0
            t1 = t
        self.start_ns, self.end_ns = t0, t1
        types: dict[str, Any] = {}
        for c in walk.connections.values():
            if c.msgdef:
                types.update(get_types_from_msg(c.msgdef, normalize_msgtype(c.msgtype)))
        ros1.register(types)
        self._ts = ros1
        self.walk = walk
        if walk.truncated:
            self.damage = f"{walk.truncated}; {walk.chunks_read} of {walk.chunk_count} chunks read whole" + (
                "; the cut chunk's complete messages kept" if walk.messages_lost_in_cut_chunk else ""
            )
        self.connections = [
            Conn(c.topic, normalize_msgtype(c.msgtype), c.count) for c in walk.connections.values()
        ]

    def _open_mcap_stream(self, mcap_file: Path) -> None:
        self.read_by = "mcap stream"
        self._mcap = mcap_file
        walk = RecordWalk()
        counts: dict[tuple[str, str], int] = {}
        types: dict[str, Any] = {}
        t0 = t1 = None
        for message in walk_records(mcap_file, walk):
            schema = message.channel.schema
            name = schema.name if schema is not None else ""
            key = (message.channel.topic, name)
            if key not in counts and schema is not None and schema.encoding == "ros2msg":
                types.update(get_types_from_msg(schema.data.decode(), name))
            counts[key] = counts.get(key, 0) + 1
            t0 = message.log_time if t0 is None else min(t0, message.log_time)
            t1 = message.log_time if t1 is None else max(t1, message.log_time)
        self.mcap_walk = walk
        self.damage = walk.damage
        self.damage_at = walk.damage_at
        if self.damage is not None and self.path.is_dir():
            self.damage_at = f"{mcap_file.name}, {walk.damage_at}"
            self.damage += _metadata_total(self.path, walk.messages_read)
        ts = get_typestore(Stores.ROS2_HUMBLE)
        ts.register({k: v for k, v in types.items() if k not in ts.fielddefs})
        self._ts = ts
        self.start_ns, self.end_ns = t0, t1
        self.connections = [Conn(topic, typ, n) for (topic, typ), n in counts.items()]

    def close(self) -> None:
        if self.reader is not None:
            self.reader.close()

    def messages(self, topics: set[str]) -> Iterator[tuple[str, str, int, Any]]:
        """(topic, msgtype, bag time ns, (deserialize, raw)) in time order."""
        if self.reader is not None:
            conns = [c for c in self.reader.connections if c.topic in topics]
            deserialize = self.reader.deserialize
            for conn, t, raw in self.reader.messages(connections=conns):
                yield conn.topic, conn.msgtype, t, (deserialize, raw, self.reader.is2)
            return
        if self._mcap is not None:
            ts = self._ts
            for message in walk_records(self._mcap, RecordWalk()):
                channel = message.channel
                if channel.topic in topics and channel.schema is not None:
                    yield (
                        channel.topic,
                        channel.schema.name,
                        message.log_time,
                        (ts.deserialize_cdr, message.data, True),
                    )
            return
        walk = ChunkWalk()
        ts = self._ts
        for rconn, t, raw in walk_chunks(self.path, walk):
            if rconn.topic in topics:
                yield rconn.topic, normalize_msgtype(rconn.msgtype), t, (ts.deserialize_ros1, raw, False)


def _mcap_file(path: Path) -> Path | None:
    """The MCAP file behind a path (a bare .mcap, or the one inside a ROS 2 bag folder)."""
    if path.is_dir():
        files = sorted(path.glob("*.mcap"))
        return files[0] if len(files) == 1 else None
    with open(path, "rb") as f:
        return path if f.read(8) == b"\x89MCAP0\r\n" else None


def _metadata_total(folder: Path, recovered: int) -> str:
    """'; N of M messages recovered' with M from a ROS 2 bag's metadata.yaml, or '' if it says none."""
    from ruamel.yaml import YAML

    try:
        info = YAML(typ="safe").load((folder / "metadata.yaml").read_text())
        total = int(info["rosbag2_bagfile_information"]["message_count"])
    except Exception:  # a damaged metadata.yaml only costs this count, not the recovery
        return ""
    return f"; {recovered} of the {total} messages in metadata.yaml read, {total - recovered} lost"


def _is_ros1(path: Path) -> bool:
    if path.is_dir():
        return False
    with open(path, "rb") as f:
        return f.read(13) == b"#ROSBAG V2.0\n"


def _describe(err: BaseException) -> str:
    text = str(err).strip().splitlines()[0] if str(err).strip() else ""
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def _yaw(q: tuple[float, float, float, float]) -> float:
    """Heading of a quaternion (x, y, z, w); scalar math, as this runs once per message."""
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _wheel_joints(path: Path, names: list[str], options: ReadOptions, where: Where) -> tuple[int, int]:
    """Indices of the left and right wheel joints: named by option, or the joints whose
    names contain 'left' and 'right' (preferring ones that also say 'wheel')."""

    def pick(side: str, chosen: str | None) -> int:
        if chosen is not None:
            if chosen not in names:
                raise BadInputError(
                    path, where_text(where), f"no joint {chosen!r}; the JointState has {', '.join(names)}"
                )
            return names.index(chosen)
        c = [i for i, n in enumerate(names) if side in n.lower()]
        wheel = [i for i in c if "wheel" in names[i].lower()]
        c = wheel or c
        if len(c) != 1:
            raise BadInputError(
                path,
                where_text(where),
                f"cannot tell the {side} wheel among joints {', '.join(names)}; name it with --{side}-joint",
            )
        return c[0]

    return pick("left", options.left_joint), pick("right", options.right_joint)


def _stamp(header: Any, bag_ns: int) -> float:
    s = header.stamp
    if s.sec == 0 and s.nanosec == 0:
        return bag_ns * 1e-9
    return s.sec + s.nanosec * 1e-9


@dataclass
class Selection:
    """Which topic plays which role, and why."""

    topics: dict[str, str]
    why: dict[str, str]
    odom_from_tf: bool


def select_topics(path: Path, conns: list[Conn], options: ReadOptions) -> Selection:
    """Find the streams by message type; two candidates for a role is an error."""
    by_type: dict[str, list[str]] = {}
    for c in conns:
        by_type.setdefault(c.msgtype, []).append(c.topic)
    types = {c.topic: c.msgtype for c in conns}
    topics: dict[str, str] = {}
    why: dict[str, str] = {}

    def named(role: str, topic: str, allowed: tuple[str, ...], option: str) -> None:
        if topic not in types:
            raise BadInputError(
                path, f"{option} {topic}", f"no such topic; the log has {', '.join(sorted(types))}"
            )
        if types[topic] not in allowed:
            raise BadInputError(
                path, f"topic {topic}", f"{role} must be {' or '.join(allowed)}, found {types[topic]}"
            )
        topics[role] = topic
        why[role] = f"chosen with {option}"

    if options.reference_topic:
        named("reference", options.reference_topic, REFERENCE_TYPES, "--reference-topic")
    else:
        for name in REFERENCE_NAMES:
            if types.get(name) in REFERENCE_TYPES:
                topics["reference"], why["reference"] = name, f"named {name}: taken as ground truth"
                break

    if options.estimate_topic:
        named("estimate", options.estimate_topic, REFERENCE_TYPES, "--estimate-topic")
        if topics.get("reference") == options.estimate_topic:
            raise BadInputError(path, f"--estimate-topic {options.estimate_topic}",
                                "is the reference too; an estimate is scored against a different stream")

    if options.scan_topic:
        named("scans", options.scan_topic, (LASER_SCAN,), "--scan-topic")
    else:
        cands = by_type.get(LASER_SCAN, [])
        if len(cands) > 1:
            raise AmbiguousTopicError(path, "scan", cands, "--scan-topic")
        if cands:
            topics["scans"], why["scans"] = cands[0], "the only sensor_msgs/LaserScan topic"

    odom_from_tf = False
    if options.wheel_radius is not None or options.wheel_separation is not None:
        # Wheel geometry given: odometry from the wheel encoders (JointState positions).
        if options.wheel_radius is None or options.wheel_separation is None:
            raise BadInputError(
                path, None, "encoder odometry needs both --wheel-radius and --wheel-separation"
            )
        if options.odom_topic:
            named("joint_states", options.odom_topic, (JOINT_STATE,), "--odom-topic")
        else:
            cands = by_type.get(JOINT_STATE, [])
            if not cands:
                raise BadInputError(
                    path, None, "wheel geometry given, but the log has no sensor_msgs/JointState topic"
                )
            if len(cands) > 1:
                raise AmbiguousTopicError(path, "joint state", cands, "--odom-topic")
            topics["joint_states"] = cands[0]
        why["joint_states"] = "wheel encoders: odometry by differential drive"
    elif options.odom_topic:
        named("odometry", options.odom_topic, (ODOMETRY,), "--odom-topic")
    else:
        cands = [t for t in by_type.get(ODOMETRY, []) if t not in (topics.get("reference"), topics.get("estimate"))]
        if len(cands) > 1:
            raise AmbiguousTopicError(path, "odometry", cands, "--odom-topic")
        if cands:
            topics["odometry"], why["odometry"] = cands[0], "the only nav_msgs/Odometry topic"
        elif by_type.get(TF_MESSAGE):
            odom_from_tf = True
            why["odometry"] = "no Odometry topic: odom -> base transforms from /tf"

    tfs = [t for t in by_type.get(TF_MESSAGE, []) if t.rstrip("/").endswith(("tf", "tf_static"))]
    if tfs:
        topics["tf"] = ",".join(sorted(tfs))
        why["tf"] = "laser mount pose" + (" and odometry" if odom_from_tf else "")

    if options.cmd_vel_topic:
        named("cmd_vel", options.cmd_vel_topic, (TWIST, TWIST_STAMPED), "--cmd-vel-topic")
    else:
        cands = by_type.get(TWIST, []) + by_type.get(TWIST_STAMPED, [])
        if len(cands) > 1:
            cands = [t for t in cands if t.rstrip("/").endswith("cmd_vel")] or cands
        if len(cands) > 1:
            raise AmbiguousTopicError(path, "velocity command", cands, "--cmd-vel-topic")
        if cands:
            topics["cmd_vel"], why["cmd_vel"] = cands[0], "velocity commands (Twist) for the velocity model"

    maps = by_type.get(OCCUPANCY_GRID, [])
    if maps:
        pick = "/map" if "/map" in maps else maps[0]
        topics["map"] = pick
        why["map"] = "nav_msgs/OccupancyGrid" + (f" (of {', '.join(maps)})" if len(maps) > 1 else "")
    return Selection(topics, why, odom_from_tf)


#: ``info`` reads this many /tf messages (besides every /tf_static) for the laser mount.
INFO_TF_MESSAGES = 50


class RosbagReader:
    """ROS 1 / ROS 2 / MCAP reader."""

    def __init__(self, path: Path, format: str) -> None:
        self.path = path
        self.format = format

    def info(self, options: ReadOptions) -> LogInfo:
        bag = _Bag(self.path, skip_bad=True)
        try:
            sel = select_topics(self.path, bag.connections, options)
        finally:
            bag.close()
        role_of = {}
        for role, topic in sel.topics.items():
            for t in topic.split(","):
                role_of[t] = role
        streams = [
            StreamInfo(
                c.topic,
                c.msgtype,
                c.count,
                role_of.get(c.topic),
                sel.why.get(role_of.get(c.topic, ""), "not used"),
            )
            for c in sorted(bag.connections, key=lambda c: c.topic)
        ]
        roles = {r: t for r, t in sel.topics.items()}
        if sel.odom_from_tf:
            roles["odometry"] = "tf (odom -> base)"
        if "joint_states" in roles:
            roles["odometry"] = f"{roles.pop('joint_states')} (wheel encoders, differential drive)"
        info = LogInfo(
            str(self.path),
            self.format,
            bag.start_ns * 1e-9 if bag.start_ns is not None else None,
            bag.end_ns * 1e-9 if bag.end_ns is not None else None,
            "epoch" if (bag.start_ns or 0) > 1e17 else "log_start",
            streams,
            roles,
        )
        if bag.index_problem:
            info.notes.append(f"rosbags could not open it ({bag.index_problem}); read by {bag.read_by}")
        if bag.damage:
            info.notes.append(f"file is damaged: {bag.damage}")
        self._frames(sel, options, info)
        return info

    def _frames(self, sel: Any, options: ReadOptions, info: LogInfo) -> None:
        """The frames of the first scan and odometry message and the laser's mount on the base,
        from the transforms up to then (static ones, and the first INFO_TF_MESSAGES of /tf)."""
        wanted = {sel.topics[r] for r in ("scans", "odometry") if r in sel.topics}
        tf_topics = {t for t in sel.topics.get("tf", "").split(",") if t}
        if "scans" not in sel.topics:
            return
        frames: dict[str, str] = {}
        tree = TransformTree()
        bag = _Bag(self.path, skip_bad=True)
        dynamic = 0
        try:
            for topic, msgtype, _t, (deserialize, raw, _cdr) in bag.messages(wanted | tf_topics):
                try:
                    msg = deserialize(raw, msgtype)
                except Exception:  # a summary: an undecodable message is ingest's to report
                    continue
                if topic in tf_topics:
                    static = topic.rstrip("/").endswith("tf_static")
                    dynamic += not static
                    for tr in msg.transforms:
                        tt, q = tr.transform.translation, tr.transform.rotation
                        tree.add(tr.header.frame_id.lstrip("/"), tr.child_frame_id.lstrip("/"),
                                 transform_matrix((tt.x, tt.y, tt.z), (q.x, q.y, q.z, q.w)))
                elif topic == sel.topics.get("scans"):
                    frames.setdefault("laser", msg.header.frame_id.lstrip("/"))
                elif hasattr(msg, "child_frame_id"):
                    frames.setdefault("odom", msg.header.frame_id.lstrip("/"))
                    frames.setdefault("base", msg.child_frame_id.lstrip("/"))
                if len(frames) >= (3 if "odometry" in sel.topics else 1) and (not tf_topics or dynamic >= INFO_TF_MESSAGES):
                    break
        finally:
            bag.close()
        if options.base_frame:
            frames["base"] = options.base_frame
        info.frames = frames
        base, laser = frames.get("base", "base_link"), frames.get("laser")
        m = tree.lookup(base, laser) if laser else None
        if m is None:
            if laser:
                info.notes.append(f"no transform from {base} to {laser}: the laser mount will be taken as identity")
            return
        (mx, my, myaw), flipped = planar(m)
        info.laser_mount = (mx, my, myaw)
        if flipped:
            info.notes.append(f"{laser} is mounted upside down: ingest mirrors the beam angles")

    def read(self, builder: LogBuilder, options: ReadOptions) -> ReadReport:
        bag = _Bag(self.path, skip_bad=options.skip_bad)
        try:
            return self._read(bag, builder, options)
        finally:
            bag.close()

    def _read(self, bag: _Bag, builder: LogBuilder, options: ReadOptions) -> ReadReport:
        if bag.damage is not None and not options.skip_bad:
            what = "file" if bag.mcap_walk is not None else "bag"
            raise BadInputError(
                self.path,
                bag.damage_at,
                f"{what} is cut short or damaged ({bag.damage}); "
                "--skip-bad recovers the messages before the damage",
            )
        sel = select_topics(self.path, bag.connections, options)
        role_by_topic: dict[str, str] = {}
        for role, topic in sel.topics.items():
            for t in topic.split(","):
                role_by_topic[t] = role
        builder.reference_expected = "reference" in sel.topics
        counts = {c.topic: c.count for c in bag.connections}
        if "scans" in sel.topics:
            builder.reserve_scans(counts.get(sel.topics["scans"], 0))
        tree = TransformTree()
        tf_odom: dict[tuple[str, str], list[tuple[float, float, float, float]]] = {}
        wheels: list[tuple[float, float, float]] = []
        wheel_index: tuple[int, int] | None = None
        frames: dict[str, str] = {}
        zero_stamps = 0
        handlers = _Handlers(builder, frames)
        index = 0
        topic = ""
        layout: ScanLayout | None = None
        layout_geometry: BeamGeometry | None = None
        add_scan = builder.add_scan
        try:
            for index, (topic, msgtype, t_ns, (deserialize, raw, is_cdr)) in enumerate(
                bag.messages(set(role_by_topic))
            ):
                where: Where = (index, topic)
                if not index & 1023:
                    builder.tick(index)
                role = role_by_topic[topic]
                if role == "scans":
                    # The common case first: a scan laid out like the previous one.
                    hit = layout.match(raw) if layout is not None else None
                    if hit is not None and layout_geometry is not None:
                        sec, nanosec, ranges = hit
                        if sec == 0 and nanosec == 0:
                            zero_stamps += 1
                            t_scan = t_ns * 1e-9
                        else:
                            t_scan = sec + nanosec * 1e-9
                        add_scan(t_scan, ranges, layout_geometry, where=where)
                        continue
                    try:
                        fast = decode_cdr(raw) if is_cdr else decode_ros1(raw)
                    except (ValueError, struct.error):
                        fast = None  # not the layout the fast path knows: rosbags decides
                    if fast is not None:
                        zero_stamps += handlers.raw_scan(fast, t_ns, where, options)
                        layout_geometry = handlers.geometry
                        layout = ScanLayout(raw, cdr=is_cdr) if layout_geometry is not None else None
                        continue
                elif role == "odometry":
                    try:
                        fast_odom = decode_odometry_cdr(raw) if is_cdr else decode_odometry_ros1(raw)
                    except (ValueError, struct.error):
                        fast_odom = None
                    if fast_odom is not None:
                        handlers.raw_odometry(fast_odom, t_ns, where)
                        continue
                try:
                    msg = deserialize(raw, msgtype)
                except Exception as err:
                    builder.bad(
                        where, f"cannot decode {msgtype}: {_describe(err)}", kind="undecodable message"
                    )
                    continue
                if role == "scans":
                    zero_stamps += handlers.scan(msg, t_ns, where, options)
                elif role == "odometry":
                    handlers.odometry(msg, t_ns, where)
                elif role == "tf":
                    static = topic.rstrip("/").endswith("tf_static")
                    for tr in msg.transforms:
                        parent, child = tr.header.frame_id.lstrip("/"), tr.child_frame_id.lstrip("/")
                        tt, q = tr.transform.translation, tr.transform.rotation
                        if not static and sel.odom_from_tf and (parent in ("odom", options.odom_frame)):
                            tf_odom.setdefault((parent, child), []).append(
                                (
                                    _stamp(tr.header, t_ns),
                                    tt.x,
                                    tt.y,
                                    _yaw((q.x, q.y, q.z, q.w)),
                                )
                            )
                            continue
                        tree.add(parent, child, transform_matrix((tt.x, tt.y, tt.z), (q.x, q.y, q.z, q.w)))
                elif role == "reference":
                    handlers.pose(msg, msgtype, t_ns, where, builder.add_reference)
                elif role == "estimate":
                    handlers.pose(msg, msgtype, t_ns, where, builder.add_estimate)
                elif role == "cmd_vel":
                    handlers.cmd_vel(msg, msgtype, t_ns, where)
                elif role == "map":
                    handlers.map(msg)
                elif role == "joint_states":
                    if wheel_index is None:
                        wheel_index = _wheel_joints(self.path, list(msg.name), options, where)
                    pos = msg.position
                    li, ri = wheel_index
                    if len(pos) <= max(li, ri):
                        builder.bad(
                            where,
                            f"JointState has {len(pos)} positions, expected the wheels at {li} and {ri}",
                        )
                        continue
                    wheels.append((_stamp(msg.header, t_ns), float(pos[li]), float(pos[ri])))
        except BadInputError:
            raise
        except Exception as err:
            problem = f"reading stopped after message {index} ({topic or 'start'}): {_describe(err)}"
            if not options.skip_bad:
                raise BadInputError(
                    self.path, f"message {index + 1}", problem + "; --skip-bad keeps what was read"
                ) from err
            builder.skip(f"message {index + 1}", problem, kind="damaged log")

        report = ReadReport(self.format, topics=dict(sel.topics))
        if bag.read_by != "rosbags":
            self._report_fallback(bag, builder, report)
        if sel.odom_from_tf:
            self._odometry_from_tf(builder, tf_odom, options, frames, report)
        if wheels:
            self._odometry_from_wheels(builder, wheels, options, report)
        base = options.base_frame or frames.get("base") or "base_link"
        frames.setdefault("base", base)
        laser_frame = frames.get("laser", "laser")
        builder.scan_frame = laser_frame
        m = tree.lookup(base, laser_frame)
        if m is None:
            report.notes.append(f"no transform from {base} to {laser_frame}: laser mount taken as identity")
        else:
            (mx, my, myaw), flipped = planar(m)
            builder.mount = (mx, my, myaw)
            if flipped:
                builder.mirror_beams = True
                report.notes.append(f"{laser_frame} is mounted upside down: beam angles mirrored")
        report.frames = frames
        first = builder.first_time
        report.time_base = "epoch" if first is not None and first > 1e8 else "log_start"
        if zero_stamps:
            report.notes.append(f"{zero_stamps} scans had a zero header stamp: bag time used")
        report.extra["message_counts"] = {c.topic: c.count for c in bag.connections}
        return report

    def _report_fallback(self, bag: _Bag, builder: LogBuilder, report: ReadReport) -> None:
        report.extra["read_by"] = bag.read_by
        how = "walking the chunks in order" if bag.read_by == "chunk walk" else "streaming its records"
        report.notes.append(f"rosbags could not open it ({bag.index_problem}); read by {how}")
        if bag.walk is not None:
            report.extra["chunks_read"] = bag.walk.chunks_read
            report.extra["chunk_count"] = bag.walk.chunk_count
        if bag.mcap_walk is not None:
            w = bag.mcap_walk
            report.extra["records_read"] = w.records_read
            report.extra["chunks_read"] = w.chunks_read
            report.extra["messages_read"] = w.messages_read
            if w.data_end and not bag.damage:
                report.notes.append("its data section is whole, up to its end record: no message is missing")
            if bag.damage:
                report.extra["damage_at"] = w.damage_at
                report.extra["chunks_lost"] = w.chunks_lost
                report.extra["messages_from_cut_chunk"] = w.messages_from_cut_chunk
        if bag.damage:
            # an MCAP file read to its data section's end lost chunks, not its tail
            whole_to_end = bag.mcap_walk is not None and bag.mcap_walk.data_end
            builder.skip(
                bag.damage_at or "end of file",
                f"{bag.damage}; {builder.n_scans} scans, {builder.n_odometry} odometry recovered",
                kind="damaged log" if whole_to_end else "truncated",
            )

    @staticmethod
    def _odometry_from_wheels(
        builder: LogBuilder,
        wheels: list[tuple[float, float, float]],
        options: ReadOptions,
        report: ReadReport,
    ) -> None:
        from pipeline.motion.encoders import differential_drive, ticks_to_angle

        w = np.asarray(sorted(wheels))
        left, right = w[:, 1], w[:, 2]
        if options.ticks_per_revolution:
            left, right = (
                ticks_to_angle(left, options.ticks_per_revolution),
                ticks_to_angle(right, options.ticks_per_revolution),
            )
        assert options.wheel_radius is not None and options.wheel_separation is not None
        poses = differential_drive(
            left, right, wheel_radius=options.wheel_radius, wheel_separation=options.wheel_separation
        )
        for i, (t, p) in enumerate(zip(w[:, 0], poses, strict=True)):
            builder.add_odometry(float(t), float(p[0]), float(p[1]), float(p[2]), where=f"joint state {i}")
        report.extra["wheel_encoders"] = {
            "wheel_radius": options.wheel_radius,
            "wheel_separation": options.wheel_separation,
            "ticks_per_revolution": options.ticks_per_revolution,
            "samples": len(wheels),
        }
        report.topics["odometry"] = f"{report.topics.get('joint_states')} (differential drive)"

    @staticmethod
    def _odometry_from_tf(
        builder: LogBuilder,
        tf_odom: dict[tuple[str, str], list[tuple[float, float, float, float]]],
        options: ReadOptions,
        frames: dict[str, str],
        report: ReadReport,
    ) -> None:
        children = {c for (_p, c) in tf_odom}
        base = options.base_frame or next((b for b in ("base_footprint", "base_link") if b in children), None)
        if base is None and len(children) == 1:
            base = next(iter(children))
        if base is None:
            return
        for (parent, child), rows in tf_odom.items():
            if child != base:
                continue
            rows.sort(key=lambda r: r[0])
            for i, (t, x, y, th) in enumerate(rows):
                builder.add_odometry(t, x, y, th, where=f"/tf transform {i} {parent}->{child}")
            frames["odom"], frames["base"] = parent, child
            report.topics["odometry"] = f"/tf {parent}->{child}"


class _Handlers:
    """Message -> builder, one method per message kind."""

    def __init__(self, builder: LogBuilder, frames: dict[str, str]) -> None:
        self.b = builder
        self.frames = frames
        self._geom: BeamGeometry | None = None
        #: The beam geometry of the last scan accepted (None until one is).
        self._geom_key: tuple[float, float, int, float, float] | None = None

    def scan(self, msg: Any, t_ns: int, where: Where, options: ReadOptions) -> int:
        h = msg.header
        return self.raw_scan(
            RawScan(
                h.stamp.sec,
                h.stamp.nanosec,
                h.frame_id,
                msg.angle_min,
                msg.angle_max,
                msg.angle_increment,
                msg.time_increment,
                msg.scan_time,
                msg.range_min,
                msg.range_max,
                msg.ranges,
            ),
            t_ns,
            where,
            options,
        )

    @property
    def geometry(self) -> BeamGeometry | None:
        return self._geom

    def raw_scan(self, m: RawScan, t_ns: int, where: Where, options: ReadOptions) -> int:
        """One scan; returns 1 if its header stamp was zero (bag time used instead)."""
        ranges = m.ranges
        rmax = options.max_range or float(m.range_max)
        key = (m.angle_min, m.angle_increment, ranges.shape[0], m.range_min, rmax)
        if key != self._geom_key:
            if not (0 <= m.range_min < rmax and math.isfinite(rmax)):
                self.b.bad(where, f"range limits [{m.range_min}, {rmax}] are not 0 <= min < max")
                return 0
            self._geom_key = key
            self._geom = BeamGeometry(
                float(m.angle_min), float(m.angle_increment), ranges.shape[0], float(m.range_min), rmax
            )
        assert self._geom is not None
        if "laser" not in self.frames:
            self.frames["laser"] = m.frame_id.lstrip("/")
        zero = m.sec == 0 and m.nanosec == 0
        t = t_ns * 1e-9 if zero else m.sec + m.nanosec * 1e-9
        self.b.add_scan(t, ranges, self._geom, where=where)
        return int(zero)

    def odometry(self, msg: Any, t_ns: int, where: Where) -> None:
        h, p, tw = msg.header, msg.pose.pose, msg.twist.twist
        q = p.orientation
        self.raw_odometry(
            RawOdometry(
                h.stamp.sec,
                h.stamp.nanosec,
                h.frame_id,
                msg.child_frame_id,
                p.position.x,
                p.position.y,
                q.x,
                q.y,
                q.z,
                q.w,
                tw.linear.x,
                tw.angular.z,
            ),
            t_ns,
            where,
        )

    def raw_odometry(self, m: RawOdometry, t_ns: int, where: Where) -> None:
        if "odom" not in self.frames:
            self.frames["odom"] = m.frame_id.lstrip("/")
            self.frames.setdefault("base", m.child_frame_id.lstrip("/"))
        t = t_ns * 1e-9 if m.sec == 0 and m.nanosec == 0 else m.sec + m.nanosec * 1e-9
        self.b.add_odometry(t, m.x, m.y, _yaw((m.qx, m.qy, m.qz, m.qw)), m.v, m.w, where=where)

    def pose(self, msg: Any, msgtype: str, t_ns: int, where: Where, add: Callable[..., None]) -> None:
        """A pose message (Odometry, PoseStamped, PoseWithCovarianceStamped) into ``add``: the
        builder's reference or estimate stream."""
        pose = msg.pose.pose if msgtype != POSE_STAMPED else msg.pose
        q = pose.orientation
        add(
            _stamp(msg.header, t_ns),
            pose.position.x,
            pose.position.y,
            _yaw((q.x, q.y, q.z, q.w)),
            where=where,
        )

    def cmd_vel(self, msg: Any, msgtype: str, t_ns: int, where: Where) -> None:
        if msgtype == TWIST_STAMPED:
            t, tw = _stamp(msg.header, t_ns), msg.twist
        else:
            t, tw = t_ns * 1e-9, msg
        self.b.add_cmd_vel(t, tw.linear.x, tw.angular.z, where=where)

    def map(self, msg: Any) -> None:
        info = msg.info
        data = np.asarray(msg.data, dtype=np.int8).reshape(info.height, info.width).astype(np.float64)
        occ = np.where(data < 0, np.nan, data / 100.0)
        o = info.origin
        yaw = _yaw((o.orientation.x, o.orientation.y, o.orientation.z, o.orientation.w))
        self.b.set_map(GridMap(occ, float(info.resolution), (o.position.x, o.position.y, yaw)))

