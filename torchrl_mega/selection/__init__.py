"""Goal selection (SELECT): the env Transform and the selectors."""

from torchrl_mega.selection.base import EnvGoalSelector, GoalSelector
from torchrl_mega.selection.transform import GoalSelectionTransform

__all__ = ["EnvGoalSelector", "GoalSelectionTransform", "GoalSelector"]
