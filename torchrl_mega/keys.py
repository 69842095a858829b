"""One place for the goal-env key layout that every component reads."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from tensordict import NestedKey
from tensordict.utils import unravel_key


@dataclass(frozen=True)
class GoalKeys:
    """The entries of a goal-conditioned transition, named once and handed to every component.

    The defaults are gymnasium's ``GoalEnv`` layout as :func:`~torchrl_mega.envs.make_torchrl_goal_env` and
    TorchRL's ``GymWrapper`` produce it, plus ``env_goal``, where
    :class:`~torchrl_mega.selection.GoalSelectionTransform` keeps the env's own desired goal once it has
    put a behavioural goal into ``desired_goal``. A pipeline with another layout builds one ``GoalKeys``
    and passes it as ``keys=`` to the transform, the writer, the sampler, the selectors and the networks;
    a component's own per-key arguments, where given, win over it.

    Args:
        observation: the observation the policy reads besides its goal.
        achieved_goal: the achieved goal (its ``"next"`` value is the goal a transition reached).
        desired_goal: the goal slot the policy and critic read: the behavioural goal in training, the env's
            goal in evaluation; relabeling rewrites it.
        env_goal: where the env's own desired goal is kept during training.
        action, reward, done, terminated: TorchRL's entries (``reward`` / ``done`` / ``terminated`` are read
            under ``"next"``).

    Example:
        >>> keys = GoalKeys(observation=("agent", "obs"), achieved_goal=("agent", "ag"))
        >>> keys.next("achieved_goal")
        ('next', 'agent', 'ag')
        >>> keys.replace(desired_goal="goal").desired_goal
        'goal'
    """

    observation: NestedKey = "observation"
    achieved_goal: NestedKey = "achieved_goal"
    desired_goal: NestedKey = "desired_goal"
    env_goal: NestedKey = "env_goal"
    action: NestedKey = "action"
    reward: NestedKey = "reward"
    done: NestedKey = "done"
    terminated: NestedKey = "terminated"

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):  # ("a",) and "a" are the same key: store one spelling
            object.__setattr__(self, field.name, unravel_key(getattr(self, field.name)))

    def next(self, name: str) -> NestedKey:
        """The entry ``name`` (a field of this class) under ``"next"``."""
        return unravel_key(("next", getattr(self, name)))

    def replace(self, **changes: Any) -> GoalKeys:
        """A copy with some keys renamed."""
        return dataclasses.replace(self, **changes)


DEFAULT_KEYS = GoalKeys()


def resolve(keys: GoalKeys | None, name: str, given: NestedKey | None) -> NestedKey:
    """A component's key ``name``: its own argument ``given`` if set, else the layout's (default layout if
    ``keys`` is None)."""
    if given is not None:
        return unravel_key(given)
    return getattr(keys or DEFAULT_KEYS, name)


def resolve_next(keys: GoalKeys | None, name: str, given: NestedKey | None) -> NestedKey:
    """As :func:`resolve`, for an entry read under ``"next"``: ``given`` (the whole key) if set, else the
    layout's ``keys.next(name)``."""
    if given is not None:
        return unravel_key(given)
    return (keys or DEFAULT_KEYS).next(name)
