"""Tiny hand-made maps shared by the service tests (exact expected outcomes)."""

from __future__ import annotations

from typing import Any

# 6 x 6 grid, a wall in column 3 with a gap in the top row; start bottom-left, goal bottom-right.
GRID_ROWS = [
    "......",
    "...#..",
    "...#..",
    "...#..",
    "...#..",
    "...#..",
]
GRID_START = [0.5, 0.5]
GRID_GOAL = [5.5, 0.5]

# 10 x 10 workspace with one square obstacle in the middle.
POLYGON_MAP: dict[str, Any] = {
    "kind": "polygons",
    "bounds": [0, 0, 10, 10],
    "obstacles": [[[3, 3], [7, 3], [7, 7], [3, 7]]],
}
POLYGON_START = [1.0, 1.0]
POLYGON_GOAL = [9.0, 9.0]


def grid_request(algorithm: str = "astar", **fields: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "map": {"kind": "grid", "rows": GRID_ROWS},
        "start": GRID_START,
        "goal": GRID_GOAL,
        "algorithm": algorithm,
        "seed": 1,
    }
    body.update(fields)
    return body


def polygon_request(algorithm: str = "visibility_graph", **fields: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "map": POLYGON_MAP,
        "start": POLYGON_START,
        "goal": POLYGON_GOAL,
        "algorithm": algorithm,
        "seed": 1,
        "raster_resolution": 0.5,
    }
    body.update(fields)
    return body
