"""Generated grid maps for the statistical checks and the scoreboard (``benchmarks/scoreboard``).

``random_grid(size, density, seed)``: a ``size × size`` grid, each cell blocked with
probability ``density`` (``numpy`` PCG64 from ``seed``), the 3×3 corners around the start
(bottom-left cell) and the goal (top-right cell) cleared; if start and goal are not connected
the next sub-seed is drawn, so every map returned is solvable. Start and goal are cell centres.
"""

from __future__ import annotations

import numpy as np

from planners.grid import GridEnv
from planners.problem import Motion, Problem


def random_grid(size: int, density: float, seed: int) -> Problem:
    """A solvable random grid problem, corner to corner (see the module docstring)."""
    for attempt in range(100):
        rng = np.random.Generator(np.random.PCG64([seed, attempt]))
        blocked = rng.random((size, size)) < density
        blocked[-3:, :3] = False  # bottom-left: the start
        blocked[:3, -3:] = False  # top-right: the goal
        env = GridEnv(blocked)
        labels = env.components(Motion())
        if labels[size - 1, 0] != 0 and labels[size - 1, 0] == labels[0, size - 1]:
            return Problem(env, (0.5, 0.5), (size - 0.5, size - 0.5))
    raise RuntimeError(f"no connected {size}x{size} map at density {density} from seed {seed}")
