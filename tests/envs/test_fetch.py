"""Tests of the Fetch goal envs (PickAndPlace Hard / Height, Stack2) and their scripted controllers."""

from __future__ import annotations

import json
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

import torchrl_mega.envs  # noqa: F401  (registers the ids)
from torchrl_mega.envs.fetch import (
    FETCH_ASSET_DIR,
    STACK2_XML,
    FetchPickAndPlaceHeightEnv,
    FetchStack2Env,
    resolve_fetch_model,
)
from torchrl_mega.envs.scripted import pick_and_place_policy, rollout, stack2_policy

HARD = "torchrl_mega/FetchPickAndPlaceHard-v0"
HEIGHT = "torchrl_mega/FetchPickAndPlaceHeight-v0"
STACK2 = "torchrl_mega/FetchStack2-v0"
IDS = (HARD, HEIGHT, STACK2)


@pytest.fixture(scope="module")
def stack2() -> gym.Env:
    env = gym.make(STACK2)
    yield env
    env.close()


@pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum) value is -?infinity")
@pytest.mark.parametrize("env_id", IDS)
def test_check_env_and_spaces(env_id: str) -> None:
    env = gym.make(env_id)
    assert env.spec.max_episode_steps == 50
    # Rendering is checked in test_render_rgb_array (needs a headless GL backend).
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    goal_dim, obs_dim = (6, 40) if env_id == STACK2 else (3, 25)
    assert obs["observation"].shape == (obs_dim,)
    assert obs["achieved_goal"].shape == obs["desired_goal"].shape == (goal_dim,)
    assert env.action_space.shape == (4,)
    _, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert reward in (-1.0, 0.0) and not terminated and not truncated and "is_success" in info
    env.close()


def test_hard_goals_always_in_the_air() -> None:
    env = gym.make(HARD)
    base = env.unwrapped
    heights, xy = [], []
    for seed in range(300):
        obs, _ = env.reset(seed=seed)
        heights.append(obs["desired_goal"][2] - base.height_offset)
        xy.append(obs["desired_goal"][:2] - base.initial_gripper_xpos[:2])
    heights, xy = np.array(heights), np.array(xy)
    assert base.height_range == (0.2, 0.45)
    assert heights.min() >= 0.2 and heights.max() <= 0.45
    # Uniform over the range, not clumped (the original puts half of the goals at height 0).
    assert heights.min() < 0.22 and heights.max() > 0.43 and abs(np.median(heights) - 0.325) < 0.03
    assert np.abs(xy).max() <= 0.15 and np.abs(xy).max() > 0.14  # x, y as in FetchPickAndPlace


def test_height_env_default_and_custom_range() -> None:
    env = gym.make(HEIGHT)
    assert env.unwrapped.height_range == (0.0, 0.45)
    h = np.array([env.reset(seed=s)[0]["desired_goal"][2] - env.unwrapped.height_offset for s in range(200)])
    assert h.min() >= 0.0 and h.max() <= 0.45
    assert np.mean(h < 1e-9) == 0.0  # no 50 % mass on the table as in the original
    custom = gym.make(HEIGHT, height_range=(0.1, 0.15))
    h = np.array(
        [custom.reset(seed=s)[0]["desired_goal"][2] - custom.unwrapped.height_offset for s in range(100)]
    )
    assert h.min() >= 0.1 and h.max() <= 0.15 and h.max() - h.min() > 0.04
    with pytest.raises(ValueError):
        FetchPickAndPlaceHeightEnv(height_range=(0.3, 0.2))
    # EzPickle round trip keeps the range (used when envs are shipped to worker processes).
    clone = pickle.loads(pickle.dumps(custom.unwrapped))
    assert clone.height_range == (0.1, 0.15)


def test_height_env_keeps_original_reward_and_kwargs() -> None:
    env = gym.make(HARD, reward_type="dense")
    obs, _ = env.reset(seed=1)
    _, reward, _, _, _ = env.step(np.zeros(4, dtype=np.float32))
    assert reward < 0 and reward != -1.0  # dense: negative distance
    sparse = gym.make(HARD).unwrapped
    ag = np.zeros((5, 3))
    dg = np.array([[0.0, 0.0, 0.01], [0.0, 0.0, 0.06], [0.03, 0.03, 0.0], [0.04, 0.04, 0.0], [1, 1, 1]])
    np.testing.assert_array_equal(sparse.compute_reward(ag, dg, {}), [0, -1, 0, -1, -1])


