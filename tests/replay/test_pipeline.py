"""rfaab replay inside a plain TorchRL off-policy pipeline: TorchRL's collector, DDPGLoss and optimiser."""

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import SerialEnv
from torchrl.modules import MLP
from torchrl.objectives import DDPGLoss, SoftUpdate

from torchrl_mega.envs import GoalEnvReward, make_torchrl_goal_env
from torchrl_mega.replay import GROUP_KEY, RFAABSampler, RFAABWriter


class Cat(nn.Module):
    def __init__(self, net, tanh=False):
        super().__init__()
        self.net, self.tanh = net, tanh

    def forward(self, *xs):
        y = self.net(torch.cat(xs, -1))
        return torch.tanh(y) if self.tanh else y


def test_rfaab_buffer_in_a_plain_torchrl_ddpg_pipeline():
    env = SerialEnv(2, lambda: make_torchrl_goal_env("FetchReach-v4"))
    actor = TensorDictModule(
        Cat(MLP(in_features=13, out_features=4, num_cells=[32]), tanh=True),
        in_keys=["observation", "desired_goal"],
        out_keys=["action"],
    )
    critic = TensorDictModule(
        Cat(MLP(in_features=17, out_features=1, num_cells=[32])),
        in_keys=["observation", "desired_goal", "action"],
        out_keys=["state_action_value"],
    )
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(10_000),
        writer=RFAABWriter(),
        sampler=RFAABSampler("rfaab_1_4_0_1_0", GoalEnvReward("FetchReach-v4")),
        batch_size=64,
    )
    loss = DDPGLoss(actor, critic)
    loss.make_value_estimator(gamma=0.98)
    target = SoftUpdate(loss, tau=0.05)
    optim = torch.optim.Adam(loss.parameters(), lr=1e-3)
    collector = Collector(
        env, actor, frames_per_batch=50, total_frames=400, auto_register_policy_transforms=False
    )
    for batch in collector:
        rb.extend(batch)
        if len(rb) == 0:
            continue
        sample = rb.sample()
        assert set(sample[GROUP_KEY].tolist()) <= {0, 1, 3}
        losses = loss(sample)
        optim.zero_grad()
        (losses["loss_actor"] + losses["loss_value"]).backward()
        optim.step()
        target.step()
    collector.shutdown()
    assert len(rb) == 400  # 8 episodes of 50 steps
    assert torch.isfinite(losses["loss_value"])
