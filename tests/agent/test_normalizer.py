import numpy as np
import pytest
import torch

from torchrl_mega.agent import ObsGoalNormalizer, make_actor_critic


def test_running_stats_match_numpy_over_batches():
    norm = ObsGoalNormalizer(3)
    data = torch.randn(1000, 3, dtype=torch.float64) * torch.tensor([1.0, 10.0, 0.1]) + 3
    for chunk in data.split(137):
        norm.update(chunk)
    assert np.allclose(norm.mean.numpy(), data.mean(0).numpy())
    assert np.allclose((norm.m2 / norm.count).numpy(), data.var(0, unbiased=False).numpy())
    z = norm(data.float())
    assert torch.allclose(z.mean(0), torch.zeros(3), atol=1e-4)
    assert torch.allclose(z.std(0), torch.ones(3), atol=1e-2)


def test_clipping_raw_and_normalised():
    norm = ObsGoalNormalizer(2)
    norm.update(torch.tensor([[0.0, 0.0], [2.0, 2.0]]))  # mean 1, std 1
    out = norm(torch.tensor([[1e6, 1.5]]))
    assert out[0, 0] == 5.0  # clipped to +5 after z-scoring
    assert torch.isclose(out[0, 1], torch.tensor(0.5), atol=1e-6)
    # raw inputs are clipped to +-200 before entering the statistics
    norm2 = ObsGoalNormalizer(1)
    norm2.update(torch.tensor([[1e9], [-1e9]]))
    assert float(norm2.m2 / norm2.count) == 200.0**2


def test_forward_never_updates_and_state_round_trips():
    actor, critic, norm = make_actor_critic(2, 1, 1, 1.0, hidden=(8,))
    norm.update(torch.randn(50, 3) * 4)
    before = norm.get_extra_state()
    actor.module(torch.randn(5, 2), torch.randn(5, 1))
    assert torch.equal(norm.mean, before["mean"])
    state = actor.state_dict()
    actor2, _, norm2 = make_actor_critic(2, 1, 1, 1.0, hidden=(8,))
    actor2.load_state_dict(state)
    assert torch.equal(norm2.mean, norm.mean) and torch.equal(norm2.count, norm.count)
    x = (torch.randn(4, 2), torch.randn(4, 1))
    assert torch.allclose(actor2.module(*x), actor.module(*x))


def test_statistics_are_not_parameters_or_buffers():
    # TorchRL losses copy parameters and buffers into target networks; the statistics must stay shared.
    actor, critic, norm = make_actor_critic(2, 1, 1, 1.0, hidden=(8,))
    names = [n for n, _ in actor.named_parameters()] + [n for n, _ in actor.named_buffers()]
    assert not any("normalizer" in n for n in names)


def test_std_floor_keeps_a_constant_coordinate_from_blowing_up():
    # FetchPush's goal height never varies: without a floor a 0.2 mm offset is z-scored to -2
    x = torch.stack(
        [torch.randn(1000, dtype=torch.float64), torch.full((1000,), 0.42489, dtype=torch.float64)], -1
    )
    query = torch.tensor([[0.0, 0.42469]])
    bare, floored = ObsGoalNormalizer(2), ObsGoalNormalizer(2, std_min=0.01)
    bare.update(x)
    floored.update(x)
    assert bare(query)[0, 1] == pytest.approx(-2.0, rel=1e-2)
    assert floored(query)[0, 1] == pytest.approx(-0.02, rel=1e-2)
    # a coordinate whose std is above the floor is untouched
    assert floored(query)[0, 0] == pytest.approx(bare(query)[0, 0].item())
