"""Moving AI ``.map`` text (``type octile``, ``height H``, ``width W``, ``map``, then H rows).

Terrain: ``.`` ``G`` and ``S`` (swamp) are free; ``@`` ``O`` ``T`` (trees) and ``W`` (water)
are blocked, as in ``planners.grid``'s rows.
"""

from __future__ import annotations

import numpy as np

from planners.grid import GridEnv
from planners.problem import InvalidInput

FIELD = "map.text"


def _header_int(line: str, name: str, number: int) -> int:
    key, _, value = line.partition(" ")
    if key != name or not value.strip().isdigit():
        raise InvalidInput(
            f"Line {number} of the .map text is {line[:40]!r}; expected '{name} <integer>'.",
            field=FIELD,
        )
    return int(value)


def parse_movingai(
    text: str,
    *,
    resolution: float = 1.0,
    origin: tuple[float, float] = (0.0, 0.0),
    max_cells: int | None = None,
) -> GridEnv:
    """The grid of a Moving AI ``.map`` file (its first row is the top of the map)."""
    lines = text.split("\n", 4)
    if len(lines) < 5:
        raise InvalidInput("The .map text is shorter than its 4-line header.", field=FIELD)
    header = [line.strip() for line in lines[:4]]
    if not header[0].startswith("type "):
        raise InvalidInput(
            f"Line 1 of the .map text is {header[0][:40]!r}; expected 'type octile'.", field=FIELD
        )
    height = _header_int(header[1], "height", 2)
    width = _header_int(header[2], "width", 3)
    if header[3] != "map":
        raise InvalidInput(
            f"Line 4 of the .map text is {header[3][:40]!r}; expected 'map'.", field=FIELD
        )
    if width < 1 or height < 1:
        raise InvalidInput(f"The map is {width}x{height} cells; it must not be empty.", field=FIELD)
    if max_cells is not None and width * height > max_cells:
        raise InvalidInput(
            f"The grid has {height}x{width} = {width * height} cells; the limit is {max_cells}.",
            code="LIMIT_EXCEEDED",
            field=FIELD,
        )
    rows = [row.rstrip("\r") for row in lines[4].split("\n")]
    while rows and not rows[-1]:
        rows.pop()
    if len(rows) != height:
        raise InvalidInput(
            f"The .map text has {len(rows)} rows; its header says {height}.", field=FIELD
        )
    for i, row in enumerate(rows):
        if len(row) != width:
            raise InvalidInput(
                f"Row {i} of the .map text has {len(row)} characters; its header says {width}.",
                field=FIELD,
            )
    grid = np.frombuffer("".join(rows).encode("utf-32-le"), dtype=np.uint32).reshape(height, width)
    free = np.isin(grid, [ord(c) for c in ".GS"])
    blocked = np.isin(grid, [ord(c) for c in "@OTW"])
    bad = ~(free | blocked)
    if bad.any():
        r, c = (int(v) for v in np.argwhere(bad)[0])
        raise InvalidInput(
            f"Row {r} column {c} of the .map text has character {rows[r][c]!r}; expected one of "
            "'.GS@OTW'.",
            field=FIELD,
        )
    return GridEnv(blocked, float(resolution), (float(origin[0]), float(origin[1])))
