"""Go-explore (appendix C, "Cutoff mechanism and Go Exploration"): explore more once the goal is reached."""

from __future__ import annotations

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from torchrl_mega.agent.exploration import EPSILON_BONUS_KEY

__all__ = ["GoExploreTransform"]


class GoExploreTransform(Transform):
    """Writes a per-env extra epsilon ``step * (steps of this episode on which the behavioural goal was
    achieved)``.

    It reads the count kept by :class:`~torchrl_mega.selection.GoalSelectionTransform` (which resets it to 0
    at each episode start, so the bonus resets too) and writes ``bonus_key``, which
    :class:`~torchrl_mega.agent.EpsilonRandomModule` adds to its base epsilon (0.1): with ``step = 0.1`` an
    agent that reached its goal 9 times explores purely at random. Append it after the goal-selection
    transform.

    Args:
        step: extra epsilon per achieved step (paper: 0.1; 0.01 in Antmaze).

    Keyword Args:
        count_key: the per-env achieved-step count. Defaults to ``"goal_reached_count"``.
        bonus_key: the written bonus, ``[..., 1]`` float32. Defaults to ``"epsilon_bonus"``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> t = GoExploreTransform(0.1)
        >>> td = TensorDict({"goal_reached_count": torch.tensor([[0], [3]])}, [2])
        >>> t._call(td)["epsilon_bonus"].flatten().tolist()
        [0.0, 0.30000001192092896]
    """

    def __init__(
        self,
        step: float = 0.1,
        *,
        count_key: NestedKey = "goal_reached_count",
        bonus_key: NestedKey = EPSILON_BONUS_KEY,
    ) -> None:
        if step < 0:
            raise ValueError(f"the go-explore step must be non-negative, got {step}")
        super().__init__(in_keys=[count_key], out_keys=[bonus_key])
        self.step = float(step)
        self.count_key = count_key
        self.bonus_key = bonus_key

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        count = next_tensordict.get(self.count_key)
        next_tensordict.set(self.bonus_key, count.to(torch.float32) * self.step)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        count_spec = observation_spec[self.count_key]
        observation_spec[self.bonus_key] = Unbounded(
            count_spec.shape, dtype=torch.float32, device=count_spec.device
        )
        return observation_spec

    def extra_repr(self) -> str:
        return f"step={self.step}"