def _stack2_resets(env: gym.Env, seeds: range) -> tuple[np.ndarray, np.ndarray]:
    """Achieved goals (block starts, [n, 2, 3]) and desired goals ([n, 6]) right after reset."""
    obs = [env.reset(seed=seed)[0] for seed in seeds]
    return np.array([o["achieved_goal"].reshape(2, 3) for o in obs]), np.array(
        [o["desired_goal"] for o in obs]
    )


def test_stack2_start_and_goal_distribution(stack2: gym.Env) -> None:
    base = stack2.unwrapped
    np.testing.assert_allclose(base.table_centre, [1.3, 0.75])
    starts, goals = _stack2_resets(stack2, range(300))
    # Top target exactly one block (5 cm) above the bottom one; bottom target on the table, at the
    # blocks' resting height.
    np.testing.assert_array_equal(goals[:, 3:5], goals[:, 0:2])
    np.testing.assert_allclose(goals[:, 5] - goals[:, 2], 0.05, atol=1e-12)
    np.testing.assert_allclose(goals[:, 2], base.height_offset, atol=1e-12)
    # Both blocks have to move: no reset is already a success.
    assert not base._is_success(starts.reshape(-1, 6), goals).any()
    offsets = starts[:, :, :2] - np.array(FetchStack2Env.BLOCK_CENTRES)
    assert np.abs(offsets).max() <= 0.03 + 1e-9 and np.abs(offsets).max() > 0.028
    np.testing.assert_allclose(starts[:, :, 2], base.height_offset, atol=1e-6)  # resting on the table
    assert base.height_offset == pytest.approx(0.425, abs=0.002)


def test_stack2_goals_in_reference_square_around_gripper_start(stack2: gym.Env) -> None:
    # Reference code: a 20 cm square centred on the gripper's start, (1.342, 0.749), not the table centre.
    base = stack2.unwrapped
    _, goals = _stack2_resets(stack2, range(400))
    rel = goals[:, :2] - base.initial_gripper_xpos[:2]
    assert np.abs(rel).max() <= 0.10
    for axis in range(2):  # reaches both edges of the square in x and y
        assert rel[:, axis].min() < -0.095 and rel[:, axis].max() > 0.095
    assert (base.goal_region, base.target_range) == ("reference", 0.10)


def test_stack2_appendix_goal_region_option() -> None:
    env = gym.make(STACK2, goal_region="appendix")
    base = env.unwrapped
    assert base.target_range == 0.15
    _, goals = _stack2_resets(env, range(300))
    rel = goals[:, :2] - base.table_centre
    assert np.abs(rel).max() <= 0.15 and np.abs(rel).max() > 0.14
    assert goals[:, 0].min() < base.initial_gripper_xpos[0] - 0.15  # outside the reference square
    narrow = gym.make(STACK2, goal_region="appendix", target_range=0.05)
    _, goals = _stack2_resets(narrow, range(50))
    assert np.abs(goals[:, :2] - base.table_centre).max() <= 0.05
    with pytest.raises(ValueError):
        FetchStack2Env(goal_region="table")
    with pytest.raises(ValueError):
        FetchStack2Env(min_goal_block_distance=-0.1)


def test_stack2_goals_near_block_starts_allowed_by_default(stack2: gym.Env) -> None:
    starts, goals = _stack2_resets(stack2, range(400))
    dist = np.linalg.norm(starts[:, :, :2] - goals[:, None, :2], axis=-1)  # [seed, block]
    assert (dist < 0.075).any(axis=0).all()  # near each of the two blocks on some seeds
    assert stack2.unwrapped.min_goal_block_distance == 0.0
    # The earlier rule, now an option: bottom targets at least 7.5 cm (x-y) from both block starts.
    env = gym.make(STACK2, min_goal_block_distance=0.075)
    starts, goals = _stack2_resets(env, range(400))
    assert np.linalg.norm(starts[:, :, :2] - goals[:, None, :2], axis=-1).min() >= 0.075


