"""Tests of the PointMaze layout, the batched wall dynamics, the goal env and the maze plot."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import torchrl_mega  # noqa: F401  (registers the ids)
from torchrl_mega.envs.pointmaze import (
    GOAL_CELL,
    GOAL_MARGIN,
    H_WALLS,
    MAZE_SIZE,
    PASSAGES,
    START_CELL,
    START_MARGIN,
    V_WALLS,
    PointMazeDynamics,
    PointMazeEnv,
    cell_of,
    cells_reached,
    shortest_path_cells,
    wall_segments,
)
from torchrl_mega.plotting.maze import plot_pointmaze

ENV_ID = "torchrl_mega/PointMaze-v0"
PASSAGES_JSON = Path(__file__).parents[2].parent / "shared" / "data" / "pointmaze_passages.json"
EPS = 1e-4  # the fixed push-back of the tests that need exact positions (push_back=EPS)
MAX_PUSH = 0.01  # the reference's random push-off is U[0, 0.01)
# The reference's measured regions (method-details.md): margins from walls only, not from open sides.
START_LOW, START_HIGH = (-0.45, -0.45), (0.5, 0.5)
GOAL_LOW, GOAL_HIGH = (8.5, 8.5), (9.325, 9.325)


def _load_json_passages() -> set[tuple[tuple[int, int], tuple[int, int]]]:
    pairs = json.loads(PASSAGES_JSON.read_text())
    return {tuple(sorted((tuple(a), tuple(b)))) for a, b in pairs}


@pytest.fixture(scope="module")
def reference_passages() -> set[tuple[tuple[int, int], tuple[int, int]]]:
    """The json's passages when available (independent of the package), else the package's own
    (which test_layout_matches_passages_json pins to the json wherever the json exists)."""
    return _load_json_passages() if PASSAGES_JSON.exists() else set(PASSAGES)


def _walls_from_passages(passages: set) -> np.ndarray:
    """Closed unit wall segments [W, 2, 2]: every cell side that is not an open passage."""
    segs = []
    n = MAZE_SIZE
    for k in range(n + 1):  # vertical line x = k - 0.5, beside row r
        for r in range(n):
            if not (0 < k < n and ((k - 1, r), (k, r)) in passages):
                segs.append(((k - 0.5, r - 0.5), (k - 0.5, r + 0.5)))
    for k in range(n + 1):  # horizontal line y = k - 0.5, beside column c
        for c in range(n):
            if not (0 < k < n and ((c, k - 1), (c, k)) in passages):
                segs.append(((c - 0.5, k - 0.5), (c + 0.5, k - 0.5)))
    return np.asarray(segs, dtype=np.float64)


def _segments_intersect(a: np.ndarray, b: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Does segment a[m]-b[m] touch the closed segment walls[w]? General orientation test, [M, W]."""
    A, B = a[:, None, :], b[:, None, :]
    C, D = walls[None, :, 0, :], walls[None, :, 1, :]

    def orient(p, q, r):
        return np.sign(
            (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
            - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])
        )

    o1, o2, o3, o4 = orient(A, B, C), orient(A, B, D), orient(C, D, A), orient(C, D, B)
    straddle = (o1 * o2 <= 0) & (o3 * o4 <= 0)
    collinear = (o1 == 0) & (o2 == 0)
    overlap = np.ones_like(straddle)
    for ax in (0, 1):
        lo = np.maximum(np.minimum(A[..., ax], B[..., ax]), np.minimum(C[..., ax], D[..., ax]))
        hi = np.minimum(np.maximum(A[..., ax], B[..., ax]), np.maximum(C[..., ax], D[..., ax]))
        overlap &= lo <= hi
    return straddle & (~collinear | overlap)


class _Uniforms:
    """Stands in for a NumPy generator: ``random(size)`` hands out given uniforms (to replay draws)."""

    def __init__(self, u: np.ndarray) -> None:
        self.u = np.asarray(u, dtype=np.float64)

    def random(self, size: tuple[int, ...]) -> np.ndarray:
        return self.u.reshape(size).copy()


def _cells(xy: np.ndarray) -> np.ndarray:
    # Exact: count the half-integer lines at or below each coordinate (no rounding in xy + 0.5).
    lines = np.arange(MAZE_SIZE + 1) - 0.5
    return np.clip((xy[..., None] >= lines).sum(-1) - 1, 0, MAZE_SIZE - 1)


