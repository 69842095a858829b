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


def test_a_checkpoint_of_the_first_format_loads_and_is_written_alike():
    # The first versions kept count/mean/m2 as plain float64 tensors and saved them in this payload.
    data = np.random.default_rng(0).normal([1.0, -3.0, 0.5], [2.0, 30.0, 1e-3], size=(185, 3)).clip(-200, 200)
    payload = {
        "count": torch.tensor(185.0, dtype=torch.float64),
        "mean": torch.from_numpy(data.mean(0)),
        "m2": torch.from_numpy(((data - data.mean(0)) ** 2).sum(0)),
    }
    actor, _, norm = make_actor_critic(2, 1, 1, 1.0, hidden=(8,))
    state = actor.state_dict()
    assert set(state["module.normalizer._extra_state"]) == {"count", "mean", "m2"}
    state["module.normalizer._extra_state"] = payload
    actor.load_state_dict(state)
    assert int(norm.count) == 185 and norm.mean.dtype == norm.m2.dtype == torch.float64
    assert torch.equal(norm.mean, payload["mean"]) and torch.equal(norm.m2, payload["m2"])
    x = np.array([[0.0, 250.0, 0.5], [3.0, -40.0, 0.4999]], dtype=np.float32).astype(np.float64)
    std = np.sqrt(data.var(0) + 1e-8)
    expected = np.clip((np.clip(x, -200, 200) - data.mean(0)) / std, -5, 5)
    np.testing.assert_allclose(norm(torch.from_numpy(x).float()).numpy(), expected, rtol=1e-5, atol=1e-5)
    written = norm.get_extra_state()  # the same keys and dtypes, so older code reads it back
    assert {k: (v.dtype, v.shape) for k, v in written.items()} == {
        k: (v.dtype, v.shape) for k, v in payload.items()
    }
    assert all(torch.equal(written[k], payload[k]) for k in payload)


def test_shares_the_running_statistics_class_of_the_density_models():
    from torchrl_mega.density import FlowDensity, RNDDensity
    from torchrl_mega.density import RunningMeanStd as DensityRunningMeanStd
    from torchrl_mega.stats import RunningMeanStd

    assert DensityRunningMeanStd is RunningMeanStd
    norm = ObsGoalNormalizer(2)
    assert isinstance(norm._stats, RunningMeanStd)
    assert isinstance(FlowDensity(2, hidden_features=(8,)).input_stats, RunningMeanStd)
    assert isinstance(RNDDensity(2).input_stats, RunningMeanStd)
    # float64 statistics and an exact count whatever dtype or device the networks move to
    norm.update(torch.randn(7, 2))
    norm.half().to("cpu")
    assert norm.mean.dtype == norm.m2.dtype == torch.float64 and norm.count.dtype == torch.int64
    assert int(norm.count) == 7


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_update_on_cuda_does_not_synchronise():
    norm = ObsGoalNormalizer(3, std_min=0.01).to("cuda")
    x = torch.randn(64, 3, device="cuda")
    torch.cuda.synchronize()
    torch.cuda.set_sync_debug_mode("error")
    try:
        norm.update(x)
        norm.update(x[:0])
        y = norm(x)
    finally:
        torch.cuda.set_sync_debug_mode("default")
    assert y.device.type == "cuda" and int(norm.count) == 64
