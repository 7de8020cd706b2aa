"""Ingest throughput against rosbags' own iterate+deserialize rate, and ingest's peak memory.

Generates (once, cached in --dir) a bag of 20,000 LaserScans x 1,080 beams (ranges and
intensities) + 10,000 Odometry messages as ROS 1, ROS 2 sqlite3 and ROS 2 mcap. Then, for
each, in fresh processes, several times: (a) rosbags' AnyReader iterating and deserializing
every message, (b) ``pipeline.stages.ingest.ingest`` on the same bag. Prints the medians, the
ratio (b)/(a) (target >= 0.7), and ingest's peak RSS (target < 600 MB).

    python bench/ingest.py [--dir /tmp/bayeslog-bench] [--repeat 3] [--scans 20000]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

KINDS = ("ros1", "ros2-sqlite3", "ros2-mcap")
BEAMS = 1080


def generate(path: Path, kind: str, n_scans: int, n_odom: int) -> None:
    from rosbags.rosbag1 import Writer as W1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as W2
    from rosbags.typesys import Stores, get_typestore

    ros1 = kind == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    rng = np.random.default_rng(0)
    tmp = path.with_name(path.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.unlink(missing_ok=True)
    if ros1:
        w = W1(tmp)
    else:
        plugin = StoragePlugin.SQLITE3 if kind == "ros2-sqlite3" else StoragePlugin.MCAP
        w = W2(tmp, version=9, storage_plugin=plugin)
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr

    def header(t_ns: int, frame: str, seq: int) -> object:
        stamp = T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        if ros1:
            return T["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id=frame)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    t0 = 1_700_000_000 * 10**9
    V, Q, P = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Point"]
    with w:
        cs = w.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=ts)
        co = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        base = rng.uniform(0.5, 20.0, BEAMS).astype(np.float32)
        events = sorted(
            [(t0 + i * 25_000_000, 0, i) for i in range(n_scans)]
            + [(t0 + i * 50_000_000, 1, i) for i in range(n_odom)]
        )
        for t_ns, kind_i, i in events:
            if kind_i == 0:
                ranges = np.roll(base, i)
                msg = T["sensor_msgs/msg/LaserScan"](
                    header=header(t_ns, "laser", i),
                    angle_min=-2.35619,
                    angle_max=2.35619,
                    angle_increment=4.71239 / (BEAMS - 1),
                    time_increment=0.0,
                    scan_time=0.025,
                    range_min=0.02,
                    range_max=30.0,
                    ranges=ranges,
                    intensities=ranges * 10,
                )
                w.write(cs, t_ns, ser(msg, "sensor_msgs/msg/LaserScan"))
            else:
                th = 0.001 * i
                pose = T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](
                        position=P(x=0.01 * i, y=0.0, z=0.0),
                        orientation=Q(x=0.0, y=0.0, z=np.sin(th / 2), w=np.cos(th / 2)),
                    ),
                    covariance=np.zeros(36),
                )
                twist = T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](
                        linear=V(x=0.2, y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=0.02)
                    ),
                    covariance=np.zeros(36),
                )
                msg = T["nav_msgs/msg/Odometry"](
                    header=header(t_ns, "odom", i), child_frame_id="base_link", pose=pose, twist=twist
                )
                w.write(co, t_ns, ser(msg, "nav_msgs/msg/Odometry"))
    os.replace(tmp, path)


RAW = """
import sys, time
from pathlib import Path
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
t0 = time.perf_counter(); n = 0
with AnyReader([Path(sys.argv[1])], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
    for conn, t, raw in r.messages():
        r.deserialize(raw, conn.msgtype); n += 1
print(n / (time.perf_counter() - t0))
"""

INGEST = """
import sys, time, shutil
from pathlib import Path
from pipeline.stages.ingest import ingest
run = Path(sys.argv[2]); shutil.rmtree(run, ignore_errors=True)
t0 = time.perf_counter()
meta = ingest(Path(sys.argv[1]), run)
dt = time.perf_counter() - t0
n = sum(meta["reader"]["message_counts"].values())
print(n / dt)
"""


def measure_rss(code: str, *args: str) -> tuple[float, float]:
    """(rate, peak RSS MB) of one child, measured with /proc polling-free wait4."""
    proc = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"benchmark child failed with {proc.returncode}")
    return float(out.strip().splitlines()[-1]), usage.ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dir", type=Path, default=Path(tempfile.gettempdir()) / "bayeslog-bench")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scans", type=int, default=20_000)
    ap.add_argument("--odom", type=int, default=10_000)
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    args.dir.mkdir(parents=True, exist_ok=True)
    results = []
    for kind in args.kinds.split(","):
        bag = args.dir / f"bench_{args.scans}_{kind}{'.bag' if kind == 'ros1' else ''}"
        if not bag.exists():
            t0 = time.perf_counter()
            generate(bag, kind, args.scans, args.odom)
            print(f"generated {bag} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        size = sum(p.stat().st_size for p in bag.rglob("*")) if bag.is_dir() else bag.stat().st_size
        raw, ours, rss = [], [], []
        for _ in range(args.repeat):
            raw.append(measure_rss(RAW, str(bag))[0])
            rate, peak = measure_rss(INGEST, str(bag), str(args.dir / f"run_{kind}"))
            ours.append(rate)
            rss.append(peak)
        r = {
            "kind": kind,
            "size_mb": size / 1e6,
            "rosbags_msgs_per_s": statistics.median(raw),
            "ingest_msgs_per_s": statistics.median(ours),
            "ratio": statistics.median(ours) / statistics.median(raw),
            "ingest_peak_rss_mb": statistics.median(rss),
            "runs": args.repeat,
        }
        results.append(r)
        print(
            f"{kind:13s} {r['size_mb']:7.1f} MB  "
            f"rosbags iterate+deserialize {r['rosbags_msgs_per_s']:9.0f} msg/s  "
            f"bayeslog ingest {r['ingest_msgs_per_s']:9.0f} msg/s  ratio {r['ratio']:.2f} (target >= 0.70)  "
            f"peak RSS {r['ingest_peak_rss_mb']:.0f} MB (target < 600)"
        )
    if args.json:
        print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
