"""Random polygon maps from a seed, for statistical tests, benchmarks and the scoreboard.

``random_polygon_map(seed)`` returns a plain map spec (``bounds``, ``obstacles``, ``start``,
``goal``, ``layout``) with 15–30 convex, pairwise separated obstacles (so convex-hull merging
keeps them all), a start and a goal in free space far apart, and the straight line between them
blocked. Layouts vary with the seed: uniform scatter, warehouse rows of shelves touching a wall,
clusters, and a mix of large and small obstacles. Same seed, same map.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon, box

LAYOUTS = ("scatter", "rows", "clusters", "mixed")
_BOUNDS = (0.0, 0.0, 100.0, 80.0)
_GAP = 1.0  # minimum distance between two obstacles (m)


def random_polygon_map(
    seed: int, *, layout: str | None = None, obstacles: int | None = None
) -> dict[str, Any]:
    """One map; ``layout`` defaults to ``LAYOUTS[seed % 4]``, ``obstacles`` to 15–30."""
    gen = np.random.default_rng(np.random.PCG64(seed))
    layout = layout or LAYOUTS[seed % len(LAYOUTS)]
    target = int(obstacles if obstacles is not None else gen.integers(15, 31))
    while True:
        polygons = _obstacles(gen, layout, target)
        endpoints = _endpoints(gen, polygons)
        if len(polygons) == target and endpoints is not None:
            start, goal = endpoints
            return {
                "layout": layout,
                "bounds": list(_BOUNDS),
                "obstacles": [
                    np.round(shapely.get_coordinates(p)[:-1], 6).tolist() for p in polygons
                ],
                "start": start,
                "goal": goal,
            }


def _obstacles(gen: np.random.Generator, layout: str, target: int) -> list[Polygon]:
    xmin, ymin, xmax, ymax = _BOUNDS
    workspace = box(xmin, ymin, xmax, ymax)
    placed: list[Polygon] = []
    centres = gen.uniform((15, 12), (85, 68), (int(gen.integers(3, 6)), 2))
    for _ in range(4000):
        if len(placed) == target:
            break
        if layout == "rows":
            poly = _shelf(gen)
        else:
            if layout == "clusters":
                centre = centres[gen.integers(len(centres))] + gen.normal(0, 9, 2)
                radius = gen.uniform(2.0, 5.0)
            elif layout == "mixed":
                centre = gen.uniform((xmin, ymin), (xmax, ymax))
                radius = gen.uniform(7.0, 12.0) if gen.random() < 0.25 else gen.uniform(1.0, 3.0)
            else:
                centre = gen.uniform((xmin, ymin), (xmax, ymax))
                radius = gen.uniform(2.0, 6.5)
            poly = _convex(gen, centre, radius)
        poly = poly.intersection(workspace)
        if not isinstance(poly, Polygon) or poly.area < 1.0:
            continue
        poly = shapely.normalize(poly.convex_hull)
        if any(poly.distance(q) < _GAP for q in placed):
            continue
        placed.append(poly)
    return placed


def _convex(gen: np.random.Generator, centre: np.ndarray, radius: float) -> Polygon:
    """Hull of a few points in a rotated ellipse around ``centre``."""
    k = int(gen.integers(4, 9))
    angles = gen.uniform(0, 2 * np.pi, k)
    radii = radius * np.sqrt(gen.uniform(0.5, 1.0, k))
    stretch, turn = gen.uniform(0.4, 1.0), gen.uniform(0, np.pi)
    x, y = radii * np.cos(angles), stretch * radii * np.sin(angles)
    c, s = np.cos(turn), np.sin(turn)
    pts = centre + np.c_[c * x - s * y, s * x + c * y]
    return Polygon(pts).convex_hull


def _shelf(gen: np.random.Generator) -> Polygon:
    """A warehouse shelf: a long thin block, vertical or horizontal, often against a wall."""
    xmin, ymin, xmax, ymax = _BOUNDS
    long, thin = gen.uniform(8.0, 30.0), gen.uniform(1.5, 4.0)
    vertical = gen.random() < 0.5
    w, h = (thin, long) if vertical else (long, thin)
    x = gen.uniform(xmin + 3, xmax - 3 - w)
    y = gen.uniform(ymin + 3, ymax - 3 - h)
    if gen.random() < 0.3:  # against a wall
        if vertical:
            y = ymin if gen.random() < 0.5 else ymax - h
        else:
            x = xmin if gen.random() < 0.5 else xmax - w
    skew = gen.uniform(-1.0, 1.0, 4)
    corners = [(x, y), (x + w, y), (x + w, y + h), (x, y + h)]
    if vertical:
        corners = [
            (cx + (skew[i] if 0 < cy < ymax else 0), cy) for i, (cx, cy) in enumerate(corners)
        ]
    else:
        corners = [
            (cx, cy + (skew[i] if 0 < cx < xmax else 0)) for i, (cx, cy) in enumerate(corners)
        ]
    return Polygon(corners).convex_hull


def _endpoints(
    gen: np.random.Generator, polygons: list[Polygon]
) -> tuple[list[float], list[float]] | None:
    xmin, ymin, xmax, ymax = _BOUNDS
    union = shapely.union_all(polygons)
    diagonal = float(np.hypot(xmax - xmin, ymax - ymin))
    for _ in range(500):
        a = np.round(gen.uniform((xmin + 1, ymin + 1), (xmax - 1, ymax - 1), (2, 2)), 3)
        if np.hypot(*(a[0] - a[1])) < 0.6 * diagonal:
            continue
        if any(union.distance(Point(p)) < 0.5 for p in a):
            continue
        if not LineString(a).intersects(union):
            continue
        return a[0].tolist(), a[1].tolist()
    return None
