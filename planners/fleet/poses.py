"""Poses along a path and their two wire forms: ``nav_msgs/Path`` and a VDA 5050 2.x order.

The one implementation of heading and quaternion: a pose's yaw is the heading of the segment
leaving it (zero-length segments take the next segment's heading), the last pose takes the last
segment's heading or the goal's yaw when one is given. Yaw is in radians in (−π, π], measured
counter-clockwise from +x (REP 103); a quaternion is the rotation about +z.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from planners.problem import InvalidInput

_ZERO_SEGMENT = 1e-12  # metres: a segment shorter than this has no heading


def normalise_yaw(yaw: float) -> float:
    """``yaw`` in (−π, π]."""
    out = math.remainder(float(yaw), 2.0 * math.pi)
    return math.pi if out == -math.pi else out


def quaternion(yaw: np.ndarray | float) -> np.ndarray:
    """``(..., 4)`` quaternions ``x, y, z, w`` of rotations by ``yaw`` about +z."""
    half = 0.5 * np.asarray(yaw, dtype=float)
    zeros = np.zeros_like(half)
    return np.stack([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def yaw_of(q: np.ndarray) -> np.ndarray:
    """Yaw (rotation about +z, in (−π, π]) of ``(..., 4)`` unit quaternions ``x, y, z, w``;
    the inverse of ``quaternion``."""
    x, y, z, w = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    out: np.ndarray = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return out


def headings(path: np.ndarray, goal_yaw: float | None = None) -> np.ndarray:
    """Yaw ``(N,)`` at each point of an ``(N, 2)`` path (see the module docstring).

    A path without any segment of positive length has the goal's yaw everywhere, else 0.
    """
    pts = np.asarray(path, dtype=float).reshape(-1, 2)
    n = len(pts)
    seg = np.diff(pts, axis=0)
    has_heading = np.hypot(seg[:, 0], seg[:, 1]) > _ZERO_SEGMENT
    fallback = 0.0 if goal_yaw is None else normalise_yaw(goal_yaw)
    if not has_heading.any():
        return np.full(n, fallback)
    yaw = np.arctan2(seg[:, 1], seg[:, 0])
    # Strategy: each zero-length segment takes the next segment with a heading (a reversed
    # running minimum of indices), trailing ones the previous (a running maximum).
    idx = np.arange(len(seg))
    nxt = np.minimum.accumulate(np.where(has_heading, idx, len(seg))[::-1])[::-1]
    prev = np.maximum.accumulate(np.where(has_heading, idx, -1))
    pick = np.where(nxt < len(seg), nxt, prev)
    out = np.empty(n)
    out[:-1] = yaw[pick]
    out[-1] = yaw[pick[-1]] if goal_yaw is None else normalise_yaw(goal_yaw)
    return out


def poses(path: np.ndarray, goal_yaw: float | None = None) -> np.ndarray:
    """``(N, 3)`` poses ``x, y, yaw`` of an ``(N, 2)`` path."""
    pts = np.asarray(path, dtype=float).reshape(-1, 2)
    return np.column_stack([pts, headings(pts, goal_yaw)])


def densify(pose_array: np.ndarray, spacing: float, *, max_poses: int) -> np.ndarray:
    """Poses no further apart than ``spacing`` along the path: every segment is cut into equal
    pieces, each new pose with its segment's heading; the vertices keep their own poses.

    Raises ``InvalidInput`` (LIMIT_EXCEEDED) when that would take more than ``max_poses``.
    """
    if not spacing > 0:
        raise InvalidInput(f"pose_spacing must be > 0 m, not {spacing!r}.", field="pose_spacing")
    p = np.asarray(pose_array, dtype=float).reshape(-1, 3)
    seg = np.diff(p[:, :2], axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    pieces = np.maximum(1, np.ceil(lengths / spacing - 1e-9)).astype(np.int64)
    total = int(pieces.sum()) + 1
    if total > max_poses:
        raise InvalidInput(
            f"A path of {lengths.sum():.6g} m at pose_spacing {spacing:g} m needs {total} poses; "
            f"the limit is {max_poses} (PLANNER_MAX_OUTPUT_POSES): choose a larger pose_spacing.",
            code="LIMIT_EXCEEDED",
            field="pose_spacing",
        )
    which = np.repeat(np.arange(len(seg)), pieces)  # segment of each generated pose
    first = np.cumsum(pieces) - pieces
    t = (np.arange(total - 1) - first[which]) / pieces[which]
    xy = p[which, :2] + t[:, None] * seg[which]
    yaw = p[which, 2]  # a segment's vertex pose holds its leaving heading already
    out = np.empty((total, 3))
    out[:-1, :2], out[:-1, 2] = xy, yaw
    out[-1] = p[-1]
    return out


def nav_path(pose_array: np.ndarray, *, frame_id: str) -> dict[str, Any]:
    """A ``nav_msgs/Path`` as ROS 2 serialises it to JSON (stamps left to the caller)."""
    p = np.asarray(pose_array, dtype=float).reshape(-1, 3)
    q = quaternion(p[:, 2]).tolist()
    header = {"frame_id": frame_id}
    return {
        "header": header,
        "poses": [
            {
                "header": header,
                "pose": {
                    "position": {"x": x, "y": y, "z": 0.0},
                    "orientation": {"x": qx, "y": qy, "z": qz, "w": qw},
                },
            }
            for (x, y, _), (qx, qy, qz, qw) in zip(p.tolist(), q, strict=True)
        ],
    }


def vda5050(pose_array: np.ndarray, *, map_id: str) -> dict[str, Any]:
    """The ``nodes`` and ``edges`` of a VDA 5050 2.x order: one node per path vertex (even
    ``sequenceId`` 0, 2, 4, …), one edge per segment (odd ``sequenceId``), all released."""
    p = np.asarray(pose_array, dtype=float).reshape(-1, 3)
    seg = np.diff(p[:, :2], axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1]).tolist()
    nodes = [
        {
            "nodeId": f"node_{i}",
            "sequenceId": 2 * i,
            "released": True,
            "nodePosition": {"x": x, "y": y, "theta": theta, "mapId": map_id},
            "actions": [],
        }
        for i, (x, y, theta) in enumerate(p.tolist())
    ]
    edges = [
        {
            "edgeId": f"edge_{i}",
            "sequenceId": 2 * i + 1,
            "startNodeId": f"node_{i}",
            "endNodeId": f"node_{i + 1}",
            "released": True,
            "length": length,
            "actions": [],
        }
        for i, length in enumerate(lengths)
    ]
    return {"nodes": nodes, "edges": edges}
