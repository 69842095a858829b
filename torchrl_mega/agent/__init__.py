"""The paper's base agent: goal-conditioned DDPG / TD3 with the tricks of Plappert et al. (2018)."""

from torchrl_mega.agent.agent import GoalConditionedAgent, NonFiniteLossError
from torchrl_mega.agent.exploration import EPSILON_BONUS_KEY, EpsilonRandomModule
from torchrl_mega.agent.loss import ClippedTD0Estimator, GoalDDPGLoss, GoalTD3Loss, return_bounds
from torchrl_mega.agent.networks import GoalActor, GoalCritic, make_actor_critic, make_mlp
from torchrl_mega.agent.normalizer import NormalizerUpdate, ObsGoalNormalizer

__all__ = [
    "EPSILON_BONUS_KEY",
    "ClippedTD0Estimator",
    "EpsilonRandomModule",
    "GoalActor",
    "GoalConditionedAgent",
    "GoalCritic",
    "GoalDDPGLoss",
    "GoalTD3Loss",
    "NonFiniteLossError",
    "NormalizerUpdate",
    "ObsGoalNormalizer",
    "make_actor_critic",
    "make_mlp",
    "return_bounds",
]
