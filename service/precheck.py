"""A streaming pre-count of a large JSON body's arrays, before anything builds objects from it.

pydantic bounds every list, but only after the whole body is parsed: a 15 MiB polygon of 1.2 M
vertices costs ~350 MiB of parse tree before its length is refused. ``oversize`` scans the raw
bytes with numpy instead (brackets, commas and quotes only, a few bytes of memory per bracket)
and reports an array that is certainly over a limit:

- a depth-2 array with more depth-3 arrays than a polygon may have vertices (``obstacles`` is
  depth 1, a polygon depth 2, a vertex depth 3);
- more depth-3 arrays than all polygons together may have;
- more depth-2 elements (commas) than the largest map may have cells or vertices.

It is an upper bound: brackets and commas inside strings are skipped, and a body with escaped
quotes is left to the parser. A body it lets through is validated normally.
"""

from __future__ import annotations

import numpy as np

PRECHECK_BYTES = 256 * 1024  # smaller bodies cannot cost much: parsed directly
_OPEN, _CLOSE, _COMMA, _QUOTE = ord("["), ord("]"), ord(","), ord('"')


BLOCK = 1 << 20  # scanned a block at a time: memory stays a few MiB whatever the body


def oversize(
    body: bytes, *, max_vertices: int, max_polygons: int, max_cells: int
) -> tuple[str, str] | None:
    """(field, detail) of a certain limit breach in ``body``, else None."""
    if len(body) < PRECHECK_BYTES or b'\\"' in body:
        return None
    depth = 0  # carried across blocks
    in_string = 0
    current = 0  # vertices of the polygon being read
    largest = total = elements = 0
    view = memoryview(body)
    for start in range(0, len(body), BLOCK):
        raw = np.frombuffer(view[start : start + BLOCK], dtype=np.uint8)
        mask = raw == _OPEN
        mask |= raw == _CLOSE
        mask |= raw == _COMMA
        mask |= raw == _QUOTE
        chars = raw[mask]
        quotes = chars == _QUOTE
        if quotes.any():  # drop what lies inside strings (an odd number of quotes before it)
            parity = (np.cumsum(quotes, dtype=np.int32) + in_string) % 2
            in_string = int(parity[-1])
            chars = chars[(parity == 0) & ~quotes]
        elif in_string:
            continue
        if not len(chars):
            continue
        step = np.zeros(len(chars), dtype=np.int32)
        opens = chars == _OPEN
        step[opens] = 1
        step[chars == _CLOSE] = -1
        level = np.cumsum(step) + depth  # after each char: an open is at its new depth
        depth = int(level[-1])
        polygons = opens & (level == 2)
        vertices = opens & (level == 3)
        elements += int(((chars == _COMMA) & (level == 2)).sum())
        total += int(vertices.sum())
        segment = np.cumsum(polygons)[vertices]  # 0: the polygon carried in from before
        counts = np.bincount(segment, minlength=int(polygons.sum()) + 1)
        counts[0] += current
        largest = max(largest, int(counts.max()))
        current = int(counts[-1])
    if total > max_polygons * (max_vertices + 1):
        return (
            "map.obstacles",
            f"The body holds {total} vertices; the map limits allow at most "
            f"{max_polygons} polygons of {max_vertices} vertices.",
        )
    if largest > max_vertices + 1:  # +1: a closed ring repeats its first vertex
        return (
            "map.obstacles",
            f"A polygon has {largest} vertices; the limit is {max_vertices} "
            "(PLANNER_MAX_VERTICES).",
        )
    if elements > max(max_cells, max_polygons * (max_vertices + 1)) + 1024:
        return (
            "map",
            f"The body holds {elements} map elements; the limit is {max_cells} cells "
            "(PLANNER_MAX_GRID_CELLS).",
        )
    return None
