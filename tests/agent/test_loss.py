import pytest
import torch
from tensordict import TensorDict

from torchrl_mega.agent import ClippedTD0Estimator, GoalDDPGLoss, GoalTD3Loss, make_actor_critic


def batch(B=64, reward=-1.0, terminated=False):
    return TensorDict(
        {
            "observation": torch.randn(B, 3),
            "desired_goal": torch.randn(B, 2),
            "action": torch.rand(B, 2) * 2 - 1,
            "next": {
                "observation": torch.randn(B, 3),
                "desired_goal": torch.randn(B, 2),
                "reward": torch.full((B, 1), reward),
                "done": torch.full((B, 1), terminated),
                "terminated": torch.full((B, 1), terminated),
            },
        },
        [B],
    )


@pytest.mark.parametrize("cls", [GoalDDPGLoss, GoalTD3Loss])
def test_targets_are_clipped_to_the_return_range(cls):
    actor, critic, _ = make_actor_critic(3, 2, 2, 1.0, hidden=(16,))
    loss = cls(actor, critic, gamma=0.9)
    assert isinstance(loss.value_estimator, ClippedTD0Estimator)
    params = loss.target_value_network_params if cls is GoalDDPGLoss else loss.target_qvalue_network_params
    head = [k for k in params.keys(True, True) if k[-1] == "bias"][-1]
    for value, expected in ((+1e3, 0.0), (-1e3, -10.0)):  # target critic output forced far out of range
        params.set(head, torch.full_like(params.get(head), value))
        _, info = loss.critic_loss(batch())
        assert torch.allclose(info["target_value"], torch.full_like(info["target_value"], expected))
    unclipped = cls(actor, critic, gamma=0.9, clip_target=False)
    params = (
        unclipped.target_value_network_params
        if cls is GoalDDPGLoss
        else unclipped.target_qvalue_network_params
    )
    params.set(head, torch.full_like(params.get(head), 1e3))
    _, info = unclipped.critic_loss(batch())
    assert (info["target_value"] > 100).all()


def test_terminal_transitions_do_not_bootstrap():
    actor, critic, _ = make_actor_critic(3, 2, 2, 1.0, hidden=(16,))
    loss = GoalDDPGLoss(actor, critic, gamma=0.9)
    _, info = loss.critic_loss(batch(reward=0.0, terminated=True))
    assert torch.equal(info["target_value"], torch.zeros_like(info["target_value"]))


@pytest.mark.parametrize("cls", [GoalDDPGLoss, GoalTD3Loss])
def test_action_l2_penalty_on_unscaled_actions(cls):
    actor, critic, _ = make_actor_critic(3, 2, 2, 4.0, hidden=(16,))
    loss = cls(actor, critic, gamma=0.98, action_l2=0.1, max_action=4.0)
    td = batch()
    _, info = loss.actor_loss(td)
    action = actor(td.clone())["action"]
    assert torch.allclose(info["action_penalty"], 0.1 * (action / 4.0).pow(2).mean())
    with_penalty, _ = loss.actor_loss(td)
    loss.action_l2 = 0.0
    total, _ = loss.actor_loss(td)
    assert torch.allclose(with_penalty - total, info["action_penalty"], atol=1e-6)


@pytest.mark.parametrize("cls", [GoalDDPGLoss, GoalTD3Loss])
def test_reduction_and_priority_weights_as_torchrls_losses(cls):
    torch.manual_seed(0)
    actor, critic, _ = make_actor_critic(3, 2, 2, 1.0, hidden=(16,))
    data = batch(32)
    loss = cls(actor, critic)  # one instance: TD3 draws its second critic afresh per instance
    actor_mean, _ = loss.actor_loss(data)
    loss.reduction = "none"
    actor_each, _ = loss.actor_loss(data)
    assert actor_each.shape == (32,)  # one value per sample, the penalty included
    torch.testing.assert_close(actor_each.mean(), actor_mean)
    critic_each, _ = loss.critic_loss(data)
    assert critic_each.shape[-1] == 32
    loss.reduction = "mean"
    assert cls(actor, critic, reduction="sum").reduction == "sum"
    # priority weights (what a PrioritizedSampler's buffer writes) weight both losses: weight 1 on sample 0
    # only gives sample 0's loss
    weighted = data.clone()
    weighted["priority_weight"] = torch.zeros(32)
    weighted["priority_weight"][0] = 1.0
    actor_w, _ = loss.actor_loss(weighted)
    torch.testing.assert_close(actor_w, actor_each[0], rtol=1e-4, atol=1e-5)


