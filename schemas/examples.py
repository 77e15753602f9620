"""OpenAPI examples: one plan request per map kind and per planner family, MAPF requests, and
answers.

Each request example is a real request: ``tests/service/test_docs.py`` validates every example
against the published schema (jsonschema) and sends every request example to the running app
(``POST /v1/plan``, ``POST /v1/mapf``), which must answer ``SOLVED``. The ``astar`` result example
is the app's real answer to the first request (the test compares them, except for the timing).
"""

from __future__ import annotations

from typing import Any

# A factory-like polygon layout (metres): a triangle and a rectangle between S and T.
_FACTORY = {
    "kind": "polygons",
    "bounds": [0, 0, 50, 40],
    "obstacles": [
        [[10, 10], [20, 10], [15, 20]],
        [[25, 15], [35, 15], [35, 30], [25, 30]],
    ],
}
_TINY_ROWS = {
    "kind": "grid",
    "resolution": 1.0,
    "origin": [0, 0],
    "rows": ["....#", ".##.#", "....."],
}
_WALLS_ROWS = {
    "kind": "grid",
    "resolution": 1.0,
    "origin": [0, 0],
    "rows": [
        "..........",
        "..####....",
        ".....#....",
        "..#..#.##.",
        "..#.......",
        "..#####...",
        "..........",
    ],
}

# name -> OpenAPI Example Object (summary, description, value)
PLAN_REQUEST_EXAMPLES: dict[str, dict[str, Any]] = {
    "grid_rows_astar": {
        "summary": "Grid (rows) · exact search: A*",
        "description": "Moving AI characters, top row first; cell centres are at x + 0.5, "
        "y + 0.5; compare_optimal adds the optimum and the gap.",
        "value": {
            "map": _TINY_ROWS,
            "start": [0.5, 2.5],
            "goal": [4.5, 0.5],
            "algorithm": "astar",
            "compare_optimal": True,
        },
    },
    "grid_cells_theta_star": {
        "summary": "Grid (0/1 cells) · any-angle search: Theta*",
        "description": "A 0.5 m grid given as 0 (free) / 1 (blocked) cells.",
        "value": {
            "map": {
                "kind": "grid",
                "resolution": 0.5,
                "origin": [0, 0],
                "cells": [
                    [0, 0, 0, 0, 0, 0],
                    [0, 1, 1, 1, 1, 0],
                    [0, 0, 0, 0, 1, 0],
                    [0, 0, 0, 0, 0, 0],
                ],
            },
            "start": [0.25, 1.75],
            "goal": [2.75, 0.25],
            "algorithm": "theta_star",
        },
    },
    "grid_aco_hybrid": {
        "summary": "Grid · ant colony: aco_hybrid (seed 004)",
        "description": "A seeded stochastic planner: the same seed gives the same result; "
        "convergence has one row per iteration.",
        "value": {
            "map": _WALLS_ROWS,
            "start": [0.5, 6.5],
            "goal": [9.5, 0.5],
            "algorithm": "aco_hybrid",
            "params": {"ants": 20, "iterations": 30},
            "seed": 7,
            "time_limit_s": 10,
            "compare_optimal": True,
        },
    },
    "grid_fdt_apf": {
        "summary": "Grid · fuzzy decision tree: fdt_apf (seed 001)",
        "description": "A reactive planner on a potential-field environment matrix.",
        "value": {
            "map": {
                "kind": "grid",
                "resolution": 1.0,
                "origin": [0, 0],
                "rows": [
                    "..........",
                    "..........",
                    "...##.....",
                    "...##.....",
                    "..........",
                    "..........",
                ],
            },
            "start": [0.5, 5.5],
            "goal": [9.5, 0.5],
            "algorithm": "fdt_apf",
        },
    },
    "polygons_visibility_graph": {
        "summary": "Polygons · exact: visibility graph",
        "description": "The Euclidean optimum among the obstacles grown by the robot radius.",
        "value": {
            "map": _FACTORY,
            "start": [5, 35],
            "goal": [45, 5],
            "algorithm": "visibility_graph",
            "robot_radius": 0.5,
        },
    },
    "polygons_aco_maklink": {
        "summary": "Polygons · MAKLINK ant colony: aco_maklink (seed 003)",
        "description": "The colony walks the MAKLINK network of link midpoints; the result "
        "carries the graph.",
        "value": {
            "map": _FACTORY,
            "start": [5, 35],
            "goal": [45, 5],
            "algorithm": "aco_maklink",
            "params": {"ants": 20, "iterations": 50},
            "seed": 7,
            "compare_optimal": True,
        },
    },
    "polygons_rasterised_astar": {
        "summary": "Polygons on a grid planner: A* at raster_resolution",
        "description": "A grid planner rasterises a polygon map at raster_resolution metres.",
        "value": {
            "map": {
                "kind": "polygons",
                "bounds": [0, 0, 20, 10],
                "obstacles": [
                    [[5, 0], [7, 0], [7, 7], [5, 7]],
                    [[12, 3], [14, 3], [14, 10], [12, 10]],
                ],
            },
            "start": [1, 1],
            "goal": [19, 9],
            "algorithm": "astar",
            "raster_resolution": 0.5,
        },
    },
}