def test_stack2_observation_layout(stack2: gym.Env) -> None:
    obs, _ = stack2.reset(seed=3)
    o, ag = obs["observation"], obs["achieved_goal"]
    grip = o[0:3]
    np.testing.assert_allclose(o[3:5], stack2.unwrapped.data.qpos[stack2.unwrapped._finger_qpos_adr])
    for i in range(2):
        block = o[10 + 15 * i : 25 + 15 * i]
        np.testing.assert_array_equal(block[0:3], ag[3 * i : 3 * i + 3])
        np.testing.assert_allclose(block[3:6], ag[3 * i : 3 * i + 3] - grip)
        np.testing.assert_allclose(block[6:9], 0.0, atol=1e-3)  # blocks start upright


def _teleport(env: gym.Env, positions: dict[int, np.ndarray]) -> None:
    base = env.unwrapped
    for i, pos in positions.items():
        qpos = base._utils.get_joint_qpos(base.model, base.data, f"object{i}:joint")
        qpos[:3] = pos
        base._utils.set_joint_qpos(base.model, base.data, f"object{i}:joint", qpos)
    mujoco.mj_forward(base.model, base.data)


def test_stack2_block_height_clamped_at_table(stack2: gym.Env) -> None:
    obs, _ = stack2.reset(seed=6)
    base = stack2.unwrapped
    # Knock object1 off the table: it lies on the floor beside it (the table spans y 0.4 to 1.1).
    floor = np.array([1.3, 1.25, 0.025])
    _teleport(stack2, {1: floor})
    for _ in range(3):
        obs, *_ = stack2.step(np.zeros(4, dtype=np.float32))
    site = base._block_site_ids[1]
    assert base.data.site_xpos[site][2] < 0.05  # really on the floor
    o, ag = obs["observation"], obs["achieved_goal"]
    np.testing.assert_allclose(ag[3:5], base.data.site_xpos[site][:2])  # true x, y
    assert ag[5] == base.height_offset  # ... but at table height
    np.testing.assert_array_equal(o[25:28], ag[3:6])
    np.testing.assert_allclose(o[28:31], ag[3:6] - o[0:3])  # relative position uses the clamped z
    # A block above the table is not touched, and the clamp is an option.
    _teleport(stack2, {0: np.array([1.3, 0.75, 0.6])})
    obs = base._get_obs()
    assert obs["achieved_goal"][2] == pytest.approx(0.6, abs=1e-9)
    raw = gym.make(STACK2, clamp_block_height=False)
    raw.reset(seed=6)
    _teleport(raw, {1: floor})
    obs = raw.unwrapped._get_obs()
    assert obs["achieved_goal"][5] == pytest.approx(0.025, abs=1e-9)
    assert obs["observation"][27] == pytest.approx(0.025, abs=1e-9)


def _block_velocities(env: gym.Env) -> tuple[np.ndarray, np.ndarray, float]:
    """Reset, drive the gripper, give object0 a known velocity: (gripper velp, block velps, dt)."""
    env.reset(seed=2)
    base = env.unwrapped
    for _ in range(2):
        env.step(np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32))
    dof = base.model.jnt_dofadr[mujoco.mj_name2id(base.model, mujoco.mjtObj.mjOBJ_JOINT, "object0:joint")]
    base.data.qvel[dof : dof + 6] = [0.0, 0.5, 0.0, 0.0, 0.0, 0.0]
    mujoco.mj_forward(base.model, base.data)
    o = base._get_obs()["observation"]
    return o[5:8], np.stack([o[19:22], o[34:37]]), base.n_substeps * base.model.opt.timestep


def test_stack2_block_velocities_are_absolute(stack2: gym.Env) -> None:
    grip_velp, velp, dt = _block_velocities(stack2)
    assert np.linalg.norm(grip_velp) > 0.005  # the gripper is moving
    np.testing.assert_allclose(velp[0], [0.0, 0.5 * dt, 0.0], atol=1e-9)
    np.testing.assert_allclose(velp[1], 0.0, atol=1e-6)  # object1 rests: no gripper motion mixed in
    # The option: relative to the gripper, as gymnasium's Fetch envs.
    grip_velp, velp, dt = _block_velocities(gym.make(STACK2, relative_block_velocity=True))
    np.testing.assert_allclose(velp[0], np.array([0.0, 0.5 * dt, 0.0]) - grip_velp, atol=1e-9)
    np.testing.assert_allclose(velp[1], -grip_velp, atol=1e-6)


@pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum) value is -?infinity")
def test_stack2_check_env_with_the_options() -> None:
    env = FetchStack2Env(
        goal_region="appendix",
        clamp_block_height=False,
        relative_block_velocity=True,
        min_goal_block_distance=0.075,
    )
    check_env(env, skip_render_check=True)


