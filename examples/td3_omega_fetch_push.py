"""TorchRL's TD3 with OMEGA choosing the behavioural goals on FetchPush-v4, rfaab relabeling the replay.

Every sampled batch's rewards are checked against the env's own ``compute_reward`` for the relabeled goals:
relabeling must never hand the loss a reward the env would not give. Run::

    python examples/td3_omega_fetch_push.py --frames 3000
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import gymnasium_robotics  # noqa: F401  (registers the Fetch ids)
import numpy as np
import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import MLP, AdditiveGaussianModule
from torchrl.objectives import SoftUpdate, TD3Loss

from torchrl_mega.density import KDEDensity
from torchrl_mega.envs import GoalEnvReward, make_torchrl_goal_env
from torchrl_mega.replay import RFAABSampler, RFAABWriter
from torchrl_mega.selection import GoalSelectionTransform, OMEGASelector, ReplayDensity


class Cat(nn.Module):
    """Concatenates its inputs (observation, goal (, action)) for one MLP."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, *xs: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat(xs, -1))


def main(frames: int = 3_000, env_id: str = "FetchPush-v4", seed: int = 0) -> dict[str, float]:
    """Trains for ``frames`` env steps; returns the counts of checked and mismatching relabeled rewards."""
    torch.manual_seed(seed)
    reward_fn = GoalEnvReward(env_id)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(100_000),
        writer=RFAABWriter(),
        sampler=RFAABSampler("rfaab_1_4_3_1_1", reward_fn),
        batch_size=256,
    )
    selector = OMEGASelector(rb, density=ReplayDensity(KDEDensity(bandwidth=0.05), rb), kl_every=50)
    env = make_torchrl_goal_env(env_id, num_envs=2)
    env = env.append_transform(GoalSelectionTransform(selector, reward_fn))
    env.set_seed(seed)
    obs_dim, goal_dim = (env.observation_spec[k].shape[-1] for k in ("observation", "desired_goal"))
    action_dim = env.action_spec.shape[-1]

    actor = TensorDictModule(
        Cat(
            nn.Sequential(
                MLP(in_features=obs_dim + goal_dim, out_features=action_dim, num_cells=[64, 64]), nn.Tanh()
            )
        ),
        in_keys=["observation", "desired_goal"],
        out_keys=["action"],
    )
    critic = TensorDictModule(
        Cat(MLP(in_features=obs_dim + goal_dim + action_dim, out_features=1, num_cells=[64, 64])),
        in_keys=["observation", "desired_goal", "action"],
        out_keys=["state_action_value"],
    )
    spec = env.action_spec_unbatched  # TD3's target smoothing clamps with it: not the batched env's spec
    policy = TensorDictSequential(actor, AdditiveGaussianModule(spec=spec, sigma_init=0.2, sigma_end=0.2))
    loss = TD3Loss(actor, critic, action_spec=spec)
    loss.make_value_estimator(gamma=0.98)
    target_update = SoftUpdate(loss, tau=0.05)
    optim = torch.optim.Adam(loss.parameters(), lr=1e-3)
    compute_reward = gym.make(env_id).unwrapped.compute_reward  # the ground truth

    checked = mismatches = optim_steps = 0
    collector = Collector(
        env, policy, frames_per_batch=100, total_frames=frames, auto_register_policy_transforms=False
    )
    for batch in collector:
        rb.extend(batch)
        if len(rb) == 0:  # the first episodes are still running
            continue
        for _ in range(10):
            sample = rb.sample()
            truth = compute_reward(
                sample["next", "achieved_goal"].double().numpy(),
                sample["desired_goal"].double().numpy(),
                None,
            )
            mismatches += int(
                (np.asarray(truth).reshape(-1) != sample["next", "reward"].reshape(-1).numpy()).sum()
            )
            checked += sample.shape[0]
            losses = loss(sample)
            optim.zero_grad()
            (losses["loss_actor"] + losses["loss_qvalue"]).backward()
            optim.step()
            target_update.step()
            optim_steps += 1
            selector.optimization_step(optim_steps)
    collector.shutdown()
    return {
        "frames": float(frames),
        "stored": float(len(rb)),
        "optim_steps": float(optim_steps),
        "checked_rewards": float(checked),
        "reward_mismatches": float(mismatches),
        "loss_qvalue": float(losses["loss_qvalue"].detach()),
        **selector.metrics(),
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=3_000)
    parser.add_argument("--env", default="FetchPush-v4")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    result = main(args.frames, args.env, args.seed)
    print(", ".join(f"{k} {v:g}" for k, v in result.items()))
    if result["reward_mismatches"]:
        raise SystemExit("relabeled rewards differ from the env's compute_reward")
