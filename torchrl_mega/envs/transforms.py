"""Env transforms for runs that continue from a checkpoint."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.envs import Transform

__all__ = ["TruncateFirstEpisodes"]


class TruncateFirstEpisodes(Transform):
    """Ends each env's first episode after a given number of steps, as truncated (``done`` and
    ``truncated`` set, as a time limit does); later episodes are left alone.

    A resumed run's envs restart from a reset, while the stopped run was in the middle of its episodes:
    cutting each env's first episode after the steps its interrupted one had left makes every later episode
    end at the env step it would have ended at had the run not stopped (``train.py`` does this on
    ``resume=``, with :meth:`~torchrl_mega.replay.RFAABWriter.end_pending_episodes` ``(hold=True)``). An
    episode that ends by itself first (its env's own ``done``) is not cut.

    Args:
        steps: per env (the env's batch entries, in order), the steps its first episode may take; ``0``
            leaves that env's first episode uncut.
        done_key: the done entry. Defaults to ``"done"``.
        truncated_key: the truncated entry, set too where the env has it. Defaults to ``"truncated"``.

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_mega.envs import BatchedPointMazeEnv
        >>> env = TransformedEnv(BatchedPointMazeEnv(2, max_episode_steps=4), TruncateFirstEpisodes([2, 0]))
        >>> data = env.rollout(6, break_when_any_done=False)
        >>> data["next", "truncated"].squeeze(-1).int().tolist()
        [[0, 1, 0, 0, 0, 1], [0, 0, 0, 1, 0, 0]]
    """

    def __init__(
        self, steps: Sequence[int], done_key: NestedKey = "done", truncated_key: NestedKey = "truncated"
    ) -> None:
        super().__init__()
        steps = torch.as_tensor(list(steps), dtype=torch.long)
        if steps.ndim != 1 or bool((steps < 0).any()):
            raise ValueError(f"TruncateFirstEpisodes needs one step count >= 0 per env, got {steps.tolist()}")
        self._left = steps  # steps left in each env's first episode (0: cut no more)
        self.done_key, self.truncated_key = done_key, truncated_key

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if not bool(self._left.any()):  # every env is past its first episode
            return next_tensordict
        done = next_tensordict.get(self.done_key)
        if done.numel() != self._left.numel():
            raise ValueError(
                f"TruncateFirstEpisodes got {self._left.numel()} step counts for an env of batch size "
                f"{tuple(next_tensordict.batch_size)}: give one per env"
            )
        left = self._left.to(done.device)
        active = left > 0
        left = left - active.long()
        cut = (active & (left == 0)).reshape(done.shape)
        ended = (done | cut).reshape(left.shape)
        self._left = torch.where(ended, 0, left).cpu()
        if bool(cut.any()):
            next_tensordict.set(self.done_key, done | cut)
            truncated = next_tensordict.get(self.truncated_key, None)
            if truncated is not None:
                next_tensordict.set(self.truncated_key, truncated | cut)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset  # (the steps are counted from the first one on)