def _adversarial_actions(rng: np.random.Generator, pos: np.ndarray, sticky: np.ndarray) -> np.ndarray:
    """A mix of random moves and moves aimed at walls, grid lines, vertices and corners."""
    n = len(pos)
    mode = rng.integers(0, 9, size=n)
    act = rng.uniform(-0.95, 0.95, size=(n, 2))  # mode 0
    sgn = rng.choice([-1.0, 1.0], size=(n, 2))
    axis = rng.integers(0, 2, size=n)
    full_axis = np.zeros((n, 2))
    full_axis[np.arange(n), axis] = 0.95 * sgn[np.arange(n), axis]
    act = np.where((mode == 1)[:, None], full_axis, act)  # straight into / away from walls
    along = full_axis.copy()
    along[np.arange(n), 1 - axis] = rng.uniform(-0.95, 0.95, size=n)
    act = np.where((mode == 2)[:, None], along, act)  # into a wall while sliding along it
    act = np.where((mode == 3)[:, None], 0.95 * sgn, act)  # full diagonal into corners
    act = np.where((mode == 4)[:, None], rng.uniform(-3, 3, size=(n, 2)), act)  # clipped
    # End exactly on the next grid line (or vertex) ahead.
    line = np.floor(pos + 0.5) + np.where(sgn > 0, 0.5, -0.5)
    act = np.where((mode == 5)[:, None], line - pos, act)
    # Pass exactly through the nearest grid vertex ahead (when in range).
    through = (line - pos) * rng.uniform(1.0, 2.5, size=(n, 1))
    act = np.where((mode == 6)[:, None], through, act)
    act = np.where((mode == 7)[:, None], rng.uniform(-1e-5, 1e-5, size=(n, 2)), act)  # pinned jitter
    act = np.where((mode == 8)[:, None], sticky, act)  # keep pushing one way: corners, long slides
    return act


# --- layout ---------------------------------------------------------------------------------------
def test_layout_matches_passages_json() -> None:
    if not PASSAGES_JSON.exists():
        pytest.skip(f"{PASSAGES_JSON} is absent: cannot compare the encoded layout with the reference")
    raw = json.loads(PASSAGES_JSON.read_text())
    assert len(raw) == 99
    assert set(PASSAGES) == _load_json_passages()


def test_layout_is_a_closed_perfect_maze() -> None:
    assert V_WALLS.shape == H_WALLS.shape == (MAZE_SIZE + 1, MAZE_SIZE)
    assert V_WALLS[0].all() and V_WALLS[-1].all() and H_WALLS[0].all() and H_WALLS[-1].all()
    assert len(PASSAGES) == 99
    # Each passage joins neighbouring cells and is an opening in exactly one grid side.
    for (x1, y1), (x2, y2) in PASSAGES:
        assert abs(x1 - x2) + abs(y1 - y2) == 1
    n_sides = 2 * MAZE_SIZE * (MAZE_SIZE + 1)
    assert V_WALLS.sum() + H_WALLS.sum() == n_sides - 99 == len(wall_segments())
    # 99 edges joining all 100 cells: a spanning tree.
    seen, stack = {START_CELL}, [START_CELL]
    while stack:
        c = stack.pop()
        for a, b in PASSAGES:
            for u, v in ((a, b), (b, a)):
                if u == c and v not in seen:
                    seen.add(v)
                    stack.append(v)
    assert len(seen) == MAZE_SIZE**2
    assert START_CELL == (0, 0) and GOAL_CELL == (9, 9)


def test_wall_segments_match_reference(reference_passages: set) -> None:
    ours = {tuple(map(tuple, np.round(s, 6))) for s in wall_segments()}
    ref = {tuple(map(tuple, np.round(s, 6))) for s in _walls_from_passages(reference_passages)}
    assert ours == ref


