"""The streaming pre-count of large bodies (``service.precheck``): exact counts across block
boundaries, strings skipped, valid bodies let through."""

from __future__ import annotations

import json

from service.precheck import BLOCK, oversize

LIMITS = {"max_vertices": 2000, "max_polygons": 2000, "max_cells": 4_194_304}


def polygon_body(sizes: list[int], note: str = "plain") -> bytes:
    obstacles = [[[i % 97 + 0.5, i % 89 + 0.5] for i in range(n)] for n in sizes]
    doc = {
        "map": {"kind": "polygons", "bounds": [0, 0, 100, 100], "obstacles": obstacles},
        "start": [0.5, 0.5],
        "goal": [99.5, 99.5],
        "algorithm": "visibility_graph",
        "note": note,
    }
    return json.dumps(doc, separators=(",", ":")).encode()


def test_a_polygon_over_the_vertex_limit_across_blocks() -> None:
    body = polygon_body([3] * 10 + [300_000] + [3])
    assert len(body) > 2 * BLOCK
    field, detail = oversize(body, **LIMITS) or ("", "")
    assert field == "map.obstacles" and "300000 vertices" in detail


def test_many_polygons_at_the_limit_pass() -> None:
    body = polygon_body([2001] * 90)  # a closed ring of 2000 vertices repeats its first
    assert len(body) > BLOCK and oversize(body, **LIMITS) is None


def test_brackets_inside_strings_do_not_count_and_escapes_fall_back() -> None:
    tricky = polygon_body([2000] * 20, note="]]]" * 50_000)
    assert oversize(tricky, **LIMITS) is None
    escaped = polygon_body([300_000], note='a \\" quote')
    assert oversize(escaped, **LIMITS) is None  # left to the parser (and its bounds)


def test_a_grid_of_cells_over_the_limit() -> None:
    rows = [[0] * 1024 for _ in range(4200)]
    body = json.dumps({"map": {"kind": "grid", "cells": rows}}, separators=(",", ":")).encode()
    field, detail = oversize(body, **LIMITS) or ("", "")
    assert field == "map" and "map elements" in detail
    small = json.dumps({"map": {"kind": "grid", "cells": rows[:4000]}}).encode()
    assert oversize(small, **LIMITS) is None
