"""README's pitfalls of TorchRL's conventions with goal envs, each as a user meets it."""

import pytest
import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import GymEnv
from torchrl.modules import MLP
from torchrl.objectives import TD3Loss

from torchrl_mega.envs import GoalEnvReward, make_torchrl_goal_env
from torchrl_mega.replay import RFAABSampler, RFAABWriter


class Cat(nn.Module):
    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, *xs):
        return self.net(torch.cat(xs, -1))


def test_make_torchrl_goal_env_num_envs_is_a_batched_env():
    env = make_torchrl_goal_env("FetchPush-v4", num_envs=3)
    env.set_seed(0)
    td = env.rollout(2)
    assert env.batch_size == (3,) and td["observation"].shape == (3, 2, 25)
    assert td["desired_goal"][:, 0].unique(dim=0).shape[0] == 3  # three envs, three goals


def test_td3_loss_wants_the_unbatched_action_spec_of_a_batched_env():
    env = make_torchrl_goal_env("FetchReach-v4", num_envs=2)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(1_000),
        writer=RFAABWriter(),
        sampler=RFAABSampler("future_4", GoalEnvReward("FetchReach-v4")),
        batch_size=32,
    )
    rb.extend(env.rollout(50, break_when_any_done=False))

    def network(in_keys, out_key, in_features, out_features, *last):
        mlp = MLP(in_features=in_features, out_features=out_features, num_cells=[16])
        return TensorDictModule(Cat(nn.Sequential(mlp, *last)), in_keys=in_keys, out_keys=[out_key])

    actor = network(["observation", "desired_goal"], "action", 13, 4, nn.Tanh())
    critic = network(["observation", "desired_goal", "action"], "state_action_value", 17, 1)
    assert env.action_spec.shape == (2, 4) and env.action_spec_unbatched.shape == (4,)
    with pytest.raises(RuntimeError):
        TD3Loss(actor, critic, action_spec=env.action_spec)(rb.sample())
    losses = TD3Loss(actor, critic, action_spec=env.action_spec_unbatched)(rb.sample())
    assert torch.isfinite(losses["loss_qvalue"])


def test_gymenv_gives_float64_goals_and_no_success_make_torchrl_goal_env_float32():
    import gymnasium_robotics  # noqa: F401  (registers the Fetch ids)

    plain = GymEnv("FetchReach-v4").fake_tensordict()
    assert plain["observation"].dtype == plain["desired_goal"].dtype == torch.float64
    assert "is_success" not in plain.keys()
    ours = make_torchrl_goal_env("FetchReach-v4").fake_tensordict()
    assert ours["observation"].dtype == ours["desired_goal"].dtype == torch.float32
    assert "is_success" in ours.keys()


def test_flattening_the_collectors_batch_is_refused():
    env = make_torchrl_goal_env("FetchReach-v4", num_envs=2)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1_000), writer=RFAABWriter())
    with pytest.raises(ValueError, match="interleaves the episodes"):
        rb.extend(env.rollout(10).reshape(-1))


def test_importing_torchrl_sets_the_spawn_start_method():
    import multiprocessing

    import torchrl  # noqa: F401

    assert multiprocessing.get_start_method() == "spawn"