def test_shortest_path_start_to_goal(reference_passages: set) -> None:
    path = shortest_path_cells(START_CELL, GOAL_CELL)
    assert path[0] == (0, 0) and path[-1] == (9, 9)
    assert len(path) == 23  # 23 cells, both ends included: 22 passages crossed
    assert len(set(path)) == len(path)
    for a, b in zip(path[:-1], path[1:], strict=True):
        assert tuple(sorted((a, b))) in reference_passages
    # Continuous positions map to their cells; reversing gives the reversed path.
    assert shortest_path_cells((0.3, -0.2), (8.8, 9.2)) == path
    assert shortest_path_cells(GOAL_CELL, START_CELL) == path[::-1]
    assert shortest_path_cells((4, 4), (4, 4)) == [(4, 4)]


def test_cell_helpers() -> None:
    xy = np.array([[0.0, 0.0], [0.49, -0.49], [0.51, 0.0], [9.4, 9.4], [3.2, 7.7], [-5.0, 20.0]])
    expected = np.array([0, 0, 1, 99, 3 + 80, 0 + 90])
    np.testing.assert_array_equal(cell_of(xy), expected)
    t = cell_of(torch.as_tensor(xy))
    assert t.dtype == torch.long
    np.testing.assert_array_equal(t.numpy(), expected)
    assert cell_of(xy.reshape(2, 3, 2)).shape == (2, 3)
    assert cells_reached(xy) == 5
    assert cells_reached(torch.as_tensor(xy, dtype=torch.float32)) == 5
    grid = np.stack(np.meshgrid(np.arange(10.0), np.arange(10.0)), -1)
    assert cells_reached(grid) == 100
    assert sorted(cell_of(grid).reshape(-1).tolist()) == list(range(100))


# --- dynamics ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("push_back", [None, EPS])
def test_random_and_adversarial_moves_never_cross_walls(
    reference_passages: set, push_back: float | None
) -> None:
    rng = np.random.default_rng(12345)
    dyn = PointMazeDynamics(push_back=push_back)
    walls = _walls_from_passages(reference_passages)
    n, steps = 2000, 150
    pos = rng.uniform(-0.5 + 1e-3, 9.5 - 1e-3, size=(n, 2))
    pos[: n // 4] = dyn.sample_start(rng, n // 4)
    compass = 0.95 * np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [1, 1], [1, -1], [-1, 1], [-1, -1]], float)
    sticky = compass[rng.integers(0, 8, size=n)]
    blocked_moves = 0
    for t in range(steps):
        change = rng.random(n) < 0.1
        sticky[change] = compass[rng.integers(0, 8, size=change.sum())]
        act = _adversarial_actions(rng, pos, sticky)
        u = rng.random((n, 2))  # the push-off draws, replayed below for the single-point path
        new = dyn.step(pos, act, rng=_Uniforms(u))
        clipped = np.clip(act, -0.95, 0.95)
        blocked_moves += int(np.any(~np.isclose(new, pos + clipped, atol=0, rtol=0), axis=1).sum())

        # Inside the free space.
        assert np.all((new >= -0.5) & (new <= 9.5)), f"left the maze at step {t}"
        # The straight move from pre to post never touches a closed wall segment.
        hits = _segments_intersect(pos, new, walls)
        assert not hits.any(), f"step {t}: {pos[hits.any(1)][:3]} -> {new[hits.any(1)][:3]}"
        # A move never goes further than its clipped action, per axis (a start closer to a wall than
        # the push-off can be pushed back by up to that distance).
        assert np.all(np.abs(new - pos) <= np.maximum(np.abs(clipped), dyn.max_push) + 1e-12)
        # Cells change only through open passages (diagonal moves: through the intermediate cell).
        c0, c1 = _cells(pos), _cells(new)
        assert np.all(np.abs(c1 - c0) <= 1)
        for i in np.nonzero(np.any(c0 != c1, axis=1))[0]:
            a, b = tuple(c0[i]), tuple(c1[i])
            if a[0] != b[0] and a[1] != b[1]:
                line = (np.maximum(c0[i], c1[i]) - 0.5).astype(float)
                tcross = (line - pos[i]) / (new[i] - pos[i])
                via = []
                if tcross[0] <= tcross[1]:
                    via.append((b[0], a[1]))
                if tcross[1] <= tcross[0]:
                    via.append((a[0], b[1]))
                for m in via:
                    assert tuple(sorted((a, m))) in reference_passages
                    assert tuple(sorted((m, b))) in reference_passages
            else:
                assert tuple(sorted((a, b))) in reference_passages, f"jumped {a} -> {b}"
        # The single-point fast path is bit-identical to the batched core.
        for i in range(0, n, 25):
            xy = dyn.step_xy(*pos[i].tolist(), *act[i].tolist(), rng=_Uniforms(u[i]))
            assert xy == tuple(new[i].tolist())
        pos = new
    # The adversarial mix must really have pressed against walls a lot.
    assert blocked_moves > 0.2 * n * steps
    assert cells_reached(pos) > 50


