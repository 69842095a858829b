"""The goal-selection env Transform: behavioural goals at reset, intrinsic success at every step."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from multiprocessing.context import get_spawning_popen
from typing import Any

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.utils import _unravel_key_to_tuple
from torchrl.data import Bounded, Composite, TensorSpec, Unbounded
from torchrl.envs.transforms import Transform
from torchrl.envs.transforms.utils import _get_reset

from torchrl_mega.envs.goal_env import check_reward_fn, check_sparse_reward, require_entries
from torchrl_mega.keys import GoalKeys, resolve
from torchrl_mega.selection.base import GoalSelector
from torchrl_mega.selection.candidates import flat_recent

RewardFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]

# Why the transform lives in the training process: what a copy in a worker would silently get wrong.
_WHY_ONE_PROCESS = (
    "its selector reads the replay buffer that the training loop fills and learns from all envs' episodes "
    "(cutoff, density, GoalDisc), in the training process: a worker's copy would see neither"
)
_WHERE_IT_GOES = "TransformedEnv(ParallelEnv(n, make_env), GoalSelectionTransform(selector, reward_fn))"


def _accepts(method: Callable, name: str) -> bool:
    parameters = inspect.signature(method).parameters
    return name in parameters or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values())


class GoalSelectionTransform(Transform):
    """Replaces the goal the policy reads by a behavioural goal chosen by a :class:`GoalSelector`.

    At each reset, for every sub-env being reset (independently inside a batched env), the selector picks a
    behavioural goal from the new first observation; it is written to ``goal_key`` (where the policy reads its
    goal) for the whole episode, while the environment's own desired goal is kept under ``env_goal_key``
    (relabeling's "actual" group and evaluation need it). At each step the transform checks, with
    ``reward_fn``, whether the behavioural goal was achieved and keeps per env

    - ``reached_key``: whether it was achieved on this step,
    - ``count_key``: how many steps of the episode achieved it (what go-explore reads),
    - ``success_key``: whether it was achieved at any step so far (intrinsic success, first-visit basis).

    The transform's output is consistent by itself: ``("next", reward_key)`` is replaced by ``reward_fn``'s
    reward for the behavioural goal it wrote into ``goal_key`` (-1 / 0 with
    :class:`~torchrl_mega.envs.GoalEnvReward`, also for a maze whose own reward is 0 / 1), so a plain TorchRL
    buffer and loss learn the goal the policy pursued. The env's reward for its own goal is
    ``reward_fn(("next", achieved_goal), ("next", env_goal))``. ``done`` and ``terminated`` stay the env's:
    they say where the env's episode ended (the collector resets there,
    :class:`~torchrl_mega.replay.RFAABWriter` splits there), and training episodes go on after a success. A
    first-visit-success terminal (mazes) belongs to the learning target, not to the episode: read it as
    ``("next", reached_key)``, or let ``RFAABSampler(..., terminate_on_success=True)`` recompute it. Train
    on envs that do not terminate on reaching their own goal (``terminate_on_success=False``, the default):
    such a ``terminated`` would be about the env's goal, not the policy's.
    ``reward_fn`` must give 0 (``success_reward``) for an achieved goal and -1 for a missed one; the first
    step checks it.

    As in the reference implementation, an achievement on the step that ends the episode (``done``) counts
    neither for the intrinsic success nor for the count (go-explore): only steps after which the episode goes
    on do.

    These five entries (the behavioural goal, the env's goal and the three trackers) are per-env state,
    declared in the env's state spec as well as its observation spec (as :class:`~torchrl.envs.RewardSum` and
    :class:`~torchrl.envs.StepCounter` do): at a partial reset, ``TransformedEnv`` hands their values to the
    transform, which keeps the rows that are not being reset (the parent env's reset entry, e.g. ``"_reset"``,
    says which are) and starts the others.

    The transform also keeps the achieved goals of every env's running episode. When envs reset, the goals
    of every episode that has just ended, in any env, go to the selector with the new episodes' starts as
    one pool shared by all resetting envs (``recent`` ``[1, L, G]`` / ``recent_lengths`` of
    :meth:`~GoalSelector.select`), so that these episodes, MEGA's newest frontier, are goal candidates of
    every env: a TorchRL collector resets an env before the training loop can store the episode in the
    replay buffer, while the reference stores every ended episode before it selects any env's next goal.
    If your loop stores episodes before the env resets, pass ``ended_episode_candidates=False`` (the
    episodes would otherwise count twice).

    When an episode ends, the selector's :meth:`~GoalSelector.episode_end` receives its intrinsic success
    (the cutoff mechanism learns from it), its first observation and its behavioural goal, and, if it takes
    an ``achieved`` argument, whether the goal was reached at any step including the last (GoalDisc learns
    from those).

    Where it goes: on the training env, in the training process, appended to the batched env
    (``TransformedEnv(SerialEnv(n, make_env), transform)``, the same over a ``ParallelEnv`` or the native
    :class:`~torchrl_mega.envs.BatchedPointMazeEnv`; a single env without a batch dimension works as a
    batch of one), collected by a single-process collector. Built inside
    each sub-env of a ``SerialEnv`` / ``ParallelEnv`` it raises when the batched env is made, and it refuses
    to be sent to another process (a multiprocess collector): its selector reads the replay buffer that the
    training loop fills and learns from every env's episodes, and a copy in a worker would see neither.
    Evaluation envs simply do without it.

    Upkeep: call ``selector.optimization_step(step)`` after every optimisation step (it refits the density
    models, the discriminator, ...); a density-based selector warns once when its model has fallen far behind
    the buffer (:class:`~torchrl_mega.selection.ReplayDensity`). To time selection apart from the env
    (``train.timing``), :meth:`~torchrl_mega.training.PhaseTimer.time_calls` wraps ``selector.select``.

    Args:
        selector: the SELECT function.
        reward_fn: ``(achieved_goal [n, G], goal [n, G]) -> reward [n, 1]`` (a torch tensor) with 0 meaning
            achieved.

    Keyword Args:
        keys: the :class:`~torchrl_mega.keys.GoalKeys` layout the five keys below default from (the default
            layout if None); an explicit ``*_key`` wins over it.
        goal_key: the goal the policy reads. Defaults to ``keys.desired_goal``.
        env_goal_key: where the env's desired goal is kept. Defaults to ``keys.env_goal``.
        achieved_goal_key: Defaults to ``keys.achieved_goal``.
        observation_key: Defaults to ``keys.observation``.
        reached_key, count_key, success_key: names of the tracking entries.
        done_key: the done entry that ends episodes; its level's reset entry of the parent env marks partial
            resets. Defaults to ``keys.done``.
        reward_key: the reward rewritten for the behavioural goal (under ``"next"``). Defaults to
            ``keys.reward``.
        rewrite_reward: write the behavioural goal's reward there; ``False`` leaves the env's. Defaults to
            ``True``.
        success_reward: reward of an achieved goal. Defaults to 0.
        ended_episode_candidates: hand the just-ended episode's achieved goals to the selector at a reset.
            Defaults to ``True``.

    Example:
        >>> import torch
        >>> from torchrl.envs import SerialEnv
        >>> from torchrl_mega.envs import make_torchrl_goal_env, GoalEnvReward
        >>> from torchrl_mega.selection import EnvGoalSelector
        >>> env = SerialEnv(2, lambda: make_torchrl_goal_env("FetchReach-v4"))
        >>> select = GoalSelectionTransform(EnvGoalSelector(), GoalEnvReward("FetchReach-v4"))
        >>> env = env.append_transform(select)
        >>> td = env.rollout(3)
        >>> bool((td["desired_goal"] == td["env_goal"]).all()), td["next", "goal_reached_count"].shape
        (True, torch.Size([2, 3, 1]))
        >>> "goal_reached_count" in env.full_state_spec.keys()  # per-env state: partial resets see it
        True

    Another layout is named once, in a :class:`~torchrl_mega.keys.GoalKeys` (here the batched PointMaze's
    entries renamed by :func:`~torchrl_mega.envs.goal_env.rename_goal_keys`):

        >>> from torchrl_mega.envs import BatchedPointMazeEnv
        >>> from torchrl_mega.envs.goal_env import rename_goal_keys
        >>> from torchrl_mega.keys import GoalKeys
        >>> keys = GoalKeys(
        ...     observation="obs", achieved_goal=("goals", "achieved"), desired_goal=("goals", "goal")
        ... )
        >>> env = BatchedPointMazeEnv(2, seed=0).append_transform(rename_goal_keys(keys))
        >>> reward = GoalEnvReward("torchrl_mega/PointMaze-v0")
        >>> env = env.append_transform(GoalSelectionTransform(EnvGoalSelector(), reward, keys=keys))
        >>> td = env.rollout(3)
        >>> bool((td["goals", "goal"] == td["env_goal"]).all()), td["next", "goal_reached"].shape
        (True, torch.Size([2, 3, 1]))
    """

    def __init__(
        self,
        selector: GoalSelector,
        reward_fn: RewardFn,
        *,
        keys: GoalKeys | None = None,
        goal_key: NestedKey | None = None,
        env_goal_key: NestedKey | None = None,
        achieved_goal_key: NestedKey | None = None,
        observation_key: NestedKey | None = None,
        reached_key: NestedKey = "goal_reached",
        count_key: NestedKey = "goal_reached_count",
        success_key: NestedKey = "intrinsic_success",
        done_key: NestedKey | None = None,
        reward_key: NestedKey | None = None,
        rewrite_reward: bool = True,
        success_reward: float = 0.0,
        ended_episode_candidates: bool = True,
    ) -> None:
        if not callable(getattr(selector, "select", None)):
            swapped = "the arguments are swapped: " if callable(getattr(reward_fn, "select", None)) else ""
            raise TypeError(
                f"GoalSelectionTransform(selector, reward_fn): the selector is a {type(selector).__name__}, "
                f"which has no select(); {swapped}pass the GoalSelector first, then the reward function, "
                "e.g. GoalSelectionTransform(MEGASelector(rb, ...), GoalEnvReward(env_id))"
            )
        check_reward_fn("GoalSelectionTransform", reward_fn)
        goal_key = resolve(keys, "desired_goal", goal_key)
        env_goal_key = resolve(keys, "env_goal", env_goal_key)
        achieved_goal_key = resolve(keys, "achieved_goal", achieved_goal_key)
        observation_key = resolve(keys, "observation", observation_key)
        done_key = resolve(keys, "done", done_key)
        reward_key = resolve(keys, "reward", reward_key)
        super().__init__(
            in_keys=[goal_key, achieved_goal_key, observation_key],
            out_keys=[goal_key, env_goal_key, reached_key, count_key, success_key],
        )
        self.selector = selector
        self.reward_fn = reward_fn
        self.goal_key = goal_key
        self.env_goal_key = env_goal_key
        self.achieved_goal_key = achieved_goal_key
        self.observation_key = observation_key
        self.reached_key = reached_key
        self.count_key = count_key
        self.success_key = success_key
        self.done_key = done_key
        self.reward_key = reward_key
        self.rewrite_reward = bool(rewrite_reward)
        self._reward_checked = False
        self.success_reward = success_reward
        self.ended_episode_candidates = bool(ended_episode_candidates)
        # a selector written against the three-argument select() still works: it just gets no recent goals
        self._selector_takes_recent = _accepts(selector.select, "recent")
        # the behavioural goal of each recent achieved goal (the entropy-gain selector's pairs)
        self._selector_takes_pairs = _accepts(selector.select, "recent_behavioural")
        self._episode_end_takes_achieved = _accepts(selector.episode_end, "achieved")
        self._start_observation: torch.Tensor | None = None
        # achieved goals of each env's running episode: [envs, capacity, G], lengths [envs], and an upper
        # bound on the longest (a Python int, so that appending needs no host synchronisation)
        self._episode_goals: torch.Tensor | None = None
        self._episode_lengths: torch.Tensor | None = None
        self._longest_bound = 0

    # -- placement -----------------------------------------------------------------------------------------
    def _check_batched_worker_compat(self) -> None:
        # TorchRL's SerialEnv / ParallelEnv call this on each sub-env's transforms when they are made
        raise RuntimeError(
            "GoalSelectionTransform cannot live inside a SerialEnv/ParallelEnv sub-env: append it to the "
            f"batched env instead, {_WHERE_IT_GOES}; {_WHY_ONE_PROCESS}"
        )

    def __getstate__(self) -> dict[str, Any]:
        # Pickled to start another process (a ParallelEnv worker, a multiprocess collector): refuse here,
        # before the replay buffer's storage gives its own message about sharing storages.
        if get_spawning_popen() is not None:
            raise RuntimeError(
                "GoalSelectionTransform cannot be sent to another process: keep it in the training process, "
                f"appended to the batched env ({_WHERE_IT_GOES}), collected by a single-process Collector; "
                f"{_WHY_ONE_PROCESS}"
            )
        return super().__getstate__()

    @property
    def reset_key(self) -> NestedKey:
        """The parent env's reset entry at ``done_key``'s level (``"_reset"`` for a flat env)."""
        parent = self.parent
        keys = ["_reset"] if parent is None else parent.reset_keys
        level = _unravel_key_to_tuple(self.done_key)[:-1]
        for key in keys:
            if _unravel_key_to_tuple(key)[:-1] == level:
                return key
        raise KeyError(f"the env has no reset entry for done_key {self.done_key!r} (its reset keys: {keys})")

    # -- episode boundaries --------------------------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if not tensordict_reset.batch_dims:  # an unbatched env: handled as a batch of one
            return self._reset(tensordict.unsqueeze(0), tensordict_reset.unsqueeze(0)).squeeze(0)
        batch = tensordict_reset.batch_size
        new_env_goal = tensordict_reset.get(self.goal_key, None)
        if new_env_goal is None or self.observation_key not in tensordict_reset.keys(True, True):
            self._require(tensordict_reset)
        device = new_env_goal.device
        reset = _get_reset(self.reset_key, tensordict).reshape(batch).to(device)
        keep = reset.logical_not().unsqueeze(-1)

        def kept(key: NestedKey, start: torch.Tensor) -> torch.Tensor:
            # the state spec brings the previous value (absent at the first reset, when every env starts)
            old = tensordict.get(key, None)
            return start if old is None else torch.where(keep, old.to(device), start)

        env_goal = kept(self.env_goal_key, new_env_goal)
        goal = kept(self.goal_key, new_env_goal).clone()  # written in place below: not the env's tensor
        rows = reset.nonzero(as_tuple=True)
        if rows[0].numel():
            observation = tensordict_reset.get(self.observation_key)
            recent, recent_lengths, recent_behavioural = self._ended_episodes(
                reset, tensordict.get(self.goal_key, None)
            )
            extra = (
                {"recent": recent, "recent_lengths": recent_lengths} if self._selector_takes_recent else {}
            )
            if self._selector_takes_pairs:
                extra["recent_behavioural"] = recent_behavioural
            chosen = self.selector.select(
                observation[rows],
                new_env_goal[rows],
                tensordict_reset.get(self.achieved_goal_key)[rows],
                **extra,
            )
            goal[rows] = chosen.to(device=goal.device, dtype=goal.dtype)
            self._remember_start(observation, rows)
            if self._episode_lengths is not None and self._episode_lengths.shape == (reset.numel(),):
                self._episode_lengths.masked_fill_(reset.reshape(-1).to(self._episode_lengths.device), 0)
        zero = torch.zeros(*batch, 1, dtype=torch.long, device=device)
        no = torch.zeros(*batch, 1, dtype=torch.bool, device=device)
        tensordict_reset.set(self.env_goal_key, env_goal)
        tensordict_reset.set(self.goal_key, goal)
        tensordict_reset.set(self.count_key, kept(self.count_key, zero))
        tensordict_reset.set(self.success_key, kept(self.success_key, no))
        tensordict_reset.set(self.reached_key, kept(self.reached_key, no))
        return tensordict_reset

    def _remember_start(self, observation: torch.Tensor, rows: tuple[torch.Tensor, ...]) -> None:
        # The first observation of every running episode, handed to the selector when the episode ends
        # (GoalDisc learns D(s0, g)). Kept here rather than in the tensordict so that the replay buffer does
        # not store a second copy of the observation with every transition.
        start = self._start_observation
        if start is None or start.shape != observation.shape or start.device != observation.device:
            start = self._start_observation = observation.detach().clone()  # the first reset starts every env
        start[rows] = observation[rows].detach()

    def _ended_episodes(
        self, reset: torch.Tensor, goal: torch.Tensor | None
    ) -> tuple[torch.Tensor | None, torch.Tensor | None, torch.Tensor | None]:
        """The achieved goals of every episode that just ended, in any env, as one pool shared by all the
        resetting envs: ``[1, L, G]``, its length ``[1]`` and the behavioural goal each was achieved under
        ``[1, L, G]`` (from ``goal``, the goals of the ended episodes; ``None`` when not given). All
        ``None`` before any step, or when ``ended_episode_candidates`` is off.

        The reference stores every ended episode before it selects any env's next goal, so each env's
        candidates include the frontier episodes of the other envs too (with fixed-length episodes all envs
        end together)."""
        goals, lengths = self._episode_goals, self._episode_lengths
        if not self.ended_episode_candidates or goals is None or lengths is None:
            return None, None, None
        flat = reset.reshape(-1).to(goals.device)
        if flat.shape[0] != goals.shape[0]:
            return None, None, None
        ended, ended_lengths = goals[flat, : max(self._longest_bound, 1)], lengths[flat]
        pool = flat_recent(ended, ended_lengths)  # [sum of lengths, G], env by env
        behavioural = None
        if goal is not None:
            pursued = goal.reshape(-1, goal.shape[-1]).to(pool.device)[flat]
            behavioural = pursued.repeat_interleave(ended_lengths, 0).to(pool.dtype).unsqueeze(0)
        return pool.unsqueeze(0), torch.tensor([pool.shape[0]], device=pool.device), behavioural

    def _append_goals(self, achieved: torch.Tensor) -> None:
        """Adds this step's achieved goals ``[*batch, G]`` to every env's running episode."""
        flat = achieved.detach().reshape(-1, achieved.shape[-1])
        goals, lengths = self._episode_goals, self._episode_lengths
        if goals is None or lengths is None or goals.shape[0] != flat.shape[0] or goals.device != flat.device:
            goals = self._episode_goals = flat.new_zeros(flat.shape[0], 64, flat.shape[1])
            lengths = self._episode_lengths = torch.zeros(flat.shape[0], dtype=torch.long, device=flat.device)
            self._longest_bound = 0
        if self._longest_bound >= goals.shape[1]:
            self._longest_bound = int(lengths.max())  # the bound may be loose (partial resets): tighten it
            if self._longest_bound >= goals.shape[1]:
                goals = self._episode_goals = torch.cat([goals, torch.zeros_like(goals)], 1)
        goals[torch.arange(flat.shape[0], device=flat.device), lengths] = flat.to(goals.dtype)
        lengths += 1
        self._longest_bound += 1

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if not next_tensordict.batch_dims:  # an unbatched env: handled as a batch of one
            return self._step(tensordict.unsqueeze(0), next_tensordict.unsqueeze(0)).squeeze(0)
        goal = tensordict.get(self.goal_key)
        next_tensordict.set(self.env_goal_key, next_tensordict.get(self.goal_key))
        next_tensordict.set(self.goal_key, goal)
        achieved = next_tensordict.get(self.achieved_goal_key, None)
        if achieved is None:
            self._require(next_tensordict)
        reward = self.reward_fn(achieved, goal)
        if not self._reward_checked:
            check_sparse_reward(self.reward_fn, achieved, goal, reward, self.success_reward)
            self._reward_checked = True
        reached = (reward.to(goal.device) >= self.success_reward).reshape(*goal.shape[:-1], 1)
        env_reward = next_tensordict.get(self.reward_key, None) if self.rewrite_reward else None
        if env_reward is not None:  # the reward for the goal the policy pursued
            next_tensordict.set(self.reward_key, reward.to(env_reward).reshape(env_reward.shape))
        done = next_tensordict.get(self.done_key, None)
        # the reference counts an achievement (and grows go-explore) only on steps the episode goes on after
        counted = reached if done is None else reached & ~done.reshape(reached.shape).to(reached.device)
        count = tensordict.get(self.count_key) + counted.long()
        success = tensordict.get(self.success_key) | counted
        next_tensordict.set(self.reached_key, reached)
        next_tensordict.set(self.count_key, count)
        next_tensordict.set(self.success_key, success)
        if self.ended_episode_candidates:
            self._append_goals(achieved)
        if done is not None and bool(done.any()):
            ended = done.reshape(success.shape[:-1])
            start = self._start_observation
            # GoalDisc's target counts the last step too (the reference's success predictor does)
            extra = (
                {"achieved": (success | reached)[ended].reshape(-1)}
                if self._episode_end_takes_achieved
                else {}
            )
            self.selector.episode_end(
                success[ended].reshape(-1),
                start_observation=None if start is None or start.shape[:-1] != ended.shape else start[ended],
                behavioural_goal=goal[ended],
                **extra,
            )
        return next_tensordict

    def _require(self, data: Any) -> None:
        """A one-line error naming an entry the env does not have and the argument that names it."""
        require_entries(
            "GoalSelectionTransform",
            data,
            {
                "goal_key": self.goal_key,
                "achieved_goal_key": self.achieved_goal_key,
                "observation_key": self.observation_key,
            },
        )

    # -- specs ---------------------------------------------------------------------------------------------
    def _state_specs(self, goal_spec: TensorSpec) -> dict[NestedKey, TensorSpec]:
        """Specs of the per-env state, shaped as the goal (batch dims and one more)."""
        shape, device = (*goal_spec.shape[:-1], 1), goal_spec.device
        return {
            self.goal_key: goal_spec.clone(),
            self.env_goal_key: goal_spec.clone(),
            self.count_key: Unbounded(shape, dtype=torch.long, device=device),
            self.success_key: Bounded(0, 1, shape, dtype=torch.bool, device=device),
            self.reached_key: Bounded(0, 1, shape, dtype=torch.bool, device=device),
        }

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        self._require(observation_spec)
        for key, spec in self._state_specs(observation_spec[self.goal_key]).items():
            observation_spec[key] = spec
        return observation_spec

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        # as RewardSum and StepCounter: the state spec makes TransformedEnv._reset pass these entries on
        state_spec = input_spec["full_state_spec"]
        if state_spec is None:
            state_spec = Composite(shape=input_spec.shape, device=input_spec.device)
        for key, spec in self._state_specs(self.parent.full_observation_spec[self.goal_key]).items():
            state_spec[key] = spec
        input_spec["full_state_spec"] = state_spec
        return input_spec
