"""RNDDensity: familiar (dense) goals score above novel (sparse) ones; frozen target; checkpointing."""

import io

import pytest
import torch
from tensordict import TensorDict

from tests.density.mixtures import DENSE, SPARSE, dense_sparse_mixture
from torchrl_mega.density import RNDDensity

torch.set_num_threads(1)


def test_dense_points_score_above_sparse_points():
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    rnd = RNDDensity(2)
    held_out = dense_sparse_mixture(2000, g)
    rnd.fit(dense_sparse_mixture(256, g))
    error_before = float(-rnd.log_prob(held_out).mean())
    for _ in range(200):
        metrics = rnd.fit(dense_sparse_mixture(256, g))
    assert set(metrics) == {"loss"}
    scores = rnd.log_prob(held_out)
    assert (scores <= 0).all()  # a negative squared error
    assert float(-scores.mean()) < 0.5 * error_before
    is_dense = (held_out - DENSE).norm(dim=1) < 0.6
    assert scores[is_dense].mean() > 2.0 * scores[~is_dense].mean()  # errors: dense < half of sparse
    points = rnd.log_prob(torch.stack([DENSE, SPARSE, SPARSE + 6.0]))
    assert points[0] > points[1] > points[2], points


def test_paper_architecture_and_frozen_target():
    rnd = RNDDensity(3)
    for net in (rnd.target, rnd.predictor):
        linears = [m for m in net if isinstance(m, torch.nn.Linear)]
        assert [m.out_features for m in linears] == [256, 256, 128]
        assert sum(isinstance(m, torch.nn.GELU) for m in net) == 2
    assert isinstance(rnd.optimizer, torch.optim.SGD)
    group = rnd.optimizer.param_groups[0]
    assert group["lr"] == 0.1 and group["weight_decay"] == 1e-5
    target_before = [p.clone() for p in rnd.target.parameters()]
    predictor_before = [p.clone() for p in rnd.predictor.parameters()]
    rnd.fit(torch.randn(256, 3))
    for p, before in zip(rnd.target.parameters(), target_before, strict=True):
        assert torch.equal(p, before) and not p.requires_grad
    assert any(
        not torch.equal(p, b) for p, b in zip(rnd.predictor.parameters(), predictor_before, strict=True)
    )


def test_state_dict_round_trip_into_fresh_model():
    torch.manual_seed(2)
    rnd = RNDDensity(2, hidden_features=(32, 32), out_features=16)
    g = torch.Generator().manual_seed(3)
    for _ in range(3):
        rnd.fit(dense_sparse_mixture(256, g))
    buffer = io.BytesIO()
    torch.save(rnd.state_dict(), buffer)
    buffer.seek(0)
    torch.manual_seed(7)  # a different random target network
    fresh = RNDDensity(2, hidden_features=(32, 32), out_features=16)
    q = dense_sparse_mixture(40, g)
    with pytest.raises(RuntimeError, match="fitted"):
        fresh.log_prob(q)
    fresh.load_state_dict(torch.load(buffer, weights_only=True))
    torch.testing.assert_close(fresh.log_prob(q), rnd.log_prob(q), rtol=0, atol=0)
    batch = dense_sparse_mixture(256, g)
    rnd.fit(batch)
    fresh.fit(batch)
    torch.testing.assert_close(fresh.log_prob(q), rnd.log_prob(q), rtol=0, atol=0)


def test_tensordict_and_dtypes():
    rnd = RNDDensity(2, hidden_features=(16, 16), in_keys=["goal"], out_keys=["novelty"])
    rnd.fit(torch.randn(64, 2, dtype=torch.float64))  # float64 input into float32 networks
    td = rnd(TensorDict(goal=torch.randn(5, 2), batch_size=[5]))
    assert td["novelty"].shape == (5,) and td["novelty"].dtype == torch.float32
    rnd.double()
    assert rnd.log_prob(torch.randn(3, 2, dtype=torch.float64)).dtype == torch.float64
    entropy = rnd.entropy(torch.randn(100, 2, dtype=torch.float64))
    assert entropy.ndim == 0 and float(entropy) >= 0  # the mean prediction error


def test_the_reference_codes_variant_is_an_option():
    # the reference's RND: one hidden layer of 256 ReLU units, 256 outputs, raw goals (not z-scored)
    from torchrl_mega.selection import make_density

    rnd = make_density(
        {
            "name": "rnd",
            "hidden_features": [256],
            "out_features": 256,
            "activation": "relu",
            "normalize": False,
        },
        goal_dim=2,
    )
    for net in (rnd.target, rnd.predictor):
        assert [type(m).__name__ for m in net] == ["Linear", "ReLU", "Linear"]
        assert net[0].out_features == 256 and net[-1].out_features == 256
    assert not rnd.normalize
    rnd.fit(torch.randn(256, 2))
    x = torch.randn(8, 2) * 5 + 3
    with torch.no_grad():
        expected = -(rnd.predictor(x) - rnd.target(x)).square().mean(-1)  # on the raw goals
    torch.testing.assert_close(rnd.log_prob(x), expected)
    reference = RNDDensity.reference(2)
    assert [type(m).__name__ for m in reference.target] == ["Linear", "ReLU", "Linear"]
    with pytest.raises(ValueError, match="activation"):
        RNDDensity(2, activation="tanh")


def test_density_rnd_reference_composes_the_reference_variant():
    from torchrl_mega.selection import make_density
    from torchrl_mega.training import compose_config

    cfg = compose_config("env=pointmaze", "selector=mega", "density=rnd_reference")
    rnd = make_density(cfg.density, goal_dim=2)
    assert isinstance(rnd, RNDDensity) and not rnd.normalize
    assert [type(m).__name__ for m in rnd.target] == ["Linear", "ReLU", "Linear"]
    assert int(cfg.density.fit_samples) == 256
    assert_reference_init(rnd)


def assert_reference_init(rnd):
    # the reference: every Linear layer orthogonal (W W^T = I on the smaller side), zero bias
    for net in (rnd.target, rnd.predictor):
        for layer in (m for m in net if isinstance(m, torch.nn.Linear)):
            w = layer.weight.detach()
            gram = w @ w.T if w.shape[0] <= w.shape[1] else w.T @ w
            torch.testing.assert_close(gram, torch.eye(gram.shape[0]), atol=1e-5, rtol=0)
            assert torch.equal(layer.bias, torch.zeros_like(layer.bias))


def test_the_reference_variant_is_initialised_as_the_reference_and_the_default_is_not():
    assert_reference_init(RNDDensity.reference(2))
    assert not torch.equal(RNDDensity(2).target[0].bias, torch.zeros(256))  # PyTorch's default init
    with pytest.raises(ValueError, match="init must be one of"):
        RNDDensity(2, init="xavier")
