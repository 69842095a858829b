"""Reading goals out of the replay buffer: the one place that touches the storage's tensors.

Every selector draws its goal candidates, and every density model its fitting sample, uniformly with
replacement from the goals of all stored transitions (method details, "Goal selection"). The stored
achieved goal of a transition is ``("next", "achieved_goal")`` (``keys.next("achieved_goal")`` of a
renamed :class:`~torchrl_mega.keys.GoalKeys` layout), the goal reached by it.
"""

from __future__ import annotations

import torch
from tensordict import NestedKey
from tensordict.utils import unravel_key
from torchrl.data import ReplayBuffer
from torchrl.data.replay_buffers.storages import TensorStorage

from torchrl_mega.keys import DEFAULT_KEYS, GoalKeys, resolve_next

# the default layout's stored keys, kept for callers that name them directly
NEXT_ACHIEVED_KEY: NestedKey = DEFAULT_KEYS.next("achieved_goal")
BEHAVIOURAL_GOAL_KEY: NestedKey = DEFAULT_KEYS.desired_goal
ENV_GOAL_KEY: NestedKey = DEFAULT_KEYS.env_goal

__all__ = [
    "BEHAVIOURAL_GOAL_KEY",
    "ENV_GOAL_KEY",
    "flat_recent",
    "NEXT_ACHIEVED_KEY",
    "next_achieved_key",
    "num_stored",
    "sample_candidates",
    "sample_stored",
    "sample_with_recent",
    "stored",
    "stored_index",
]


def next_achieved_key(keys: GoalKeys | None, given: NestedKey | None = None) -> NestedKey:
    """The stored achieved goal (candidates, density samples): ``given`` if set, else the layout's
    ``keys.next("achieved_goal")`` (``("next", "achieved_goal")`` when ``keys`` is None).

    Example:
        >>> from torchrl_mega.keys import GoalKeys
        >>> next_achieved_key(GoalKeys(achieved_goal=("goals", "achieved")))
        ('next', 'goals', 'achieved')
        >>> next_achieved_key(GoalKeys(achieved_goal="ag"), given="other")
        'other'
    """
    return resolve_next(keys, "achieved_goal", given)


def num_stored(replay: ReplayBuffer) -> int:
    """Number of transitions in the buffer's storage (0 before the first write)."""
    return len(replay)


def stored(replay: ReplayBuffer, key: NestedKey = NEXT_ACHIEVED_KEY) -> torch.Tensor:
    """A view ``[len(replay), ...]`` of one entry of every stored transition (no copy).

    Args:
        replay: a replay buffer over a tensor storage (``LazyTensorStorage`` / ``LazyMemmapStorage``).
        key: the entry, e.g. ``("next", "achieved_goal")`` (default), ``"desired_goal"`` (the behavioural
            goals) or ``"env_goal"`` (the environment's desired goals).

    Raises:
        TypeError: the storage is not a tensor storage.
        RuntimeError: the buffer is empty.
        KeyError: the transitions have no such entry.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
        >>> _ = rb.extend(TensorDict({("next", "achieved_goal"): torch.arange(8.0).reshape(4, 2)}, [4]))
        >>> stored(rb).shape
        torch.Size([4, 2])
    """
    storage = replay.storage
    if not isinstance(storage, TensorStorage):
        raise TypeError(
            f"goal sampling needs a tensor storage (LazyTensorStorage, LazyMemmapStorage), got "
            f"{type(storage).__name__}"
        )
    n = len(replay)
    if n == 0:
        raise RuntimeError("the replay buffer is empty: no stored goals to sample")
    data = storage._storage
    key = unravel_key(key)
    if key not in data.keys(True, True):
        raise KeyError(f"the stored transitions have no entry {key!r}")
    return data.get(key)[:n]


def stored_index(
    replay: ReplayBuffer, num: int | tuple[int, ...], device: torch.device | str | None = None
) -> torch.Tensor:
    """Indices of ``num`` stored transitions drawn uniformly with replacement (shape ``num``)."""
    n = len(replay)
    if n == 0:
        raise RuntimeError("the replay buffer is empty: no stored goals to sample")
    shape = (num,) if isinstance(num, int) else tuple(num)
    data = replay.storage._storage
    if device is None:
        device = data.device if data.device is not None else "cpu"
    return torch.randint(n, shape, device=device)


def sample_stored(
    replay: ReplayBuffer,
    num: int | tuple[int, ...],
    keys: NestedKey | tuple[NestedKey, ...] = NEXT_ACHIEVED_KEY,
    device: torch.device | str | None = None,
) -> torch.Tensor | tuple[torch.Tensor, ...]:
    """Entries of ``num`` stored transitions drawn uniformly with replacement.

    With several ``keys`` all entries come from the same transitions (e.g. behavioural and achieved goal
    pairs), returned as a tuple in the order of ``keys``.

    Args:
        replay: a replay buffer over a tensor storage.
        num: number of draws, or a shape (e.g. ``(envs, candidates)``).
        keys: one nested key, or a tuple of several. A tuple of strings such as ``("next", "achieved_goal")``
            is one nested key; pass several keys as a tuple of keys, e.g. ``(("next", "achieved_goal"),
            ("desired_goal",))``, or a list.
        device: device of the result. Defaults to the storage's.

    Returns:
        ``[*shape, ...]`` tensors.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
        >>> ag = torch.arange(8.0).reshape(4, 2)
        >>> _ = rb.extend(TensorDict({("next", "achieved_goal"): ag, "desired_goal": ag + 1}, [4]))
        >>> a, g = sample_stored(rb, (3, 5), [("next", "achieved_goal"), "desired_goal"])
        >>> a.shape, bool((g == a + 1).all())
        (torch.Size([3, 5, 2]), True)
    """
    single = isinstance(keys, str) or (isinstance(keys, tuple) and all(isinstance(k, str) for k in keys))
    key_list = [keys] if single else list(keys)
    values = [stored(replay, k) for k in key_list]
    index = stored_index(replay, num, device=values[0].device)
    out = tuple(v[index].to(device) if device is not None else v[index] for v in values)
    return out[0] if single else out


