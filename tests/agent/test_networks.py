"""Actor and critic networks: architecture and initialisation as the reference implementation."""

import torch
from torch import nn

from torchrl_mega.agent import make_actor_critic, make_mlp


def singular_values(layer: nn.Linear) -> torch.Tensor:
    return torch.linalg.svdvals(layer.weight.detach())


def test_hidden_layers_orthogonal_gain_one_and_head_gain_point_one():
    net = make_mlp(6, 3, hidden=(64, 64, 64))
    linears = [m for m in net if isinstance(m, nn.Linear)]
    assert len(linears) == 4
    for layer in linears[:-1]:
        torch.testing.assert_close(singular_values(layer), torch.ones(min(layer.weight.shape)))
    # the output layer: orthogonal with gain 0.1 (method details, "Agent")
    torch.testing.assert_close(singular_values(linears[-1]), torch.full((3,), 0.1))
    assert all(bool((layer.bias == 0).all()) for layer in linears)
    assert [type(m) for m in net[:3]] == [nn.Linear, nn.LayerNorm, nn.GELU]


def test_actor_and_critic_heads_start_small():
    torch.manual_seed(0)
    actor, critic, _ = make_actor_critic(4, 2, 2, 1.0, hidden=(256, 256, 256))
    for module in (actor.module.net, critic.module.net):
        head = [m for m in module if isinstance(m, nn.Linear)][-1]
        assert float(singular_values(head).max()) < 0.1 + 1e-5
    assert make_mlp(4, 1, hidden=(8,), output_gain=1.0)[-1].weight.norm() > 0.5