@pytest.mark.parametrize("push_back", [1e-4, 1e-3])
def test_sliding_keeps_the_parallel_component(push_back: float) -> None:
    """For every wall side: a move into it stops push_back off it and keeps its parallel component."""
    rng = np.random.default_rng(0)
    dyn = PointMazeDynamics(push_back=push_back)
    pos, act, expected = [], [], []
    for normal_axis, table in ((0, V_WALLS), (1, H_WALLS)):
        par_axis = 1 - normal_axis
        for k, c in zip(*np.nonzero(table), strict=True):
            wall = k - 0.5
            for side in (-1, 1):  # the cell below/left (-1) or above/right (+1) of the line
                cell_n = k - 1 if side < 0 else k
                if not 0 <= cell_n < MAZE_SIZE:
                    continue
                for _ in range(5):
                    dist = rng.uniform(0.05, 0.5)  # distance of the start from the wall
                    p = np.empty(2)
                    p[normal_axis] = wall + dist if side > 0 else wall - dist
                    p[par_axis] = c + rng.uniform(-0.45, 0.45)
                    d = np.empty(2)
                    d[normal_axis] = -side * rng.uniform(dist + 1e-3, 0.95)
                    lo, hi = c - 0.45 - p[par_axis], c + 0.45 - p[par_axis]
                    d[par_axis] = rng.uniform(max(lo, -0.95), min(hi, 0.95))
                    e = p + d
                    e[normal_axis] = wall + side * push_back
                    pos.append(p)
                    act.append(d)
                    expected.append(e)
    pos, act, expected = map(np.asarray, (pos, act, expected))
    assert len(pos) > 500
    new = dyn.step(pos, act)
    np.testing.assert_allclose(new, expected, rtol=0, atol=1e-12)
    # Pinned against the wall: pushing straight into it again does not move it at all, and pushing
    # into it while sliding back moves only the parallel coordinate (back to where it started).
    normal_mask = np.abs(expected - (pos + act)) > 0
    push = np.where(normal_mask, act, 0.0)
    np.testing.assert_array_equal(dyn.step(new, push), new)
    back = np.where(normal_mask, act, -act)
    np.testing.assert_allclose(dyn.step(new, back), np.where(normal_mask, new, pos), rtol=0, atol=1e-12)


def test_corners_and_passages() -> None:
    dyn = PointMazeDynamics(push_back=EPS)
    # Cell (0, 0): outer walls south and west. A diagonal into that corner is stopped on both axes.
    np.testing.assert_allclose(
        dyn.step([[-0.2, -0.2]], [[-0.9, -0.9]]), [[-0.5 + EPS, -0.5 + EPS]], atol=1e-12
    )
    # Every cell corner whose two sides are walls of that cell blocks a diagonal on both axes.
    pos, act, expected = [], [], []
    for cx in range(MAZE_SIZE):
        for cy in range(MAZE_SIZE):
            for sx in (-1, 1):
                for sy in (-1, 1):
                    wall_x = V_WALLS[cx + (sx > 0), cy]
                    wall_y = H_WALLS[cy + (sy > 0), cx]
                    if wall_x and wall_y:
                        pos.append((cx, cy))
                        act.append((0.9 * sx, 0.9 * sy))
                        expected.append((cx + sx * (0.5 - EPS), cy + sy * (0.5 - EPS)))
    assert len(pos) > 20
    np.testing.assert_allclose(dyn.step(np.array(pos, float), act), expected, atol=1e-12)
    # Two lines in one move: through an open passage, then into a wall beyond it, which keeps the
    # parallel remainder. East from (0, 0) into (1, 0), whose north side is a wall ...
    assert ((0, 0), (1, 0)) in PASSAGES and ((1, 0), (1, 1)) not in PASSAGES
    np.testing.assert_allclose(dyn.step([[0.3, 0.2]], [[0.6, 0.5]]), [[0.9, 0.5 - EPS]], atol=1e-12)
    # ... and north from (0, 0) into (0, 1), whose east side is a wall.
    assert ((0, 0), (0, 1)) in PASSAGES and ((0, 1), (1, 1)) not in PASSAGES
    np.testing.assert_allclose(dyn.step([[0.2, 0.3]], [[0.5, 0.6]]), [[0.5 - EPS, 0.9]], atol=1e-12)
    # Moves through every open passage are untouched.
    a = np.array([p[0] for p in sorted(PASSAGES)], float)
    b = np.array([p[1] for p in sorted(PASSAGES)], float)
    d = 0.9 * (b - a)
    np.testing.assert_array_equal(dyn.step(a, d), a + d)
    np.testing.assert_array_equal(dyn.step(b, -d), b - d)
    # Over-range actions are clipped; broadcasting one action over many points works.
    np.testing.assert_array_equal(dyn.step([[0.0, 0.0]], [[5.0, 0.0]]), [[0.95, 0.0]])
    assert dyn.step(np.zeros((7, 2)), np.array([0.1, 0.2])).shape == (7, 2)


