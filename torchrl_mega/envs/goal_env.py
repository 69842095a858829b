"""Turning any gymnasium goal env into a TorchRL env, and its reward function into a torch one; reading a
TorchRL env's goal-key layout."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import inspect
import os
import tempfile
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tensordict import NestedKey
from tensordict.utils import unravel_key
from torchrl.envs import DoubleToFloat, EnvBase, GymWrapper, RenameTransform, SerialEnv, TransformedEnv

from torchrl_mega.keys import DEFAULT_KEYS, GoalKeys

SUCCESS_KEY = "is_success"
# where gymnasium envs report success in ``info``: Fetch and ours say "is_success", gymnasium-robotics' mazes
# "success"
INFO_SUCCESS_KEYS = ("is_success", "success")


class UnknownEnvError(ValueError):
    """Raised with a one-line message when an env id cannot be made."""


class SuccessInObservation(gym.ObservationWrapper):
    """Copies the env's success flag from ``info`` into the Dict observation as ``"is_success"`` (``(1,)``).

    TorchRL's info readers are fragile with goal envs (no ``is_success`` at reset); an observation entry has a
    proper spec, is carried through batched envs and collectors, and is read by evaluation.

    Args:
        env: a gymnasium goal env.
        info_keys: the ``info`` entries that may hold the flag, first found wins. Defaults to
            ``("is_success", "success")`` (Fetch and this package's envs; gymnasium-robotics' mazes).
    """

    def __init__(self, env: gym.Env, info_keys: tuple[str, ...] = INFO_SUCCESS_KEYS):
        super().__init__(env)
        spaces = dict(env.observation_space.spaces)
        spaces[SUCCESS_KEY] = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        self.info_keys = tuple(info_keys)
        self._success = 0.0

    def _read(self, info: dict) -> float:
        for key in self.info_keys:
            if key in info:
                return float(info[key])
        return 0.0

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._success = self._read(info)
        return self.observation(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._success = self._read(info)
        return self.observation(obs), reward, terminated, truncated, info

    def observation(self, observation: dict) -> dict:
        return {**observation, SUCCESS_KEY: np.array([self._success], dtype=np.float32)}


def make_gym_goal_env(env_id: str, **gym_kwargs: Any) -> gym.Env:
    """``gymnasium.make`` with the torchrl_mega and gymnasium_robotics ids registered, and clear errors."""
    import gymnasium_robotics  # noqa: F401  (registers the Fetch / maze ids)

    import torchrl_mega.envs  # noqa: F401

    try:
        env = gym.make(env_id, **gym_kwargs)
    except gym.error.Error as err:
        raise UnknownEnvError(
            f"cannot make env {env_id!r} ({type(err).__name__}: {err}); pick a config in conf/env/ "
            "or a registered gymnasium goal-env id"
        ) from None
    _remove_maze_xml(env)
    space = env.observation_space
    if not isinstance(space, gym.spaces.Dict) or not {"observation", "achieved_goal", "desired_goal"} <= set(
        space.spaces
    ):
        raise UnknownEnvError(
            f"env {env_id!r} is not a goal env: its observation must be a Dict with observation, "
            "achieved_goal and desired_goal"
        )
    return env


def _remove_maze_xml(env: gym.Env) -> None:
    # gymnasium-robotics' mazes write their MJCF to the temp folder and never delete it (one file per env
    # made: thousands over a test suite or a sweep); MuJoCo has read it by now
    path = getattr(env.unwrapped, "tmp_xml_file_path", None)
    if isinstance(path, str) and os.path.dirname(path) == tempfile.gettempdir():
        with contextlib.suppress(FileNotFoundError):
            os.remove(path)


# the layout's entries an env produces (env_goal is GoalSelectionTransform's), renamed on the way out
_RENAMED_OUT = ("observation", "achieved_goal", "desired_goal", "reward", "done", "terminated")


def rename_goal_keys(keys: GoalKeys) -> RenameTransform:
    """A :class:`~torchrl.envs.RenameTransform` from gymnasium's goal-env names (``DEFAULT_KEYS``) to the
    layout ``keys``: every entry ``keys`` renames except ``env_goal`` (no env writes it), the action
    included (renamed back on its way into the env).

    Args:
        keys: the :class:`~torchrl_mega.keys.GoalKeys` layout to produce.

    Example:
        >>> from torchrl_mega.envs import BatchedPointMazeEnv
        >>> keys = GoalKeys(observation="obs", desired_goal=("goals", "desired"))
        >>> env = BatchedPointMazeEnv(2).append_transform(rename_goal_keys(keys))
        >>> sorted(env.observation_spec.keys(True, True), key=str)
        [('goals', 'desired'), 'achieved_goal', 'is_success', 'obs']
    """
    renamed = [name for name in _RENAMED_OUT if getattr(keys, name) != getattr(DEFAULT_KEYS, name)]
    inverse = [] if keys.action == DEFAULT_KEYS.action else [DEFAULT_KEYS.action]
    return RenameTransform(
        in_keys=[getattr(DEFAULT_KEYS, name) for name in renamed],
        out_keys=[getattr(keys, name) for name in renamed],
        in_keys_inv=inverse,
        out_keys_inv=[keys.action] if inverse else [],
    )


def make_torchrl_goal_env(
    env_id: str,
    *,
    num_envs: int | None = None,
    device: str | torch.device = "cpu",
    keys: GoalKeys | None = None,
    **gym_kwargs: Any,
) -> EnvBase:
    """A TorchRL env for a gymnasium goal env: float32 entries plus an ``"is_success"`` observation.

    Args:
        env_id: the gymnasium id.

    Keyword Args:
        num_envs: ``None`` (default): one env. ``n``: a ``SerialEnv`` of ``n`` such envs (batch ``[n]``), on
            which a :class:`~torchrl_mega.selection.GoalSelectionTransform` is appended; for worker processes,
            ``ParallelEnv(n, partial(make_torchrl_goal_env, env_id))``.
        device: the env's device. Defaults to CPU.
        keys: a :class:`~torchrl_mega.keys.GoalKeys` layout the env's entries are renamed to
            (:func:`rename_goal_keys`); gymnasium's names if None.
        gym_kwargs: passed to ``gymnasium.make``.

    Example:
        >>> env = make_torchrl_goal_env("FetchReach-v4")
        >>> sorted(k for k in env.observation_spec.keys())
        ['achieved_goal', 'desired_goal', 'is_success', 'observation']
        >>> env = make_torchrl_goal_env("FetchReach-v4", keys=GoalKeys(achieved_goal="ag"))
        >>> sorted(k for k in env.observation_spec.keys())
        ['ag', 'desired_goal', 'is_success', 'observation']
        >>> make_torchrl_goal_env("FetchReach-v4", num_envs=3).rollout(2)["desired_goal"].shape
        torch.Size([3, 2, 3])
    """
    if num_envs is not None:
        if int(num_envs) < 1:
            raise ValueError(
                f"make_torchrl_goal_env: num_envs must be a positive number of envs, got {num_envs}"
            )
        make = functools.partial(make_torchrl_goal_env, env_id, device=device, keys=keys, **gym_kwargs)
        return SerialEnv(int(num_envs), make, device=device)
    env = SuccessInObservation(make_gym_goal_env(env_id, **gym_kwargs))
    env = TransformedEnv(GymWrapper(env, device=device), DoubleToFloat())
    if keys is not None and keys != DEFAULT_KEYS:
        env.append_transform(rename_goal_keys(keys))
    return env


def _leaf(key: NestedKey) -> str:
    key = unravel_key(key)
    return key if isinstance(key, str) else key[-1]


def goal_keys_from_env(env: EnvBase, **overrides: NestedKey) -> GoalKeys:
    """The :class:`~torchrl_mega.keys.GoalKeys` layout of a TorchRL env, read off its specs.

    Each entry is the env's only one named as the field (``"observation"``, ``"achieved_goal"``,
    ``"desired_goal"``, ``"env_goal"`` in the observation spec, nested ones such as
    ``("agent", "achieved_goal")`` included; ``"done"`` and ``"terminated"`` among its done keys), the
    env's only action / reward key whatever its name, and ``"env_goal"`` where the env has none yet (the
    :class:`~torchrl_mega.selection.GoalSelectionTransform` writes it). ``overrides`` name entries directly
    and are not searched for.

    Args:
        env: a TorchRL env (batched or transformed ones included).
        overrides: :class:`~torchrl_mega.keys.GoalKeys` fields taken as given, e.g. ``achieved_goal=("goals",
            "achieved")`` for an entry not named as the field.

    Raises:
        ValueError: (one line) an entry is missing or ambiguous: name it in ``overrides`` or pass the
            components ``keys=GoalKeys(...)``.
        TypeError: an override is not a ``GoalKeys`` field.

    Example:
        >>> from torchrl_mega.envs import BatchedPointMazeEnv
        >>> keys = GoalKeys(achieved_goal=("goals", "achieved_goal"))
        >>> env = BatchedPointMazeEnv(2).append_transform(rename_goal_keys(keys))
        >>> goal_keys_from_env(env).next("achieved_goal")
        ('next', 'goals', 'achieved_goal')
        >>> goal_keys_from_env(env, env_goal="kept_goal").env_goal  # an override is taken as is
        'kept_goal'
    """
    fields = [field.name for field in dataclasses.fields(GoalKeys)]
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise TypeError(f"goal_keys_from_env got unknown entries {unknown}; the GoalKeys fields are {fields}")
    observations = list(env.observation_spec.keys(True, True))
    where: dict[str, Sequence[NestedKey]] = {
        "action": env.action_keys,
        "reward": env.reward_keys,
        "done": env.done_keys,
        "terminated": env.done_keys,
    }
    found = dict(overrides)
    for name in fields:
        if name in found:
            continue
        candidates = [unravel_key(k) for k in where.get(name, observations)]
        matches = [k for k in candidates if _leaf(k) == name]
        if not matches and name in ("action", "reward") and len(candidates) == 1:
            matches = candidates  # a single action / reward, renamed
        if not matches and name == "env_goal":
            matches = [DEFAULT_KEYS.env_goal]
        if len(matches) != 1:
            problem = f"several entries named {name!r}: {matches}" if matches else f"no entry named {name!r}"
            raise ValueError(
                f"goal_keys_from_env cannot tell the env's {name} entry ({problem}, among {candidates}): "
                f"pass keys=GoalKeys({name}=...) to the components, or goal_keys_from_env(env, {name}=...)"
            )
        found[name] = matches[0]
    return GoalKeys(**found)


class GoalEnvReward:
    """A torch reward function ``(achieved_goal, goal) -> reward [..., 1]`` from the env's ``compute_reward``,
    in the -1 / 0 convention (0: achieved) that Bellman clipping, relabeling and goal selection expect.

    The env's vectorised ``compute_reward(achieved, desired, info)`` is the ground truth. Where it also takes
    torch tensors (this package's mazes) it is called on them directly, on their device; otherwise (NumPy
    envs such as Fetch) each call makes one host round trip.

    The convention is read off the env itself: the reward of a goal against itself (achieved) and against a
    far one (not achieved). -1 / 0 (Fetch, this package's envs) needs no offset; 0 / 1 (gymnasium-robotics'
    mazes) gets ``offset = -1``. Any other pair, or an explicit ``offset`` that does not give -1 / 0, is a
    one-line error naming ``offset`` (a wrong convention would otherwise call every step "reached"). Goals of
    another size than the env's (``goal_dim``) are a one-line error too: a vectorised norm would compare a
    maze's 2-D goals with Fetch's reward as readily as 3-D ones.

    Args:
        env_id: the gymnasium id (the env is made once, unwrapped, and kept for its reward).
        offset: added to the env's reward; ``None`` (default) works it out as above.
        gym_kwargs: passed to ``gymnasium.make``.

    Example:
        >>> import torch
        >>> reward = GoalEnvReward("FetchReach-v4")
        >>> reward(torch.zeros(2, 3), torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])).flatten().tolist()
        [0.0, -1.0]
        >>> GoalEnvReward("PointMaze_UMaze-v3").offset  # gymnasium-robotics' 0 / 1 reward
        -1.0
    """

    def __init__(self, env_id: str, *, offset: float | None = None, **gym_kwargs: Any) -> None:
        self.env_id = env_id
        self.gym_kwargs = gym_kwargs
        self._env = make_gym_goal_env(env_id, **gym_kwargs).unwrapped
        goal = np.asarray(self._env.reset(seed=0)[0]["desired_goal"], dtype=np.float64).reshape(1, -1)
        far = goal + 1e3
        achieved, missed = (
            float(np.asarray(self._env.compute_reward(goal, g, None)).reshape(-1)[0]) for g in (goal, far)
        )
        if offset is None:
            if (achieved, missed) == (0.0, -1.0):
                offset = 0.0
            elif (achieved, missed) == (1.0, 0.0):
                offset = -1.0
            else:
                raise ValueError(
                    f"{env_id}: compute_reward gives {achieved} for an achieved goal and {missed} for a "
                    "missed one; pass offset= so that they become 0 and -1"
                )
        self.offset = float(offset)
        if (achieved + self.offset, missed + self.offset) != (0.0, -1.0):
            raise ValueError(
                f"{env_id}: with offset={self.offset} an achieved goal's reward is {achieved + self.offset} "
                f"and a missed one's {missed + self.offset}, not 0 and -1: pass offset={-achieved} (or leave "
                "it out)"
            )
        self.goal_dim = int(goal.shape[-1])
        self._torch = self._takes_torch(goal)

    def _takes_torch(self, goal: np.ndarray) -> bool:
        """Whether ``compute_reward`` works on torch tensors and returns one (then no host round trip)."""
        t = torch.as_tensor(goal, dtype=torch.float32)
        try:
            out = self._env.compute_reward(t, t + 1e3, None)
        except Exception:  # a NumPy-only reward: any failure just means the NumPy path
            return False
        return isinstance(out, torch.Tensor)

    def __call__(self, achieved_goal: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        if achieved_goal.shape[-1] != self.goal_dim or goal.shape[-1] != self.goal_dim:
            # a vectorised norm would happily compare goals of another env's size
            raise ValueError(
                f"GoalEnvReward({self.env_id!r}) rewards {self.goal_dim}-D goals, got "
                f"{achieved_goal.shape[-1]}-D achieved goals and {goal.shape[-1]}-D goals: build it with the "
                "id of the env the goals come from"
            )
        shape = achieved_goal.shape[:-1]
        if self._torch:
            ag = achieved_goal.detach().reshape(-1, achieved_goal.shape[-1])
            reward = self._env.compute_reward(
                ag, goal.detach().reshape(-1, goal.shape[-1]).to(ag.device), None
            )
            return (reward.to(torch.float32) + self.offset).reshape(*shape, 1).to(goal.device)
        ag = achieved_goal.detach().cpu().double().numpy()
        g = goal.detach().cpu().double().numpy()
        reward = self._env.compute_reward(ag.reshape(-1, ag.shape[-1]), g.reshape(-1, g.shape[-1]), None)
        out = torch.as_tensor(np.asarray(reward, dtype=np.float32) + self.offset).reshape(*shape, 1)
        return out.to(goal.device)

    def __getstate__(self):
        return {"env_id": self.env_id, "offset": self.offset, "gym_kwargs": self.gym_kwargs}

    def __setstate__(self, state):
        self.__init__(state["env_id"], offset=state["offset"], **state["gym_kwargs"])


class MissingEntryError(KeyError):
    """A component's entry is not in the data (a ``KeyError`` whose message reads as one line)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def require_entries(owner: str, present: Any, wanted: dict[str, NestedKey]) -> None:
    """Raises a one-line :class:`MissingEntryError` (a ``KeyError``) naming the first entry of ``wanted``
    (``{argument: key}``) missing from ``present`` (keys, or a spec / tensordict to read them off), the
    entries there are, and the argument that names it.

    Example:
        >>> require_entries("MyModule", ["obs", "goal"], {"goal_key": "goal"})
        >>> require_entries("MyModule", ["obs"], {"goal_key": "goal"})
        Traceback (most recent call last):
        ...
        torchrl_mega.envs.goal_env.MissingEntryError: MyModule: no entry 'goal' among ['obs']: pass ...
    """
    keys = present.keys(True, True) if hasattr(present, "keys") else present
    keys = {unravel_key(k) for k in keys}
    for argument, key in wanted.items():
        if unravel_key(key) not in keys:
            names = sorted(str(k) for k in keys)
            raise MissingEntryError(
                f"{owner}: no entry {key!r} among {names}: pass {argument}=... or keys=GoalKeys(...)"
            )


