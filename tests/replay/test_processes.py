"""A multiprocess collector is refused with the documented one-line reason, not a pickling error."""

import pytest
from torchrl.collectors import MultiSyncCollector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import SerialEnv

from torchrl_mega.envs import GoalEnvReward, make_torchrl_goal_env
from torchrl_mega.replay import RFAABSampler, RFAABWriter
from torchrl_mega.selection import EnvGoalSelector, GoalSelectionTransform


def fetch_reach():  # module level: the workers can import it
    return make_torchrl_goal_env("FetchReach-v4")


def test_a_multiprocess_collector_writing_into_an_rfaab_buffer_is_refused():
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(1_000),
        writer=RFAABWriter(),
        sampler=RFAABSampler("future_4", GoalEnvReward("FetchReach-v4")),
        batch_size=32,
    )
    rb.extend(SerialEnv(2, fetch_reach).rollout(50, break_when_any_done=False))
    with pytest.raises(RuntimeError, match="RFAABWriter cannot be sent to another process.*single-process"):
        collector = MultiSyncCollector(
            [fetch_reach], None, frames_per_batch=50, total_frames=100, replay_buffer=rb
        )
        try:
            for _ in collector:
                pass
        finally:
            collector.shutdown()


def test_a_multiprocess_collector_over_the_transformed_env_is_refused():
    env = SerialEnv(2, fetch_reach)
    env = env.append_transform(GoalSelectionTransform(EnvGoalSelector(), GoalEnvReward("FetchReach-v4")))
    with pytest.raises(RuntimeError, match="GoalSelectionTransform cannot be sent to another process"):
        MultiSyncCollector([env], None, frames_per_batch=50, total_frames=100)


def fetch_reach_with(selector):  # module level: a factory that carries a selector to the workers
    env = make_torchrl_goal_env("FetchReach-v4")
    return env.append_transform(GoalSelectionTransform(selector, GoalEnvReward("FetchReach-v4")))


def test_a_factory_that_carries_a_selector_is_refused():
    from functools import partial

    from torchrl_mega.selection import AchievedSelector

    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1_000), writer=RFAABWriter())
    rb.extend(SerialEnv(2, fetch_reach).rollout(50, break_when_any_done=False))
    with pytest.raises(RuntimeError, match="AchievedSelector cannot be sent to another process"):
        collector = MultiSyncCollector(
            [partial(fetch_reach_with, AchievedSelector(rb))], None, frames_per_batch=50, total_frames=100
        )
        collector.shutdown()
