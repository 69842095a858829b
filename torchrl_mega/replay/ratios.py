"""Parsing of rfaab relabeling names (appendix C, "Goal Relabeling").

``rfaab_R_F_A_B_H`` gives the relative shares of Real (keep the stored goal), Future, Actual (past desired
goals), Achieved (past achieved goals) and Behavioural (past behavioural goals) experience in a batch.
``future_K`` is the strategy of Andrychowicz et al. (2017): ``rfaab_1_K_0_0_0``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

GROUPS = ("real", "future", "actual", "achieved", "behavioural")

_NUM = r"(\d+(?:\.\d+)?)"
_RFAAB = re.compile(r"^rfaab" + rf"_{_NUM}" * 5 + "$")
_FUTURE = re.compile(rf"^future_{_NUM}$")


@dataclass(frozen=True)
class RFAABRatios:
    """Relative shares of the five relabeling groups (normalised by their sum when sampling).

    Args:
        real: share of transitions that keep their stored (behavioural) goal.
        future: share relabeled with an achieved goal from later in the same episode.
        actual: share relabeled with a past desired goal of the environment.
        achieved: share relabeled with any past achieved goal.
        behavioural: share relabeled with any past behavioural goal.

    Example:
        >>> RFAABRatios.parse("rfaab_1_4_3_1_1").probs()
        (0.1, 0.4, 0.3, 0.1, 0.1)
    """

    real: float = 1.0
    future: float = 4.0
    actual: float = 3.0
    achieved: float = 1.0
    behavioural: float = 1.0

    def __post_init__(self) -> None:
        values = self.as_tuple()
        if any(v < 0 for v in values) or sum(values) <= 0:
            raise ValueError(f"rfaab ratios must be non-negative with a positive sum, got {values}")

    def as_tuple(self) -> tuple[float, float, float, float, float]:
        return (self.real, self.future, self.actual, self.achieved, self.behavioural)

    def probs(self) -> tuple[float, ...]:
        total = sum(self.as_tuple())
        return tuple(v / total for v in self.as_tuple())

    @property
    def name(self) -> str:
        return "rfaab_" + "_".join(f"{v:g}" for v in self.as_tuple())

    @classmethod
    def parse(cls, name: str | RFAABRatios) -> RFAABRatios:
        """Parses ``rfaab_R_F_A_A_B``, ``future_K`` or ``real`` (no relabeling) into ratios.

        Raises:
            ValueError: a one-line message naming the accepted forms.
        """
        if isinstance(name, RFAABRatios):
            return name
        text = str(name).strip().lower()
        if text in ("real", "none"):
            return cls(1, 0, 0, 0, 0)
        match = _RFAAB.match(text)
        if match:
            values = [float(v) for v in match.groups()]
            if sum(values) > 0:
                return cls(*values)
        match = _FUTURE.match(text)
        if match:
            return cls(1, float(match.group(1)), 0, 0, 0)
        raise ValueError(
            f"relabel={name!r} is not a relabeling strategy: use rfaab_R_F_A_A_B with five non-negative "
            "numbers, not all zero (e.g. rfaab_1_4_3_1_1), future_K (e.g. future_4) or real"
        )
