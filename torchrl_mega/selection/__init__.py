"""Goal selection (SELECT): the env Transforms, the selectors, the Q cutoff and go-explore."""

from torchrl_mega.selection import entropy as _entropy
from torchrl_mega.selection.base import EnvGoalSelector, GoalSelector
from torchrl_mega.selection.candidates import (
    BEHAVIOURAL_GOAL_KEY,
    ENV_GOAL_KEY,
    NEXT_ACHIEVED_KEY,
    next_achieved_key,
    sample_candidates,
    sample_stored,
    stored,
)
from torchrl_mega.selection.cutoff import QCutoff, cutoff_floor
from torchrl_mega.selection.entropy import (
    discrete_entropy,
    discrete_entropy_gain_scores,
    expected_entropy_gain,
    next_step_entropy,
    toy_conditional,
)
from torchrl_mega.selection.entropy_gain import EntropyGainSelector
from torchrl_mega.selection.factory import (
    SELECTORS,
    make_cutoff,
    make_density,
    make_go_explore,
    make_replay_density,
    make_selector,
)
from torchrl_mega.selection.go_explore import GoExploreTransform
from torchrl_mega.selection.goal_disc import GoalDiscSelector
from torchrl_mega.selection.omega import OMEGAEntropyGainSelector, OMEGASelector
from torchrl_mega.selection.omega_mixin import OMEGAMixin, omega_alpha
from torchrl_mega.selection.selectors import (
    AchievedSelector,
    Candidates,
    CandidateSelector,
    DiverseSelector,
    MEGASelector,
    MinQSelector,
    ReplayDensity,
)
from torchrl_mega.selection.transform import GoalSelectionTransform

# the submodule entropy_gain (EntropyGainSelector) was bound under the function's name when imported
entropy_gain = _entropy.entropy_gain

__all__ = [
    "BEHAVIOURAL_GOAL_KEY",
    "ENV_GOAL_KEY",
    "NEXT_ACHIEVED_KEY",
    "SELECTORS",
    "AchievedSelector",
    "CandidateSelector",
    "Candidates",
    "DiverseSelector",
    "EntropyGainSelector",
    "EnvGoalSelector",
    "GoExploreTransform",
    "GoalDiscSelector",
    "GoalSelectionTransform",
    "GoalSelector",
    "MEGASelector",
    "MinQSelector",
    "OMEGAEntropyGainSelector",
    "OMEGAMixin",
    "OMEGASelector",
    "QCutoff",
    "ReplayDensity",
    "cutoff_floor",
    "discrete_entropy",
    "discrete_entropy_gain_scores",
    "entropy_gain",
    "expected_entropy_gain",
    "make_cutoff",
    "make_density",
    "make_go_explore",
    "make_replay_density",
    "make_selector",
    "next_achieved_key",
    "next_step_entropy",
    "omega_alpha",
    "sample_candidates",
    "sample_stored",
    "stored",
    "toy_conditional",
]
