"""Map ingestion: the map formats fleets have, parsed to a ``GridEnv`` (pure functions, no I/O).

- ``occupancy_grid``: ``nav_msgs/OccupancyGrid`` values (row-major from the bottom-left cell).
- ``ros_map``: a ``map_server`` YAML text and its PGM/PNG image.
- ``movingai``: a Moving AI ``.map`` text.

Each parser bounds the map's size before the work it would cost (``max_cells``) and raises
``InvalidInput`` naming the offending field; a rotated map (non-zero yaw) is refused, never
silently placed axis-aligned.
"""

from planners.maps.movingai import parse_movingai
from planners.maps.occupancy import occupancy_to_blocked, parse_occupancy_grid, quaternion_yaw
from planners.maps.ros import parse_ros_map

__all__ = [
    "occupancy_to_blocked",
    "parse_movingai",
    "parse_occupancy_grid",
    "parse_ros_map",
    "quaternion_yaw",
]
