"""Write ``service/static/examples.json``: the playground's built-in maps, from ``tests/data``.

Run ``python scripts/playground_examples.py`` after changing the data or this list;
``tests/service/test_playground.py`` fails while the committed file differs from what this writes.
Every example is a map plus a start and goal in world coordinates (metres, y up; grid rows top
row first, points at cell centres).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
OUT = ROOT / "service" / "static" / "examples.json"


def aco_grid(name: str, title: str) -> dict[str, Any]:
    maps = json.loads((DATA / "aco_grids" / "aco_grid_maps.json").read_text())["maps"]
    (grid,) = [m["grid"] for m in maps if m["name"] == name]
    rows = ["".join("@" if c == "1" else "." for c in row) for row in grid]
    h, w = len(rows), len(rows[0])
    return {
        "id": name,
        "title": title,
        "source": "tests/data/aco_grids (the textbook MATLAB ant-colony G matrices)",
        "map": {"kind": "grid", "resolution": 1.0, "origin": [0, 0], "rows": rows},
        "start": [0.5, h - 0.5],  # the top-left cell, as in the MATLAB code
        "goal": [w - 0.5, 0.5],  # the bottom-right cell
    }


def movingai(name: str, line: int) -> dict[str, Any]:
    text = (DATA / "movingai" / f"{name}.map").read_text().splitlines()
    at = text.index("map")
    rows = [r for r in text[at + 1 :] if r]
    h = len(rows)
    scen = (DATA / "movingai" / f"{name}-random-1.scen").read_text().splitlines()[1:]
    fields = scen[line].split("\t")
    sx, sy, gx, gy = (int(v) for v in fields[4:8])  # column, row from the top
    return {
        "id": name,
        "title": f"Moving AI {name} ({len(rows[0])}×{h})",
        "source": f"tests/data/movingai/{name}.map, scenario line {line + 1} of "
        f"{name}-random-1.scen (optimum {float(fields[8]):.4f})",
        "map": {"kind": "grid", "resolution": 1.0, "origin": [0, 0], "rows": rows},
        "start": [sx + 0.5, h - sy - 0.5],
        "goal": [gx + 0.5, h - gy - 0.5],
    }


def warehouse() -> dict[str, Any]:
    shelves = [
        [[x, y], [x + 6, y], [x + 6, y + 2.5], [x, y + 2.5]]
        for y in (6.0, 14.0, 22.0, 30.0)
        for x in (8.0, 16.0, 24.0, 36.0, 44.0)
    ]
    wall = [[30.0, 0.0], [31.0, 0.0], [31.0, 26.0], [30.0, 26.0]]  # a wall with one way round
    return {
        "id": "warehouse_polygons",
        "title": "Warehouse layout (polygons, 60×40 m)",
        "source": "generated in scripts/playground_examples.py: 20 shelves and a wall",
        "map": {"kind": "polygons", "bounds": [0, 0, 60, 40], "obstacles": [wall, *shelves]},
        "start": [3.0, 3.0],
        "goal": [57.0, 37.0],
    }


def factory() -> dict[str, Any]:
    data = json.loads((ROOT / "tests" / "planners" / "factory_map.json").read_text())
    return {
        "id": "factory_polygons",
        "title": "Seed 003 factory reconstruction (polygons, 50×40 m)",
        "source": "tests/planners/factory_map.json",
        "map": {"kind": "polygons", "bounds": data["bounds"], "obstacles": data["obstacles"]},
        "start": data["start"],
        "goal": data["goal"],
    }


def empty(w: int, h: int) -> dict[str, Any]:
    return {
        "id": "empty_grid",
        "title": f"Empty {w}×{h} grid (paint your own)",
        "source": "",
        "map": {"kind": "grid", "resolution": 1.0, "origin": [0, 0], "rows": ["." * w] * h},
        "start": [0.5, h - 0.5],
        "goal": [w - 0.5, 0.5],
    }


def examples() -> list[dict[str, Any]]:
    return [
        aco_grid("aco_textbook_20x20", "Textbook ant-colony grid 20×20"),
        aco_grid("aco_variant_20x20_winsleo", "Variant ant-colony grid 20×20"),
        movingai("room-32-32-4", 15),
        movingai("warehouse-10-20-10-2-1", 0),
        warehouse(),
        factory(),
        empty(30, 20),
    ]


def render() -> str:
    return json.dumps({"examples": examples()}, indent=1) + "\n"


if __name__ == "__main__":
    OUT.write_text(render())
    sys.stdout.write(f"wrote {OUT.relative_to(ROOT)}\n")
