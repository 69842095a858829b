"""RFAABWriter: episode bookkeeping across collector batches and parallel envs."""

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import SerialEnv

from torchrl_mega.envs import make_torchrl_goal_env
from torchrl_mega.replay import RFAABWriter


def _episodes(data):
    order = torch.argsort(data["episode"].squeeze(-1) * 10_000 + data["episode_step"].squeeze(-1))
    data = data[order]
    ids = data["episode"].squeeze(-1)
    return [data[ids == e] for e in ids.unique()]


def test_collector_batches_split_episodes_across_parallel_envs():
    env = SerialEnv(3, lambda: make_torchrl_goal_env("torchrl_mega/PointMaze-v0", max_episode_steps=20))
    env.set_seed(0)
    # 3 envs x 7 steps per batch: every 20-step episode is split over several batches.
    collector = Collector(env, None, frames_per_batch=21, total_frames=21 * 12)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10_000), writer=RFAABWriter())
    collected = 0
    for batch in collector:
        rb.extend(batch)
        collected += batch.numel()
    collector.shutdown()
    writer = rb.writer
    assert len(rb) + writer.pending_transitions == collected
    assert len(rb) % 20 == 0 and writer.episodes_written == len(rb) // 20
    data = rb[:]
    slots = torch.arange(len(rb))
    for episode in _episodes(data):
        assert episode.shape[0] == 20
        assert episode["episode_step"].squeeze(-1).tolist() == list(range(20))
        assert episode["episode_steps_left"].squeeze(-1).tolist() == list(range(19, -1, -1))
        # one env's consecutive transitions: s'_t == s_{t+1}, and a single trajectory id
        assert torch.equal(episode["next", "observation"][:-1], episode["observation"][1:])
        assert episode["collector", "traj_ids"].unique().numel() == 1
        assert bool(episode["next", "done"][-1]) and not bool(episode["next", "done"][:-1].any())
    # episodes are stored in consecutive slots, so step t + k is at slot + k
    ep = data["episode"].squeeze(-1)
    left = data["episode_steps_left"].squeeze(-1)
    assert torch.equal(ep[slots + left], ep)


def _toy_batch(n_envs, steps, lengths, start=0):
    """Synthetic collector output: env e ends an episode every lengths[e] steps."""
    t = torch.arange(start, start + steps)
    done = torch.stack([(t + 1) % length == 0 for length in lengths]).unsqueeze(-1)
    x = torch.stack([t.float() + 1000 * e for e in range(n_envs)]).unsqueeze(-1)
    return TensorDict({"x": x, ("next", "done"): done}, [n_envs, steps])


def test_wrap_restarts_at_episode_boundaries_and_keeps_future_valid():
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(25), writer=RFAABWriter())
    for k in range(10):
        rb.extend(_toy_batch(2, 5, [4, 6], start=5 * k))
    data = rb[:]
    n = len(rb)
    slots = torch.arange(n)
    left = data["episode_steps_left"].squeeze(-1)
    assert int((slots + left).max()) < n
    ep = data["episode"].squeeze(-1)
    assert torch.equal(ep[slots + left], ep)  # every stored slot's future stays in its own episode
    x = data["x"].squeeze(-1)
    assert torch.equal(x[slots + left] - x, left.float())  # and is the right number of steps ahead


def test_state_dict_and_dumps_keep_unfinished_episodes(tmp_path):
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=RFAABWriter())
    rb.extend(_toy_batch(2, 5, [4, 3]))
    pending = rb.writer.pending_transitions
    assert pending == 1 + 2
    rb.dumps(tmp_path / "rb")
    rb2 = TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=RFAABWriter())
    rb2.loads(tmp_path / "rb")
    assert len(rb2) == len(rb) and rb2.writer.pending_transitions == pending
    assert rb2.writer.episodes_written == rb.writer.episodes_written
    # the restored pending steps join the next batch's steps in one episode
    rb2.extend(_toy_batch(2, 5, [4, 3], start=5))
    rb.extend(_toy_batch(2, 5, [4, 3], start=5))
    assert torch.equal(rb2[:]["x"], rb[:]["x"])
    written = rb2.writer.end_pending_episodes()
    assert written.numel() > 0 and rb2.writer.pending_transitions == 0


def test_extend_returns_slots_of_incoming_rows():
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=RFAABWriter())
    batch = _toy_batch(1, 6, [4])
    index = rb.writer.extend(batch)
    assert index.shape == (1, 6)
    assert index[0, :4].tolist() == [0, 1, 2, 3] and index[0, 4:].tolist() == [-1, -1]


def test_keys_limit_what_is_stored_and_keep_the_bookkeeping():
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(100), writer=RFAABWriter(keys=["x", ("next", "x"), "absent"])
    )
    batch = _toy_batch(2, 6, [3, 3])
    batch.set(("next", "x"), batch["x"] + 1)
    batch.set("noise", torch.zeros(2, 6, 1))
    batch.set(("next", "noise"), torch.zeros(2, 6, 1))
    rb.extend(batch)
    stored = set(rb[:].keys(True, True))
    assert stored == {"x", ("next", "x"), ("next", "done"), "episode", "episode_step", "episode_steps_left"}
    assert rb[:]["next", "x"].sub(rb[:]["x"]).eq(1).all()
    everything = TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=RFAABWriter())
    everything.extend(batch)
    assert {"noise", ("next", "noise")} <= set(everything[:].keys(True, True))
