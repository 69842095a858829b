"""The PointMaze of Trott et al. (2019) as used by MEGA: a kinematic point in a 10 x 10 maze.

Cells have unit size and centres ``(0..9)^2``, so the free space is ``[-0.5, 9.5]^2``. The state and the
goal space are both the point's ``(x, y)``. An action in ``[-0.95, 0.95]^2`` is added to the position; a
move that would cross a wall stops at the wall (pushed back off it by a random distance in
``[0, 0.01)``, as in the reference code) and keeps the remainder of its component parallel to the wall,
i.e. it slides. The agent only learns about walls by bumping into them. Episodes start uniformly in
:data:`START_REGION` ``= [-0.45, 0.5]^2`` (in cell (0, 0)) and the desired goal is uniform in
:data:`GOAL_REGION` ``= [8.5, 9.325]^2`` (in cell (9, 9)); success is a distance below 0.15. The regions
keep a margin from the walls of their cell only, not from its open sides (the reference's measured regions,
see :func:`cell_region`).

The module has three layers:

* the layout (:data:`LAYOUT`, parsed at import into wall tables, :data:`PASSAGES` and
  :func:`wall_segments`),
* :class:`PointMazeDynamics`, a vectorised NumPy core that steps any number of points at once,
* :class:`PointMazeEnv`, the single-maze gymnasium goal env registered as ``torchrl_mega/PointMaze-v0``,

plus coverage helpers for training metrics (:func:`cell_of`, :func:`cells_reached`,
:func:`shortest_path_cells`).

Example:
    >>> import numpy as np
    >>> dyn = PointMazeDynamics(push_back=1e-4)  # a fixed push-back, for a reproducible example
    >>> dyn.step(np.array([[0.0, 0.0]]), np.array([[0.9, 0.0]]))  # wall east of cell (0, 0)? no: passage
    array([[0.9, 0. ]])
    >>> dyn.step(np.array([[0.0, 0.0]]), np.array([[0.0, -0.9]]))  # the outer wall stops it
    array([[ 0.    , -0.4999]])
    >>> GOAL_REGION
    (array([8.5, 8.5]), array([9.325, 9.325]))
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium_robotics.core import GoalEnv

__all__ = [
    "GOAL_CELL",
    "GOAL_MARGIN",
    "GOAL_REGION",
    "H_WALLS",
    "LAYOUT",
    "MAX_PUSH_OFF",
    "MAZE_SIZE",
    "PASSAGES",
    "START_CELL",
    "START_MARGIN",
    "START_REGION",
    "SUCCESS_DISTANCE",
    "V_WALLS",
    "PointMazeDynamics",
    "PointMazeEnv",
    "cell_of",
    "cell_region",
    "cells_reached",
    "compute_reward",
    "shortest_path_cells",
    "wall_segments",
]

# The maze drawing (y grows upwards: the first cell row is y = 9). Every cell is 4 characters wide:
# "+---" is a wall on a horizontal grid line, "|" a wall on a vertical one; S and G mark the start and
# goal cells. This is the single source of the layout: the dynamics, the renderer and the plots use it.
LAYOUT = """\
+---+---+---+---+---+---+---+---+---+---+
|   |                           |     G |
+   +---+   +---+---+---+---+---+   +   +
|       |   |       |       |       |   |
+---+   +   +   +---+   +---+   +---+---+
|   |       |       |       |   |       |
+   +---+   +   +---+---+   +   +   +---+
|       |   |   |   |   |   |       |   |
+---+   +   +   +   +   +   +   +---+   +
|   |       |       |       |       |   |
+   +   +---+   +---+---+   +   +---+   +
|                       |   |           |
+---+   +---+---+---+   +   +   +---+   +
|   |   |   |   |   |   |       |   |   |
+   +   +   +   +   +---+   +---+   +---+
|           |   |       |               |
+   +   +---+   +   +---+---+   +---+---+
|   |   |               |       |       |
+   +---+   +   +---+   +   +---+   +   +
| S         |       |               |   |
+---+---+---+---+---+---+---+---+---+---+
"""

MAZE_SIZE = 10
SUCCESS_DISTANCE = 0.15
START_MARGIN = 0.05  # starts are at least this far from the walls of the start cell
GOAL_MARGIN = 0.175  # desired goals are at least this far from the walls of the goal cell
MAX_ACTION = 0.95
MAX_PUSH_OFF = 0.01  # the reference pushes a blocked point off its wall by U[0, MAX_PUSH_OFF)
LOW, HIGH = -0.5, MAZE_SIZE - 0.5


def _parse_layout(drawing: str, size: int) -> tuple[np.ndarray, np.ndarray, tuple[int, int], tuple[int, int]]:
    """Parse the drawing into wall tables and the S / G cells.

    Returns ``v_walls[k, r]`` (wall on the vertical line ``x = k - 0.5`` beside cell row ``r``),
    ``h_walls[k, c]`` (wall on the horizontal line ``y = k - 0.5`` beside cell column ``c``), both of shape
    ``[size + 1, size]``, and the start and goal cells.
    """
    lines = drawing.splitlines()
    if len(lines) != 2 * size + 1 or any(len(line) != 4 * size + 1 for line in lines):
        raise ValueError(f"maze drawing must be {2 * size + 1} lines of {4 * size + 1} characters")
    v_walls = np.zeros((size + 1, size), dtype=bool)
    h_walls = np.zeros((size + 1, size), dtype=bool)
    marks: dict[str, tuple[int, int]] = {}
    for i, line in enumerate(lines):
        if i % 2 == 0:  # grid line y = k - 0.5 with k = size - i / 2
            k = size - i // 2
            for c in range(size):
                seg = line[4 * c + 1 : 4 * c + 4]
                if seg not in ("---", "   "):
                    raise ValueError(f"bad horizontal segment {seg!r} on drawing line {i}")
                h_walls[k, c] = seg == "---"
        else:  # cell row
            r = size - 1 - i // 2
            for k in range(size + 1):
                if line[4 * k] not in "| ":
                    raise ValueError(f"bad vertical segment {line[4 * k]!r} on drawing line {i}")
                v_walls[k, r] = line[4 * k] == "|"
            for c in range(size):
                mark = line[4 * c + 1 : 4 * c + 4].strip()
                if mark:
                    marks[mark] = (c, r)
    if not (v_walls[0].all() and v_walls[-1].all() and h_walls[0].all() and h_walls[-1].all()):
        raise ValueError("the outer boundary of the maze must be closed")
    if set(marks) != {"S", "G"}:
        raise ValueError(f"expected exactly the marks S and G, got {sorted(marks)}")
    return v_walls, h_walls, marks["S"], marks["G"]


V_WALLS, H_WALLS, START_CELL, GOAL_CELL = _parse_layout(LAYOUT, MAZE_SIZE)
V_WALLS.setflags(write=False)
H_WALLS.setflags(write=False)

# Open passages between neighbouring cells, each as ((x1, y1), (x2, y2)) with the smaller cell first.
PASSAGES: frozenset[tuple[tuple[int, int], tuple[int, int]]] = frozenset(
    [((k - 1, r), (k, r)) for k in range(1, MAZE_SIZE) for r in range(MAZE_SIZE) if not V_WALLS[k, r]]
    + [((c, k - 1), (c, k)) for k in range(1, MAZE_SIZE) for c in range(MAZE_SIZE) if not H_WALLS[k, c]]
)

_NEIGHBOURS: dict[tuple[int, int], list[tuple[int, int]]] = {
    (x, y): [] for x in range(MAZE_SIZE) for y in range(MAZE_SIZE)
}
for _a, _b in sorted(PASSAGES):
    _NEIGHBOURS[_a].append(_b)
    _NEIGHBOURS[_b].append(_a)


def cell_region(
    cell: tuple[int, int], margin: float, regions: str = "walls"
) -> tuple[np.ndarray, np.ndarray]:
    """The box ``[low, high)`` of a cell in which starts or goals are sampled.

    Args:
        cell: the cell ``(x, y)``.
        margin: distance kept from the cell's sides.
        regions: ``"walls"`` (the reference code's regions): the margin is kept only from the sides that are
            walls, an open side is the box's edge; ``"cell"``: the margin is kept from all four sides.

    Returns:
        float64 ``low[2]``, ``high[2]``.

    Example:
        >>> cell_region(START_CELL, START_MARGIN)  # walls west and south of cell (0, 0)
        (array([-0.45, -0.45]), array([0.5, 0.5]))
        >>> cell_region(START_CELL, START_MARGIN, "cell")
        (array([-0.45, -0.45]), array([0.45, 0.45]))
    """
    if regions not in ("walls", "cell"):
        raise ValueError(f"regions must be 'walls' or 'cell', got {regions!r}")
    x, y = int(cell[0]), int(cell[1])
    if regions == "cell":
        west = east = south = north = True
    else:
        west, east = bool(V_WALLS[x, y]), bool(V_WALLS[x + 1, y])
        south, north = bool(H_WALLS[y, x]), bool(H_WALLS[y + 1, x])
    low = np.array([x - 0.5 + margin * west, y - 0.5 + margin * south])
    high = np.array([x + 0.5 - margin * east, y + 0.5 - margin * north])
    return low, high


# The reference's sampling boxes: [-0.45, 0.5]^2 and [8.5, 9.325]^2 in this layout.
START_REGION = cell_region(START_CELL, START_MARGIN)
GOAL_REGION = cell_region(GOAL_CELL, GOAL_MARGIN)
for _a in (*START_REGION, *GOAL_REGION):
    _a.setflags(write=False)


def wall_segments() -> np.ndarray:
    """All wall segments of the maze (outer boundary included), one per cell side.

    Returns:
        float64 array ``[W, 2, 2]``: segment ``w`` runs from ``(x, y) = out[w, 0]`` to ``out[w, 1]``.

    Example:
        >>> wall_segments().shape
        (121, 2, 2)
    """
    segs = []
    for k, r in zip(*np.nonzero(V_WALLS), strict=True):
        segs.append(((k - 0.5, r - 0.5), (k - 0.5, r + 0.5)))
    for k, c in zip(*np.nonzero(H_WALLS), strict=True):
        segs.append(((c - 0.5, k - 0.5), (c + 0.5, k - 0.5)))
    return np.asarray(segs, dtype=np.float64)


def _exact_round(v: np.ndarray) -> np.ndarray:
    """``floor(v + 0.5)`` without its rounding error: for ``v`` within an ulp below a half-integer line,
    ``v + 0.5`` rounds up to the next integer and would put the point in the cell beyond the line (from
    where the line itself is never checked, letting the point walk through a wall)."""
    c = np.floor(v + 0.5)
    return c - (v < c - 0.5)


def _select(mask: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.where(mask, a, b)`` for float64 arrays of one shape, bit-exact, via integer bit masks (about
    2x faster than ``np.where`` when the mask is unpredictable, as wall hits are)."""
    m = mask.astype(np.int64)
    np.negative(m, out=m)  # all ones where mask
    bi = b.view(np.int64)
    r = a.view(np.int64) ^ bi
    r &= m
    r ^= bi
    return r.view(np.float64)


class PointMazeDynamics:
    """Vectorised wall-respecting kinematics of the point: ``pos' = pos + action`` with sliding.

    Because a move is below one cell per axis, a move crosses at most one vertical and at most one
    horizontal grid line, and sliding along a wall does not change the timing of the other axis
    (``x(t) = x0 + t dx`` until x is blocked, likewise y). So a move is resolved exactly, without an
    open-ended iteration: find each axis' crossing time, resolve the earlier crossing first (is there a
    wall where the path meets the line?), then the later one from the position the first left behind.
    A blocked axis stops at its wall minus a push-off distance (by default, as in the reference code, drawn
    from U[0, ``max_push_off``) for every point and axis at every step; with ``push_back`` a fixed
    distance); the other axis keeps its whole remaining move.
    A move into a corner is blocked on both axes; a move that meets two walls one after the other is
    stopped by both. (This is what a bounded iterative "hit, slide, repeat" resolution converges to after
    at most two rounds, computed in one vectorised pass.) Walls are closed segments: a path through a
    grid vertex (within ``tol``) is blocked if any wall touches that vertex, and a move that ends exactly
    on a wall line counts as hitting it. Start cells are computed without rounding error, so a point an
    ulp away from a wall is never taken to be on its other side.

    The random push-off draws two uniforms per point and step (``rng.random(pos.shape)``), whether or not a
    wall is hit, so the random stream does not depend on the trajectory. Draws below ``10 * tol`` are raised
    to ``10 * tol`` (probability ~1e-6 per draw): a point left exactly on a wall line would be counted in
    the cell beyond it.

    Args:
        push_back: ``None`` (default, the reference's behaviour): a blocked point is pushed off the wall by
            U[0, ``max_push_off``); a float: the fixed distance a blocked point is kept off the wall (this
            package's behaviour before, with ``1e-4``).
        max_action: actions are clipped to ``[-max_action, max_action]`` per axis (must be < 1).
        tol: tolerance when deciding which wall segment a path meets on a grid line.
        max_push_off: upper end of the random push-off.
        regions: ``"walls"`` (default, the reference's regions :data:`START_REGION` and
            :data:`GOAL_REGION`): starts and goals keep their margins from the walls of their cells only;
            ``"cell"`` (the behaviour before): from every side of the cell (see :func:`cell_region`).
        seed: seed of the generator used when :meth:`step` gets no ``rng``.

    Example:
        >>> dyn = PointMazeDynamics()
        >>> rng = np.random.default_rng(0)
        >>> pos = dyn.sample_start(rng, 4)
        >>> pos = dyn.step(pos, rng.uniform(-0.95, 0.95, size=(4, 2)), rng=rng)
        >>> pos.shape
        (4, 2)
    """

    def __init__(
        self,
        push_back: float | None = None,
        max_action: float = MAX_ACTION,
        tol: float = 1e-9,
        *,
        max_push_off: float = MAX_PUSH_OFF,
        regions: str = "walls",
        seed: int | None = None,
    ) -> None:
        if not 0.0 < max_action < 1.0:
            raise ValueError("max_action must be in (0, 1): the exact resolution assumes sub-cell moves")
        if not 0.0 < tol < 1e-6:
            raise ValueError("tol must be in (0, 1e-6)")
        if push_back is not None and not 10 * tol <= push_back < 0.05:
            # A point left on a wall line would be counted in the cell beyond it.
            raise ValueError("push_back must be None or in [10 * tol, 0.05)")
        if not 10 * tol < max_push_off < 0.05:
            raise ValueError("max_push_off must be in (10 * tol, 0.05)")
        self.push_back = None if push_back is None else float(push_back)
        self.max_push_off = float(max_push_off)
        self.min_push_off = 10.0 * float(tol)
        self.max_action = float(max_action)
        self.tol = float(tol)
        self.regions = regions
        self.start_region = cell_region(START_CELL, START_MARGIN, regions)
        self.goal_region = cell_region(GOAL_CELL, GOAL_MARGIN, regions)
        self.rng = np.random.default_rng(seed)
        n = MAZE_SIZE
        # Flat tables indexed by line * n + cell for a single np.take per check.
        self._v = np.ascontiguousarray(V_WALLS.reshape(-1))
        self._h = np.ascontiguousarray(H_WALLS.reshape(-1))
        self._v_list: list[bool] = self._v.tolist()
        self._h_list: list[bool] = self._h.tolist()
        self._n = n

    def _blocked(
        self, table: np.ndarray, other: np.ndarray, line: np.ndarray, along: np.ndarray
    ) -> np.ndarray:
        """Is there a wall on grid line ``line`` of ``table`` where a path meets it at ``along``?

        Within ``tol`` of a grid vertex every wall touching that vertex counts, the two on this line and
        the two on the crossing line (in ``other``): walls are closed segments, and a point moving along
        an open gap of a grid line meets the end of the next wall exactly at the vertex.
        """
        n, tol = self._n, self.tol
        lo_u = np.floor(along + (0.5 - tol))
        hi_u = np.floor(along + (0.5 + tol))
        base = line * n
        blocked = table.take((base + np.clip(lo_u, 0, n - 1)).astype(np.intp))
        blocked |= table.take((base + np.clip(hi_u, 0, n - 1)).astype(np.intp))
        near = lo_u != hi_u  # within tol of the crossing line hi_u - 0.5
        if near.any():
            cross = np.clip(hi_u, 0, n) * n
            side_a = other.take((cross + np.clip(line - 1, 0, n - 1)).astype(np.intp))
            side_b = other.take((cross + np.clip(line, 0, n - 1)).astype(np.intp))
            blocked |= near & (side_a | side_b)
        return blocked

    @property
    def max_push(self) -> float:
        """The largest distance a blocked point can be put off its wall."""
        return self.max_push_off if self.push_back is None else self.push_back

    def push_offs(self, rng: np.random.Generator | None, shape: tuple[int, ...]) -> np.ndarray:
        """Random push-off distances ``[*shape]`` in ``[10 * tol, max_push_off)`` (two per point and step)."""
        u = (self.rng if rng is None else rng).random(shape) * self.max_push_off
        return np.maximum(u, self.min_push_off, out=u)

    def step(self, pos: np.ndarray, action: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Move every point by its (clipped) action, stopping at and sliding along walls.

        Args:
            pos: positions ``[..., 2]`` inside the free space ``[-0.5, 9.5]^2``.
            action: moves ``[..., 2]`` (broadcast against ``pos``); clipped to ``max_action``.
            rng: generator of the random push-off (``self.rng`` when None; unused with ``push_back``).

        Returns:
            New float64 positions ``[..., 2]`` (a new array; the inputs are not modified).
        """
        pos = np.asarray(pos, dtype=np.float64)
        act = np.clip(np.asarray(action, dtype=np.float64), -self.max_action, self.max_action)
        pos, act = np.broadcast_arrays(pos, act)
        # Contiguous per-axis copies: the ~70 element-wise ops below run faster than on strided views.
        x0, y0 = np.ascontiguousarray(pos[..., 0]), np.ascontiguousarray(pos[..., 1])
        dx, dy = np.ascontiguousarray(act[..., 0]), np.ascontiguousarray(act[..., 1])
        n = self._n
        if self.push_back is None:
            push = self.push_offs(rng, pos.shape)
            ex, ey = push[..., 0], push[..., 1]
        else:
            ex = ey = self.push_back

        # Start cell and, per axis, the only grid line the move can reach: index k is the line k - 0.5.
        cx = np.clip(_exact_round(x0), 0, n - 1)
        cy = np.clip(_exact_round(y0), 0, n - 1)
        sx = np.sign(dx)
        sy = np.sign(dy)
        kx = cx + (dx > 0)
        ky = cy + (dy > 0)
        lx = kx - 0.5
        ly = ky - 0.5
        x1 = x0 + dx
        y1 = y0 + dy
        # Reaching the line counts (a closed wall is touched at the end of the move too). The sign of a
        # rounded difference is exact, so this equals x1 >= lx (moving right) or x1 <= lx (left).
        hit_x = ((x1 - lx) * sx >= 0) & (dx != 0)
        hit_y = ((y1 - ly) * sy >= 0) & (dy != 0)
        # Fraction of the move at which each line is met (finite; meaningless where it is not hit, and
        # then unused: the order only matters when both lines are hit).
        tx = np.fmin((lx - x0) / (dx + (dx == 0)), 2.0)
        ty = np.fmin((ly - y0) / (dy + (dy == 0)), 2.0)
        x_first = tx <= ty

        # Checks on the free path (the other axis not blocked yet) ...
        bx_free = hit_x & self._blocked(self._v, self._h, kx, y0 + tx * dy)
        by_free = hit_y & self._blocked(self._h, self._v, ky, x0 + ty * dx)
        # ... and after the other axis was blocked first: it then sits in its start cell.
        bx_stay = hit_x & self._v.take((kx * n + cy).astype(np.intp))
        by_stay = hit_y & self._h.take((ky * n + cx).astype(np.intp))
        # Boolean selects as bit operations (np.where is slow on unpredictable masks).
        y_first = ~x_first
        block_x = (x_first & bx_free) | (y_first & ((by_free & bx_stay) | (~by_free & bx_free)))
        block_y = (y_first & by_free) | (x_first & ((bx_free & by_stay) | (~bx_free & by_free)))

        out = np.empty(pos.shape, dtype=np.float64)
        out[..., 0] = _select(block_x, lx - sx * ex, x1)
        out[..., 1] = _select(block_y, ly - sy * ey, y1)
        return out

    def step_xy(
        self, x0: float, y0: float, dx: float, dy: float, rng: np.random.Generator | None = None
    ) -> tuple[float, float]:
        """One point, in plain Python floats: the same arithmetic as :meth:`step` (bit-identical results,
        the same random draws from ``rng``), about 10x faster than :meth:`step` on a single point. Used by
        :class:`PointMazeEnv`.

        Example:
            >>> PointMazeDynamics(push_back=1e-4).step_xy(0.0, 0.0, 0.0, -0.9)
            (0.0, -0.4999)
        """
        m, n, tol = self.max_action, self._n, self.tol
        if self.push_back is None:  # drawn before any early return, as in step; push_offs' arithmetic
            u0, u1 = (self.rng if rng is None else rng).random((2,)).tolist()
            ex = max(u0 * self.max_push_off, self.min_push_off)
            ey = max(u1 * self.max_push_off, self.min_push_off)
        else:
            ex = ey = self.push_back
        dx = min(max(dx, -m), m)
        dy = min(max(dy, -m), m)
        cx = math.floor(x0 + 0.5)
        cx = min(max(cx - (x0 < cx - 0.5), 0), n - 1)  # see _exact_round
        cy = math.floor(y0 + 0.5)
        cy = min(max(cy - (y0 < cy - 0.5), 0), n - 1)
        kx = cx + (dx > 0)
        ky = cy + (dy > 0)
        lx = kx - 0.5
        ly = ky - 0.5
        x1 = x0 + dx
        y1 = y0 + dy
        hit_x = dx != 0 and (x1 >= lx if dx > 0 else x1 <= lx)
        hit_y = dy != 0 and (y1 >= ly if dy > 0 else y1 <= ly)
        if not (hit_x or hit_y):
            return x1, y1
        tx = (lx - x0) / dx if hit_x else 2.0
        ty = (ly - y0) / dy if hit_y else 2.0

        def blocked(table: list[bool], other: list[bool], k: int, along: float) -> bool:
            lo_u = math.floor(along + (0.5 - tol))
            hi_u = math.floor(along + (0.5 + tol))
            if table[k * n + min(max(lo_u, 0), n - 1)] or table[k * n + min(max(hi_u, 0), n - 1)]:
                return True
            if lo_u == hi_u:
                return False
            cross = min(max(hi_u, 0), n) * n
            return other[cross + min(max(k - 1, 0), n - 1)] or other[cross + min(max(k, 0), n - 1)]

        if tx <= ty:
            block_x = hit_x and blocked(self._v_list, self._h_list, kx, y0 + tx * dy)
            if block_x:
                block_y = hit_y and self._h_list[ky * n + cx]
            else:
                block_y = hit_y and blocked(self._h_list, self._v_list, ky, x0 + ty * dx)
        else:
            block_y = hit_y and blocked(self._h_list, self._v_list, ky, x0 + ty * dx)
            if block_y:
                block_x = hit_x and self._v_list[kx * n + cy]
            else:
                block_x = hit_x and blocked(self._v_list, self._h_list, kx, y0 + tx * dy)
        x = (lx - ex if dx > 0 else lx + ex) if block_x else x1
        y = (ly - ey if dy > 0 else ly + ey) if block_y else y1
        return x, y

    @staticmethod
    def _sample_box(
        rng: np.random.Generator, region: tuple[np.ndarray, np.ndarray], n: int | None
    ) -> np.ndarray:
        size = (2,) if n is None else (n, 2)
        return rng.uniform(region[0], region[1], size=size)

    def sample_start(self, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
        """Uniform start positions in ``self.start_region`` (the start cell, ``START_MARGIN`` from its walls).

        Args:
            rng: NumPy generator.
            n: number of positions (``None`` gives one position of shape ``[2]``).

        Returns:
            float64 array ``[2]`` or ``[n, 2]``.
        """
        return self._sample_box(rng, self.start_region, n)

    def sample_goal(self, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
        """Uniform desired goals in ``self.goal_region`` (the goal cell, ``GOAL_MARGIN`` from its walls).

        Args:
            rng: NumPy generator.
            n: number of goals (``None`` gives one goal of shape ``[2]``).

        Returns:
            float64 array ``[2]`` or ``[n, 2]``.
        """
        return self._sample_box(rng, self.goal_region, n)


def _is_torch(x: Any) -> bool:
    return type(x).__module__.startswith("torch")


def compute_reward(achieved_goal: Any, desired_goal: Any, threshold: float = SUCCESS_DISTANCE) -> Any:
    """Sparse reward: 0 where ``||achieved - desired|| < threshold``, else -1, over ``[..., 2]``.

    Works on NumPy arrays (float64 result) and torch tensors (result in the input's float dtype).

    Example:
        >>> compute_reward(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([0.1, 0.0]))
        array([ 0., -1.])
    """
    if _is_torch(achieved_goal) or _is_torch(desired_goal):
        import torch

        ag = torch.as_tensor(achieved_goal)
        dg = torch.as_tensor(desired_goal, device=ag.device)
        dist = torch.linalg.vector_norm(ag - dg, dim=-1)
        dtype = dist.dtype if dist.is_floating_point() else torch.get_default_dtype()
        return (dist < threshold).to(dtype) - 1.0
    diff = np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal, dtype=np.float64)
    return (np.linalg.norm(diff, axis=-1) < threshold).astype(np.float64) - 1.0


def cell_of(xy: Any) -> Any:
    """Index ``x + 10 y`` (0..99) of the cell that contains each position of ``xy[..., 2]``.

    Positions are rounded to the nearest cell centre and clipped into the maze.

    Args:
        xy: NumPy array or torch tensor ``[..., 2]``.

    Returns:
        int64 array / long tensor ``[...]``.

    Example:
        >>> cell_of(np.array([[0.2, -0.3], [9.1, 8.8]]))
        array([ 0, 99])
    """
    n = MAZE_SIZE
    if _is_torch(xy):
        import torch

        ij = torch.floor(xy + 0.5)
        ij = (ij - (xy < ij - 0.5).to(ij.dtype)).clamp(0, n - 1).long()
        return ij[..., 0] + n * ij[..., 1]
    ij = np.clip(_exact_round(np.asarray(xy, dtype=np.float64)), 0, n - 1).astype(np.int64)
    return ij[..., 0] + n * ij[..., 1]


def cells_reached(points: Any) -> int:
    """Number of distinct maze cells among ``points[..., 2]`` (NumPy or torch).

    Example:
        >>> cells_reached(np.array([[0.0, 0.0], [0.3, 0.1], [1.0, 0.0]]))
        2
    """
    cells = cell_of(points)
    if _is_torch(cells):
        import torch

        return int(torch.unique(cells).numel())
    return int(np.unique(cells).size)


def _as_cell(c: Any) -> tuple[int, int]:
    x, y = (int(np.clip(np.floor(float(v) + 0.5), 0, MAZE_SIZE - 1)) for v in c)
    return x, y


def shortest_path_cells(
    start: tuple[float, float] = START_CELL, goal: tuple[float, float] = GOAL_CELL
) -> list[tuple[int, int]]:
    """Shortest cell path through the open passages (breadth-first search), both ends included.

    Args:
        start: start cell ``(x, y)``; a continuous position is mapped to its cell.
        goal: goal cell ``(x, y)``, likewise.

    Returns:
        The cells ``[(x, y), ...]`` from ``start`` to ``goal``.

    Example:
        >>> len(shortest_path_cells((0, 0), (9, 9)))  # 22 passages from S to G
        23
    """
    s, g = _as_cell(start), _as_cell(goal)
    parent: dict[tuple[int, int], tuple[int, int] | None] = {s: None}
    queue = deque([s])
    while queue:
        cell = queue.popleft()
        if cell == g:
            break
        for nxt in _NEIGHBOURS[cell]:
            if nxt not in parent:
                parent[nxt] = cell
                queue.append(nxt)
    if g not in parent:  # cannot happen in a perfect maze; kept for edited layouts
        raise ValueError(f"no path from {s} to {g}")
    path = [g]
    while (prev := parent[path[-1]]) is not None:
        path.append(prev)
    return path[::-1]


def _disk_mask(h: int, w: int, cy: float, cx: float, r: float) -> np.ndarray:
    yy, xx = np.ogrid[:h, :w]
    return (yy + 0.5 - cy) ** 2 + (xx + 0.5 - cx) ** 2 <= r * r


class PointMazeEnv(GoalEnv):
    """Single PointMaze goal env (gymnasium-robotics ``GoalEnv`` API); id ``torchrl_mega/PointMaze-v0``.

    Observation: a Dict of float64 ``(x, y)`` Boxes on ``[-0.5, 9.5]^2``: ``observation`` and
    ``achieved_goal`` (both the position) and ``desired_goal``. Action: float32 Box ``[-0.95, 0.95]^2``
    (actions outside are clipped). Reward: 0 on success (distance < 0.15), else -1. ``terminated`` is
    False unless ``terminate_on_success`` (useful for evaluation); truncation comes from the TimeLimit of
    the registered id (50 steps). ``info["is_success"]`` is 0.0 / 1.0.

    Args:
        render_mode: ``None`` or ``"rgb_array"`` (a numpy drawing of maze, point and goal).
        distance_threshold: success radius.
        push_back: ``None`` (default, the reference's behaviour): a blocked move is pushed off the wall by
            U[0, 0.01), drawn from the env's seeded ``np_random``; a float: a fixed distance it is kept off
            the wall (the behaviour before, with ``1e-4``).
        terminate_on_success: end the episode on success (the paper's training episodes never do).
        cell_px: pixels per maze cell in renders.
        regions: ``"walls"`` (default, the reference's): starts uniform in ``[-0.45, 0.5]^2`` and goals in
            ``[8.5, 9.325]^2``, margins kept from walls only; ``"cell"`` (the behaviour before): margins from
            every side of the cell, ``[-0.45, 0.45]^2`` and ``[8.675, 9.325]^2``.

    ``reset(options=...)`` accepts ``{"start": (x, y), "goal": (x, y)}`` (each optional) to place the point
    or the desired goal instead of sampling them.

    Example:
        >>> import gymnasium as gym
        >>> import torchrl_mega  # registers the id
        >>> env = gym.make("torchrl_mega/PointMaze-v0")
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> reward, terminated, info["is_success"]
        (-1.0, False, 0.0)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        render_mode: str | None = None,
        distance_threshold: float = SUCCESS_DISTANCE,
        push_back: float | None = None,
        terminate_on_success: bool = False,
        cell_px: int = 24,
        regions: str = "walls",
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.distance_threshold = float(distance_threshold)
        self.terminate_on_success = bool(terminate_on_success)
        self.cell_px = int(cell_px)
        self.dynamics = PointMazeDynamics(push_back=push_back, regions=regions)
        box = gym.spaces.Box(LOW, HIGH, shape=(2,), dtype=np.float64)
        self.observation_space = gym.spaces.Dict(
            {"observation": box, "achieved_goal": box, "desired_goal": box}
        )
        self.action_space = gym.spaces.Box(-MAX_ACTION, MAX_ACTION, shape=(2,), dtype=np.float32)
        self._pos: np.ndarray | None = None
        self._goal = np.zeros(2)
        self._background: np.ndarray | None = None

    # --- GoalEnv API -------------------------------------------------------------------------------
    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> Any:
        """Sparse reward over ``[..., 2]`` goals (NumPy or torch); equals the reward of ``step``."""
        return compute_reward(achieved_goal, desired_goal, self.distance_threshold)

    def compute_terminated(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> Any:
        """Success when ``terminate_on_success``, else False, over ``[..., 2]`` goals (NumPy)."""
        success = compute_reward(achieved_goal, desired_goal, self.distance_threshold) == 0
        return success & self.terminate_on_success

    def compute_truncated(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> Any:
        """Always False: the registered TimeLimit truncates."""
        return np.zeros(np.shape(achieved_goal)[:-1], dtype=bool)

    # --- gymnasium API ---------------------------------------------------------------------------
    def _get_obs(self) -> dict[str, np.ndarray]:
        assert self._pos is not None
        return {
            "observation": self._pos.copy(),
            "achieved_goal": self._pos.copy(),
            "desired_goal": self._goal.copy(),
        }

    @staticmethod
    def _check_xy(name: str, xy: Any) -> np.ndarray:
        arr = np.asarray(xy, dtype=np.float64).reshape(-1)
        if arr.shape != (2,) or not np.all((arr > LOW) & (arr < HIGH)):
            raise ValueError(f"options[{name!r}] must be an (x, y) inside ({LOW}, {HIGH})^2, got {xy!r}")
        return arr.copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Sample a start in the start region and a desired goal in the goal region (or take them from
        options)."""
        super().reset(seed=seed)
        options = options or {}
        # Draw both every time so the sequence of random numbers does not depend on the options.
        start = self.dynamics.sample_start(self.np_random)
        goal = self.dynamics.sample_goal(self.np_random)
        self._pos = self._check_xy("start", options["start"]) if "start" in options else start
        self._goal = self._check_xy("goal", options["goal"]) if "goal" in options else goal
        return self._get_obs(), {}

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Apply the clipped action; returns ``(obs, reward, terminated, truncated, info)``."""
        if self._pos is None:
            raise RuntimeError("call reset() before step()")
        dx, dy = np.asarray(action, dtype=np.float64).reshape(2).tolist()
        if not (math.isfinite(dx) and math.isfinite(dy)):
            raise ValueError(f"action must be finite, got {action!r}")
        x, y = self.dynamics.step_xy(float(self._pos[0]), float(self._pos[1]), dx, dy, self.np_random)
        self._pos = np.array([x, y], dtype=np.float64)
        obs = self._get_obs()
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"]))
        success = reward == 0.0
        info = {"is_success": float(success)}
        return obs, reward, bool(success and self.terminate_on_success), False, info

    @property
    def position(self) -> np.ndarray:
        """Current ``(x, y)`` of the point (a copy)."""
        if self._pos is None:
            raise RuntimeError("call reset() first")
        return self._pos.copy()

    @property
    def goal(self) -> np.ndarray:
        """Current desired goal (a copy)."""
        return self._goal.copy()

    # --- rendering -------------------------------------------------------------------------------
    def _to_px(self, xy: np.ndarray) -> tuple[float, float]:
        """(row, col) pixel coordinates of a maze position (y grows upwards in the maze)."""
        s, pad = self.cell_px, self._pad
        return (HIGH - xy[1]) * s + pad, (xy[0] - LOW) * s + pad

    @property
    def _pad(self) -> int:
        return max(1, self.cell_px // 12)

    def _draw_background(self) -> np.ndarray:
        s, pad, n = self.cell_px, self._pad, MAZE_SIZE
        size = n * s + 2 * pad
        img = np.full((size, size, 3), 245, dtype=np.uint8)
        low, high = self.dynamics.goal_region  # shade the desired-goal region (y grows upwards)
        r0, c0 = self._to_px(np.array([low[0], high[1]]))  # top left corner
        r1, c1 = self._to_px(np.array([high[0], low[1]]))
        img[int(r0) : int(r1), int(c0) : int(c1)] = (255, 225, 225)
        for a, b in wall_segments():
            (r0, c0), (r1, c1) = self._to_px(a), self._to_px(b)
            rlo, rhi = int(round(min(r0, r1))) - pad, int(round(max(r0, r1))) + pad
            clo, chi = int(round(min(c0, c1))) - pad, int(round(max(c0, c1))) + pad
            img[max(rlo, 0) : rhi, max(clo, 0) : chi] = 30
        return img

    def render(self) -> np.ndarray | None:
        """An ``H x W x 3`` uint8 image of the maze, the goal (red disk of the success radius) and the
        point (blue), when ``render_mode == "rgb_array"``; else None."""
        if self.render_mode != "rgb_array":
            return None
        if self._background is None:
            self._background = self._draw_background()
        img = self._background.copy()
        h, w = img.shape[:2]
        radius = self.distance_threshold * self.cell_px
        img[_disk_mask(h, w, *self._to_px(self._goal), max(radius, 2.0))] = (220, 40, 40)
        if self._pos is not None:
            img[_disk_mask(h, w, *self._to_px(self._pos), max(0.12 * self.cell_px, 2.0))] = (30, 80, 220)
        return img
