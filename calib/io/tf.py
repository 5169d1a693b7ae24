"""Static transforms (tf_static) from a log, chained into every connected frame pair.

A TransformStamped with ``header.frame_id = a`` and ``child_frame_id = b`` is T_a_b (p_a = T_a_b @ p_b),
formats.md §6. The result holds the direct edges and every chain through the tree, both directions,
so ``tfs[("cam_optical", "velo_link")]`` is a prior T_cam_lidar whenever both frames are in one tree.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from calib.geometry.se3 import R_from_quat_xyzw, invert, make_T
from calib.io.log import TF_MESSAGE, Log


def _frame(name: str) -> str:
    return str(name).lstrip("/")  # ROS1 frames often carry a leading slash


def transform_to_T(transform: Any) -> np.ndarray:
    """geometry_msgs/Transform -> 4x4 float64."""
    t, q = transform.translation, transform.rotation
    R = R_from_quat_xyzw(np.array([q.x, q.y, q.z, q.w], dtype=np.float64))
    return make_T(R, np.array([t.x, t.y, t.z], dtype=np.float64))


def chain_transforms(edges: dict[tuple[str, str], np.ndarray]) -> dict[tuple[str, str], np.ndarray]:
    """All T_a_b for frames a != b connected through ``edges`` (which map (parent, child) -> T_parent_child)."""
    graph: dict[str, list[tuple[str, np.ndarray]]] = {}
    for (a, b), T in edges.items():
        graph.setdefault(a, []).append((b, T))  # p_a = T_a_b p_b
        graph.setdefault(b, []).append((a, invert(T)))
    out: dict[tuple[str, str], np.ndarray] = {}
    for root in graph:
        seen = {root: np.eye(4)}
        queue = deque([root])
        while queue:
            a = queue.popleft()
            for b, T_a_b in graph[a]:
                if b not in seen:
                    seen[b] = seen[a] @ T_a_b  # T_root_b = T_root_a T_a_b
                    queue.append(b)
        for b, T in seen.items():
            if b != root:
                out[(root, b)] = T
    return out


def read_static_edges(log: Log) -> dict[tuple[str, str], np.ndarray]:
    """The transforms exactly as published on ``*tf_static`` TFMessage topics (later ones override)."""
    topics = [t for t in log.topics_of_type(TF_MESSAGE) if t.rstrip("/").endswith("tf_static")]
    edges: dict[tuple[str, str], np.ndarray] = {}
    for topic, _log_ns, raw in log.raw_messages(topics):
        msg = log.decode(topic, raw)
        for ts in msg.transforms:
            edges[(_frame(ts.header.frame_id), _frame(ts.child_frame_id))] = transform_to_T(ts.transform)
    return edges


def read_static_transforms(log: Log) -> dict[tuple[str, str], np.ndarray]:
    """``{(parent, child): T_parent_child (4, 4)}`` from tf_static, chained: every connected pair, both ways.

    Empty when the log has no tf_static.
    """
    return chain_transforms(read_static_edges(log))