@pytest.mark.parametrize("regions", ["walls", "cell"])
def test_start_and_goal_distributions(regions: str) -> None:
    dyn = PointMazeDynamics(regions=regions)
    rng = np.random.default_rng(7)
    if regions == "walls":  # the reference's regions, the default
        boxes = ((START_LOW, START_HIGH), (GOAL_LOW, GOAL_HIGH))
    else:  # the margin from every side of the cell
        boxes = tuple(
            (np.asarray(cell, float) - (0.5 - m), np.asarray(cell, float) + (0.5 - m))
            for cell, m in ((START_CELL, START_MARGIN), (GOAL_CELL, GOAL_MARGIN))
        )
    for sample, (low, high) in zip((dyn.sample_start, dyn.sample_goal), boxes, strict=True):
        low, high = np.asarray(low, float), np.asarray(high, float)
        pts = sample(rng, 40_000)
        assert pts.shape == (40_000, 2) and pts.dtype == np.float64
        assert np.all((pts >= low) & (pts < high))
        # The bounds are the measured ones, not just bounds: samples come within 1e-3 of every edge.
        assert np.all(pts.min(0) < low + 1e-3) and np.all(pts.max(0) > high - 1e-3)
        hist, _, _ = np.histogram2d(pts[:, 0], pts[:, 1], bins=5, range=list(zip(low, high, strict=True)))
        assert np.abs(hist / hist.mean() - 1).max() < 0.12  # 1600 per bin, sd 40: 4.8 sd
        assert sample(rng).shape == (2,)
        # Samples stay inside their cell (the open sides are the cell's edges).
        assert len(np.unique(cell_of(pts))) == 1
    # The env draws from the same distributions.
    env = PointMazeEnv(regions=regions)
    env.reset(seed=0)
    starts, goals = [], []
    for _ in range(2000):
        obs, _ = env.reset()
        starts.append(obs["observation"])
        goals.append(obs["desired_goal"])
    starts, goals = np.asarray(starts), np.asarray(goals)
    for pts, (low, high) in zip((starts, goals), boxes, strict=True):
        assert np.all((pts >= low) & (pts < high))
        assert np.all(pts.min(0) < np.asarray(low) + 0.01) and np.all(pts.max(0) > np.asarray(high) - 0.01)


