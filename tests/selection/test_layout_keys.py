"""keys=: every selector and the transform read a renamed GoalKeys layout as they read the default one."""

from __future__ import annotations

import pytest
import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import RenameTransform

from torchrl_mega.density import KDEDensity
from torchrl_mega.envs import BatchedPointMazeEnv
from torchrl_mega.keys import DEFAULT_KEYS, GoalKeys
from torchrl_mega.selection import (
    BEHAVIOURAL_GOAL_KEY,
    ENV_GOAL_KEY,
    NEXT_ACHIEVED_KEY,
    AchievedSelector,
    DiverseSelector,
    EntropyGainSelector,
    EnvGoalSelector,
    GoalDiscSelector,
    GoalSelectionTransform,
    MEGASelector,
    MinQSelector,
    OMEGASelector,
    QCutoff,
    ReplayDensity,
)

KEYS = GoalKeys(
    observation="obs",
    achieved_goal=("goals", "achieved"),
    desired_goal=("goals", "desired"),
    env_goal=("goals", "env"),
)
RENAMED = ("observation", "achieved_goal", "desired_goal", "env_goal")


def renamed_copy(replay: TensorDictReplayBuffer, keys: GoalKeys | None) -> TensorDictReplayBuffer:
    """The buffer's transitions in a plain buffer, in the default layout (``keys=None``) or in ``keys``'."""
    data = replay[:].select(*RENAMED, *(("next", name) for name in RENAMED), strict=False)
    # behavioural goals that are not the env's (as a goal-selecting run stores), so that reading one for
    # the other (OMEGA's env goals, the entropy gain's behavioural goals) changes the result
    data["desired_goal"] = data["next", "achieved_goal"]
    if keys is not None:
        for name in RENAMED:
            for prefix in ((), ("next",)):
                old = (*prefix, getattr(DEFAULT_KEYS, name))
                if old in data.keys(True, True):
                    data.rename_key_(old, (*prefix, *(KEYS.next(name)[1:])))
    out = TensorDictReplayBuffer(storage=LazyTensorStorage(len(data)))
    out.extend(data)
    return out


def density(replay, keys):
    return ReplayDensity(KDEDensity(), replay, fit_samples=300, keys=keys)


SELECTORS = {
    "mega": lambda rb, agent, keys: MEGASelector(rb, density=density(rb, keys), keys=keys),
    "diverse": lambda rb, agent, keys: DiverseSelector(rb, density=density(rb, keys), keys=keys),
    "achieved": lambda rb, agent, keys: AchievedSelector(rb, keys=keys),
    "minq": lambda rb, agent, keys: MinQSelector(rb, agent, cutoff=QCutoff(0.98, 50), keys=keys),
    "omega": lambda rb, agent, keys: OMEGASelector(
        rb, agent, density=density(rb, keys), cutoff=QCutoff(0.98, 50), kl_every=1, kl_samples=200, keys=keys
    ),
    "goaldisc": lambda rb, agent, keys: GoalDiscSelector(
        rb, obs_dim=2, goal_dim=2, hidden=(16,), train_every=1, batch_size=2, keys=keys
    ),
    "entropy_gain": lambda rb, agent, keys: EntropyGainSelector(
        rb, density=density(rb, keys), conditional_fit_every=1, conditional_samples=300, keys=keys
    ),
}


def run(selector, replay):
    """Two rounds of upkeep and selection from the stored starts (GoalDisc learns from the first)."""
    starts = replay[:8]
    obs = starts.get(selector.keys.observation)
    env_goal = starts.get(selector.keys.desired_goal)
    achieved = starts.get(selector.keys.achieved_goal)
    torch.manual_seed(0)
    picked = []
    for step in (1, 2):
        selector.optimization_step(step)
        goals = selector.select(obs, env_goal, achieved)
        selector.episode_end(torch.arange(8) % 2 == 0, obs, goals)
        picked.append(goals)
    return torch.stack(picked), selector.metrics()


