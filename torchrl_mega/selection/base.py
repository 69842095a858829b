"""The SELECT interface: given the start of new episodes, choose their behavioural goals."""

from __future__ import annotations

from multiprocessing.context import get_spawning_popen
from typing import Any

import torch
from torch import nn


class GoalSelector(nn.Module):
    """Chooses one behavioural goal per resetting env (Algorithm 1, SELECT).

    Subclasses implement :meth:`select`; they may also learn from finished episodes through
    :meth:`episode_end` (the cutoff mechanism and GoalDisc do), refit models in :meth:`optimization_step`
    and keep state in their ``state_dict``.
    Everything they need from training (the replay buffer's achieved goals, a density model, the critic) is
    handed to them at construction: no global state.
    """

    def select(
        self,
        observation: torch.Tensor,
        desired_goal: torch.Tensor,
        achieved_goal: torch.Tensor,
        *,
        recent: torch.Tensor | None = None,
        recent_lengths: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Returns goals ``[n, G]`` for ``n`` envs starting an episode.

        Args:
            observation: first observations ``[n, obs_dim]`` (raw, unnormalised).
            desired_goal: the environment's desired goals ``[n, G]``.
            achieved_goal: the goals achieved at the first state ``[n, G]``.

        Keyword Args:
            recent: the achieved goals of the episodes that have just ended, not yet in the replay buffer:
                ``[1, L, G]``, one pool for all ``n`` envs (what
                :class:`~torchrl_mega.selection.GoalSelectionTransform` passes: every episode that ended on
                this step, in any env), or ``[n, L, G]`` per env (the first ``recent_lengths[i]`` of row
                ``i``). Candidate selectors add them to their pool, as the reference does (it stores every
                ended episode before selecting).
            recent_lengths: ``[1]`` or ``[n]``, their lengths (0 where no episode has ended yet).
        """
        raise NotImplementedError

    def optimization_step(self, step: int) -> None:
        """Called after every optimisation step (``step`` counts them): refit density models and the like."""

    def episode_end(
        self,
        intrinsic_success: torch.Tensor,
        start_observation: torch.Tensor | None = None,
        behavioural_goal: torch.Tensor | None = None,
    ) -> None:
        """Called when training episodes end (by :class:`~torchrl_mega.selection.GoalSelectionTransform`).

        Args:
            intrinsic_success: ``[k]`` bools, one per finished episode: was its behavioural goal achieved at
                some step (the cutoff mechanism learns from it)?
            start_observation: ``[k, obs_dim]`` first observations of those episodes (GoalDisc trains on
                them), or ``None`` when the caller does not track them.
            behavioural_goal: ``[k, G]`` the goals they pursued, or ``None``.
        """

    def metrics(self) -> dict[str, float]:
        """Scalars to log (e.g. the cutoff value)."""
        return {}

    def __getstate__(self) -> dict[str, Any]:
        # Pickled to start another process (an env factory of a multiprocess collector or a ParallelEnv that
        # carries a selector): refuse here, before its replay buffer's storage fails to pickle in TorchRL.
        if get_spawning_popen() is not None:
            raise RuntimeError(
                f"{type(self).__name__} cannot be sent to another process: it reads the replay buffer the "
                "training loop fills and learns from every env's episodes; keep it in the training process, "
                "with GoalSelectionTransform appended to the batched env and a single-process Collector"
            )
        return super().__getstate__()


class EnvGoalSelector(GoalSelector):
    """Pursue the environment's own desired goal: the HER baseline (``selector=env``).

    Example:
        >>> import torch
        >>> g = torch.randn(3, 2)
        >>> bool((EnvGoalSelector().select(torch.zeros(3, 4), g, torch.zeros(3, 2)) == g).all())
        True
    """

    def select(self, observation, desired_goal, achieved_goal, *, recent=None, recent_lengths=None):
        return desired_goal