def test_reference_regions_are_the_defaults() -> None:
    """Goal region [8.5, 9.325]^2 (area 0.68) and start region [-0.45, 0.5]^2, from the walls of the cells."""
    rng = np.random.default_rng(3)
    for dyn in (PointMazeDynamics(), PointMazeEnv().dynamics):
        starts, goals = dyn.sample_start(rng, 20_000), dyn.sample_goal(rng, 20_000)
        for pts, low, high in ((starts, START_LOW, START_HIGH), (goals, GOAL_LOW, GOAL_HIGH)):
            np.testing.assert_allclose(pts.min(0), low, atol=2e-3)
            np.testing.assert_allclose(pts.max(0), high, atol=2e-3)
            assert np.all((pts >= low) & (pts < high))
        area = np.prod(goals.max(0) - goals.min(0))
        assert abs(area - 0.68) < 0.01
    from torchrl_mega.envs.pointmaze import GOAL_REGION, START_REGION, cell_region

    np.testing.assert_allclose(np.asarray(START_REGION), [START_LOW, START_HIGH], atol=1e-12)
    np.testing.assert_allclose(np.asarray(GOAL_REGION), [GOAL_LOW, GOAL_HIGH], atol=1e-12)
    # Margins come from the walls: a side of a cell gets the margin exactly when it is a wall.
    for x in range(MAZE_SIZE):
        for y in range(MAZE_SIZE):
            low, high = cell_region((x, y), 0.1)
            np.testing.assert_allclose(
                low, [x - 0.5 + 0.1 * V_WALLS[x, y], y - 0.5 + 0.1 * H_WALLS[y, x]], atol=1e-12
            )
            np.testing.assert_allclose(
                high, [x + 0.5 - 0.1 * V_WALLS[x + 1, y], y + 0.5 - 0.1 * H_WALLS[y + 1, x]], atol=1e-12
            )
    with pytest.raises(ValueError):
        cell_region((0, 0), 0.1, "everywhere")


def _pinned_push_offs(dyn_or_env, n: int) -> np.ndarray:
    """Distances from the wall after pushing points straight into the outer walls (west and south of the
    start cell, east and north of the goal cell) from 0.3 away."""
    starts = np.array([[-0.2, 0.0], [0.0, -0.2], [9.2, 9.0], [9.0, 9.2]])
    moves = np.array([[-0.9, 0.0], [0.0, -0.9], [0.9, 0.0], [0.0, 0.9]])
    walls = np.array([-0.5, -0.5, 9.5, 9.5])
    axis = np.array([0, 1, 0, 1])
    out = []
    for i in range(n):
        k = i % 4
        if isinstance(dyn_or_env, PointMazeEnv):
            dyn_or_env.reset(options={"start": tuple(starts[k])})
            obs, *_ = dyn_or_env.step(moves[k].astype(np.float32))
            new = obs["observation"]
        else:
            new = dyn_or_env.step(starts[k : k + 1], moves[k : k + 1])[0]
        np.testing.assert_array_equal(new[1 - axis[k]], starts[k, 1 - axis[k]])  # no move along the wall
        out.append(abs(new[axis[k]] - walls[k]))
    return np.asarray(out)


def test_push_off_is_uniform_below_one_hundredth() -> None:
    """The reference pushes a blocked point off the wall by U[0, 0.01), not by a fixed distance."""
    for source in (PointMazeEnv(), PointMazeDynamics()):
        if isinstance(source, PointMazeEnv):
            source.reset(seed=0)
        d = _pinned_push_offs(source, 4000)
        assert np.all((d >= 0) & (d < MAX_PUSH))
        assert len(np.unique(d)) > 3900  # varies from hit to hit
        assert d.min() < 5e-5 and d.max() > MAX_PUSH - 5e-5
        assert abs(d.mean() - MAX_PUSH / 2) < 3e-4  # sd of the mean 4.6e-5
        hist, _ = np.histogram(d, bins=10, range=(0.0, MAX_PUSH))
        assert np.abs(hist / hist.mean() - 1).max() < 0.2  # 400 per bin, sd 20: 4 sd
    # Batched: every blocked axis gets its own draw.
    dyn = PointMazeDynamics()
    new = dyn.step(np.zeros((1000, 2)), np.array([-0.9, -0.9]), rng=np.random.default_rng(1))  # a corner
    d = new + 0.5
    assert np.all((d > 0) & (d < MAX_PUSH)) and len(np.unique(d)) == d.size
    # The env's draws come from its seeded np_random: the same seed gives the same push-offs.
    a, b = PointMazeEnv(), PointMazeEnv()
    a.reset(seed=5), b.reset(seed=5)
    np.testing.assert_array_equal(_pinned_push_offs(a, 50), _pinned_push_offs(b, 50))
    c = PointMazeEnv()
    c.reset(seed=6)
    assert not np.array_equal(_pinned_push_offs(a, 50), _pinned_push_offs(c, 50))


