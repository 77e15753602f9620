"""``nav_msgs/OccupancyGrid``: occupancy values 0–100 (−1 unknown), row-major from the
bottom-left cell, placed by ``info.origin`` (a pose; only an unrotated one is accepted).

Rule (the same for ``ros_map``, whose image is first turned into these values): a cell is
blocked when its value is ``>= occupied_threshold``; an unknown cell (−1) is blocked unless
``unknown == "free"``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from planners.fleet.poses import yaw_of
from planners.grid import GridEnv
from planners.problem import InvalidInput

YAW_TOLERANCE = 1e-9  # radians; a map rotated by more is refused


def quaternion_yaw(x: float, y: float, z: float, w: float, *, field: str) -> float:
    """Yaw (rad) of an orientation quaternion; a tilted (roll/pitch) one is refused."""
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not norm > 0:
        raise InvalidInput(f"The orientation quaternion of {field} is zero.", field=field)
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    if abs(x) > YAW_TOLERANCE or abs(y) > YAW_TOLERANCE:
        raise InvalidInput(
            f"The map origin {field} is tilted (quaternion x={x:g}, y={y:g}); only a rotation "
            "about z is meaningful for a 2-D map.",
            field=field,
        )
    return float(yaw_of(np.array([x, y, z, w])))


def check_unrotated(yaw: float, *, field: str) -> None:
    """A non-zero map yaw is a clear error: planning on a rotated map is not supported."""
    if abs(math.remainder(yaw, 2 * math.pi)) > YAW_TOLERANCE:
        raise InvalidInput(
            f"The map is rotated (yaw {yaw:g} rad at {field}); only maps with yaw 0 are "
            "supported: rotate the map (or the robot's frame) before sending it.",
            field=field,
        )


def occupancy_to_blocked(
    values: np.ndarray, *, occupied_threshold: int, unknown: str, field: str
) -> np.ndarray:
    """Blocked cells of occupancy ``values`` (any shape); a value outside −1..100 is refused."""
    bad = (values < -1) | (values > 100)
    if bad.any():
        k = int(np.flatnonzero(bad.ravel())[0])
        raise InvalidInput(
            f"Value {int(values.ravel()[k])} at index {k} is not an occupancy (-1 unknown, "
            "0..100).",
            field=field,
        )
    blocked = values >= occupied_threshold
    if unknown == "blocked":
        blocked |= values == -1
    return np.asarray(blocked)


def parse_occupancy_grid(
    data: Sequence[int] | np.ndarray,
    *,
    width: int,
    height: int,
    resolution: float,
    origin: tuple[float, float],
    yaw: float = 0.0,
    occupied_threshold: int = 65,
    unknown: str = "blocked",
    max_cells: int | None = None,
) -> GridEnv:
    """The grid of an OccupancyGrid message (``data[0]`` is the bottom-left cell)."""
    check_unrotated(yaw, field="map.info.origin.orientation")
    if width < 1 or height < 1:
        raise InvalidInput(
            f"The map is {width}x{height} cells; it must not be empty.", field="map.info"
        )
    if max_cells is not None and width * height > max_cells:
        raise InvalidInput(
            f"The grid has {height}x{width} = {width * height} cells; the limit is {max_cells}.",
            code="LIMIT_EXCEEDED",
            field="map.info",
        )
    if len(data) != width * height:
        raise InvalidInput(
            f"'data' has {len(data)} values; info.width x info.height is "
            f"{width} x {height} = {width * height}.",
            field="map.data",
        )
    values = np.asarray(data, dtype=np.int64).reshape(height, width)
    blocked = occupancy_to_blocked(
        values, occupied_threshold=occupied_threshold, unknown=unknown, field="map.data"
    )
    return GridEnv(blocked[::-1].copy(), float(resolution), (float(origin[0]), float(origin[1])))