def check_reward_fn(owner: str, reward_fn: Any) -> None:
    """Raises a one-line ``TypeError`` unless ``reward_fn`` can be called as ``reward_fn(achieved_goal,
    goal)`` (checked on its signature, where it has one: a gymnasium ``compute_reward(achieved, desired,
    info)`` would otherwise fail at its first call with a bare ``TypeError`` about ``info``).

    Example:
        >>> check_reward_fn("MyModule", lambda ag, g: -(ag != g).any(-1).float())
        >>> check_reward_fn("MyModule", lambda ag, g, info: -(ag != g).any(-1).float())
        Traceback (most recent call last):
        ...
        TypeError: MyModule: reward_fn(ag, g, info) cannot be called as reward_fn(achieved_goal, goal): ...
    """
    if not callable(reward_fn):
        raise TypeError(
            f"{owner}: reward_fn must be a function (achieved_goal, goal) -> reward, got a "
            f"{type(reward_fn).__name__}: e.g. GoalEnvReward(env_id)"
        )
    try:
        signature = inspect.signature(reward_fn)
    except (TypeError, ValueError):  # a builtin without a signature: its first call tells
        return
    try:
        signature.bind(None, None)
    except TypeError:
        raise TypeError(
            f"{owner}: reward_fn{signature} cannot be called as reward_fn(achieved_goal, goal): wrap it "
            "(e.g. lambda ag, g: compute_reward(ag, g, None)) or use GoalEnvReward(env_id)"
        ) from None


