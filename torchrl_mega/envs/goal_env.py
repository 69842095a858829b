"""Turning any gymnasium goal env into a TorchRL env, and its reward function into a torch one."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torchrl.envs import DoubleToFloat, EnvBase, GymWrapper, TransformedEnv

SUCCESS_KEY = "is_success"


class UnknownEnvError(ValueError):
    """Raised with a one-line message when an env id cannot be made."""


class SuccessInObservation(gym.ObservationWrapper):
    """Copies ``info["is_success"]`` into the Dict observation as ``"is_success"`` (shape ``(1,)``).

    TorchRL's info readers are fragile with goal envs (no ``is_success`` at reset); an observation entry has a
    proper spec, is carried through batched envs and collectors, and is read by evaluation.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        spaces = dict(env.observation_space.spaces)
        spaces[SUCCESS_KEY] = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        self._success = 0.0

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._success = float(info.get(SUCCESS_KEY, 0.0))
        return self.observation(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._success = float(info.get(SUCCESS_KEY, 0.0))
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
    space = env.observation_space
    if not isinstance(space, gym.spaces.Dict) or not {"observation", "achieved_goal", "desired_goal"} <= set(
        space.spaces
    ):
        raise UnknownEnvError(
            f"env {env_id!r} is not a goal env: its observation must be a Dict with observation, "
            "achieved_goal and desired_goal"
        )
    return env


def make_torchrl_goal_env(env_id: str, *, device: str | torch.device = "cpu", **gym_kwargs: Any) -> EnvBase:
    """A TorchRL env for a gymnasium goal env: float32 entries plus an ``"is_success"`` observation.

    Example:
        >>> env = make_torchrl_goal_env("FetchReach-v4")
        >>> sorted(k for k in env.observation_spec.keys())
        ['achieved_goal', 'desired_goal', 'is_success', 'observation']
    """
    env = SuccessInObservation(make_gym_goal_env(env_id, **gym_kwargs))
    return TransformedEnv(GymWrapper(env, device=device), DoubleToFloat())


class GoalEnvReward:
    """A torch reward function ``(achieved_goal, goal) -> reward [..., 1]`` from the env's ``compute_reward``.

    The env's vectorised ``compute_reward(achieved, desired, info)`` (NumPy) is the ground truth; a GPU run
    pays one host round trip per call. Pass ``torch_fn`` to use a pure torch reward instead.

    Args:
        env_id: the gymnasium id (the env is made once, unwrapped, and kept for its reward).
        offset: added to the env's reward, e.g. -1 for envs whose sparse reward is 0 / 1 (gymnasium-robotics'
            mazes), so that every reward is -1 / 0 as the Bellman clipping and relabeling expect.
        gym_kwargs: passed to ``gymnasium.make``.

    Example:
        >>> import torch
        >>> reward = GoalEnvReward("FetchReach-v4")
        >>> reward(torch.zeros(2, 3), torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])).flatten().tolist()
        [-0.0, -1.0]
    """

    def __init__(self, env_id: str, *, offset: float = 0.0, **gym_kwargs: Any) -> None:
        self.env_id = env_id
        self.offset = float(offset)
        self.gym_kwargs = gym_kwargs
        self._env = make_gym_goal_env(env_id, **gym_kwargs).unwrapped

    def __call__(self, achieved_goal: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        ag = achieved_goal.detach().cpu().double().numpy()
        g = goal.detach().cpu().double().numpy()
        shape = ag.shape[:-1]
        reward = self._env.compute_reward(ag.reshape(-1, ag.shape[-1]), g.reshape(-1, g.shape[-1]), None)
        out = torch.as_tensor(np.asarray(reward, dtype=np.float32) + self.offset).reshape(*shape, 1)
        return out.to(goal.device)

    def __getstate__(self):
        return {"env_id": self.env_id, "offset": self.offset, "gym_kwargs": self.gym_kwargs}

    def __setstate__(self, state):
        self.__init__(state["env_id"], offset=state["offset"], **state["gym_kwargs"])