def test_make_value_estimator_honours_value_type():
    from torchrl.objectives.utils import ValueEstimators

    actor, critic, _ = make_actor_critic(3, 2, 2, 1.0, hidden=(16,))
    loss = GoalDDPGLoss(actor, critic, gamma=0.9)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.5)
    assert (
        loss.gamma == 0.5
        and loss.min_return == -2.0
        and isinstance(loss.value_estimator, ClippedTD0Estimator)
    )
    with pytest.raises(NotImplementedError, match="TD\\(0\\)"):
        loss.make_value_estimator(ValueEstimators.TDLambda)
    with pytest.raises(TypeError, match="gamma only"):
        loss.make_value_estimator(lmbda=0.9)


def _stream(steps, B=64, seed=1):
    """Replay-like batches: -1 / 0 rewards, some terminal transitions."""
    g = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        td = batch(B)
        inputs = ("observation", "desired_goal", "action", ("next", "observation"), ("next", "desired_goal"))
        for key in inputs:
            td[key] = torch.randn(td[key].shape, generator=g)
        td["next", "reward"] = -(torch.rand(B, 1, generator=g) < 0.8).float()
        td["next", "terminated"] = torch.rand(B, 1, generator=g) < 0.1
        yield td


def _losses(direct, fused, steps=320, loop_adam=False):
    from torchrl_mega.agent import GoalConditionedAgent

    torch.manual_seed(0)
    actor, critic, norm = make_actor_critic(3, 2, 2, 1.0, hidden=(32, 32))
    agent = GoalConditionedAgent(actor, critic, norm, GoalDDPGLoss(actor, critic, direct=direct), fused=fused)
    if loop_adam:  # Adam's per-parameter loop, the optimiser before the fast update
        agent.actor_optim = torch.optim.Adam(agent.actor_params, lr=1e-3)
        agent.critic_optim = torch.optim.Adam(agent.critic_params, lr=1e-3)
    out = []
    for td in _stream(steps):
        m = agent.update(td)
        out.append(torch.stack([m["loss_critic"], m["loss_actor"], m["q_target"], td["td_error"].sum()]))
    return torch.stack(out)


def test_fast_update_learns_what_torchrls_path_learns_over_320_steps():
    """The direct loss path and Adam's multi-tensor kernel change no number over 320 optimisation steps, 8
    target updates (every 40 steps: a path that read stale target parameters would part at step 41);
    Adam's fused kernel changes them only by float rounding."""
    before = _losses(direct=False, fused=False, loop_adam=True)
    assert torch.equal(_losses(direct=True, fused=False), before)
    torch.testing.assert_close(_losses(direct=True, fused=True), before, rtol=1e-4, atol=1e-5)


def test_direct_path_weights_reduces_and_writes_td_error_as_torchrls():
    torch.manual_seed(0)
    actor, critic, _ = make_actor_critic(3, 2, 2, 1.0, hidden=(16,))
    direct, generic = GoalDDPGLoss(actor, critic, reduction="sum"), GoalDDPGLoss(actor, critic, direct=False)
    generic.reduction = "sum"
    generic.load_state_dict(direct.state_dict())
    assert direct._direct_ok() and not generic._direct_ok()
    data = batch(32, terminated=True)
    data["next", "terminated"][:16] = False
    data["priority_weight"] = torch.rand(32)
    a, b = data.clone(), data.clone()
    (lc_a, info_a), (lc_b, info_b) = direct.critic_loss(a), generic.critic_loss(b)
    assert torch.equal(lc_a, lc_b) and torch.equal(a["td_error"], b["td_error"])
    for key in ("pred_value", "target_value", "target_value_max", "pred_value_max"):
        assert torch.equal(info_a[key], info_b[key]), key
    (la_a, ia), (la_b, ib) = direct.actor_loss(a), generic.actor_loss(b)
    assert torch.equal(la_a, la_b) and torch.equal(ia["action_penalty"], ib["action_penalty"])