def test_fixed_push_back_option() -> None:
    """push_back=1e-4 keeps the behaviour before: every blocked point ends 1e-4 off the wall."""
    d = _pinned_push_offs(PointMazeDynamics(push_back=EPS), 40)
    np.testing.assert_allclose(d, EPS, rtol=0, atol=1e-12)
    env = PointMazeEnv(push_back=EPS)
    env.reset(seed=0)
    np.testing.assert_allclose(_pinned_push_offs(env, 40), EPS, rtol=0, atol=1e-12)
    with pytest.raises(ValueError):
        PointMazeDynamics(push_back=0.0)
    with pytest.raises(ValueError):
        PointMazeDynamics(max_push_off=0.1)


# --- env ---------------------------------------------------------------------------------------
def test_success_rule_and_reward() -> None:
    env = PointMazeEnv()
    for goal, reward in (
        ((0.1499, 0.0), 0.0),
        ((0.15, 0.0), -1.0),
        ((0.0, -0.1501), -1.0),
        ((0.1, 0.1), 0.0),
    ):
        obs, _ = env.reset(seed=0, options={"start": (0.0, 0.0), "goal": goal})
        obs, r, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        assert r == reward and isinstance(r, float)
        assert info["is_success"] == reward + 1.0 and isinstance(info["is_success"], float)
        assert terminated is False and truncated is False
    with pytest.raises(ValueError):
        env.reset(options={"start": (10.0, 0.0)})
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.array([np.nan, 0.0]))
    # Over-range actions are clipped to the action bound.
    env.reset(seed=0, options={"start": (0.0, 0.0)})
    obs, *_ = env.step(np.array([5.0, 0.0]))
    np.testing.assert_array_equal(obs["observation"], [0.95, 0.0])


def test_compute_reward_vectorised_equals_step_reward() -> None:
    env = gym.make(ENV_ID)
    env.action_space.seed(0)
    ags, dgs, rewards, successes = [], [], [], []
    for ep in range(12):
        # Half the episodes start next to the goal so both reward values occur.
        opts = {"start": (9.0 + 0.1 * np.sin(ep), 9.0)} if ep % 2 else None
        env.reset(seed=ep, options=opts)
        ag, dg, rw, sc = [], [], [], []
        for _ in range(50):
            act = env.action_space.sample() * (0.1 if ep % 2 else 1.0)
            obs, r, terminated, truncated, info = env.step(act)
            assert terminated is False
            ag.append(obs["achieved_goal"])
            dg.append(obs["desired_goal"])
            rw.append(r)
            sc.append(info["is_success"])
            np.testing.assert_array_equal(obs["observation"], obs["achieved_goal"])
        assert truncated is True  # the registered TimeLimit of 50 steps
        ags.append(ag), dgs.append(dg), rewards.append(rw), successes.append(sc)
    ags, dgs, rewards = np.asarray(ags), np.asarray(dgs), np.asarray(rewards)
    assert set(np.unique(rewards)) == {-1.0, 0.0}
    batch = env.unwrapped.compute_reward(ags, dgs, {})
    assert batch.shape == (12, 50)
    np.testing.assert_array_equal(batch, rewards)
    np.testing.assert_array_equal(np.asarray(successes), rewards + 1.0)
    tb = env.unwrapped.compute_reward(
        torch.as_tensor(ags, dtype=torch.float32), torch.as_tensor(dgs, dtype=torch.float32), None
    )
    assert tb.dtype == torch.float32
    np.testing.assert_array_equal(tb.numpy(), rewards)
    assert not env.unwrapped.compute_terminated(ags, dgs, {}).any()
    assert not env.unwrapped.compute_truncated(ags, dgs, {}).any()


def test_terminate_on_success_option() -> None:
    env = PointMazeEnv(terminate_on_success=True)
    env.reset(seed=0, options={"start": (9.0, 9.0), "goal": (9.05, 9.0)})
    obs, r, terminated, _, _ = env.step(np.zeros(2))
    assert r == 0.0 and terminated is True
    assert env.compute_terminated(obs["achieved_goal"], obs["desired_goal"], {})


def _check_env_warnings(env: gym.Env) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    return [str(w.message) for w in caught]


