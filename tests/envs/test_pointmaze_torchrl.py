"""The native batched PointMaze TorchRL env against the gymnasium id and the SerialEnv path it replaces."""

from __future__ import annotations

import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from torchrl.collectors import Collector
from torchrl.envs import SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

import torchrl_mega  # noqa: F401  (registers the ids)
from torchrl_mega.envs import BatchedPointMazeEnv, GoalEnvReward, make_torchrl_goal_env
from torchrl_mega.envs.pointmaze import PointMazeDynamics
from torchrl_mega.envs.pointmaze_torchrl import TorchPointMazeDynamics
from torchrl_mega.selection import EnvGoalSelector, GoalSelectionTransform
from torchrl_mega.selection.go_explore import GoExploreTransform

from .test_pointmaze import _adversarial_actions, _Uniforms

ENV_ID = "torchrl_mega/PointMaze-v0"
CONF = str(Path(__file__).resolve().parents[2] / "conf")
START_LOW, START_HIGH = np.array([-0.45, -0.45]), np.array([0.5, 0.5])
GOAL_LOW, GOAL_HIGH = np.array([8.5, 8.5]), np.array([9.325, 9.325])
KEYS = ("observation", "achieved_goal", "desired_goal", "is_success")
cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")


def _serial(n: int, **kwargs) -> SerialEnv:
    return SerialEnv(n, lambda: make_torchrl_goal_env(ENV_ID, max_episode_steps=50, **kwargs))


# --- dynamics -------------------------------------------------------------------------------------
@pytest.mark.parametrize("push_back", [None, 1e-4])
def test_torch_dynamics_bit_identical_to_numpy(push_back: float | None) -> None:
    """Random and adversarial moves (walls, grid lines, vertices, corners, slides): the same positions."""
    rng = np.random.default_rng(0)
    np_dyn, t_dyn = PointMazeDynamics(push_back=push_back), TorchPointMazeDynamics(push_back=push_back)
    n = 3000
    pos = rng.uniform(-0.5 + 1e-3, 9.5 - 1e-3, size=(n, 2))
    compass = 0.95 * np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [1, 1], [1, -1], [-1, 1], [-1, -1]], float)
    sticky = compass[rng.integers(0, 8, size=n)]
    tpos = torch.from_numpy(pos)
    for _ in range(100):
        act = _adversarial_actions(rng, pos, sticky).astype(np.float32)  # the policy's float32 actions
        u = rng.random((n, 2))
        new = np_dyn.step(pos, act, rng=_Uniforms(u))
        push = torch.from_numpy(np.maximum(u * 0.01, 1e-8))
        tnew = t_dyn.step(tpos, torch.from_numpy(act), push)
        assert tnew.dtype == torch.float64
        np.testing.assert_array_equal(tnew.numpy(), new)
        pos, tpos = new, tnew
    with pytest.raises(ValueError):
        TorchPointMazeDynamics().step(tpos, torch.zeros(n, 2))  # the random push-off needs its distances


# --- specs and keys ------------------------------------------------------------------------------
def test_specs_and_keys_match_the_serial_env() -> None:
    env, ref = BatchedPointMazeEnv(3, seed=0), _serial(3)
    check_env_specs(env)
    for name in ("full_observation_spec", "full_action_spec", "full_reward_spec", "full_done_spec"):
        assert getattr(env, name) == getattr(ref, name), name
    assert env.full_state_spec == ref.full_state_spec and env.batch_size == ref.batch_size
    env.set_seed(0), ref.set_seed(0)
    a, b = env.rollout(60, break_when_any_done=False), ref.rollout(60, break_when_any_done=False)
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in b.keys(True, True):
        assert (a[key].dtype, a[key].shape) == (b[key].dtype, b[key].shape), key
    # The episode semantics: 50 steps, truncated (not terminated) at the 50th, then a new episode.
    trunc = a["next", "truncated"].squeeze(-1)
    assert trunc[:, 49].all() and not trunc[:, :49].any() and not trunc[:, 50:].any()
    assert not a["next", "terminated"].any()
    np.testing.assert_array_equal(a["next", "done"], a["next", "truncated"])
    np.testing.assert_array_equal(a["observation"], a["achieved_goal"])
    np.testing.assert_array_equal(a["is_success"], 0.0 * a["is_success"])  # at reset and far from goals
    assert (a["next", "reward"] == -1).all()