# POST /v1/plan with the fleet members: a via point, a goal in a wall snapped within the
# tolerance, a goal yaw, and both path outputs.
PLAN_REQUEST_EXAMPLES["grid_route_astar"] = {
    "summary": "Grid · via point, goal tolerance, goal yaw, nav_path and vda5050",
    "description": "The goal [4.5, 2.5] is in a wall; goal_tolerance 1 m replaces it by the "
    "nearest reachable free point (goal_reached false, goal_distance 0.5). poses carry the yaw "
    "of each segment, the last one the goal's; nav_path has a pose every pose_spacing metres.",
    "value": {
        "map": _TINY_ROWS,
        "start": [0.5, 0.5],
        "waypoints": [[0.5, 2.5]],
        "goal": [4.5, 2.5, 1.5708],
        "goal_tolerance": 1.0,
        "algorithm": "astar",
        "output": ["nav_path", "vda5050"],
        "pose_spacing": 0.5,
        "frame_id": "map",
    },
}

# POST /v1/matrix: exact lengths between many points.
MATRIX_REQUEST_EXAMPLES: dict[str, dict[str, Any]] = {
    "matrix_grid": {
        "summary": "Cost matrix · grid, 2 sources x 3 targets",
        "description": "8-connected lattice optima with the exact ends; null where no path.",
        "value": {
            "map": _TINY_ROWS,
            "sources": [[0.5, 2.5], [0.5, 0.5]],
            "targets": [[4.5, 0.5], [3.5, 2.5], [2.5, 0.5]],
        },
    },
    "matrix_polygons": {
        "summary": "Cost matrix · polygon map with a robot radius",
        "description": "Visibility-graph lengths among the obstacles grown by the radius.",
        "value": {
            "map": _FACTORY,
            "sources": [[5, 35], [45, 35]],
            "targets": [[45, 5], [30, 10]],
            "robot_radius": 0.5,
        },
    },
}


# POST /v1/mapf (and POST /v1/jobs): many robots on one grid, conflict-free.
_MAPF_GRID = {
    "kind": "grid",
    "resolution": 1.0,
    "origin": [0, 0],
    "rows": ["......", ".#..#.", "......", ".#..#.", "......"],
}
_MAPF_AGENTS = [
    {"id": "r1", "start": [0.5, 4.5], "goal": [5.5, 0.5]},
    {"id": "r2", "start": [5.5, 4.5], "goal": [0.5, 0.5]},
    {"id": "r3", "start": [2.5, 2.5], "goal": [3.5, 2.5]},
]
MAPF_REQUEST_EXAMPLES: dict[str, dict[str, Any]] = {
    "mapf_lacam": {
        "summary": "MAPF · three robots, the default solver (lacam)",
        "description": "World points are snapped to the cells containing them; the result "
        "has one cell and point per time step for every robot.",
        "value": {"map": _MAPF_GRID, "agents": _MAPF_AGENTS, "seed": 1},
    },
    "mapf_cbs": {
        "summary": "MAPF · the same robots, optimal sum of costs (cbs)",
        "description": "Conflict-based search: optimal for the objective, exponential in "
        "the worst case.",
        "value": {
            "map": _MAPF_GRID,
            "agents": _MAPF_AGENTS,
            "algorithm": "cbs",
            "objective": "sum_of_costs",
            "time_limit_s": 10,
        },
    },
}

