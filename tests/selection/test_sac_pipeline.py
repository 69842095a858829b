"""MEGA goal selection + KDE density in a plain TorchRL SAC pipeline (no code from train.py)."""

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import SerialEnv
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate

from torchrl_mega.density import KDEDensity
from torchrl_mega.envs import GoalEnvReward, make_torchrl_goal_env
from torchrl_mega.selection import GoalSelectionTransform, MEGASelector, ReplayDensity


class Cat(nn.Module):
    def __init__(self, *layers):
        super().__init__()
        self.net = nn.Sequential(*layers)

    def forward(self, *xs):
        return self.net(torch.cat(xs, -1))


def test_mega_selection_drives_a_torchrl_sac_pipeline():
    env_id = "FetchReach-v4"
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(5_000), batch_size=64)  # TorchRL's own buffer
    density = ReplayDensity(KDEDensity(bandwidth=0.1), rb, fit_samples=1_000)
    selector = MEGASelector(rb, density=density, num_candidates=20)  # no critic needed without the cutoff
    env = SerialEnv(2, lambda: make_torchrl_goal_env(env_id))
    env = env.append_transform(GoalSelectionTransform(selector, GoalEnvReward(env_id)))

    actor_net = Cat(MLP(in_features=13, out_features=8, num_cells=[32]), NormalParamExtractor())
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=["observation", "desired_goal"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        spec=env.action_spec,
    )
    qvalue = ValueOperator(
        Cat(MLP(in_features=17, out_features=1, num_cells=[32])),
        in_keys=["observation", "desired_goal", "action"],
    )
    loss = SACLoss(actor, qvalue)
    loss.make_value_estimator(gamma=0.98)
    updater = SoftUpdate(loss, tau=0.05)
    optim = torch.optim.Adam(loss.parameters(), lr=1e-3)

    collector = Collector(
        env, actor, frames_per_batch=100, total_frames=600, auto_register_policy_transforms=False
    )
    chosen = []
    for i, batch in enumerate(collector):
        rb.extend(batch.reshape(-1))
        density.maybe_fit(i + 1)
        first = batch[:, 0]
        chosen.append(first["desired_goal"])
        # a batch is one 50-step episode per env; its goal was chosen at the reset that ended the previous
        # batch, i.e. from what was stored before that: past achieved goals from the third batch on
        if i >= 2:
            stored = rb[:]["next", "achieved_goal"]
            assert (first["desired_goal"][:, None] == stored[None]).all(-1).any(-1).all()
            assert not torch.equal(first["desired_goal"], first["env_goal"])
        losses = loss(rb.sample())
        optim.zero_grad()
        (losses["loss_actor"] + losses["loss_qvalue"] + losses["loss_alpha"]).backward()
        optim.step()
        updater.step()
    collector.shutdown()
    assert density.fitted and torch.isfinite(losses["loss_qvalue"])
    assert len(rb) == 600
