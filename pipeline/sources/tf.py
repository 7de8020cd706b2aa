"""A small transform tree: static edges collected from /tf_static and /tf, chained in 3-D."""

from __future__ import annotations

from collections import deque

import numpy as np


def transform_matrix(t: tuple[float, float, float], q: tuple[float, float, float, float]) -> np.ndarray:
    """4x4 homogeneous matrix of a translation and a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    n = x * x + y * y + z * z + w * w
    s = 2.0 / n if n > 0 else 0.0
    m = np.eye(4)
    m[:3, :3] = [
        [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
        [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
        [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
    ]
    m[:3, 3] = t
    return m


def planar(m: np.ndarray) -> tuple[tuple[float, float, float], bool]:
    """((x, y, yaw), upside_down) of a 3-D transform seen from above."""
    yaw = float(np.arctan2(m[1, 0], m[0, 0]))
    return (float(m[0, 3]), float(m[1, 3]), yaw), bool(m[2, 2] < 0)


class TransformTree:
    """Parent -> child transforms, the first one seen for each edge."""

    def __init__(self) -> None:
        self.edges: dict[tuple[str, str], np.ndarray] = {}

    def add(self, parent: str, child: str, m: np.ndarray) -> None:
        self.edges.setdefault((parent.lstrip("/"), child.lstrip("/")), m)

    def lookup(self, source: str, target: str) -> np.ndarray | None:
        """The pose of ``target`` in ``source``'s frame, by any chain of edges, or None."""
        source, target = source.lstrip("/"), target.lstrip("/")
        if source == target:
            return np.eye(4)
        adj: dict[str, list[tuple[str, np.ndarray]]] = {}
        for (p, c), m in self.edges.items():
            adj.setdefault(p, []).append((c, m))
            adj.setdefault(c, []).append((p, np.linalg.inv(m)))
        seen = {source: np.eye(4)}
        todo = deque([source])
        while todo:
            f = todo.popleft()
            for g, m in adj.get(f, []):
                if g not in seen:
                    seen[g] = seen[f] @ m
                    if g == target:
                        return seen[g]
                    todo.append(g)
        return None
