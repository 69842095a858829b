"""Candidate sampling from the replay buffer: shapes, sources, uniformity, independence, errors."""

import numpy as np
import pytest
import torch
from scipy import stats
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ListStorage, ReplayBuffer, TensorDictReplayBuffer

from torchrl_mega.selection.candidates import (
    NEXT_ACHIEVED_KEY,
    sample_candidates,
    sample_stored,
    stored,
)


def test_candidates_are_stored_achieved_goals(pointmaze_replay):
    goals = stored(pointmaze_replay)
    assert goals.shape == (len(pointmaze_replay), 2)
    cand = sample_candidates(pointmaze_replay, 3, 100)
    assert cand.shape == (3, 100, 2)
    # every candidate is one of the stored ("next", "achieved_goal") entries
    match = (cand.reshape(-1, 1, 2) == goals.reshape(1, -1, 2)).all(-1).any(-1)
    assert bool(match.all())
    # and per env independent draws (not one draw shared by all envs)
    assert not torch.equal(cand[0], cand[1])


def test_several_keys_come_from_the_same_transitions(pointmaze_replay):
    ag, g, step = sample_stored(pointmaze_replay, 500, [NEXT_ACHIEVED_KEY, "desired_goal", "episode_step"])
    data = pointmaze_replay[:]
    rows = (ag.reshape(-1, 1, 2) == data["next", "achieved_goal"].reshape(1, -1, 2)).all(-1)
    # each sampled achieved goal's transition(s) has the sampled behavioural goal and step
    for i in range(0, 500, 50):
        idx = rows[i].nonzero().squeeze(-1)
        assert bool((data["desired_goal"][idx] == g[i]).all(-1).any())
        assert bool((data["episode_step"][idx] == step[i]).any())


def test_draws_are_uniform_with_replacement():
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    # 10 transitions with distinct goals; the draw must be uniform over transitions
    rb.extend(TensorDict({("next", "achieved_goal"): torch.arange(10.0).reshape(10, 1)}, [10]))
    cand = sample_candidates(rb, 40, 100).reshape(-1).long()
    counts = np.bincount(cand.numpy(), minlength=10)
    assert stats.chisquare(counts).pvalue > 1e-3
    # power: a 20% excess on one goal over 4,000 draws is detected
    skew = np.full(10, 0.088)
    skew[0] = 0.208
    assert stats.chisquare(counts, skew / skew.sum() * counts.sum()).pvalue < 1e-6
    # with replacement: more draws than transitions per env is fine, and repeats occur
    assert len(torch.unique(sample_candidates(rb, 1, 100))) <= 10


def test_only_written_slots_are_candidates():
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    rb.extend(TensorDict({("next", "achieved_goal"): torch.ones(5, 2)}, [5]))
    assert bool((sample_candidates(rb, 4, 200) == 1).all())  # never the 995 unwritten slots


def test_clear_errors():
    empty = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    with pytest.raises(RuntimeError, match="empty"):
        sample_candidates(empty, 1, 10)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    rb.extend(TensorDict({"x": torch.zeros(3, 1)}, [3]))
    with pytest.raises(KeyError, match="achieved_goal"):
        sample_candidates(rb, 1, 10)
    listed = ReplayBuffer(storage=ListStorage(10))
    listed.extend([1, 2])
    with pytest.raises(TypeError, match="tensor storage"):
        stored(listed)


def test_union_with_the_just_ended_episode_is_uniform():
    # 10 stored goals 0..9, and per env a just-ended episode (env 0: 5 goals 10..14; env 1: 2 goals 20, 21;
    # env 2: none yet): each env draws uniformly over its own union (15, 12 and 10 goals)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    rb.extend(TensorDict({("next", "achieved_goal"): torch.arange(10.0).reshape(10, 1)}, [10]))
    recent = torch.zeros(3, 6, 1)
    recent[0, :5, 0] = torch.arange(10.0, 15.0)
    recent[1, :2, 0] = torch.tensor([20.0, 21.0])
    recent[1, 2:, 0] = -1.0  # beyond the length: never drawn
    cand = sample_candidates(rb, 3, 6000, recent=recent, recent_lengths=torch.tensor([5, 2, 0]))
    assert cand.shape == (3, 6000, 1)
    for env, pool in enumerate([range(15), [*range(10), 20, 21], range(10)]):
        values = cand[env, :, 0].long()
        assert set(values.tolist()) == set(pool)
        counts = np.array([(values == v).sum().item() for v in pool])
        assert stats.chisquare(counts).pvalue > 1e-3
    # an empty buffer: the recent goals alone
    empty = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    only = sample_candidates(empty, 1, 500, recent=recent[:1], recent_lengths=torch.tensor([5]))
    assert set(only.reshape(-1).tolist()) == set(range(10, 15))
    with pytest.raises(RuntimeError, match="no stored goals"):
        sample_candidates(empty, 1, 10, recent=recent[2:], recent_lengths=torch.tensor([0]))
