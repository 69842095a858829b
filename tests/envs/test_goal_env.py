"""make_torchrl_goal_env and GoalEnvReward on envs with other conventions (gymnasium-robotics' mazes)."""

import pytest
import torch

from torchrl_mega.envs import GoalEnvReward, make_torchrl_goal_env
from torchrl_mega.envs.goal_env import make_gym_goal_env

MAZE = "PointMaze_UMaze-v3"  # gymnasium-robotics: reward 1 on success, 0 otherwise; info["success"]


def test_reward_convention_is_read_off_the_env():
    reward = GoalEnvReward(MAZE)
    assert reward.offset == -1.0
    g = torch.tensor([[1.0, 1.0], [1.0, 1.0]])
    ag = torch.tensor([[1.0, 1.0], [3.0, 1.0]])
    assert reward(ag, g).flatten().tolist() == [0.0, -1.0]  # achieved: 0, missed: -1
    assert GoalEnvReward("torchrl_mega/PointMaze-v0").offset == 0.0
    assert GoalEnvReward(MAZE, offset=-1.0).offset == -1.0  # an explicit, consistent offset is kept


def test_an_inconsistent_offset_is_refused():
    # offset 0 on a 0 / 1 maze would call every step "reached": a one-line error naming the fix
    with pytest.raises(ValueError, match=r"pass offset=-1\.0"):
        GoalEnvReward(MAZE, offset=0.0)


def test_torch_rewards_stay_on_the_tensors_device():
    reward = GoalEnvReward("torchrl_mega/PointMaze-v0")
    assert reward._torch  # our mazes' compute_reward takes torch tensors: no NumPy round trip
    g = torch.zeros(4, 3, 2, dtype=torch.float64)
    out = reward(g + 0.05, g)
    assert out.shape == (4, 3, 1) and out.dtype == torch.float32 and bool((out == 0).all())
    assert not GoalEnvReward("FetchReach-v4")._torch


def test_maze_success_flag_is_read_from_info_success():
    env = make_torchrl_goal_env(MAZE, continuing_task=False)
    flags = []
    for seed in range(10):  # head straight for the goal; some starts see it across no wall
        env.set_seed(seed)
        td = env.reset()
        for _ in range(150):
            td["action"] = (4 * (td["desired_goal"] - td["achieved_goal"])).clamp(-1, 1)
            td = env.step(td)
            flags.append(float(td["next", "is_success"]))
            if bool(td["next", "done"]):
                break
            td = td["next"]
        if max(flags) == 1.0:
            break
    assert max(flags) == 1.0, "info['success'] was not read"


def test_a_maze_leaves_no_file_in_the_temp_folder(tmp_path, monkeypatch):
    # gymnasium-robotics writes each maze's MJCF to the temp folder and never deletes it
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.setattr("tempfile.tempdir", None)  # re-read TMPDIR
    env = make_gym_goal_env(MAZE)
    assert env.unwrapped.tmp_xml_file_path.startswith(str(tmp_path))
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()
    make_torchrl_goal_env(MAZE).rollout(3)
    assert list(tmp_path.iterdir()) == []