def test_stack2_success_needs_both_blocks(stack2: gym.Env) -> None:
    obs, _ = stack2.reset(seed=4)
    dg = obs["desired_goal"]
    # Bottom block on its target, top block still at its start: not a success.
    _teleport(stack2, {0: dg[:3]})
    obs, reward, _, _, info = stack2.step(np.zeros(4, dtype=np.float32))
    assert np.linalg.norm(obs["achieved_goal"][:3] - dg[:3]) < 0.01
    assert reward == -1.0 and info["is_success"] == 0.0
    # Both blocks stacked on their targets: success, and the stack stays up.
    _teleport(stack2, {1: dg[3:]})
    for _ in range(5):
        obs, reward, _, _, info = stack2.step(np.zeros(4, dtype=np.float32))
    assert reward == 0.0 and info["is_success"] == 1.0

    base = stack2.unwrapped
    ag = np.tile(dg, (4, 1))
    ag[1, 0] += 0.06  # bottom block off by 6 cm
    ag[2, 5] += 0.06  # top block off by 6 cm
    ag[3, [0, 3]] += 0.04  # both off by 4 cm: each is within 5 cm
    np.testing.assert_array_equal(base.compute_reward(ag, np.tile(dg, (4, 1)), {}), [0, -1, -1, 0])
    np.testing.assert_array_equal(base._is_success(ag, np.tile(dg, (4, 1))), [1, 0, 0, 1])
    with pytest.raises(ValueError):
        base.compute_reward(ag[:, :3], dg[:3], {})


def test_stack2_dense_reward_and_pickle() -> None:
    env = FetchStack2Env(
        reward_type="dense",
        goal_region="appendix",
        clamp_block_height=False,
        relative_block_velocity=True,
        min_goal_block_distance=0.1,
    )
    dg = np.array([1.3, 0.75, 0.425, 1.3, 0.75, 0.475])
    ag = dg + np.array([0.03, 0.0, 0.0, 0.0, 0.04, 0.0])
    assert env.compute_reward(ag, dg, {}) == pytest.approx(-0.07)
    with pytest.raises(ValueError):
        FetchStack2Env(reward_type="shaped")
    clone = pickle.loads(pickle.dumps(env))
    assert clone.reward_type == "dense" and clone.min_goal_block_distance == 0.1
    assert (
        clone.goal_region,
        clone.target_range,
        clone.clamp_block_height,
        clone.relative_block_velocity,
    ) == (
        "appendix",
        0.15,
        False,
        True,
    )


@pytest.mark.parametrize("env_id,policy", [(HARD, pick_and_place_policy), (STACK2, stack2_policy)])
def test_compute_reward_vectorised_equals_step_reward(env_id: str, policy) -> None:
    env = gym.make(env_id)
    ags, dgs, rewards, successes = [], [], [], []
    rng = np.random.default_rng(0)
    for seed in range(2):
        obs, _ = env.reset(seed=seed)
        for _ in range(50):
            # The scripted episode reaches the goal (rewards of 0), the random one keeps -1s.
            action = policy(obs) if seed == 0 else rng.uniform(-1, 1, 4).astype(np.float32)
            obs, reward, _, _, info = env.step(action)
            ags.append(obs["achieved_goal"])
            dgs.append(obs["desired_goal"])
            rewards.append(reward)
            successes.append(info["is_success"])
    rewards = np.array(rewards)
    assert (rewards == 0).any() and (rewards == -1).any()
    batched = env.unwrapped.compute_reward(np.array(ags), np.array(dgs), {})
    assert batched.shape == rewards.shape
    np.testing.assert_array_equal(batched, rewards)
    np.testing.assert_array_equal(np.array(successes), (rewards == 0).astype(np.float32))
    # Extra leading dims broadcast too.
    nd = env.unwrapped.compute_reward(np.array(ags).reshape(2, 50, -1), np.array(dgs).reshape(2, 50, -1), {})
    np.testing.assert_array_equal(nd.reshape(-1), rewards)