@pytest.mark.parametrize("name", sorted(SELECTORS))
def test_a_renamed_layout_selects_as_the_default_one(pointmaze_replay, agent, name):
    default_rb, renamed_rb = renamed_copy(pointmaze_replay, None), renamed_copy(pointmaze_replay, KEYS)
    torch.manual_seed(1)
    default = SELECTORS[name](default_rb, agent, None)
    torch.manual_seed(1)
    renamed = SELECTORS[name](renamed_rb, agent, KEYS)
    assert renamed.candidate_key == ("next", "goals", "achieved")
    goals, metrics = run(renamed, renamed_rb)
    expected, expected_metrics = run(default, default_rb)
    torch.testing.assert_close(goals, expected, rtol=0, atol=0)
    assert metrics == expected_metrics
    if name == "omega":
        assert renamed.env_goal_key == ("goals", "env") and float(renamed.alpha) == float(default.alpha) > 0


def test_default_layout_keys_are_todays():
    assert (NEXT_ACHIEVED_KEY, BEHAVIOURAL_GOAL_KEY, ENV_GOAL_KEY) == (
        ("next", "achieved_goal"),
        "desired_goal",
        "env_goal",
    )
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(4))
    kde = ReplayDensity(KDEDensity(), rb)
    omega = OMEGASelector(rb, density=kde)
    gain = EntropyGainSelector(rb, density=kde)
    assert kde.key == omega.candidate_key == gain.candidate_key == NEXT_ACHIEVED_KEY
    assert (omega.env_goal_key, gain.behavioural_key) == ("env_goal", "desired_goal")
    t = GoalSelectionTransform(EnvGoalSelector(), lambda ag, g: ag)
    assert (t.goal_key, t.env_goal_key, t.achieved_goal_key, t.observation_key, t.done_key) == (
        "desired_goal",
        "env_goal",
        "achieved_goal",
        "observation",
        "done",
    )


def test_an_explicit_key_wins_over_the_layout():
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(4))
    kde = ReplayDensity(KDEDensity(), rb, keys=KEYS, key="stored_goal")
    assert kde.key == "stored_goal"
    omega = OMEGASelector(rb, density=kde, keys=KEYS, candidate_key=("next", "other"))
    assert (omega.candidate_key, omega.env_goal_key) == (("next", "other"), ("goals", "env"))
    omega = OMEGASelector(rb, density=kde, keys=KEYS, env_goal_key="kept")
    assert (omega.candidate_key, omega.env_goal_key) == (("next", "goals", "achieved"), "kept")
    gain = EntropyGainSelector(rb, density=kde, keys=KEYS, behavioural_key=("pursued",))
    assert gain.behavioural_key == "pursued"
    t = GoalSelectionTransform(EnvGoalSelector(), lambda ag, g: ag, keys=KEYS, goal_key="policy_goal")
    assert (t.goal_key, t.env_goal_key, t.achieved_goal_key, t.observation_key) == (
        "policy_goal",
        ("goals", "env"),
        ("goals", "achieved"),
        "obs",
    )


def test_the_transform_follows_the_layout_in_a_batched_env(reward_fn):
    """keys= on the transform alone gives the same rollout as its four per-key arguments."""
    names = ["observation", "achieved_goal", "desired_goal"]

    def rollout(**kwargs):
        env = BatchedPointMazeEnv(3, max_episode_steps=4, seed=0)
        env = env.append_transform(RenameTransform(names, [getattr(KEYS, n) for n in names]))
        env = env.append_transform(GoalSelectionTransform(EnvGoalSelector(), reward_fn, **kwargs))
        torch.manual_seed(0)
        return env.rollout(10, break_when_any_done=False)

    with_keys = rollout(keys=KEYS)
    per_key = rollout(
        observation_key="obs",
        achieved_goal_key=("goals", "achieved"),
        goal_key=("goals", "desired"),
        env_goal_key=("goals", "env"),
    )
    assert (with_keys == per_key).all()
    assert ("next", "goals", "env") in with_keys.keys(True, True)
    assert "env_goal" not in with_keys.keys()