def flat_recent(recent: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """The valid entries of ``recent`` ``[n, L, G]`` (row ``i``: its first ``lengths[i]``) as ``[M, G]``,
    row by row.

    Example:
        >>> import torch
        >>> recent = torch.arange(12.0).reshape(2, 3, 2)
        >>> flat_recent(recent, torch.tensor([1, 2])).tolist()
        [[0.0, 1.0], [6.0, 7.0], [8.0, 9.0]]
    """
    keep = torch.arange(recent.shape[1], device=recent.device)[None] < lengths[:, None].to(recent.device)
    return recent[keep]


def sample_with_recent(
    replay: ReplayBuffer,
    num: int,
    recent: torch.Tensor,
    recent_lengths: torch.Tensor,
    key: NestedKey = NEXT_ACHIEVED_KEY,
    device: torch.device | str | None = None,
    rows: int | None = None,
) -> torch.Tensor:
    """``num`` goals per row drawn uniformly with replacement from the union of the stored goals and that
    row's recent goals: ``[n, num, G]``.

    Row ``i``'s pool is the ``len(replay)`` stored entries plus ``recent[i, :recent_lengths[i]]``; each is
    equally likely. This is how just-ended episodes, which a TorchRL collector has not yet handed to the
    buffer when the envs reset, join the candidate pool as the reference's do (it stores every ended episode
    before selecting any env's next goal). A ``recent`` of one row (``[1, L, G]``, ``[1]``) is one pool
    shared by all ``rows`` rows.

    Args:
        replay: a replay buffer over a tensor storage (may be empty).
        num: draws per row.
        recent: ``[n, L, G]`` recent goals per row (only the first ``recent_lengths[i]`` of row ``i`` count).
        recent_lengths: ``[n]`` integer lengths.
        key: the stored entry. Defaults to ``("next", "achieved_goal")``.
        device: device of the result. Defaults to ``recent``'s.
        rows: number of rows ``n`` when ``recent`` is one shared row. Defaults to ``recent.shape[0]``.

    Raises:
        RuntimeError: a row's pool is empty (empty buffer and no recent goals in that row).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
        >>> _ = rb.extend(TensorDict({("next", "achieved_goal"): torch.zeros(4, 2)}, [4]))
        >>> recent = torch.ones(1, 50, 2)  # an episode of 50 goals at (1, 1) that just ended
        >>> goals = sample_with_recent(rb, 10_000, recent, torch.tensor([50]))
        >>> round(float((goals[..., 0] == 1).float().mean()), 1)  # 50 of the 54 goals in the pool
        0.9
    """
    device = torch.device(device) if device is not None else recent.device
    n_stored = len(replay)
    if rows is not None and recent.shape[0] == 1 and rows != 1:  # one pool shared by every row
        recent = recent.expand(rows, *recent.shape[1:])
        recent_lengths = recent_lengths.reshape(1).expand(rows)
    lengths = recent_lengths.to(device=device, dtype=torch.long)
    total = lengths + n_stored
    if n_stored == 0 and not bool((total > 0).all()):
        raise RuntimeError("no stored goals and no recent goals to sample candidates from")
    rows = recent.shape[0]
    # uniform integers in [0, total_i): floor(U * total_i), clamped against U * total rounding up to total
    u = torch.rand(rows, num, device=device, dtype=torch.float64)
    index = (u * total[:, None]).floor().long().minimum(total[:, None] - 1)
    from_recent = index >= n_stored
    recent = recent.to(device)
    recent_index = (index - n_stored).clamp(0, max(recent.shape[1] - 1, 0))
    picked_recent = recent.gather(1, recent_index[..., None].expand(rows, num, recent.shape[-1]))
    if n_stored == 0:
        return picked_recent
    values = stored(replay, key)
    picked_stored = values[index.clamp_max(n_stored - 1).to(values.device)].to(device=device)
    return torch.where(from_recent[..., None], picked_recent.to(picked_stored.dtype), picked_stored)


def sample_candidates(
    replay: ReplayBuffer,
    num_envs: int,
    num_candidates: int = 100,
    key: NestedKey = NEXT_ACHIEVED_KEY,
    device: torch.device | str | None = None,
    recent: torch.Tensor | None = None,
    recent_lengths: torch.Tensor | None = None,
) -> torch.Tensor:
    """``num_candidates`` goal candidates for each of ``num_envs`` envs: ``[num_envs, num_candidates, G]``.

    Each env gets its own independent draw, uniform with replacement over all stored achieved goals, and,
    given ``recent`` / ``recent_lengths`` (``[num_envs, L, G]`` / ``[num_envs]`` per env, or ``[1, L, G]`` /
    ``[1]`` shared by all: the episodes that have just ended), over the union of the stored goals and the
    recent ones (:func:`sample_with_recent`).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
        >>> _ = rb.extend(TensorDict({("next", "achieved_goal"): torch.randn(4, 2)}, [4]))
        >>> sample_candidates(rb, 3, 100).shape
        torch.Size([3, 100, 2])
    """
    if recent is not None:
        if recent_lengths is None:
            raise ValueError("recent goals need recent_lengths")
        return sample_with_recent(
            replay, num_candidates, recent, recent_lengths, key, device=device, rows=num_envs
        )
    return sample_stored(replay, (num_envs, num_candidates), key, device=device)