@pytest.mark.parametrize("env_id", IDS)
def test_seeding_is_deterministic(env_id: str) -> None:
    env_a, env_b = gym.make(env_id), gym.make(env_id)
    actions = np.random.default_rng(1).uniform(-1, 1, (10, 4)).astype(np.float32)
    obs_a, _ = env_a.reset(seed=7)
    obs_b, _ = env_b.reset(seed=123)
    assert not np.array_equal(obs_a["desired_goal"], obs_b["desired_goal"])
    obs_b, _ = env_b.reset(seed=7)
    for key in obs_a:
        np.testing.assert_array_equal(obs_a[key], obs_b[key])
    for a in actions:
        obs_a = env_a.step(a)[0]
        obs_b = env_b.step(a)[0]
    for key in obs_a:
        np.testing.assert_array_equal(obs_a[key], obs_b[key])


def test_render_callback_moves_target_sites(stack2: gym.Env) -> None:
    obs, _ = stack2.reset(seed=5)
    base = stack2.unwrapped
    base._render_callback()  # what render() runs before drawing; needs no GL context
    for i in range(2):
        site = mujoco.mj_name2id(base.model, mujoco.mjtObj.mjOBJ_SITE, f"target{i}")
        np.testing.assert_allclose(base.data.site_xpos[site], obs["desired_goal"][3 * i : 3 * i + 3])


def test_resolve_fetch_model_is_absolute_and_cached(tmp_path: Path) -> None:
    first = resolve_fetch_model(STACK2_XML, cache_dir=tmp_path)
    assert resolve_fetch_model(STACK2_XML, cache_dir=tmp_path) == first
    assert len(list(tmp_path.iterdir())) == 1
    text = Path(first).read_text()
    assert str(FETCH_ASSET_DIR / "robot.xml") in text and 'meshdir="/' in text
    model = mujoco.MjModel.from_xml_path(first)
    for name in ("object0:joint", "object1:joint"):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert model.jnt_type[jid] == mujoco.mjtJoint.mjJNT_FREE


@pytest.mark.parametrize("env_id,policy", [(HARD, pick_and_place_policy), (STACK2, stack2_policy)])
def test_scripted_controller_succeeds(env_id: str, policy) -> None:
    env = gym.make(env_id)
    results = [rollout(env, policy, seed=seed) for seed in range(10)]
    assert all(steps == 50 for _, steps in results)
    assert sum(success for success, _ in results) >= 8


def test_scripted_stack2_needs_the_controller(stack2: gym.Env) -> None:
    # Control for the test above: doing nothing never stacks the blocks.
    assert not any(rollout(stack2, lambda obs: np.zeros(4, dtype=np.float32), seed=s)[0] for s in range(3))


# Runs in a fresh process so that the GL backend is picked before any OpenGL import. It loads fetch.py
# by path rather than through the package, whose import pulls in torch and torchrl (~5 s).
_RENDER_SCRIPT = textwrap.dedent(
    """
    import importlib.util, json, sys
    try:
        import mujoco  # with MUJOCO_GL set, this import already loads the GL backend

        ctx = mujoco.GLContext(16, 16)
        ctx.make_current()
        ctx.free()
    except Exception as exc:  # no usable GL backend: not a failure of the env
        print(repr(exc)); sys.exit(3)
    spec = importlib.util.spec_from_file_location("fetch_under_test", sys.argv[1])
    fetch = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fetch)
    out = {}
    for cls in (fetch.FetchPickAndPlaceHeightEnv, fetch.FetchStack2Env):
        env = cls(render_mode="rgb_array", width=64, height=48)
        env.reset(seed=0)
        img = env.render()
        out[cls.__name__] = [list(img.shape), str(img.dtype), float(img.std())]
        env.close()
    print(json.dumps(out))
    """
)


def test_render_rgb_array() -> None:
    import torchrl_mega.envs.fetch as fetch_module

    reasons = []
    for backend in ("egl", "osmesa"):
        env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
        proc = subprocess.run(
            [sys.executable, "-c", _RENDER_SCRIPT, fetch_module.__file__],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        if proc.returncode == 3:
            reasons.append(f"{backend}: {proc.stdout.strip()[-200:]}")
            continue
        assert proc.returncode == 0, proc.stderr[-2000:]
        result = json.loads(proc.stdout.strip().splitlines()[-1])
        assert len(result) == 2
        for shape, dtype, std in result.values():
            assert shape == [48, 64, 3] and dtype == "uint8" and std > 1.0
        return
    pytest.skip("no headless OpenGL backend (tried MUJOCO_GL=egl, osmesa): " + "; ".join(reasons))