def test_check_env() -> None:
    assert _check_env_warnings(gym.make(ENV_ID, render_mode="rgb_array").unwrapped) == []
    assert _check_env_warnings(gym.make(ENV_ID).unwrapped) == []
    made = _check_env_warnings(gym.make(ENV_ID))
    # The only remaining warning is check_env's note that the made env is wrapped.
    assert all("different from the unwrapped" in m for m in made), made


def test_spaces() -> None:
    env = gym.make(ENV_ID)
    assert env.spec.max_episode_steps == 50
    act = env.action_space
    assert act.dtype == np.float32 and act.shape == (2,)
    np.testing.assert_array_equal(act.low, np.float32(-0.95))
    np.testing.assert_array_equal(act.high, np.float32(0.95))
    for key in ("observation", "achieved_goal", "desired_goal"):
        box = env.observation_space[key]
        assert box.dtype == np.float64 and box.shape == (2,)
        np.testing.assert_array_equal(box.low, -0.5)
        np.testing.assert_array_equal(box.high, 9.5)


def test_seeding_is_deterministic() -> None:
    def rollout(seed: int) -> np.ndarray:
        env = gym.make(ENV_ID)
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        out = [obs["observation"], obs["desired_goal"]]
        for _ in range(60):
            obs, _, _, truncated, _ = env.step(env.action_space.sample())
            out.append(obs["achieved_goal"])
            if truncated:
                obs, _ = env.reset()  # unseeded reset continues the seeded generator
                out += [obs["observation"], obs["desired_goal"]]
        return np.asarray(out)

    np.testing.assert_array_equal(rollout(3), rollout(3))
    assert not np.array_equal(rollout(3)[:2], rollout(4)[:2])


def test_render() -> None:
    env = PointMazeEnv(render_mode="rgb_array", cell_px=24)
    env.reset(seed=0, options={"start": (0.0, 0.0), "goal": (9.0, 9.0)})
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8
    assert img.shape[0] == img.shape[1] >= 240
    red = (img[..., 0] > 200) & (img[..., 1] < 80) & (img[..., 2] < 80)
    blue = (img[..., 2] > 200) & (img[..., 0] < 80)
    rows, cols = np.nonzero(blue)
    assert blue.sum() > 5 and rows.mean() > 0.85 * img.shape[0] and cols.mean() < 0.15 * img.shape[1]
    rows, cols = np.nonzero(red)
    assert red.sum() > 5 and rows.mean() < 0.15 * img.shape[0] and cols.mean() > 0.85 * img.shape[1]
    dark = img.max(axis=2) < 60
    assert 0.05 < dark.mean() < 0.4  # walls
    env.step(np.array([0.9, 0.0], np.float32))
    assert not np.array_equal(env.render(), img)
    assert PointMazeEnv().render() is None


def test_plot_pointmaze(tmp_path: Path) -> None:
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    rng = np.random.default_rng(0)
    dyn = PointMazeDynamics()
    pos = dyn.sample_start(rng, 8)
    traj = [pos]
    for _ in range(40):
        pos = dyn.step(pos, rng.uniform(-0.95, 0.95, size=pos.shape))
        traj.append(pos)
    traj = np.stack(traj, axis=1)  # [8, 41, 2]
    ax = plot_pointmaze(
        points=torch.as_tensor(traj.reshape(-1, 2)),
        values=np.tile(np.arange(41), 8),
        trajectories=traj,
        goal=(9.0, 9.0),
        title="coverage",
        colorbar=True,
        marker="s",
    )
    walls = [c for c in ax.collections if isinstance(c, LineCollection) and len(c.get_segments()) == 121]
    assert len(walls) == 1
    assert ax.get_title() == "coverage"
    out = tmp_path / "maze.png"
    ax.figure.savefig(out, dpi=60)
    assert out.stat().st_size > 1000
    # On given axes, with a list of ragged trajectories and no points.
    fig = Figure()
    ax2 = fig.add_subplot()
    assert plot_pointmaze(ax2, trajectories=[traj[0, :10], traj[1]], goal=np.zeros((3, 2))) is ax2
    fig.savefig(tmp_path / "maze2.png", dpi=40)
    assert (tmp_path / "maze2.png").stat().st_size > 500
