"""Tests of the AntMaze goal envs: API, observation layout, distributions, reward, walls, physics."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import torchrl_mega  # noqa: F401  (registers the ids)
from torchrl_mega.envs.antmaze import U_MAZE, AntMazeEnv, antmaze_xml, maze_cells

BIG, SMALL = "torchrl_mega/AntMaze-v0", "torchrl_mega/AntMazeSmall-v0"
# Expected values written out from the spec rather than derived from the module.
GOAL_REGION = {BIG: ((-3.5, 12.5), (3.5, 19.5)), SMALL: ((-0.875, 3.125), (0.875, 4.875))}
FREE_SPACE = {BIG: (-4.0, 20.0), SMALL: (-1.0, 5.0)}
SCALE = {BIG: 8.0, SMALL: 2.0}
OPEN_CELLS_8 = {(0, 0), (8, 0), (16, 0), (16, 8), (16, 16), (8, 16), (0, 16)}


def _blocked_cells_8() -> set[tuple[int, int]]:
    ring = {(x, y) for x in range(-8, 25, 8) for y in range(-8, 25, 8) if x in (-8, 24) or y in (-8, 24)}
    return ring | {(0, 8), (8, 8)}


def _make(env_id: str, **kwargs) -> AntMazeEnv:
    return gym.make(env_id, **kwargs).unwrapped


@pytest.mark.parametrize("env_id", [BIG, SMALL])
def test_check_env(env_id):
    # Rendering is checked headless in its own test (check_env would also try the "human" mode).
    check_env(_make(env_id), skip_render_check=True)


@pytest.mark.parametrize("env_id", [BIG, SMALL])
def test_spaces_and_observation_layout(env_id):
    env = gym.make(env_id)
    assert env.spec.max_episode_steps == 500
    assert env.action_space == gym.spaces.Box(-30.0, 30.0, (8,), np.float32)
    obs, info = env.reset(seed=0)
    for key, dim in (("observation", 30), ("achieved_goal", 2), ("desired_goal", 2)):
        assert obs[key].shape == (dim,) and obs[key].dtype == np.float64
        assert env.observation_space[key].dtype == np.float64
    data = env.unwrapped.data
    assert obs["observation"][-1] == 0.0
    for t in range(1, 6):
        obs, *_ = env.step(env.action_space.sample())
        o = obs["observation"]
        np.testing.assert_array_equal(o[:15], data.qpos[:15])
        np.testing.assert_array_equal(o[15:29], data.qvel[:14])
        assert o[29] == pytest.approx(0.001 * t)
        np.testing.assert_array_equal(obs["achieved_goal"], data.qpos[:2])  # the torso's free joint
    env.reset(seed=1)
    assert env.step(env.action_space.sample())[0]["observation"][-1] == pytest.approx(0.001)


def test_timestep_and_frame_skip():
    env = _make(BIG)
    assert env.model.opt.timestep == pytest.approx(0.02)
    assert env.frame_skip == 5 and env.dt == pytest.approx(0.1)
    assert env.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    fast = AntMazeEnv(frame_skip=2)
    assert fast.dt == pytest.approx(0.04) and fast.metadata["render_fps"] == 25


def test_start_distribution():
    env = _make(BIG)
    qpos, qvel = [], []
    for seed in range(100):
        env.reset(seed=seed)
        qpos.append(env.data.qpos.copy())
        qvel.append(env.data.qvel.copy())
    qpos, qvel = np.array(qpos), np.array(qvel)
    assert np.abs(qpos[:, :2]).max() <= 0.1 and np.abs(qpos[:, :2]).max() > 0.08  # U(-0.1, 0.1) around 0
    assert np.all(np.abs(qpos[:, 2] - 0.75) <= 0.1)
    np.testing.assert_allclose(np.linalg.norm(qpos[:, 3:7], axis=1), 1.0)
    assert np.abs(qpos[:, 7:]).max() <= 0.1  # joints start at 0 + noise
    assert 0.08 < qvel.std() < 0.12 and abs(qvel.mean()) < 0.02
    assert len({tuple(q[:2]) for q in qpos}) == 100


@pytest.mark.parametrize("env_id", [BIG, SMALL])
def test_desired_goal_distribution(env_id):
    env = _make(env_id)
    (lx, ly), (hx, hy) = GOAL_REGION[env_id]
    goals = np.array([env.reset(seed=s)[0]["desired_goal"] for s in range(400)])
    assert np.all(goals >= [lx, ly]) and np.all(goals <= [hx, hy])
    width = hx - lx
    # Uniform over the region: its corners are approached and the mean is central.
    assert np.all(goals.min(0) < np.array([lx, ly]) + 0.05 * width)
    assert np.all(goals.max(0) > np.array([hx, hy]) - 0.05 * width)
    np.testing.assert_allclose(goals.mean(0), [(lx + hx) / 2, (ly + hy) / 2], atol=0.06 * width)
    # Unseeded resets continue the generator: goals differ between episodes.
    assert not np.array_equal(env.reset()[0]["desired_goal"], env.reset()[0]["desired_goal"])


def test_coverage_goal_distribution_small():
    env = AntMazeEnv(scaling=2.0, goal_distribution="coverage")
    cells = [(0, 0), (2, 0), (4, 0), (4, 2), (4, 4), (2, 4), (0, 4)]
    offsets = (-0.75, -0.25, 0.25, 0.75)
    grid = {(cx + dx, cy + dy) for cx, cy in cells for dx in offsets for dy in offsets}
    assert len(grid) == 112
    goals = {tuple(np.round(env.reset(seed=s)[0]["desired_goal"], 9)) for s in range(2000)}
    assert goals == grid


def test_success_distance_defaults():
    assert _make(BIG).success_distance == 1.0
    assert _make(SMALL).success_distance == 0.5
    assert AntMazeEnv(scaling=2.0, success_distance=0.25).success_distance == 0.25
    with pytest.raises(ValueError):
        AntMazeEnv(goal_low=(1.0, 1.0), goal_high=(0.0, 0.0))


@pytest.mark.parametrize(("env_id", "threshold"), [(BIG, 1.0), (SMALL, 0.5)])
def test_compute_reward_rule_and_vectorisation(env_id, threshold):
    env = _make(env_id)
    dg = np.array([3.0, -2.0])
    direction = np.array([0.6, 0.8])
    inside = dg + 0.999 * threshold * direction
    border = dg + np.array([threshold, 0.0])  # exactly at the threshold
    assert env.compute_reward(inside, dg, {}) == 0.0
    assert not np.signbit(env.compute_reward(inside, dg, {}))  # a plain 0, not -0
    assert env.compute_reward(border, dg, {}) == -1.0  # success needs distance strictly below
    rng = np.random.default_rng(0)
    ag = rng.uniform(-2, 2, (4, 5, 2)) * threshold + dg
    r = env.compute_reward(ag, np.broadcast_to(dg, ag.shape), None)
    assert r.shape == (4, 5) and r.dtype == np.float64
    expected = np.where(np.linalg.norm(ag - dg, axis=-1) < threshold, 0.0, -1.0)
    np.testing.assert_array_equal(r, expected)
    assert set(np.unique(r)) == {0.0, -1.0}


@pytest.mark.parametrize("terminate_on_success", [False, True])
def test_step_reward_matches_compute_reward(terminate_on_success):
    # A goal region collapsed onto the start and a small threshold: both outcomes occur as the ant moves.
    env = AntMazeEnv(
        success_distance=0.3,
        goal_low=(0.0, 0.0),
        goal_high=(0.0, 0.0),
        terminate_on_success=terminate_on_success,
    )
    env.action_space.seed(0)
    obs, info = env.reset(seed=0)
    assert info["is_success"] == 1.0  # the start lies within 0.1 * sqrt(2) of the goal
    outcomes = set()
    for _ in range(300):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert isinstance(reward, float) and isinstance(info["is_success"], float)
        assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert info["is_success"] == float(reward == 0.0)
        assert terminated == (terminate_on_success and reward == 0.0)
        assert truncated is False
        outcomes.add(reward)  # (the raw env may step on after a termination, which keeps this simple)
    assert outcomes == {0.0, -1.0}


def test_truncation_after_500_steps():
    env = gym.make(BIG)
    env.reset(seed=0)
    zeros = np.zeros(8, np.float32)
    for t in range(1, 501):
        _, _, terminated, truncated, _ = env.step(zeros)
        assert not terminated
        assert truncated == (t == 500)


@pytest.mark.parametrize("env_id", [BIG, SMALL])
def test_wall_geoms_follow_block_map(env_id):
    env = _make(env_id)
    s = SCALE[env_id]
    model = env.model
    walls = [model.geom(i) for i in range(model.ngeom) if model.geom(i).name.startswith("wall_")]
    centres = {(round(float(g.pos[0] * 8 / s)), round(float(g.pos[1] * 8 / s))) for g in walls}
    assert len(walls) == 18 and centres == _blocked_cells_8()
    for g in walls:
        np.testing.assert_allclose(g.size[:2], [s / 2, s / 2])
        assert g.type[0] == mujoco.mjtGeom.mjGEOM_BOX
        assert g.pos[2] - g.size[2] == pytest.approx(0.0)
        assert g.size[2] == pytest.approx(max(s / 4, 1.0))  # HIRO's 0.5 * scaling tall, at least 2
        assert g.contype[0] == 1 and g.conaffinity[0] == 1
    # The helper the plots use agrees with the geoms.
    xy = np.array([[x * s / 8, y * s / 8] for x in range(-8, 25, 8) for y in range(-8, 25, 8)])
    free = env.is_free(xy)
    expected = [(x, y) in OPEN_CELLS_8 for x in range(-8, 25, 8) for y in range(-8, 25, 8)]
    np.testing.assert_array_equal(free, expected)
    lo, hi = FREE_SPACE[env_id]
    assert env.is_free([lo + 1e-6, lo + 1e-6]) and not env.is_free([lo - 1e-6, 0.0])
    assert env.is_free([hi - 1e-6, hi - 1e-6]) and not env.is_free([0.0, hi + 1e-6])


def _push_torso(env: AntMazeEnv, start_xy, force_xy, steps: int = 100) -> np.ndarray:
    env.reset(seed=0)
    qpos = env.data.qpos.copy()
    qpos[:2] = start_xy
    env.set_state(qpos, np.zeros(env.model.nv))
    env.data.xfrc_applied[env.model.body("torso").id, :2] = force_xy
    path = np.array([env.step(np.zeros(8))[0]["achieved_goal"] for _ in range(steps)])
    env.data.xfrc_applied[:] = 0.0
    return path


@pytest.mark.parametrize(
    ("env_id", "start", "force", "axis", "limit"),
    [
        (BIG, (8.0, 0.0), (0.0, 30.0), 1, 4.0),  # from the bottom corridor into the (8, 8) block
        (BIG, (16.0, 8.0), (-30.0, 0.0), 0, 12.0),  # from the right corridor into the (8, 8) block
        (BIG, (0.0, 0.0), (-30.0, 0.0), 0, -4.0),  # into the outer wall
        (SMALL, (2.0, 0.0), (0.0, 30.0), 1, 1.0),  # small maze: into the (2, 2) block
    ],
)
def test_walls_stop_the_torso(env_id, start, force, axis, limit):
    env = _make(env_id)
    path = _push_torso(env, start, force)
    sign = np.sign(force[axis])
    travelled = sign * (path[:, axis] - start[axis])
    reach = sign * (limit - start[axis])
    assert travelled.max() > reach - 0.5  # the force drove the ant up to the wall ...
    assert travelled.max() < reach - 0.1  # ... whose face the torso (radius 0.25) never crosses
    assert np.all(env.is_free(path))


@pytest.mark.parametrize("env_id", [BIG, SMALL])
def test_random_actions_stay_inside_and_finite(env_id):
    env = gym.make(env_id)
    env.action_space.seed(1)
    env.reset(seed=1)
    lo, hi = FREE_SPACE[env_id]
    data = env.unwrapped.data
    for _ in range(300):
        obs, *_ = env.step(env.action_space.sample())
        xy = obs["achieved_goal"]
        assert np.all(xy > lo) and np.all(xy < hi) and env.unwrapped.is_free(xy)
        assert np.all(np.isfinite(data.qpos)) and np.abs(data.qvel).max() < 1e3
        assert 0.1 < data.qpos[2] < 1.5  # torso height stays physical


def test_seeding_determinism():
    a, b = gym.make(BIG), gym.make(BIG)
    actions = np.random.default_rng(0).uniform(-30, 30, (30, 8)).astype(np.float32)
    oa, _ = a.reset(seed=7)
    ob, _ = b.reset(seed=7)
    for act in actions:
        for key in oa:
            np.testing.assert_array_equal(oa[key], ob[key])
        oa, ra, *_ = a.step(act)
        ob, rb, *_ = b.step(act)
        assert ra == rb
    oc, _ = b.reset(seed=8)
    od, _ = a.reset(seed=7)
    assert not np.array_equal(oc["observation"], od["observation"])
    assert not np.array_equal(oc["desired_goal"], od["desired_goal"])


def test_actions_reach_the_actuators():
    env = _make(BIG)
    env.reset(seed=0)
    model, data = env.model, env.data
    assert model.nu == 8 and np.all(model.actuator_gear[:, 0] == 1.0)
    action = np.array([30, -30, 15, -15, 30, 30, -30, -30], np.float32)
    env.step(action)
    np.testing.assert_allclose(data.actuator_force, action)
    # Each motor drives its own hinge (dof 6 + joint index - 1), in HIRO's order hip_4, ankle_4, hip_1, ...
    dof = {model.joint(j).name: model.jnt_dofadr[j] for j in range(model.njnt)}
    order = ["hip_4", "ankle_4", "hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3"]
    np.testing.assert_allclose(data.qfrc_actuator[[dof[n] for n in order]], action)
    env.step(np.full(8, 100.0, np.float32))  # outside the range: the actuators clamp
    np.testing.assert_allclose(data.actuator_force, 30.0)
    # Torques move the legs: full torque versus none from the same state.
    env.reset(seed=0)
    still = env.step(np.zeros(8, np.float32))[0]["observation"][7:15]
    env.reset(seed=0)
    pushed = env.step(np.full(8, 30.0, np.float32))[0]["observation"][7:15]
    assert np.abs(pushed - still).min() > 1e-3


# An open-loop gait (per-joint offset + amplitude * sin(2 pi t / period + phase), found by a small
# cross-entropy search) that walks the ant along +x: the physics allow locomotion.
_GAIT_PERIOD = 9.8
_GAIT_AMP = np.array([17, -28, -2, -28, -26, -26, -29, -30], float)
_GAIT_PHASE = np.array([1.5, 5.7, 3.8, 0.6, 3.9, 4.8, 5.2, 6.1])
_GAIT_OFFSET = np.array([-11, 14, 30, 18, -1, 29, 11, 13], float)


def test_ant_walks_with_a_periodic_gait():
    env = _make(BIG)
    for seed in range(3):
        start = env.reset(seed=seed)[0]["achieved_goal"].copy()
        for t in range(100):
            action = _GAIT_OFFSET + _GAIT_AMP * np.sin(2 * np.pi * t / _GAIT_PERIOD + _GAIT_PHASE)
            obs, *_ = env.step(np.clip(action, -30, 30))
        dx, dy = obs["achieved_goal"] - start
        assert dx > 3.0 and abs(dy) < 2.5, (seed, dx, dy)
        assert obs["observation"][2] > 0.4  # upright, not dragged on its back


def test_pickle_round_trip():
    env = AntMazeEnv(scaling=2.0, success_distance=0.3, goal_distribution="coverage", frame_skip=4)
    clone = pickle.loads(pickle.dumps(env))
    assert (clone.scaling, clone.success_distance, clone.goal_distribution, clone.frame_skip) == (
        2.0,
        0.3,
        "coverage",
        4,
    )
    a, b = env.reset(seed=5)[0], clone.reset(seed=5)[0]
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])


def test_maze_cells_and_xml():
    cells = maze_cells(U_MAZE, 8.0)
    assert {tuple(c) for c in cells["free"].astype(int)} == OPEN_CELLS_8
    assert {tuple(c) for c in cells["walls"].astype(int)} == _blocked_cells_8()
    np.testing.assert_array_equal(cells["start"], [0, 0])
    np.testing.assert_array_equal(cells["goal"], [0, 16])
    model = mujoco.MjModel.from_xml_string(antmaze_xml(U_MAZE, 8.0))
    torso = model.body("torso")
    np.testing.assert_allclose(torso.pos, [0, 0, 0.75])
    assert model.geom("torso_geom").size[0] == pytest.approx(0.25)
    assert model.nq == 15 and model.nv == 14
    np.testing.assert_allclose(model.actuator_ctrlrange, np.tile([-30.0, 30.0], (8, 1)))
    with pytest.raises(ValueError):
        maze_cells(("###", "#.#", "###"), 1.0)  # no start cell


_RENDER_SCRIPT = textwrap.dedent(
    """
    import numpy as np, gymnasium as gym, torchrl_mega
    for mode in ("rgb_array", "depth_array"):
        env = gym.make("torchrl_mega/AntMazeSmall-v0", render_mode=mode, width=64, height=48)
        env.reset(seed=0)
        frame = env.render()
        assert frame.shape[:2] == (48, 64), frame.shape
        assert np.isfinite(frame).all() and frame.std() > 0
        env.close()
    print("RENDER_OK")
    """
)


def test_headless_render():
    # A separate process: the GL backend is fixed per process and other tests may use another one.
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).parents[2]), env.get("PYTHONPATH", "")])
    proc = subprocess.run(
        [sys.executable, "-c", _RENDER_SCRIPT], env=env, capture_output=True, text=True, timeout=120
    )
    if "RENDER_OK" not in proc.stdout:
        if "could not render" in proc.stderr:
            pytest.skip(f"no OpenGL backend for MUJOCO_GL={env['MUJOCO_GL']}: {proc.stderr[-300:]}")
        pytest.fail(proc.stderr[-2000:])