def test_check_env_specs_variants() -> None:
    check_env_specs(BatchedPointMazeEnv(1, seed=1))
    check_env_specs(BatchedPointMazeEnv(7, push_back=1e-4, terminate_on_success=True, seed=2))
    check_env_specs(
        TransformedEnv(BatchedPointMazeEnv(2), GoalSelectionTransform(EnvGoalSelector(), _reward))
    )


def _reward(ag: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
    return ((ag - g).norm(dim=-1, keepdim=True) < 0.15).float() - 1.0


# --- identical trajectories --------------------------------------------------------------------
def _gym_rollout(starts, goals, actions, push_u, **env_kwargs):
    """Each gymnasium env from its start to its goal under the actions; its push-off uniforms replayed."""
    out = {k: [] for k in ("obs", "goal", "reward", "terminated", "truncated", "success")}
    for i in range(len(starts)):
        env = gym.make(ENV_ID, **env_kwargs)
        obs, _ = env.reset(seed=i, options={"start": tuple(starts[i]), "goal": tuple(goals[i])})
        rows = {k: [] for k in out}
        for t in range(actions.shape[1]):
            if push_u is not None:
                env.unwrapped.np_random = _Uniforms(push_u[t][i])
            obs, reward, terminated, truncated, info = env.step(actions[i, t])
            for k, v in zip(
                rows,
                (obs["observation"], obs["desired_goal"], reward, terminated, truncated, info["is_success"]),
                strict=True,
            ):
                rows[k].append(v)
        for k in out:
            out[k].append(rows[k])
    return {k: np.asarray(v) for k, v in out.items()}


@pytest.mark.parametrize(
    ("push_back", "terminate_on_success"), [(None, False), (1e-4, False), (None, True)], ids=str
)
def test_identical_trajectories_to_the_gymnasium_env(push_back, terminate_on_success) -> None:
    """Same starts, goals (reset options / reset kwargs), actions and push-off uniforms: the same positions,
    rewards, successes and dones, to the bit (the float32 observations of the float64 states).

    The NumPy and torch generators cannot be aligned, so the starts and goals are given explicitly and the
    gymnasium env's push-off uniforms are replayed from the batched env's generator (a copy of its state
    after the reset; a step draws ``torch.rand((N, 2))``)."""
    rng = np.random.default_rng(1)
    n, steps = 8, 50
    starts = rng.uniform(START_LOW, START_HIGH, size=(n, 2))
    goals = rng.uniform(GOAL_LOW, GOAL_HIGH, size=(n, 2))
    starts[:3] = goals[:3] + rng.uniform(-0.3, 0.3, size=(3, 2))  # near the goal: successes occur
    starts[:3] = np.clip(starts[:3], 8.6, 9.4)
    actions = rng.uniform(-1.2, 1.2, size=(n, steps, 2)).astype(np.float32)
    actions[:3] *= 0.1
    actions[3:5, :, 0] = -0.95  # slide along the west wall
    env = BatchedPointMazeEnv(n, seed=3, push_back=push_back, terminate_on_success=terminate_on_success)
    td = env.reset(start=torch.from_numpy(starts), goal=torch.from_numpy(goals))
    np.testing.assert_array_equal(td["observation"].numpy(), starts.astype(np.float32))
    replay = torch.Generator().set_state(env._generator.get_state())
    push_u = [torch.rand((n, 2), generator=replay, dtype=torch.float64).numpy() for _ in range(steps)]
    tds = []
    for t in range(steps):
        td["action"] = torch.from_numpy(actions[:, t])
        td = env.step(td)
        tds.append(td["next"].clone())
        td = td["next"]
    ours = torch.stack(tds, 1)
    ref = _gym_rollout(
        starts,
        goals,
        actions,
        push_u if push_back is None else None,
        push_back=push_back,
        terminate_on_success=terminate_on_success,
    )
    np.testing.assert_array_equal(ours["observation"].numpy(), ref["obs"].astype(np.float32))
    np.testing.assert_array_equal(ours["achieved_goal"].numpy(), ref["obs"].astype(np.float32))
    np.testing.assert_array_equal(ours["desired_goal"].numpy(), ref["goal"].astype(np.float32))
    np.testing.assert_array_equal(ours["reward"].squeeze(-1).numpy(), ref["reward"])
    np.testing.assert_array_equal(ours["is_success"].squeeze(-1).numpy(), ref["success"])
    np.testing.assert_array_equal(ours["terminated"].squeeze(-1).numpy(), ref["terminated"])
    np.testing.assert_array_equal(ours["truncated"].squeeze(-1).numpy(), ref["truncated"])
    np.testing.assert_array_equal(ours["done"].squeeze(-1).numpy(), ref["terminated"] | ref["truncated"])
    assert ref["success"].any() and not ref["success"].all()
    assert ref["truncated"][:, -1].all()
    if push_back is None:  # the replayed push-offs really mattered: wall hits end off 1e-4
        assert (np.abs(ref["obs"][3:5, :, 0] + 0.5) > 2e-4).any()
    assert terminate_on_success == bool(ref["terminated"].any())


# --- reset: regions, seeding, push-off, partial ----------------------------------------------------
def test_reset_regions_seeding_and_push_off() -> None:
    env = BatchedPointMazeEnv(4000, seed=0)
    td = env.reset()
    starts, goals = td["observation"].double().numpy(), td["desired_goal"].double().numpy()
    for pts, low, high in ((starts, START_LOW, START_HIGH), (goals, GOAL_LOW, GOAL_HIGH)):
        assert np.all((pts >= low - 1e-6) & (pts <= high + 1e-6))
        np.testing.assert_allclose(pts.min(0), low, atol=2e-3)
        np.testing.assert_allclose(pts.max(0), high, atol=2e-3)
    assert not td["done"].any() and (td["is_success"] == 0).all()
    # Seeds: the same seed gives the same episodes, another seed others; set_seed reseeds.
    again = BatchedPointMazeEnv(4000, seed=0).reset()
    np.testing.assert_array_equal(again["observation"], td["observation"])
    env.set_seed(0)
    np.testing.assert_array_equal(env.reset()["desired_goal"], td["desired_goal"])
    assert not torch.equal(BatchedPointMazeEnv(4000, seed=1).reset()["observation"], td["observation"])
    # The push-off: into the west wall from the start region, U[0, 0.01) off it.
    td["action"] = torch.tensor([-0.95, 0.0]).expand(4000, 2)
    start_x = env.position[:, 0].numpy()
    nxt = env.step(td)["next"]
    d = env.position[:, 0].numpy()[start_x < 0.449] + 0.5  # starts beyond x = 0.45 stop short of it
    assert d.size > 3500
    assert np.all((d >= 0) & (d < 0.01)) and len(np.unique(d)) == d.size
    assert d.min() < 1e-4 and d.max() > 0.0099 and abs(d.mean() - 0.005) < 3e-4
    np.testing.assert_array_equal(nxt["observation"][:, 1], td["observation"][:, 1])  # no slide
    fixed = BatchedPointMazeEnv(5, push_back=1e-4, seed=0)
    td = fixed.reset(start=torch.tensor([0.2, 0.0]))
    td["action"] = torch.tensor([-0.95, 0.0]).expand(5, 2)
    fixed.step(td)
    np.testing.assert_allclose(fixed.position[:, 0].numpy(), -0.5 + 1e-4, rtol=0, atol=1e-15)
    # The old regions stay available.
    cell = BatchedPointMazeEnv(4000, regions="cell", seed=0).reset()
    assert cell["observation"].max() <= 0.45 and cell["desired_goal"].min() >= 8.675
    with pytest.raises(ValueError):
        BatchedPointMazeEnv(2).reset(start=torch.tensor([10.0, 0.0]))
    with pytest.raises(ValueError):
        BatchedPointMazeEnv(2).reset(goal=torch.zeros(3, 2))


def test_partial_reset_and_truncation() -> None:
    env = BatchedPointMazeEnv(4, max_episode_steps=5, seed=0)
    td = env.reset()
    for _ in range(3):
        td = env.rand_step(td)["next"]
    pos, goal = env.position, env.goal
    assert env.elapsed_steps.tolist() == [3, 3, 3, 3]
    mask = torch.tensor([True, False, True, False]).unsqueeze(-1)
    td["_reset"] = mask
    td = env.reset(td)
    m = mask.squeeze(-1)
    assert env.elapsed_steps.tolist() == [0, 3, 0, 3]
    np.testing.assert_array_equal(env.position[~m], pos[~m])
    np.testing.assert_array_equal(env.goal[~m], goal[~m])
    np.testing.assert_array_equal(td["observation"][~m], pos[~m].float())
    assert not torch.equal(env.goal[m], goal[m]) and (env.position[m].abs() <= 0.5).all()
    td = env.rand_step(td)["next"]
    td = env.rand_step(td)["next"]
    assert td["truncated"].squeeze(-1).tolist() == [False, True, False, True]
    np.testing.assert_array_equal(td["done"], td["truncated"])
    # Stepping on past the limit keeps truncating (the gymnasium TimeLimit's rule).
    assert env.rand_step(td)["next", "truncated"].squeeze(-1).tolist() == [False, True, False, True]


# --- under a collector, with partial resets ---------------------------------------------------------
def _check_collected(batch, max_steps: int) -> int:
    """Within each env's stream: a step continues the last unless that one ended, then a new episode
    starts in the start region with a new goal; episodes are at most ``max_steps`` and truncated exactly
    there unless terminated first. Returns the number of episodes that ended."""
    obs, nobs = batch["observation"], batch["next", "observation"]
    done = batch["next", "done"].squeeze(-1)
    ended = 0
    for i in range(batch.shape[0]):
        length = 0
        for t in range(batch.shape[1]):
            length += 1
            if t > 0:
                if done[i, t - 1]:
                    assert ((obs[i, t] >= -0.45) & (obs[i, t] < 0.5)).all()
                    assert not torch.equal(batch["desired_goal"][i, t], batch["desired_goal"][i, t - 1])
                    length = 1
                else:
                    np.testing.assert_array_equal(obs[i, t], nobs[i, t - 1])
                    np.testing.assert_array_equal(
                        batch["desired_goal"][i, t], batch["desired_goal"][i, t - 1]
                    )
            assert length <= max_steps
            assert bool(batch["next", "truncated"][i, t]) == (length == max_steps)
            if done[i, t]:
                ended += 1
                assert length == max_steps or bool(batch["next", "terminated"][i, t])
    return ended


def test_collector_with_partial_resets() -> None:
    """Success ends episodes (a 12.6 success radius: envs end at different steps) and the collector
    resets only the finished envs."""
    n, max_steps = 6, 20
    env = BatchedPointMazeEnv(
        n, max_episode_steps=max_steps, terminate_on_success=True, distance_threshold=12.6, seed=0
    )
    collector = Collector(env, None, frames_per_batch=n * 40, total_frames=n * 120)
    ended, partial = 0, False
    for batch in collector:
        assert batch.shape == (n, 40)
        ended += _check_collected(batch, max_steps)
        done = batch["next", "done"].squeeze(-1)
        partial |= bool((done.any(0) & ~done.all(0)).any())
        assert (batch["next", "terminated"] == (batch["next", "reward"] == 0)).all()
    collector.shutdown()
    assert partial and ended > 3 * n


def test_collector_with_goal_selection_transform() -> None:
    """GoalSelectionTransform (EnvGoalSelector) and go-explore on top, as train.py builds the train env."""
    n = 4
    env = TransformedEnv(
        BatchedPointMazeEnv(
            n, max_episode_steps=10, terminate_on_success=True, distance_threshold=12.6, seed=0
        ),
        GoalSelectionTransform(EnvGoalSelector(), GoalEnvReward(ENV_ID)),
    )
    env.append_transform(GoExploreTransform(0.1))
    check_env_specs(env)
    collector = Collector(env, None, frames_per_batch=n * 30, total_frames=n * 60)
    for batch in collector:
        np.testing.assert_array_equal(batch["desired_goal"], batch["env_goal"])
        np.testing.assert_array_equal(batch["next", "desired_goal"], batch["next", "env_goal"])
        count = batch["next", "goal_reached_count"]
        np.testing.assert_allclose(batch["next", "epsilon_bonus"], 0.1 * count.float(), rtol=1e-6)
        # The count restarts with each episode: a new episode's first count is at most 1.
        done = batch["next", "done"].squeeze(-1)
        first = torch.zeros_like(done)
        first[:, 1:] = done[:, :-1]
        assert (count.squeeze(-1)[first] <= 1).all()
        assert _check_collected(batch, 10) > 0
    collector.shutdown()


# --- devices ---------------------------------------------------------------------------------------
def _fixed_rollout(device: str) -> torch.Tensor:
    env = BatchedPointMazeEnv(64, device=device, push_back=1e-4, seed=0)
    rng = np.random.default_rng(0)
    starts = torch.from_numpy(rng.uniform(START_LOW, START_HIGH, size=(64, 2)))
    td = env.reset(start=starts, goal=torch.tensor([9.0, 9.0]))
    actions = torch.from_numpy(rng.uniform(-0.95, 0.95, size=(50, 64, 2)).astype(np.float32))
    out = []
    for t in range(50):
        td["action"] = actions[t].to(device)
        td = env.step(td)["next"]
        out.append(env.position.cpu())
    return torch.stack(out)


def test_cpu_device() -> None:
    env = BatchedPointMazeEnv(3, device="cpu", seed=0)
    td = env.rollout(5)
    assert td.device == torch.device("cpu") and env.observation_spec.device == torch.device("cpu")
    assert _fixed_rollout("cpu").shape == (50, 64, 2)


@cuda
def test_cuda_device() -> None:
    env = BatchedPointMazeEnv(4096, device="cuda", seed=0)
    check_env_specs(env)
    td = env.rollout(60, break_when_any_done=False)
    assert td.device.type == "cuda" and td["next", "observation"].device.type == "cuda"
    assert td["next", "truncated"][:, 49].all()
    assert env._generator.device.type == "cuda"
    # Same starts, goals and actions (fixed push-back): the same float64 positions as on the CPU.
    torch.testing.assert_close(_fixed_rollout("cuda"), _fixed_rollout("cpu"), rtol=0, atol=0)
    # Seeded on the GPU: reproducible there.
    a, b = BatchedPointMazeEnv(8, device="cuda", seed=5), BatchedPointMazeEnv(8, device="cuda", seed=5)
    torch.testing.assert_close(a.rollout(20)["next", "observation"], b.rollout(20)["next", "observation"])


# --- train.py's factories -------------------------------------------------------------------------
def _cfg(*overrides: str):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose("config", overrides=list(overrides))


def test_factories_use_the_batched_env_for_pointmaze() -> None:
    from torchrl_mega.training import ConfigError, make_env, make_eval_env

    cfg = _cfg("env=pointmaze", "train.num_envs=3")
    assert cfg.env.batched is True
    env = make_env(cfg, 3)
    assert isinstance(env, BatchedPointMazeEnv) and env.batch_size == (3,) and env.max_episode_steps == 50
    ev = make_eval_env(cfg)
    assert isinstance(ev, BatchedPointMazeEnv) and ev.batch_size == (cfg.train.eval_envs,)
    serial = make_env(_cfg("env=pointmaze", "env.batched=false"), 3)
    assert isinstance(serial, SerialEnv)
    assert serial.full_observation_spec == env.full_observation_spec
    assert not _cfg("env=fetch_reach").env.get("batched", False)
    with pytest.raises(ConfigError, match="only torchrl_mega/PointMaze-v0"):
        make_env(_cfg("env=point_maze_umaze", "env.batched=true"), 2)
    with pytest.raises(ConfigError, match="render_mode"):
        make_env(_cfg("env=pointmaze", "+env.kwargs.render_mode=rgb_array"), 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        kw = make_env(_cfg("env=pointmaze", "+env.kwargs.push_back=0.001"), 2)
    assert kw.dynamics.push_back == 0.001
