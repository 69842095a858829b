"""rfaab relabeling as a replay Writer / Sampler pair over any TorchRL sampler, and MEP's trajectory
priorities on TorchRL's PrioritizedSampler."""

from torchrl_mega.replay.mep import MEPSampler, mep_priorities
from torchrl_mega.replay.ratios import GROUPS, RFAABRatios
from torchrl_mega.replay.sampler import GROUP_KEY, RFAABSampler
from torchrl_mega.replay.writer import EPISODE_KEY, STEP_KEY, STEPS_LEFT_KEY, RFAABWriter

__all__ = [
    "GROUPS",
    "GROUP_KEY",
    "EPISODE_KEY",
    "STEP_KEY",
    "STEPS_LEFT_KEY",
    "MEPSampler",
    "RFAABRatios",
    "RFAABSampler",
    "RFAABWriter",
    "mep_priorities",
]
