"""RFAABWriter sees where episodes start: rollouts that reset, restarted collectors, interleaved batches."""

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import InitTracker, SerialEnv

from torchrl_mega.envs import make_torchrl_goal_env
from torchrl_mega.replay import GROUP_KEY, RFAABSampler, RFAABWriter


def reward_fn(achieved, goal):
    return -((achieved - goal).norm(dim=-1, keepdim=True) > 0.05).float()


def stored_episodes(rb):
    data = rb[:]
    episode = data["episode"].squeeze(-1)
    return [data[episode == e] for e in episode.unique().tolist()]


def assert_one_env_each(rb, longest):
    """Every stored episode is one env's consecutive steps, from its reset on."""
    for episode in stored_episodes(rb):
        assert episode.shape[0] <= longest
        assert episode["episode_step"].squeeze(-1).tolist() == list(range(episode.shape[0]))
        assert torch.equal(episode["next", "observation"][:-1], episode["observation"][1:])
        assert not bool(episode["next", "done"][:-1].any()) and bool(episode["next", "done"][-1])


def fetch_buffer(**writer_kwargs):
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(10_000),
        writer=RFAABWriter(**writer_kwargs),
        sampler=RFAABSampler("future_4", reward_fn),
        batch_size=256,
    )


def test_each_rollout_starts_new_episodes():
    # env.rollout(60) resets the envs: the 10 steps after a 50-step episode end must not be joined to the
    # next rollout's first episode
    env = SerialEnv(2, lambda: make_torchrl_goal_env("FetchReach-v4"))
    env.set_seed(0)
    rb = fetch_buffer()
    for _ in range(3):
        rb.extend(env.rollout(60, break_when_any_done=False))
    assert_one_env_each(rb, longest=50)
    lengths = sorted(episode.shape[0] for episode in stored_episodes(rb))
    assert lengths == [10] * 4 + [50] * 6  # 2 envs x (50 + 10) x 3 rollouts, the last 10 still pending
    assert rb.writer.pending_transitions == 20
    # future goals come from later steps of the transition's own episode
    batch = rb.sample()
    data = rb[:]
    future = batch[GROUP_KEY] == 1
    for i, goal in zip(batch["index"][future].tolist(), batch["desired_goal"][future], strict=True):
        later = data["next", "achieved_goal"][i : i + int(data["episode_steps_left"][i]) + 1]
        assert (later == goal).all(-1).any()


def test_a_rollout_with_init_tracker_splits_at_is_init():
    env = SerialEnv(2, lambda: make_torchrl_goal_env("FetchReach-v4")).append_transform(InitTracker())
    rb = fetch_buffer(continuity_keys=[])  # only the reset marker tells
    for _ in range(2):
        rb.extend(env.rollout(30, break_when_any_done=False))
    assert_one_env_each(rb, longest=30)
    assert rb.writer.episodes_written == 2 and rb.writer.pending_transitions == 60


def test_a_collector_that_resets_at_each_batch():
    env = SerialEnv(2, lambda: make_torchrl_goal_env("FetchReach-v4"))
    collector = Collector(env, None, frames_per_batch=60, total_frames=240, reset_at_each_iter=True)
    rb = fetch_buffer(continuity_keys=[])  # only the trajectory ids tell
    for batch in collector:
        rb.extend(batch)
    collector.shutdown()
    assert_one_env_each(rb, longest=30)
    assert rb.writer.episodes_written == 6 and rb.writer.pending_transitions == 60


def test_interleaved_batches_are_refused_and_lose_nothing():
    env = SerialEnv(2, lambda: make_torchrl_goal_env("FetchReach-v4"))
    rb = fetch_buffer()
    batch = env.rollout(20, break_when_any_done=False)
    for interleaved in (batch.transpose(0, 1).reshape(-1), batch.transpose(0, 1), batch.reshape(-1)):
        with pytest.raises(ValueError, match="interleaves the episodes of different envs.*\\[envs, time\\]"):
            rb.extend(interleaved)
        assert rb.writer.pending_transitions == 0 and len(rb) == 0
    rb.extend(batch)  # the [envs, time] batch as it came
    assert rb.writer.pending_transitions == 40


def test_one_step_batches_as_train_py_collects_them():
    # train.py's collector hands over [envs, 1] batches: the continuity check must take a single step
    import torch
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from torchrl_mega.replay import RFAABWriter

    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=RFAABWriter())
    obs = torch.zeros(2, 1, 3)
    for t in range(4):
        done = torch.full((2, 1, 1), t == 3)
        step = TensorDict(
            {"observation": obs + t, ("next", "observation"): obs + t + 1, ("next", "done"): done}, [2, 1]
        )
        rb.extend(step)
    assert len(rb) == 8  # both 4-step episodes, written whole
