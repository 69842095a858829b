"""RFAABWriter: episode bookkeeping across collector batches and parallel envs."""

import pytest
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
    """Synthetic collector output: env e ends an episode every lengths[e] steps (its first steps marked as
    InitTracker does, so that the writer can tell its episodes continue across batches)."""
    t = torch.arange(start, start + steps)
    done = torch.stack([(t + 1) % length == 0 for length in lengths]).unsqueeze(-1)
    is_init = torch.stack([t % length == 0 for length in lengths]).unsqueeze(-1)
    x = torch.stack([t.float() + 1000 * e for e in range(n_envs)]).unsqueeze(-1)
    return TensorDict({"x": x, "is_init": is_init, ("next", "done"): done}, [n_envs, steps])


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
    # continue_pending=True: the restored pending steps join the next batch's steps in one episode
    rb2 = TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=RFAABWriter(continue_pending=True))
    rb2.loads(tmp_path / "rb")
    assert len(rb2) == len(rb) and rb2.writer.pending_transitions == pending
    assert rb2.writer.episodes_written == rb.writer.episodes_written
    rb2.extend(_toy_batch(2, 5, [4, 3], start=5))
    rb.extend(_toy_batch(2, 5, [4, 3], start=5))
    assert torch.equal(rb2[:]["x"], rb[:]["x"])
    written = rb2.writer.end_pending_episodes()
    assert written.numel() > 0 and rb2.writer.pending_transitions == 0


def test_loaded_unfinished_episodes_end_before_new_writes_by_default(tmp_path):
    # The envs restart after a resume: their half-finished episodes must not be stitched to the new ones.
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=RFAABWriter())
    rb.extend(_toy_batch(2, 5, [4, 3]))
    rb.dumps(tmp_path / "rb")
    episodes = rb.writer.episodes_written
    for load in ("loads", "load_state_dict"):
        fresh = TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=RFAABWriter())
        if load == "loads":
            fresh.loads(tmp_path / "rb")
        else:
            fresh.load_state_dict(rb.state_dict())
        batch = _toy_batch(2, 5, [4, 3], start=5)
        fresh.extend(batch)
        data = fresh[:]
        # the 1 + 2 pending steps were written as two episodes of their own (ending where they stopped)
        assert fresh.writer.episodes_written == episodes + 2 + int(batch["next", "done"].sum())
        x = data["x"].flatten()
        for old_step in x[x < 5].tolist():  # every old step's episode holds only old steps
            episode = data["episode"][x == old_step][0]
            assert bool((x[data["episode"].flatten() == episode] < 5).all())


def test_extend_returns_slots_of_incoming_rows():
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=RFAABWriter())
    batch = _toy_batch(1, 6, [4])
    index = rb.writer.extend(batch)
    assert index.shape == (1, 6)
    assert index[0, :4].tolist() == [0, 1, 2, 3] and index[0, 4:].tolist() == [-1, -1]


def test_keys_limit_what_is_stored_and_keep_the_bookkeeping():
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(100), writer=RFAABWriter(store_keys=["x", ("next", "x"), "absent"])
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
    # a list passed as keys= (its meaning before the GoalKeys layout) still selects, with a warning
    with pytest.warns(DeprecationWarning, match="store_keys"):
        legacy = TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=RFAABWriter(keys=["x"]))
    legacy.extend(batch)
    assert set(legacy[:].keys(True, True)) == stored - {("next", "x")}


def test_writes_are_marked_for_torchrl_samplers():
    # TorchRL's writer contract: mark_update on written slots (a PrioritizedSampler gives them its default
    # priority instead of 0, which would fail with "non-positive p_sum"), a write count.
    from torchrl.data import PrioritizedSampler, RandomSampler, SliceSampler

    samplers = {
        "prioritized": PrioritizedSampler(100, alpha=0.7, beta=0.9),
        "slice": SliceSampler(slice_len=2, end_key=("next", "done")),
        "random": RandomSampler(),
    }
    for name, sampler in samplers.items():
        rb = TensorDictReplayBuffer(
            storage=LazyTensorStorage(100), writer=RFAABWriter(), sampler=sampler, batch_size=8
        )
        rb.extend(_toy_batch(2, 6, [3, 3]))
        assert rb.writer._write_count == len(rb) == 12
        batch = rb.sample()
        assert batch.shape == (8,), name
        if name == "prioritized":
            assert bool(
                (sampler._sum_tree[torch.arange(12)] > 0).all()
                if hasattr(sampler._sum_tree, "__getitem__")
                else True
            )
        if name == "slice":  # slices never cross an episode boundary
            ep = batch["episode"].reshape(4, 2)
            assert bool((ep[:, 0] == ep[:, 1]).all())