def check_sparse_reward(
    reward_fn: Any, achieved: torch.Tensor, goal: torch.Tensor, reward: Any, success_reward: float
) -> None:
    """Raises a one-line error unless ``reward_fn`` returns one torch reward per goal in the sparse
    convention the components read: ``success_reward`` for an achieved goal, ``success_reward - 1`` for a
    missed one (0 / -1 by default).

    Checked on the rewards of a first call (``reward``, for ``achieved`` and ``goal``; a ``TypeError`` if it
    is not a tensor, e.g. NumPy's) and on two probes from its achieved goals: each against itself (achieved)
    and against a goal 1e3 away (missed). A 0 / 1 reward would otherwise call every step "reached" (and
    terminal).

    Example:
        >>> ag = torch.zeros(4, 2)
        >>> ok = lambda a, g: -((a - g).norm(dim=-1) > 0.1).float()
        >>> check_sparse_reward(ok, ag, ag + 1, ok(ag, ag + 1), 0.0)
        >>> zero_one = lambda a, g: ((a - g).norm(dim=-1) <= 0.1).float()
        >>> check_sparse_reward(zero_one, ag, ag + 1, zero_one(ag, ag + 1), 0.0)
        Traceback (most recent call last):
        ...
        ValueError: reward_fn gives 1.0 for an achieved goal and 0.0 for a missed one, not 0.0 and -1.0 ...
    """
    if not isinstance(reward, torch.Tensor):
        kind = f"{type(reward).__module__}.{type(reward).__qualname__}".removeprefix("builtins.")
        raise TypeError(
            f"reward_fn returned a {kind}, not a torch.Tensor: return one (torch.as_tensor(...), on the "
            "goals' device), or use GoalEnvReward(env_id), which wraps a NumPy compute_reward"
        )
    goals = achieved.shape[:-1].numel()
    if reward.numel() != goals:
        raise ValueError(
            f"reward_fn returned rewards of shape {tuple(reward.shape)} for {goals} goals of shape "
            f"{tuple(achieved.shape)}: return one reward per goal, [..., 1] or [...]"
        )
    ag = achieved.detach().reshape(-1, achieved.shape[-1])[:8]
    achieved_reward = torch.as_tensor(reward_fn(ag, ag)).detach().float().flatten()
    missed_reward = torch.as_tensor(reward_fn(ag, ag + 1e3)).detach().float().flatten()
    values = torch.as_tensor(reward).detach().float().flatten().unique().tolist()
    success, failure = float(success_reward), float(success_reward) - 1.0
    got = (float(achieved_reward.min()), float(missed_reward.max()))
    if got != (success, failure) or not set(values) <= {success, failure}:
        raise ValueError(
            f"reward_fn gives {got[0]} for an achieved goal and {got[1]} for a missed one, not {success} and "
            f"{failure} (its values: {values[:4]}): use GoalEnvReward(env_id), shift a 0 / 1 reward by -1 "
            "(lambda ag, g: r(ag, g) - 1), or set success_reward"
        )
