"""A replay Writer that stores whole episodes contiguously, with the bookkeeping rfaab needs."""

from __future__ import annotations

import json
import warnings
from collections.abc import Sequence
from multiprocessing.context import get_spawning_popen
from pathlib import Path
from typing import Any

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.utils import _unravel_key_to_tuple as _tuple
from tensordict.utils import unravel_key
from torchrl.data.replay_buffers.writers import Writer

from torchrl_mega.envs.goal_env import require_entries
from torchrl_mega.keys import DEFAULT_KEYS, GoalKeys, resolve_next

EPISODE_KEY = "episode"
STEP_KEY = "episode_step"
STEPS_LEFT_KEY = "episode_steps_left"


def _differ(a: torch.Tensor, b: torch.Tensor, batch_dims: int) -> torch.Tensor:
    """Where two ``[*batch, *feature]`` tensors differ (NaN equals NaN), over their first ``batch_dims``."""
    same = (a == b) | (a.isnan() & b.isnan()) if a.is_floating_point() else a == b
    if same.ndim == batch_dims:
        return ~same
    return ~same.flatten(batch_dims).all(-1)  # (flatten, not reshape: a batch may hold one step, T - 1 = 0)


def _mark_truncated(episode: TensorDictBase, done_key: NestedKey, truncated_key: NestedKey) -> None:
    """Sets the last step's done (and truncated, where stored): the episode is cut there."""
    for key in (done_key, truncated_key):
        if key in episode.keys(True, True):
            episode.get(key)[-1] = True


