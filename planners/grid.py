"""Occupancy grids: the world frame, inflation, reachability and the one line-of-sight test.

Frame (ALGORITHMS.md §0): rows top row first; cell ``(row, col)`` of an ``H``-row grid with
resolution ``r`` and origin ``(ox, oy)`` has its centre at
``(ox + (col + 0.5)·r, oy + (H − row − 0.5)·r)``. Internally segments are tested in *grid
coordinates* ``(u, v) = ((x − ox)/r, H − (y − oy)/r)``, where cell ``(row, col)`` is the open
square ``col < u < col + 1``, ``row < v < row + 1``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import ndimage

from planners.problem import InvalidInput, Motion

FREE_CHARS = frozenset(".G")
BLOCKED_CHARS = frozenset("@OTW#")
_EPS = 1e-9
# character code → 0 unknown, 1 free, 2 blocked (a table lookup; codes >= 127 read as unknown)
_CHAR_KIND = np.zeros(128, dtype=np.uint8)
_CHAR_KIND[[ord(c) for c in FREE_CHARS]] = 1
_CHAR_KIND[[ord(c) for c in BLOCKED_CHARS]] = 2
_CHAR_KIND.setflags(write=False)


@dataclass(frozen=True, eq=False)
class GridEnv:
    """A boolean occupancy grid (``True`` = blocked) placed in the world frame."""

    blocked: np.ndarray
    resolution: float = 1.0
    origin: tuple[float, float] = (0.0, 0.0)

    @property
    def shape(self) -> tuple[int, int]:
        h, w = self.blocked.shape
        return int(h), int(w)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """World bounds ``(xmin, ymin, xmax, ymax)``."""
        h, w = self.shape
        ox, oy = self.origin
        return ox, oy, ox + w * self.resolution, oy + h * self.resolution

    # -- construction -------------------------------------------------------------------
    @staticmethod
    def from_rows(
        rows: list[str], resolution: float = 1.0, origin: tuple[float, float] = (0.0, 0.0)
    ) -> GridEnv:
        """Parse Moving AI characters: ``.``/``G`` free; ``@ O T W #`` blocked."""
        if not rows or not rows[0]:
            raise InvalidInput("Grid map is empty.", field="map.rows")
        width = len(rows[0])
        for i, row in enumerate(rows):
            if len(row) != width:
                raise InvalidInput(
                    f"Row {i} has {len(row)} characters; row 0 has {width} (rows must be equal).",
                    field=f"map.rows.{i}",
                )
        text = np.frombuffer("".join(rows).encode("utf-32-le"), dtype=np.uint32)
        kind = _CHAR_KIND[np.minimum(text, _CHAR_KIND.size - 1)]  # 0 bad, 1 free, 2 blocked
        blocked = kind == 2
        bad = kind == 0
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            r, c = divmod(k, width)
            raise InvalidInput(
                f"Row {r} column {c} has character {rows[r][c]!r}; expected one of '.G@OTW#'.",
                field=f"map.rows.{r}",
            )
        return GridEnv(blocked.reshape(len(rows), width), float(resolution), _xy(origin))

    @staticmethod
    def from_cells(
        cells: list[list[int]] | np.ndarray,
        resolution: float = 1.0,
        origin: tuple[float, float] = (0.0, 0.0),
    ) -> GridEnv:
        """0 = free, 1 = blocked, top row first."""
        if isinstance(cells, np.ndarray):
            arr = cells
        else:
            if not cells or not cells[0]:
                raise InvalidInput("Grid map is empty.", field="map.cells")
            width = len(cells[0])
            for i, row in enumerate(cells):
                if len(row) != width:
                    raise InvalidInput(
                        f"Row {i} has {len(row)} cells; row 0 has {width} (rows must be equal).",
                        field=f"map.cells.{i}",
                    )
            arr = np.asarray(cells)
        if arr.ndim != 2 or arr.size == 0:
            raise InvalidInput("Grid map must be a non-empty 2-D array.", field="map.cells")
        bad = (arr != 0) & (arr != 1)
        if bad.any():
            r, c = (int(v) for v in np.argwhere(bad)[0])
            value = np.asarray(arr[r, c]).item()  # Python scalar: reads 2, not np.int64(2)
            raise InvalidInput(
                f"Cell ({r}, {c}) has value {value!r}; expected 0 (free) or 1 (blocked).",
                field=f"map.cells.{r}",
            )
        return GridEnv(arr.astype(bool), float(resolution), _xy(origin))

    # -- frame --------------------------------------------------------------------------
    def to_grid_coords(self, points: np.ndarray) -> np.ndarray:
        """World points ``(N, 2)`` to grid coordinates ``(N, 2)`` of ``(u, v)``."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        h, _ = self.shape
        u = (pts[:, 0] - self.origin[0]) / self.resolution
        v = h - (pts[:, 1] - self.origin[1]) / self.resolution
        return np.column_stack([u, v])

    def cell_centers(self, cells: np.ndarray) -> np.ndarray:
        """Cells ``(N, 2)`` of ``(row, col)`` to world centres ``(N, 2)``."""
        rc = np.asarray(cells, dtype=float).reshape(-1, 2)
        h, _ = self.shape
        x = self.origin[0] + (rc[:, 1] + 0.5) * self.resolution
        y = self.origin[1] + (h - rc[:, 0] - 0.5) * self.resolution
        return np.column_stack([x, y])

    def contains(self, point: tuple[float, float]) -> bool:
        xmin, ymin, xmax, ymax = self.extent
        return xmin <= point[0] <= xmax and ymin <= point[1] <= ymax

    def cell_of(self, point: tuple[float, float]) -> tuple[int, int] | None:
        """The cell containing a world point (points on the far edges belong to the last
        row/column); None outside the map."""
        if not self.contains(point):
            return None
        h, w = self.shape
        ((u, v),) = self.to_grid_coords(np.array([point]))
        col = min(int(math.floor(u)), w - 1)
        row = min(int(math.floor(v)), h - 1)
        return max(row, 0), max(col, 0)

    # -- robot radius -------------------------------------------------------------------
    def inflated(self, robot_radius: float) -> GridEnv:
        """Block every cell whose centre is within ``robot_radius`` of a blocked cell's centre
        (exact Euclidean distance transform)."""
        if robot_radius <= 0 or not self.blocked.any():
            return self
        dist = ndimage.distance_transform_edt(~self.blocked) * self.resolution
        return GridEnv(dist <= robot_radius + 1e-12, self.resolution, self.origin)

    # -- reachability -------------------------------------------------------------------
    def components(self, motion: Motion) -> np.ndarray:
        """Labels of the free space's connected components (0 = blocked).

        Strategy: every motion has exactly the 4-connected components. Without corner cutting a
        diagonal step needs both orthogonal cells free; with it, one (the line-of-sight rule
        forbids passing between two blocked cells that touch at a corner); either way the step
        has a free orthogonal detour.
        """
        del motion  # the same components for every motion (see above)
        structure = ndimage.generate_binary_structure(2, 1)
        labels, _ = ndimage.label(~self.blocked, structure=structure)
        return np.asarray(labels)

    # -- collision ----------------------------------------------------------------------
    def segment_free(self, a: tuple[float, float], b: tuple[float, float]) -> bool:
        """The shared line-of-sight rule of ALGORITHMS.md §0 for one world segment."""
        (u0, v0), (u1, v1) = self.to_grid_coords(np.array([a, b]))
        return bool(segment_free_uv(self.blocked, u0, v0, u1, v1))

    def path_free(self, path: np.ndarray) -> bool:
        """Every segment of a world polyline passes ``segment_free``."""
        uv = self.to_grid_coords(path)
        return bool(polyline_free_uv(self.blocked, uv))


def _xy(origin: tuple[float, float] | list[float]) -> tuple[float, float]:
    return float(origin[0]), float(origin[1])


@njit(cache=True)
def _is_blocked(blocked: np.ndarray, row: int, col: int) -> bool:
    h, w = blocked.shape
    if row < 0 or col < 0 or row >= h or col >= w:
        return True  # outside the map counts as blocked
    return bool(blocked[row, col])


@njit(cache=True)
def _near_int(x: float) -> bool:
    return bool(abs(x - np.round(x)) < 1e-9)


@njit(cache=True)
def segment_free_uv(blocked: np.ndarray, u0: float, v0: float, u1: float, v1: float) -> bool:
    """Line of sight in grid coordinates (see module docstring).

    A segment is free when it (1) enters the open interior of no blocked cell, (2) runs along
    no grid line with blocked cells on both sides, and (3) passes through no lattice point
    where two blocked cells touch only at a corner. Strategy: split the segment at every
    crossing of an integer u or v; each piece lies inside one cell (or along one grid line),
    which its midpoint identifies; the split points are the only candidate lattice points.
    """
    h, w = blocked.shape
    for u, v in ((u0, v0), (u1, v1)):
        if u < -1e-9 or v < -1e-9 or u > w + 1e-9 or v > h + 1e-9:
            return False
    du = u1 - u0
    dv = v1 - v0
    if abs(du) < 1e-12 and abs(dv) < 1e-12:
        # A point: free if some cell whose closure holds it is free and no blocked interior.
        cu = int(np.floor(u0))
        cv = int(np.floor(v0))
        if not _near_int(u0) and not _near_int(v0):
            return not _is_blocked(blocked, cv, cu)
        ru = int(np.round(u0))
        rv = int(np.round(v0))
        cols = (ru - 1, ru) if _near_int(u0) else (cu, cu)
        rows = (rv - 1, rv) if _near_int(v0) else (cv, cv)
        for r in rows:
            for c in cols:
                if not _is_blocked(blocked, r, c):
                    return True
        return False
    # Integer crossings of u and of v, each an increasing sequence in t, merged on the fly.
    nu = 0
    u_first = 0
    u_step = 1
    if abs(du) > 1e-12:
        lo = int(np.floor(min(u0, u1))) + 1
        hi = int(np.ceil(max(u0, u1))) - 1
        nu = max(0, hi - lo + 1)
        u_first, u_step = (lo, 1) if du > 0 else (hi, -1)
    nv = 0
    v_first = 0
    v_step = 1
    if abs(dv) > 1e-12:
        lo_v = int(np.floor(min(v0, v1))) + 1
        hi_v = int(np.ceil(max(v0, v1))) - 1
        nv = max(0, hi_v - lo_v + 1)
        v_first, v_step = (lo_v, 1) if dv > 0 else (hi_v, -1)
    on_vline = abs(du) <= 1e-12 and _near_int(u0)
    on_hline = abs(dv) <= 1e-12 and _near_int(v0)
    length = np.hypot(du, dv)
    iu = 0
    iv = 0
    ta = 0.0
    while True:
        tu = (u_first + u_step * iu - u0) / du if iu < nu else 2.0
        tv = (v_first + v_step * iv - v0) / dv if iv < nv else 2.0
        tb = min(tu, tv, 1.0)
        if (tb - ta) * length > 1e-9:
            tm = 0.5 * (ta + tb)
            um = u0 + tm * du
            vm = v0 + tm * dv
            if on_vline:
                c = int(np.round(um))
                r = int(np.floor(vm))
                if _is_blocked(blocked, r, c - 1) and _is_blocked(blocked, r, c):
                    return False
            elif on_hline:
                r = int(np.round(vm))
                c = int(np.floor(um))
                if _is_blocked(blocked, r - 1, c) and _is_blocked(blocked, r, c):
                    return False
            elif _is_blocked(blocked, int(np.floor(vm)), int(np.floor(um))):
                return False
        if tb >= 1.0:
            break
        # Interior split point: a lattice point when both coordinates are integers.
        up = u0 + tb * du
        vp = v0 + tb * dv
        if _near_int(up) and _near_int(vp):
            c = int(np.round(up))
            r = int(np.round(vp))
            nw = _is_blocked(blocked, r - 1, c - 1)
            ne = _is_blocked(blocked, r - 1, c)
            sw = _is_blocked(blocked, r, c - 1)
            se = _is_blocked(blocked, r, c)
            if (nw and se and not ne and not sw) or (ne and sw and not nw and not se):
                return False
        if tu <= tv:
            iu += 1
        else:
            iv += 1
        ta = tb
    return True


@njit(cache=True)
def polyline_free_uv(blocked: np.ndarray, uv: np.ndarray) -> bool:
    if uv.shape[0] == 1:
        return segment_free_uv(blocked, uv[0, 0], uv[0, 1], uv[0, 0], uv[0, 1])
    for i in range(uv.shape[0] - 1):
        if not segment_free_uv(blocked, uv[i, 0], uv[i, 1], uv[i + 1, 0], uv[i + 1, 1]):
            return False
    return True


@njit(cache=True)
def cells_visible(blocked: np.ndarray, r0: int, c0: int, r1: int, c1: int) -> bool:
    """Line of sight between two cell centres (Theta* and smoothing)."""
    return segment_free_uv(blocked, c0 + 0.5, r0 + 0.5, c1 + 0.5, r1 + 0.5)


def motion_offsets(motion: Motion) -> np.ndarray:
    """``(K, 2)`` neighbour offsets ``(drow, dcol)``; orthogonal first, then diagonal."""
    ortho = [(-1, 0), (0, 1), (1, 0), (0, -1)]
    diag = [(-1, 1), (1, 1), (1, -1), (-1, -1)]
    return np.array(ortho + (diag if motion.connectivity == 8 else []), dtype=np.int64)
