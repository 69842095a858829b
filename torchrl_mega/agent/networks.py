"""Goal-conditioned actor and critic (appendix C, "Base Implementation")."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import NestedKey
from tensordict.nn import TensorDictModule
from torch import nn

from torchrl_mega.agent.normalizer import ObsGoalNormalizer
from torchrl_mega.keys import GoalKeys, resolve


def make_mlp(
    in_features: int,
    out_features: int,
    hidden: Sequence[int] = (512, 512, 512),
    layer_norm: bool = True,
    activation: type[nn.Module] = nn.GELU,
    output_gain: float = 0.1,
) -> nn.Sequential:
    """``hidden`` blocks of Linear -> LayerNorm -> activation, then a Linear head; orthogonal init.

    Hidden layers get orthogonal weights of gain 1, the head orthogonal weights of gain ``output_gain``
    (0.1, as the reference implementation: the first actions and Q-values start near 0, so early Q-values
    are not dominated by an arbitrary large head); all biases 0.
    """
    layers: list[nn.Module] = []
    width = in_features
    for h in hidden:
        layers += [nn.Linear(width, h), *([nn.LayerNorm(h)] if layer_norm else []), activation()]
        width = h
    layers.append(nn.Linear(width, out_features))
    for m in layers:
        if isinstance(m, nn.Linear):
            nn.init.orthogonal_(m.weight, gain=output_gain if m is layers[-1] else 1.0)
            nn.init.zeros_(m.bias)
    return nn.Sequential(*layers)


class GoalActor(nn.Module):
    """``max_action * tanh(MLP(normalise(concat(obs, goal))))``."""

    def __init__(self, normalizer: ObsGoalNormalizer, action_dim: int, max_action: float, **mlp_kwargs):
        super().__init__()
        self.normalizer = normalizer
        self.max_action = float(max_action)
        self.net = make_mlp(normalizer.size, action_dim, **mlp_kwargs)

    def forward(self, observation: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        x = self.normalizer(torch.cat([observation, goal], -1))
        return self.max_action * torch.tanh(self.net(x))


class GoalCritic(nn.Module):
    """``Q(s, g, a) = MLP(concat(normalise(concat(obs, goal)), a))``: the raw action, as the reference feeds
    it (not ``a / max_action``; ``max_action`` is kept for reference only)."""

    def __init__(self, normalizer: ObsGoalNormalizer, action_dim: int, max_action: float, **mlp_kwargs):
        super().__init__()
        self.normalizer = normalizer
        self.max_action = float(max_action)
        self.net = make_mlp(normalizer.size + action_dim, 1, **mlp_kwargs)

    def forward(self, observation: torch.Tensor, goal: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x = self.normalizer(torch.cat([observation, goal], -1))
        return self.net(torch.cat([x, action], -1))


def make_actor_critic(
    obs_dim: int,
    goal_dim: int,
    action_dim: int,
    max_action: float,
    *,
    hidden: Sequence[int] = (512, 512, 512),
    layer_norm: bool = True,
    keys: GoalKeys | None = None,
    observation_key: NestedKey | None = None,
    goal_key: NestedKey | None = None,
    action_key: NestedKey | None = None,
    value_key: NestedKey = "state_action_value",
    normalizer: ObsGoalNormalizer | None = None,
) -> tuple[TensorDictModule, TensorDictModule, ObsGoalNormalizer]:
    """Builds the actor and critic ``TensorDictModule`` s sharing one :class:`ObsGoalNormalizer`.

    Args:
        obs_dim, goal_dim, action_dim: input / output sizes.
        max_action: the actor's output bound (symmetric action space).
        hidden: widths of the hidden layers (paper: three of 512).
        layer_norm: LayerNorm after each hidden Linear (paper: yes).
        keys: the :class:`~torchrl_mega.keys.GoalKeys` layout the keys default from (default layout if None).
        observation_key, goal_key, action_key: tensordict keys; default to ``keys.observation``,
            ``keys.desired_goal`` and ``keys.action``.
        value_key: the critic's output. Defaults to ``"state_action_value"``.
        normalizer: an existing normaliser to share; a new one is made otherwise.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> actor, critic, norm = make_actor_critic(4, 2, 2, 1.0, hidden=(32, 32))
        >>> td = TensorDict({"observation": torch.randn(8, 4), "desired_goal": torch.randn(8, 2)}, [8])
        >>> critic(actor(td))["state_action_value"].shape
        torch.Size([8, 1])
        >>> from torchrl_mega.keys import GoalKeys
        >>> keys = GoalKeys(desired_goal="goal")
        >>> actor, critic, _ = make_actor_critic(4, 2, 2, 1.0, hidden=(32,), keys=keys)
        >>> actor.in_keys, critic.in_keys
        (['observation', 'goal'], ['observation', 'goal', 'action'])
    """
    observation_key = resolve(keys, "observation", observation_key)
    goal_key = resolve(keys, "desired_goal", goal_key)
    action_key = resolve(keys, "action", action_key)
    normalizer = normalizer or ObsGoalNormalizer(obs_dim + goal_dim)
    kwargs = {"hidden": tuple(hidden), "layer_norm": layer_norm}
    actor = TensorDictModule(
        GoalActor(normalizer, action_dim, max_action, **kwargs),
        in_keys=[observation_key, goal_key],
        out_keys=[action_key],
    )
    critic = TensorDictModule(
        GoalCritic(normalizer, action_dim, max_action, **kwargs),
        in_keys=[observation_key, goal_key, action_key],
        out_keys=[value_key],
    )
    return actor, critic, normalizer