class RFAABWriter(Writer):
    """Writes collector batches to a 1-D storage one complete episode at a time.

    A collector over ``E`` parallel envs yields batches of shape ``[E, T]`` whose episodes may start in one
    batch and end in a later one. This writer keeps each env's unfinished episode aside and, when the
    episode ends (``done_key`` is set), writes it into consecutive storage slots with three extra entries
    per transition: ``"episode"`` (a global episode id), ``"episode_step"`` (t) and ``"episode_steps_left"``
    (transitions after this one in its episode). Future relabeling can then find the achieved goal ``k``
    steps later at slot ``index + k`` without any search.

    An episode never wraps around the end of the storage: when it does not fit, writing restarts at slot 0.
    Because future goals only look forward, the surviving tail of a partly overwritten old episode still
    points only at its own transitions, so every stored slot stays valid for relabeling.

    TorchRL's writer contract holds: the slots written are marked updated for every entity attached to the
    storage (a ``PrioritizedSampler`` gives them its default priority; with
    ``SliceSampler(end_key=("next", "done"))`` slices stay inside episodes), ``_write_count`` counts written
    transitions, and :meth:`extend` returns, for each incoming transition, its storage slot once written
    (``-1`` while its episode is still running).

    An episode starts where its env was reset. Within a batch that is right after a ``done``; at the start
    of a batch the writer also sees a reset that came without one (each ``env.rollout(T)`` resets its envs,
    a new collector or ``reset_at_each_iter`` restart them): the first step's ``init_key`` (TorchRL's
    :class:`~torchrl.envs.InitTracker`) is set, its trajectory id (``traj_key``) changed, or its observation
    is not the next observation of the env's last step (``continuity_keys``). The unfinished episode is then
    written as it stands, ended as truncated (its last ``("next", "done")`` and, where stored,
    ``("next", "truncated")`` set), and the new steps start an episode of their own. A batch with none of
    these entries (e.g. the observation renamed, ``keys=`` not passed) cannot be checked: it is refused (a
    one-line error naming the entries looked for) unless it continues no episode across batches (every
    env's last step done, no episode left from earlier batches).

    Batches must keep the ``[envs, time]`` layout of a collector or of ``env.rollout``. A flattened batch
    (``batch.reshape(-1)``, the usual TorchRL habit) or a ``[time, envs]`` one interleaves the episodes of
    different envs, and future relabeling would then hand one env's goals to another: a reset marker, a
    trajectory change or an observation jump inside a batch where no episode ended is an error;
    ``num_envs`` checks the env dimension.

    Unfinished episodes are part of :meth:`state_dict` (and :meth:`dumps`). After loading them, the writer
    ends them before it writes anything new, as truncated episodes: resumed envs restart, and their new
    episodes must not be stitched to the old ones. ``continue_pending=True`` keeps them running instead (only
    right if the envs' own states were restored too). :meth:`end_pending_episodes` with ``hold=True`` ends
    them but writes each only with its env's next episode: a resumed run whose envs finish the interrupted
    episodes' steps (``train.py``'s) then grows its buffer at the same env steps as one that never stopped.

    Args:
        done_key: the key marking the last transition of an episode. Defaults to the layout's ``done`` under
            ``"next"``: ``("next", "done")``.
        store_keys: the entries to store (``done_key`` and the bookkeeping are always stored); entries a
            batch lacks are skipped. ``None`` (default) stores everything the collector hands over, including
            the transforms' per-step bookkeeping that learning never reads: naming the keys the loss and the
            relabeling read makes every replay sample gather fewer fields.

    Keyword Args:
        keys: the goal-env key layout (:class:`~torchrl_mega.keys.GoalKeys`); ``done_key``, where given, wins
            over it. A list of entries passed as ``keys`` is read as ``store_keys`` (this argument's meaning
            before the layout existed; deprecated).
        num_envs: the number of parallel envs every batch must have (its leading dimension); ``None``
            (default) takes it from the first batch.
        traj_key: the collector's trajectory ids. Defaults to ``("collector", "traj_ids")``; batches without
            it are not checked this way.
        init_key: the entry marking an episode's first step. Defaults to ``"is_init"`` (``InitTracker``).
        continuity_keys: entries whose ``"next"`` value at step ``t`` is their value at step ``t + 1``
            inside an episode. Defaults to the layout's ``observation``; those a batch lacks (or lacks under
            ``"next"``) are not checked (and with neither ``init_key`` nor ``traj_key``, see above).
        continue_pending: keep loaded unfinished episodes running. Defaults to ``False``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=RFAABWriter())
        >>> done = torch.zeros(2, 3, 1, dtype=torch.bool); done[:, 2] = True
        >>> batch = TensorDict({"x": torch.randn(2, 3, 1), ("next", "done"): done}, [2, 3])
        >>> _ = rb.extend(batch)  # two envs, one 3-step episode each
        >>> len(rb), rb[:]["episode_steps_left"].flatten().tolist()
        (6, [2, 1, 0, 2, 1, 0])
    """

    def __init__(
        self,
        done_key: NestedKey | None = None,
        store_keys: Sequence[NestedKey] | None = None,
        *,
        keys: GoalKeys | Sequence[NestedKey] | None = None,
        num_envs: int | None = None,
        traj_key: NestedKey = ("collector", "traj_ids"),
        init_key: NestedKey = "is_init",
        continuity_keys: Sequence[NestedKey] | None = None,
        continue_pending: bool = False,
    ) -> None:
        super().__init__()
        if keys is not None and not isinstance(keys, GoalKeys):
            warnings.warn(
                "RFAABWriter(keys=[...]) now takes the goal-env layout (GoalKeys); pass the entries to store "
                "as store_keys=[...]",
                DeprecationWarning,
                stacklevel=2,
            )
            if store_keys is not None:
                raise TypeError("RFAABWriter got both store_keys and a list of keys")
            keys, store_keys = None, keys
        self.done_key = resolve_next(keys, "done", done_key)
        self.store_keys = (
            None
            if store_keys is None
            else list(dict.fromkeys(unravel_key(k) for k in (*store_keys, self.done_key)))
        )
        self.num_envs = None if num_envs is None else int(num_envs)
        self.traj_key = unravel_key(traj_key)
        self.init_key = unravel_key(init_key)
        layout = keys or DEFAULT_KEYS
        if continuity_keys is None:
            continuity_keys = (layout.observation,)
        self.continuity_keys = [unravel_key(k) for k in continuity_keys]
        self.truncated_key = unravel_key((*_tuple(self.done_key)[:-1], "truncated"))
        self.continue_pending = bool(continue_pending)
        self._cursor = 0
        self._episodes = 0
        self._write_count = 0
        self._pending: list[list[TensorDictBase]] = []
        # per env: ended episodes written just before its next one (end_pending_episodes(hold=True))
        self._held: list[list[TensorDictBase]] = []
        self._end_pending_before_writing = False
        # per env: the trajectory id of the last transition seen, whether it ended its episode, and the
        # "next" values of the continuity keys
        self._last_traj: torch.Tensor | None = None
        self._last_done: torch.Tensor | None = None
        self._last_next: dict[NestedKey, torch.Tensor] = {}

    # -- writing -------------------------------------------------------------------------------------------
    def add(self, data: TensorDictBase) -> torch.Tensor:
        return self.extend(data.unsqueeze(0))

    def extend(self, data: TensorDictBase) -> torch.Tensor:
        """Buffers ``data`` (``[T]`` for one env, ``[*envs, T]`` for batched envs) and writes every finished
        episode. Returns the storage indices written (possibly empty)."""
        if data.ndim == 0:
            raise ValueError("RFAABWriter.extend expects a batch of transitions with a time dimension")
        if self._end_pending_before_writing:
            self.end_pending_episodes()
        rows = data.reshape(-1, data.shape[-1]) if data.ndim > 1 else data.unsqueeze(0)
        if self.num_envs is not None and rows.shape[0] != self.num_envs:
            raise ValueError(
                f"RFAABWriter(num_envs={self.num_envs}) got a batch of shape {tuple(data.shape)}: extend "
                "with the collector's [envs, time] batch (not batch.reshape(-1))"
            )
        require_entries("RFAABWriter", rows, {"done_key": self.done_key})
        restarted = self._restarted(rows)
        if not self._pending:
            self._pending = [[] for _ in range(rows.shape[0])]
            self._held = [[] for _ in range(rows.shape[0])]
        elif len(self._pending) != rows.shape[0]:
            raise ValueError(
                f"RFAABWriter got batches from {rows.shape[0]} envs after {len(self._pending)}: "
                "use one writer per set of parallel envs"
            )
        if restarted is not None:
            self._end_pending(restarted.nonzero().squeeze(-1).tolist())
        self._remember_last(rows)
        # "index" is what the buffer writes back into incoming batches; it is not part of a transition.
        if self.store_keys is None:
            rows = rows.exclude("index")
        else:
            rows = rows.select(*self.store_keys, strict=False)
        done = rows.get(self.done_key).reshape(rows.shape[0], rows.shape[1])
        ends = done.nonzero().tolist()  # one sync: [(env, t), ...] in env-major order
        finished: list[TensorDictBase] = []
        from_this_batch: list[tuple[int, int, int]] = []  # (env, first t, last t + 1) of each episode's tail
        start = [0] * rows.shape[0]
        for env, t in ends:
            for episode in self._held[env]:  # (no rows of this batch)
                finished.append(episode)
                from_this_batch.append((env, start[env], start[env]))
            self._held[env] = []
            chunks = self._pending[env]
            chunks.append(rows[env, start[env] : t + 1])
            finished.append(torch.cat(chunks) if len(chunks) > 1 else chunks[0])
            from_this_batch.append((env, start[env], t + 1))
            self._pending[env] = []
            start[env] = t + 1
        for env, s in enumerate(start):
            if s < rows.shape[1]:
                # A copy: collectors may reuse the memory of the batch they hand out.
                self._pending[env].append(rows[env, s:].clone())
        # The buffer records the returned index in the incoming batch: give each incoming transition its
        # slot, or -1 while its episode is unfinished.
        out = torch.full(rows.shape[:2], -1, dtype=torch.long, device=rows.device)
        if finished:
            index = self._write_episodes(finished)
            end = 0
            for episode, (env, s, e) in zip(finished, from_this_batch, strict=True):
                end += episode.shape[0]
                out[env, s:e] = index[end - (e - s) : end]
        return out.reshape(data.shape)

    def _restarted(self, rows: TensorDictBase) -> torch.Tensor | None:
        """Which envs were reset before this batch without their episode ending (``[E]``, or ``None`` if it
        cannot be told); raises if an episode starts inside the batch where none ended (interleaved envs)."""
        present = set(rows.keys(True, True))
        shape = rows.shape[:2]
        done = rows.get(self.done_key).reshape(shape).bool()
        starts: list[torch.Tensor] = []  # [E, T]: an episode starts at t (whether or not t - 1 was done)
        if self.init_key in present:
            starts.append(rows.get(self.init_key).reshape(shape).bool())
        if self.traj_key in present:
            ids = rows.get(self.traj_key).reshape(shape)
            changed = torch.zeros(shape, dtype=torch.bool, device=ids.device)
            changed[:, 1:] = ids[:, 1:] != ids[:, :-1]
            if self._last_traj is not None and self._last_traj.shape[0] == shape[0]:
                changed[:, 0] = ids[:, 0] != self._last_traj.to(ids.device)
            starts.append(changed)
        for key in self.continuity_keys:
            next_key = unravel_key(("next", key))
            if key not in present or next_key not in present:
                continue
            now, after = rows.get(key), rows.get(next_key)
            jumped = torch.zeros(shape, dtype=torch.bool, device=now.device)
            jumped[:, 1:] = _differ(now[:, 1:], after[:, :-1], 2)
            last = self._last_next.get(key)
            if last is not None and last.shape == now[:, 0].shape:
                jumped[:, 0] = _differ(now[:, 0], last.to(now.device), 1)
            starts.append(jumped)
        if not starts:
            self._refuse_unchecked(rows, done)
            return None
        start = starts[0]
        for more in starts[1:]:
            start = start | more.to(start.device)
        if bool((start[:, 1:] & ~done[:, :-1].to(start.device)).any()):
            raise ValueError(
                "RFAABWriter: an episode starts inside the batch where none ended (a reset marker, a new "
                "trajectory id or an observation that is not the previous step's next one), so the batch "
                "interleaves the episodes of different envs (e.g. batch.reshape(-1) or a [time, envs] "
                "batch): extend with the [envs, time] batch that env.rollout or the collector gives"
            )
        if not self._pending or len(self._pending) != shape[0]:
            return None
        return start[:, 0].cpu()

    def _refuse_unchecked(self, rows: TensorDictBase, done: torch.Tensor) -> None:
        """Raises where a batch that carries none of the entries that tell an env's restart would continue an
        episode across batches (one unfinished before it, or one it leaves unfinished): the writer could not
        tell a restarted env (``env.rollout``) or a flattened batch from one env's continuing steps."""
        if not (any(self._pending) or not bool(done[:, -1].all())):
            return  # only whole episodes: nothing to stitch
        looked_for = [f"{self.init_key!r} (init_key)", f"{self.traj_key!r} (traj_key)"]
        looked_for += [
            f"{key!r} with {unravel_key(('next', key))!r} (continuity_keys)" for key in self.continuity_keys
        ]
        raise ValueError(
            f"RFAABWriter cannot tell whether an env was reset between batches: the batch has none of "
            f"{', '.join(looked_for)}, and an episode continues across batches (a restarted env or a "
            "flattened batch would be stitched into it): name an entry your batches have, "
            "keys=GoalKeys(observation=...) as for the other components, continuity_keys=[...], init_key= "
            "or traj_key="
        )

    def _remember_last(self, rows: TensorDictBase) -> None:
        present = set(rows.keys(True, True))
        if self.traj_key in present:
            self._last_traj = rows.get(self.traj_key).reshape(rows.shape[:2])[:, -1].clone()
        self._last_done = rows.get(self.done_key).reshape(rows.shape[:2])[:, -1].bool().clone()
        self._last_next = {
            key: rows.get(("next", key))[:, -1].clone()
            for key in self.continuity_keys
            if key in present and unravel_key(("next", key)) in present
        }

    def _end_pending(self, envs: list[int], *, hold: bool = False, flush: bool = False) -> torch.Tensor:
        """Ends the unfinished episodes of ``envs`` as they stand (truncated) and writes them after the env's
        held episodes; ``hold``: holds them too; ``flush``: writes the held episodes of every env."""
        finished = []
        for env in envs:
            chunks = self._pending[env]
            if chunks:
                episode = torch.cat(chunks) if len(chunks) > 1 else chunks[0].clone()
                _mark_truncated(episode, self.done_key, self.truncated_key)
                self._held[env].append(episode)
                self._pending[env] = []
            if not hold and (chunks or flush):
                finished += self._held[env]
                self._held[env] = []
        if not finished:
            return torch.zeros(0, dtype=torch.long)
        return self._write_episodes(finished)

    def _write_episodes(self, episodes: list[TensorDictBase]) -> torch.Tensor:
        flat = torch.cat(episodes)
        device = flat.device
        lengths = torch.tensor([ep.shape[0] for ep in episodes], device=device)
        capacity = self._storage._max_size_along_dim0(batched_data=flat)
        if int(lengths.max()) > capacity:
            raise ValueError(f"an episode of {int(lengths.max())} steps does not fit a storage of {capacity}")
        starts = []
        cursor = self._cursor
        for length in lengths.tolist():
            if cursor + length > capacity:
                cursor = 0
            starts.append(cursor)
            cursor += length
        self._cursor = cursor
        starts_t = torch.tensor(starts, device=device)
        first = torch.cumsum(lengths, 0) - lengths  # offset of each episode's first step in `flat`
        episode_of_row = torch.repeat_interleave(torch.arange(len(episodes), device=device), lengths)
        step = torch.arange(flat.shape[0], device=device) - first[episode_of_row]
        index = starts_t[episode_of_row] + step
        flat.set(EPISODE_KEY, (self._episodes + episode_of_row).unsqueeze(-1))
        flat.set(STEP_KEY, step.unsqueeze(-1))
        flat.set(STEPS_LEFT_KEY, (lengths[episode_of_row] - 1 - step).unsqueeze(-1))
        self._episodes += len(episodes)
        # The storage would count written items as its length; with slots skipped at the end of a pass the
        # length is the highest slot ever written instead (as TorchRL's own ``write_at`` does).
        self._storage.set(index, flat, set_cursor=False)
        self._storage._len = min(max(len(self._storage), int(index.max()) + 1), capacity)
        self._write_count += flat.shape[0]
        for entity in self._storage._attached_entities_iter():  # e.g. a PrioritizedSampler: default priority
            entity.mark_update(index)
        return index

    def end_pending_episodes(self, *, hold: bool = False) -> torch.Tensor:
        """Ends every unfinished episode now, as truncated (e.g. when resuming, since the envs restart), and
        writes it, with any held before; returns the slots written.

        Future relabeling of these episodes only uses the steps that were actually collected.

        Keyword Args:
            hold: write each one only just before its env's next episode (which the envs then end where
                the interrupted one would have: e.g. :class:`~torchrl_mega.envs.TruncateFirstEpisodes`), so
                that the buffer holds what it would have held without the interruption. Defaults to
                ``False``: written now.

        Example:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
            >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10), writer=RFAABWriter())
            >>> done = torch.zeros(1, 2, 1, dtype=torch.bool)
            >>> starts = torch.tensor([[[True], [False]]])  # is_init, as InitTracker marks episode starts
            >>> x = torch.zeros(1, 2, 1)
            >>> batch = TensorDict({"x": x, "is_init": starts, ("next", "done"): done}, [1, 2])
            >>> _ = rb.extend(batch)
            >>> _ = rb.writer.end_pending_episodes(hold=True)
            >>> len(rb), rb.writer.pending_transitions  # 2 steps held back
            (0, 2)
            >>> done[0, 0] = True  # the restarted env's next episode: 1 step, then another starts
            >>> starts[0, 1] = True
            >>> batch = TensorDict({"x": x + 1, "is_init": starts, ("next", "done"): done}, [1, 2])
            >>> _ = rb.extend(batch)
            >>> len(rb), rb[:]["episode_steps_left"].flatten().tolist()  # written with it, as its own
            (3, [1, 0, 0])
        """
        self._end_pending_before_writing = False
        written = self._end_pending(list(range(len(self._pending))), hold=hold, flush=True)
        self._last_traj = self._last_done = None
        self._last_next = {}
        return written

    @property
    def episodes_written(self) -> int:
        return self._episodes

    @property
    def pending_transitions(self) -> int:
        """Transitions not in the storage yet: of unfinished episodes (and of held ones)."""
        return sum(self.pending_lengths)

    @property
    def pending_lengths(self) -> list[int]:
        """Per env, its transitions not in the storage yet: of its unfinished episode and of the held ones
        before it (:meth:`end_pending_episodes`), i.e. how far it is since its last written episode ended."""
        return [
            sum(chunk.shape[0] for chunk in chunks) + sum(episode.shape[0] for episode in episodes)
            for chunks, episodes in zip(self._pending, self._held, strict=True)
        ]

    # -- state ---------------------------------------------------------------------------------------------
    def _empty(self, empty_write_count: bool = True) -> None:
        self._cursor = 0
        self._episodes = 0
        self._pending = []
        self._held = []
        self._end_pending_before_writing = False
        self._last_traj = self._last_done = None
        self._last_next = {}
        if empty_write_count:
            self._write_count = 0

    def state_dict(self) -> dict[str, Any]:
        pending = [torch.cat(chunks) if chunks else None for chunks in self._pending]
        return {
            "cursor": self._cursor,
            "episodes": self._episodes,
            "write_count": self._write_count,
            "pending": pending,
            "held": [list(held) for held in self._held],
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._cursor = int(state_dict["cursor"])
        self._episodes = int(state_dict["episodes"])
        self._write_count = int(state_dict.get("write_count", 0))
        self._pending = [[] if td is None else [td] for td in state_dict["pending"]]
        held = state_dict.get("held") or []  # (none before hold= existed)
        self._held = (
            [list(h) for h in held] if len(held) == len(self._pending) else [[] for _ in self._pending]
        )
        # the envs that produced these episodes restart: end them before anything new is written
        self._end_pending_before_writing = not self.continue_pending and any(self._pending + self._held)
        self._last_traj = self._last_done = None
        self._last_next = {}

    def dumps(self, path: str | Path) -> None:
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        state = self.state_dict()
        with open(path / "writer_metadata.json", "w") as f:
            json.dump(
                {
                    "cursor": state["cursor"],
                    "episodes": state["episodes"],
                    "write_count": state["write_count"],
                },
                f,
            )
        pending = {str(i): td for i, td in enumerate(state["pending"]) if td is not None}
        held = {str(i): h for i, h in enumerate(state["held"]) if h}
        torch.save(
            {"n_envs": len(state["pending"]), "pending": pending, "held": held}, path / "writer_pending.pt"
        )

    def loads(self, path: str | Path) -> None:
        path = Path(path)
        with open(path / "writer_metadata.json") as f:
            meta = json.load(f)
        saved = torch.load(path / "writer_pending.pt", weights_only=False)
        pending = [saved["pending"].get(str(i)) for i in range(saved["n_envs"])]
        held = [saved.get("held", {}).get(str(i), []) for i in range(saved["n_envs"])]
        self.load_state_dict({**meta, "pending": pending, "held": held})

    def __getstate__(self) -> dict[str, Any]:
        # Pickled to start another process (a multiprocess collector's workers): a copy there would write
        # its own episodes with its own cursor over the same storage.
        if get_spawning_popen() is not None:
            raise RuntimeError(
                "RFAABWriter cannot be sent to another process: it holds every env's unfinished episode and "
                "the storage cursor; keep the replay buffer in the training process and rb.extend(batch) "
                "there, from a single-process Collector"
            )
        return super().__getstate__()

    def __repr__(self) -> str:
        keys = "" if self.store_keys is None else f", store_keys={self.store_keys}"
        return f"{type(self).__name__}(cursor={self._cursor}, episodes={self._episodes}{keys})"
