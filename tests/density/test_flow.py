"""FlowDensity: learns a known 2-D density, running statistics, checkpointing with the Adam state."""

import io

import pytest
import torch
from tensordict import TensorDict

from tests.density.mixtures import DENSE, SPARSE, dense_sparse_mixture
from torchrl_mega.density import FlowDensity, RNDDensity, RunningMeanStd

torch.set_num_threads(1)


def test_learns_dense_and_sparse_regions():
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    flow = FlowDensity(2, hidden_features=(64, 64))
    held_out = dense_sparse_mixture(2000, g)
    flow.fit(dense_sparse_mixture(1000, g))
    first = float(flow.log_prob(held_out).mean())
    losses = [flow.fit(dense_sparse_mixture(1000, g))["loss"] for _ in range(150)]
    last = float(flow.log_prob(held_out).mean())
    assert last > first + 1.0, (first, last)
    assert sum(losses[-20:]) / 20 < sum(losses[:20]) / 20
    scores = flow.log_prob(torch.stack([DENSE, SPARSE, SPARSE + 6.0]))
    assert scores[0] > scores[1] + 2.0 and scores[1] > scores[2], scores
    # Ranking over held-out points: the dense component's points score higher on average.
    is_dense = (held_out - DENSE).norm(dim=1) < 0.6
    held_scores = flow.log_prob(held_out)
    assert held_scores[is_dense].mean() > held_scores[~is_dense].mean() + 2.0


def test_masks_alternate_and_paper_sizes():
    flow = FlowDensity(3)
    couplings = list(flow.flow.transform.transforms)
    assert len(couplings) == 6
    masks = [c.mask for c in couplings]
    for a, b in zip(masks[:-1], masks[1:], strict=True):
        assert torch.equal(a, ~b)
    first_mlp = couplings[0].hyper
    assert [m.out_features for m in first_mlp if hasattr(m, "out_features")] == [256, 256, 2]
    assert any(isinstance(m, torch.nn.LeakyReLU) for m in first_mlp)
    assert isinstance(flow.optimizer, torch.optim.Adam)
    assert flow.optimizer.param_groups[0]["lr"] == 1e-3


