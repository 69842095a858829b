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