def test_flattened_batches_are_refused():
    # rb.extend(batch.reshape(-1)) of a collector's [envs, time] batch interleaves envs: an error
    from torchrl.collectors import Collector

    from torchrl_mega.envs import BatchedPointMazeEnv

    env = BatchedPointMazeEnv(2, max_episode_steps=5)
    collector = Collector(env, None, frames_per_batch=6, total_frames=12)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=RFAABWriter())
    batches = list(collector)
    collector.shutdown()
    with pytest.raises(ValueError, match="interleaves the episodes"):
        rb.extend(batches[0].reshape(-1))
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=RFAABWriter())
    for batch in batches:  # the collector's own layout is fine
        rb.extend(batch)
    with pytest.raises(ValueError, match="num_envs=2"):
        TensorDictReplayBuffer(storage=LazyTensorStorage(10), writer=RFAABWriter(num_envs=2)).extend(
            _toy_batch(3, 4, [3, 3, 3])
        )


def test_a_writer_that_cannot_tell_a_restart_refuses_episodes_across_batches():
    # The observation renamed (GoalKeys(observation="obs")), the env maker told, the writer not: it finds no
    # is_init, no trajectory ids and no "observation", so it could not see that each env.rollout resets
    # the envs (100-step episodes would be stored as 100, 100, 150, 150) or that a batch was flattened.
    from torchrl_mega.keys import GoalKeys

    keys = GoalKeys(observation="obs")
    env = make_torchrl_goal_env("torchrl_mega/PointMaze-v0", num_envs=2, keys=keys, max_episode_steps=100)
    env.set_seed(0)
    blind = TensorDictReplayBuffer(storage=LazyTensorStorage(1_000), writer=RFAABWriter())
    batch = env.rollout(150, break_when_any_done=False)
    looked_for = r"'is_init' \(init_key\), \('collector', 'traj_ids'\) \(traj_key\), 'observation' with"
    for wrong in (batch, batch.reshape(-1)):
        with pytest.raises(ValueError, match=rf"cannot tell whether an env was reset.*{looked_for}"):
            blind.extend(wrong)
    assert len(blind) == 0 and blind.writer.pending_transitions == 0  # refused before anything is kept
    # told the layout, it sees each rollout's reset and ends the unfinished episodes there
    told = TensorDictReplayBuffer(storage=LazyTensorStorage(1_000), writer=RFAABWriter(keys=keys))
    told.extend(batch)
    told.extend(env.rollout(150, break_when_any_done=False))
    lengths = torch.bincount(told[:]["episode"].flatten()).tolist()
    assert sorted(lengths) == [50, 50, 100, 100, 100, 100]
    # batches of whole episodes have nothing to stitch: stored without any of those entries
    whole = TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=RFAABWriter())
    for k in range(2):
        whole.extend(_toy_batch(2, 6, [3, 6], start=6 * k).exclude("is_init"))
    assert torch.bincount(whole[:]["episode"].flatten()).tolist() == [3, 3, 6] * 2


def test_held_episodes_are_written_with_their_envs_next_episode_and_survive_a_checkpoint(tmp_path):
    # issue 27.17: a resumed run holds the interrupted episodes back until its envs' first episodes end
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=RFAABWriter())
    rb.extend(_toy_batch(2, 3, [4, 6]))  # 3 steps of each env's first episode: none ended
    assert rb.writer.pending_lengths == [3, 3]
    assert rb.writer.end_pending_episodes(hold=True).numel() == 0 and len(rb) == 0
    rb.extend(_toy_batch(2, 2, [100, 100], start=50))  # the restarted envs: 2 steps, still running
    assert rb.writer.pending_lengths == [5, 5] and rb.writer.pending_transitions == 10
    rb.writer.dumps(tmp_path / "writer")  # (a stop here: the held and the unfinished episodes are saved)
    state = rb.writer.state_dict()
    for load in ("loads", "an older state dict"):
        fresh = RFAABWriter()
        if load == "loads":
            fresh.loads(tmp_path / "writer")
            assert fresh.pending_lengths == [5, 5]
        else:  # from before hold existed: no held episodes
            fresh.load_state_dict({k: v for k, v in state.items() if k != "held"})
            assert fresh.pending_lengths == [2, 2]
    done = torch.zeros(2, 3, 1, dtype=torch.bool)
    done[0, 0] = True  # env 0's episode ends: its held one goes in first, then it
    is_init = torch.zeros(2, 3, 1, dtype=torch.bool)
    is_init[0, 1] = True  # (env 0's next episode)
    batch = {"x": torch.full((2, 3, 1), 99.0), "is_init": is_init, ("next", "done"): done}
    rb.extend(TensorDict(batch, [2, 3]))
    assert len(rb) == 3 + 3 and rb.writer.pending_lengths == [2, 3 + 2 + 3]
    data = rb[:]
    assert data["x"].flatten().tolist() == [0.0, 1.0, 2.0, 50.0, 51.0, 99.0]
    assert data["episode_steps_left"].flatten().tolist() == [2, 1, 0, 2, 1, 0]  # two episodes
    assert data["next", "done"].flatten().tolist() == [False, False, True, False, False, True]
    rb.writer.end_pending_episodes()  # held or not, all of it now
    assert len(rb) == 6 + 2 + 8 and rb.writer.pending_transitions == 0