# POST /v1/maps: the tiny grid above in every grid encoding (all five register to one id, the
# digest of the normalised map), and a polygon map.
_TINY_PGM = "UDUKNSAzCjI1NQr+/v7+AP4AAP4A/v7+/v4="  # P5 5x3: 254 free, 0 occupied, top row first
MAP_EXAMPLES: dict[str, dict[str, Any]] = {
    "grid_rows": {"summary": "grid: Moving AI characters, top row first", "value": _TINY_ROWS},
    "grid_cells": {
        "summary": "grid: 0/1 cells, top row first",
        "value": {
            "kind": "grid",
            "resolution": 1.0,
            "origin": [0, 0],
            "cells": [[0, 0, 0, 0, 1], [0, 1, 1, 0, 1], [0, 0, 0, 0, 0]],
        },
    },
    "movingai": {
        "summary": "movingai: a .map file's text",
        "value": {
            "kind": "movingai",
            "text": "type octile\nheight 3\nwidth 5\nmap\n....@\n.@@.@\n.....\n",
        },
    },
    "occupancy_grid": {
        "summary": "occupancy_grid: nav_msgs/OccupancyGrid as JSON, bottom row first",
        "value": {
            "kind": "occupancy_grid",
            "info": {
                "resolution": 1.0,
                "width": 5,
                "height": 3,
                "origin": {
                    "position": {"x": 0.0, "y": 0.0, "z": 0.0},
                    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                },
            },
            "data": [0, 0, 0, 0, 0, 0, 100, 100, 0, 100, 0, 0, 0, 0, 100],
        },
    },
    "ros_map": {
        "summary": "ros_map: map_server YAML and a base64 PGM",
        "value": {
            "kind": "ros_map",
            "yaml": "image: tiny.pgm\nresolution: 1.0\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
            "occupied_thresh: 0.65\nfree_thresh: 0.196\n",
            "image": _TINY_PGM,
        },
    },
    "polygons": {"summary": "polygons: bounds and obstacle rings", "value": _FACTORY},
}
# The id POST /v1/maps gives every grid example above (a digest: the same on every server).
TINY_MAP_ID = "3ec17fd07c6ffc0c13003fc3f294cf86"
REGISTERED_MAP_PLAN_EXAMPLE: dict[str, Any] = {
    "summary": "A registered map by id · A*",
    "description": "After POST /v1/maps with any encoding of the tiny grid, plans name it by "
    "id instead of sending it again.",
    "value": {
        "map": {"id": TINY_MAP_ID},
        "start": [0.5, 2.5],
        "goal": [4.5, 0.5],
        "algorithm": "astar",
    },
}

# The app's answer to PLAN_REQUEST_EXAMPLES["grid_rows_astar"] (planning time aside).
PLAN_RESULT_EXAMPLE: dict[str, Any] = {
    "status": "SOLVED",
    "path": [[0.5, 2.5], [1.5, 2.5], [2.5, 2.5], [3.5, 2.5], [3.5, 1.5], [3.5, 0.5], [4.5, 0.5]],
    "length": 6.0,
    "turns": 2,
    "cells": [[0, 0], [0, 1], [0, 2], [0, 3], [1, 3], [2, 3], [2, 4]],
    "raw": None,
    "convergence": None,
    "best_iteration": None,
    "iterations": None,
    "expanded": 8,
    "planning_time_ms": 0.21,
    "seed": 5378553316806395043,
    "params": {"heuristic_weight": 1.0},
    "optimal": 6.0,
    "optimality_gap": 0.0,
    "graph": None,
    "stages": [{"name": "search", "length": 6.0, "turns": 2}],
    "extras": {},
    "warnings": [],
    "message": "",
    "poses": [
        [0.5, 2.5, 0.0],
        [1.5, 2.5, 0.0],
        [2.5, 2.5, 0.0],
        [3.5, 2.5, -1.5707963267948966],
        [3.5, 1.5, -1.5707963267948966],
        [3.5, 0.5, 0.0],
        [4.5, 0.5, 0.0],
    ],
    "legs": [{"start": [0.5, 2.5], "goal": [4.5, 0.5], "length": 6.0, "turns": 2}],
    "goal_reached": True,
    "goal_distance": 0.0,
    "nav_path": None,
    "vda5050": None,
}

# The app's answer to that request with "start": [1.5, 1.5] (inside the wall).
PROBLEM_EXAMPLE: dict[str, Any] = {
    "type": "https://pathplanner.dev/problems/start-occupied",
    "title": "Start in an obstacle",
    "status": 422,
    "detail": "Start [1.5, 1.5] is inside an obstacle.",
    "code": "START_OCCUPIED",
    "instance": "/v1/plan",
    "errors": [
        {
            "field": "start",
            "pointer": "#/start",
            "message": "Start [1.5, 1.5] is inside an obstacle.",
            "type": "start_occupied",
        }
    ],
}

# POST /v1/jobs's 202 answer (id and times differ per job).
JOB_EXAMPLE: dict[str, Any] = {
    "id": "f5f004ef-8f30-4905-9af9-1e6dd83eb1eb",
    "state": "running",  # a free worker slot: stored as running (else "queued", attempts 0)
    "algorithm": "astar",
    "created_at": "2026-12-15T07:16:21.675981+00:00",
    "started_at": "2026-12-15T07:16:21.676012+00:00",
    "finished_at": None,
    "expires_at": None,
    "attempts": 1,
    "cancel_requested": False,
    "progress": None,
    "error": None,
    "result": None,
}


def openapi_request_examples(*groups: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Request examples as an OpenAPI ``examples`` map (copies)."""
    return {name: dict(example) for group in groups for name, example in group.items()}
