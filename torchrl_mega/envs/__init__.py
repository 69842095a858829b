"""The paper's environments as gymnasium goal envs, registered on import.

Entry points are strings so importing the package stays cheap: MuJoCo models are only built when an env
is made.
"""

from gymnasium.envs.registration import register, registry

_ENVS = {
    "torchrl_mega/PointMaze-v0": ("torchrl_mega.envs.pointmaze:PointMazeEnv", 50, {}),
    "torchrl_mega/AntMaze-v0": ("torchrl_mega.envs.antmaze:AntMazeEnv", 500, {"scaling": 8.0}),
    "torchrl_mega/AntMazeSmall-v0": ("torchrl_mega.envs.antmaze:AntMazeEnv", 500, {"scaling": 2.0}),
    "torchrl_mega/FetchPickAndPlaceHard-v0": (
        "torchrl_mega.envs.fetch:FetchPickAndPlaceHeightEnv",
        50,
        {"height_range": (0.2, 0.45)},
    ),
    "torchrl_mega/FetchPickAndPlaceHeight-v0": ("torchrl_mega.envs.fetch:FetchPickAndPlaceHeightEnv", 50, {}),
    "torchrl_mega/FetchStack2-v0": ("torchrl_mega.envs.fetch:FetchStack2Env", 50, {}),
}

for _id, (_entry, _steps, _kwargs) in _ENVS.items():
    if _id not in registry:
        register(id=_id, entry_point=_entry, max_episode_steps=_steps, kwargs=_kwargs)

from torchrl_mega.envs.goal_env import (  # noqa: E402
    SUCCESS_KEY,
    GoalEnvReward,
    SuccessInObservation,
    UnknownEnvError,
    goal_keys_from_env,
    make_gym_goal_env,
    make_torchrl_goal_env,
    rename_goal_keys,
)
from torchrl_mega.envs.pointmaze_torchrl import BatchedPointMazeEnv  # noqa: E402
from torchrl_mega.envs.transforms import TruncateFirstEpisodes  # noqa: E402

__all__ = [
    "SUCCESS_KEY",
    "BatchedPointMazeEnv",
    "GoalEnvReward",
    "SuccessInObservation",
    "TruncateFirstEpisodes",
    "UnknownEnvError",
    "goal_keys_from_env",
    "make_gym_goal_env",
    "make_torchrl_goal_env",
    "rename_goal_keys",
]
