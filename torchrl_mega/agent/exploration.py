"""Exploration modules: the paper's epsilon-random actions with a per-env hook for go-explore."""

from __future__ import annotations

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.utils import expand_as_right
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import EGreedyModule

from torchrl_mega.keys import GoalKeys, resolve

EPSILON_BONUS_KEY = "epsilon_bonus"


class EpsilonRandomModule(EGreedyModule):
    """With probability ``eps + bonus`` replace the whole action by a uniform random action from the spec.

    Like :class:`~torchrl.modules.EGreedyModule` (whose annealing it keeps), but the probability may differ
    per env: if the tensordict holds ``bonus_key`` (one value per env, e.g. written by the go-explore
    transform each time the behavioural goal is reached), it is added to ``eps``. Without that entry this
    is plain epsilon-random exploration. Active only under ``ExplorationType.RANDOM`` (collection).

    Args:
        spec: the action spec (random actions are ``spec.rand()``).
        eps: base probability. Defaults to 0.1 (appendix C).

    Keyword Args:
        bonus_key: per-env extra probability. Defaults to ``"epsilon_bonus"``.
        keys: the :class:`~torchrl_mega.keys.GoalKeys` layout ``action_key`` defaults from.
        action_key: the action entry. Defaults to ``keys.action``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> module = EpsilonRandomModule(Bounded(-1, 1, (2,)), eps=0.0)
        >>> bonus = torch.tensor([[0.0], [0.0], [1.0], [1.0]])
        >>> td = TensorDict({"action": torch.zeros(4, 2), "epsilon_bonus": bonus}, [4])
        >>> out = module(td)["action"]
        >>> bool((out[:2] == 0).all()) and bool((out[2:] != 0).all())
        True
    """

    def __init__(
        self,
        spec,
        eps: float = 0.1,
        *,
        bonus_key: NestedKey = EPSILON_BONUS_KEY,
        keys: GoalKeys | None = None,
        action_key: NestedKey | None = None,
    ) -> None:
        super().__init__(
            spec,
            eps_init=float(eps),
            eps_end=float(eps),
            annealing_num_steps=1,
            action_key=resolve(keys, "action", action_key),
        )
        self.bonus_key = bonus_key

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() not in (ExplorationType.RANDOM, None):
            return tensordict
        action = tensordict.get(self.action_key)
        eps = self.eps.to(action.device).expand(tensordict.shape)
        bonus = tensordict.get(self.bonus_key, None)
        if bonus is not None:
            eps = eps + bonus.reshape(tensordict.shape).to(eps.dtype)
        replace = expand_as_right(torch.rand(tensordict.shape, device=action.device) < eps, action)
        spec = self.spec[self.action_key]
        random_action = spec.rand(action.shape[: action.ndim - spec.ndim]).to(action.device)
        tensordict.set(self.action_key, torch.where(replace, random_action, action))
        return tensordict