def test_running_statistics_are_exact_over_all_fits():
    g = torch.Generator().manual_seed(2)
    flow = FlowDensity(2, hidden_features=(16, 16))
    batches = [torch.randn(n, 2, generator=g) * torch.tensor([3.0, 0.5]) + 2.0 for n in (100, 37, 512)]
    for batch in batches:
        flow.fit(batch)
    seen = torch.cat(batches)
    assert int(flow.input_stats.count) == seen.shape[0]
    torch.testing.assert_close(flow.input_stats.mean, seen.mean(0), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(flow.input_stats.std, seen.std(0, correction=0) + 1e-4, rtol=1e-5, atol=1e-5)
    rms = RunningMeanStd(2, eps=0.0)
    rms.update(seen[:10])
    rms.update(seen[10:])
    torch.testing.assert_close(rms.normalize(seen).mean(0), torch.zeros(2), rtol=0, atol=1e-5)


@pytest.mark.parametrize("make", [lambda: FlowDensity(2, hidden_features=(16, 16)), lambda: RNDDensity(2)])
def test_input_statistics_keep_their_checkpoint_layout(make):
    # Checkpoints of the first versions hold the running statistics as these three buffers.
    model = make()
    model.fit(torch.randn(50, 2, generator=torch.Generator().manual_seed(5)))
    state = model.state_dict()
    layout = {k: v.dtype for k, v in state.items() if k.startswith("input_stats.")}
    assert layout == {
        "input_stats.count": torch.int64,
        "input_stats.mean": torch.float32,
        "input_stats.m2": torch.float32,
    }
    # statistics written in that layout load, and z-score with (x - mean) / (std + eps)
    state["input_stats.count"] = torch.tensor(4)
    state["input_stats.mean"] = torch.tensor([1.0, -2.0])
    state["input_stats.m2"] = torch.tensor([16.0, 4.0])  # population std 2 and 1
    fresh = make()
    fresh.load_state_dict(state)
    z = fresh.input_stats.normalize(torch.tensor([[5.0, -1.0]]))
    torch.testing.assert_close(z, torch.tensor([[4.0 / (2.0 + 1e-4), 1.0 / (1.0 + 1e-4)]]))


def test_state_dict_round_trip_includes_optimizer():
    torch.manual_seed(3)
    g = torch.Generator().manual_seed(4)
    flow = FlowDensity(2, hidden_features=(32, 32))
    for _ in range(5):
        flow.fit(dense_sparse_mixture(256, g))
    state = flow.state_dict()
    assert "_extra_state" in state and "optimizer" in state["_extra_state"]
    buffer = io.BytesIO()
    torch.save(state, buffer)
    buffer.seek(0)

    torch.manual_seed(99)  # different initial weights
    fresh = FlowDensity(2, hidden_features=(32, 32))
    with pytest.raises(RuntimeError, match="fitted"):
        fresh.log_prob(torch.zeros(1, 2))
    fresh.load_state_dict(torch.load(buffer, weights_only=True))
    assert fresh.fitted and int(fresh.num_updates) == 5
    q = dense_sparse_mixture(50, g)
    torch.testing.assert_close(fresh.log_prob(q), flow.log_prob(q), rtol=0, atol=0)
    # The same next update gives the same weights only if Adam's moments and step count were restored.
    batch = dense_sparse_mixture(256, g)
    torch.manual_seed(99)
    no_moments = FlowDensity(2, hidden_features=(32, 32))
    no_moments.load_state_dict({k: v for k, v in state.items() if k != "_extra_state"}, strict=False)
    for model in (flow, fresh, no_moments):
        model.fit(batch)
    for p, p_fresh in zip(flow.parameters(), fresh.parameters(), strict=True):
        torch.testing.assert_close(p_fresh, p, rtol=0, atol=0)
    pairs = zip(flow.parameters(), no_moments.parameters(), strict=True)
    assert any(not torch.allclose(p, q) for p, q in pairs)


def test_loaded_models_do_not_share_optimizer_state():
    g = torch.Generator().manual_seed(5)
    flow = FlowDensity(2, hidden_features=(16, 16))
    flow.fit(dense_sparse_mixture(128, g))
    other = FlowDensity(2, hidden_features=(16, 16))
    other.load_state_dict(flow.state_dict())
    moment = flow.optimizer.state[flow.optimizer.param_groups[0]["params"][0]]["exp_avg"].clone()
    other.fit(dense_sparse_mixture(128, g))
    after = flow.optimizer.state[flow.optimizer.param_groups[0]["params"][0]]["exp_avg"]
    torch.testing.assert_close(after, moment, rtol=0, atol=0)


def test_double_precision_and_tensordict():
    g = torch.Generator().manual_seed(6)
    flow = FlowDensity(2, hidden_features=(16, 16), out_keys=["flow_log_density"])
    flow.fit(dense_sparse_mixture(128, g))
    flow.double()
    exp_avg = flow.optimizer.state[flow.optimizer.param_groups[0]["params"][0]]["exp_avg"]
    assert exp_avg.dtype == torch.float64
    metrics = flow.fit(dense_sparse_mixture(128, g).double())
    assert set(metrics) == {"loss"}
    q = dense_sparse_mixture(6, g)
    assert flow.log_prob(q.double()).dtype == torch.float64
    assert flow.log_prob(q).dtype == torch.float32  # returned in the query's dtype
    td = flow(TensorDict(achieved_goal=q.reshape(2, 3, 2), batch_size=[2, 3]))
    assert td["flow_log_density"].shape == (2, 3)
    assert not td["flow_log_density"].requires_grad
    with pytest.raises(ValueError, match="2-dimensional"):
        flow.fit(torch.zeros(10, 3))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_moves_weights_statistics_and_adam_state():
    g = torch.Generator().manual_seed(7)
    flow = FlowDensity(2, hidden_features=(16, 16))
    flow.fit(dense_sparse_mixture(128, g))
    flow.to("cuda")
    exp_avg = flow.optimizer.state[flow.optimizer.param_groups[0]["params"][0]]["exp_avg"]
    assert exp_avg.device.type == "cuda" and flow.input_stats.mean.device.type == "cuda"
    flow.fit(dense_sparse_mixture(128, g).cuda())
    flow.fit(dense_sparse_mixture(128, g))  # CPU samples are moved to the model's device
    out = flow.log_prob(dense_sparse_mixture(4, g).cuda())
    assert out.device.type == "cuda" and torch.isfinite(out).all()