def test_direct_path_falls_back_where_it_does_not_apply():
    from tensordict.nn import TensorDictSequential

    actor, critic, _ = make_actor_critic(3, 2, 2, 1.0, hidden=(16,))
    loss = GoalDDPGLoss(actor, TensorDictSequential(critic))  # not a plain module: TorchRL's path
    assert not loss._direct_ok()
    critic_loss, _ = loss.critic_loss(batch())
    assert critic_loss.isfinite()


def test_param_slots_put_the_modules_own_parameters_back_on_error():
    from torchrl_mega.agent.loss import ParamSlots

    actor, critic, _ = make_actor_critic(3, 2, 2, 1.0, hidden=(16,))
    loss = GoalDDPGLoss(actor, critic)
    slots = ParamSlots(loss.actor_network, list(loss.actor_network_params.keys(True, True)))
    own = loss.actor_network.module.net[0].weight
    target = loss.target_actor_network_params.get(("module", "net", "0", "weight"))
    with pytest.raises(RuntimeError, match="inside"):
        with slots.swapped(loss.target_actor_network_params):
            assert loss.actor_network.module.net[0].weight is target
            raise RuntimeError("inside")
    assert loss.actor_network.module.net[0].weight is own


def test_direct_path_reads_done_without_terminated_and_checks_shapes_as_torchrls():
    actor, critic, _ = make_actor_critic(3, 2, 2, 1.0, hidden=(16,))
    direct, generic = GoalDDPGLoss(actor, critic), GoalDDPGLoss(actor, critic, direct=False)
    generic.load_state_dict(direct.state_dict())
    data = batch(16, terminated=True)
    data["next", "done"][:8] = False
    del data["next", "terminated"]
    (a, _), (b, _) = direct.critic_loss(data.clone()), generic.critic_loss(data.clone())
    assert torch.equal(a, b)
    data["next", "reward"] = data["next", "reward"].squeeze(-1)  # [B] rewards against [B, 1] values
    with pytest.raises(RuntimeError, match="same shape"):
        direct.critic_loss(data)


def test_direct_path_only_where_the_modules_hold_the_trained_parameters():
    actor, critic, _ = make_actor_critic(3, 2, 2, 1.0, hidden=(16,))
    loss = GoalDDPGLoss(actor, critic)
    assert loss._direct_ok()
    loss.to(torch.float64)  # a conversion keeps the parameters' identity: still direct
    assert loss._direct_ok()
    key = ("module", "net", "0", "weight")
    loss.actor_network.module.net[0].weight = torch.nn.Parameter(loss.actor_network_params.get(key).clone())
    assert not loss._direct_ok()  # the module holds other tensors: TorchRL's path swaps the trained ones in


def test_direct_path_only_for_positional_single_output_modules():
    from tensordict.nn import TensorDictModule

    from torchrl_mega.agent.loss import _plain

    actor, critic, _ = make_actor_critic(3, 2, 2, 1.0, hidden=(16,))
    assert _plain(actor) and _plain(critic)
    by_name = TensorDictModule(
        actor.module, in_keys={"observation": "observation", "goal": "desired_goal"}, out_keys=["action"]
    )
    assert not _plain(by_name)  # inputs passed as keywords: TorchRL's path calls it right
    assert not GoalDDPGLoss(by_name, critic)._direct_ok()
