import copy
import shutil

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tests.agent.test_loss import batch
from torchrl_mega.agent import (
    EpsilonRandomModule,
    GoalConditionedAgent,
    GoalDDPGLoss,
    GoalTD3Loss,
    NonFiniteLossError,
    make_actor_critic,
)


def make_agent(kind="ddpg", **kwargs):
    actor, critic, norm = make_actor_critic(3, 2, 2, 1.0, hidden=(16, 16))
    if kind == "ddpg":
        loss = GoalDDPGLoss(actor, critic, gamma=0.98)
        return GoalConditionedAgent(actor, critic, norm, loss, **kwargs)
    loss = GoalTD3Loss(actor, critic, gamma=0.98)
    return GoalConditionedAgent(actor, critic, norm, loss, policy_delay=2, target_update_every=80, **kwargs)


def target_params(agent):
    loss = agent.loss
    p = (
        loss.target_value_network_params
        if hasattr(loss, "target_value_network_params")
        else loss.target_qvalue_network_params
    )
    return p.clone()


@pytest.mark.parametrize("kind,every", [("ddpg", 40), ("td3", 80)])
def test_target_update_cadence(kind, every):
    agent = make_agent(kind)
    td = batch()
    before = target_params(agent)
    for step in range(1, 2 * every + 1):
        agent.update(td)
        now = target_params(agent)
        changed = not all(
            torch.equal(a, b) for a, b in zip(before.values(True, True), now.values(True, True), strict=True)
        )
        assert changed == (step % every == 0), step
        before = now


def test_polyak_coefficient():
    agent = make_agent("ddpg", tau=0.05, target_update_every=1)
    loss = agent.loss
    target = loss.target_value_network_params.clone()
    agent.update(batch())
    online = loss.value_network_params
    new = loss.target_value_network_params
    key = next(iter(new.keys(True, True)))
    assert torch.allclose(new.get(key), 0.95 * target.get(key) + 0.05 * online.get(key), atol=1e-6)


def test_td3_policy_delay():
    agent = make_agent("td3")
    td = batch()
    for step in range(4):
        before = copy.deepcopy(agent.actor.state_dict())
        agent.update(td)
        after = agent.actor.state_dict()
        moved = any(not torch.equal(before[k], after[k]) for k in after if k.startswith("module.net"))
        assert moved == (step % 2 == 0)


def test_gradient_value_clipping():
    agent = make_agent("ddpg", grad_clip=1e-3)
    agent.update(batch())
    grads = [p.grad for p in agent.critic_params + agent.actor_params if p.grad is not None]
    assert grads and max(float(g.abs().max()) for g in grads) <= 1e-3 + 1e-9


def test_non_finite_loss_raises_and_touches_nothing():
    agent = make_agent("ddpg")
    td = batch()
    td["next", "reward"][0] = float("nan")
    before = copy.deepcopy(agent.state_dict())
    with pytest.raises(NonFiniteLossError, match="non-finite loss"):
        agent.update(td)
    after = agent.state_dict()
    for key, value in before["modules"].items():
        if isinstance(value, torch.Tensor):
            assert torch.equal(value, after["modules"][key]), key
    assert after["actor_optim"]["state"] == {}


def test_state_dict_round_trip_includes_optimisers_and_normaliser():
    agent = make_agent("td3")
    agent.normalizer.update(torch.randn(100, 5))
    for _ in range(3):
        agent.update(batch())
    fresh = make_agent("td3")
    fresh.load_state_dict(agent.state_dict())
    td = batch()
    assert torch.allclose(
        fresh.q_value(td["observation"], td["desired_goal"]),
        agent.q_value(td["observation"], td["desired_goal"]),
    )
    assert torch.equal(fresh.normalizer.mean, agent.normalizer.mean)
    assert int(fresh.optim_steps) == 3
    assert fresh.critic_optim.state_dict()["state"].keys() == agent.critic_optim.state_dict()["state"].keys()


def test_q_value_uses_trained_critic():
    agent = make_agent("ddpg")
    td = batch()
    q0 = agent.q_value(td["observation"], td["desired_goal"])
    for _ in range(5):
        agent.update(td)
    assert not torch.allclose(q0, agent.q_value(td["observation"], td["desired_goal"]))


def test_epsilon_random_module_per_env_bonus():
    spec = Bounded(-1, 1, (2,))
    module = EpsilonRandomModule(spec, eps=0.1)
    n = 20000
    td = TensorDict({"action": torch.zeros(n, 2), "epsilon_bonus": torch.zeros(n, 1)}, [n])
    td["epsilon_bonus"][n // 2 :] = 0.4
    with set_exploration_type(ExplorationType.RANDOM):
        out = module(td)["action"]
    replaced = (out != 0).any(-1).float()
    assert abs(replaced[: n // 2].mean() - 0.1) < 0.015 and abs(replaced[n // 2 :].mean() - 0.5) < 0.02
    assert (out.abs() <= 1).all()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td["action"].zero_()
        assert (module(td)["action"] == 0).all()


def test_exploration_policy_noise_scales_with_max_action():
    actor, critic, norm = make_actor_critic(3, 2, 2, 5.0, hidden=(8,))
    agent = GoalConditionedAgent(actor, critic, norm, GoalDDPGLoss(actor, critic, max_action=5.0))
    policy = agent.exploration_policy(Bounded(-5, 5, (2,)), noise=0.1, eps=0.0)
    td = batch(4000)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        noisy = policy(td.clone())["action"]
    clean = actor(td.clone())["action"]
    diff = (noisy - clean)[(clean.abs() < 4).all(-1)]
    assert abs(float(diff.std()) - 0.5) < 0.05


@pytest.mark.parametrize("saved_fused", [False, True])
def test_loaded_optimiser_state_keeps_this_agents_adam_kernel(saved_fused):
    saved = make_agent("ddpg", fused=saved_fused)
    saved.update(batch())
    agent = make_agent("ddpg", fused=not saved_fused)
    agent.load_state_dict(saved.state_dict())
    for optim in (agent.actor_optim, agent.critic_optim):
        assert optim.param_groups[0]["fused"] is (not saved_fused or None)
        assert optim.param_groups[0]["foreach"] is (saved_fused or None)
    agent.update(batch())  # the loaded step counts work with this agent's kernel
    assert int(agent.optim_steps) == 2


@pytest.mark.skipif(
    not (shutil.which("c++") or shutil.which("g++")), reason="torch.compile on CPU needs a C++ compiler"
)
@pytest.mark.parametrize("kind", ["ddpg", "td3"])
def test_compiled_losses_learn_what_eager_ones_do(kind):
    def make(**kwargs):
        torch.manual_seed(0)
        actor, critic, norm = make_actor_critic(3, 2, 2, 1.0, hidden=(16, 16))
        if kind == "ddpg":
            return GoalConditionedAgent(actor, critic, norm, GoalDDPGLoss(actor, critic), **kwargs)
        # no target smoothing noise: compiled code draws random numbers from another stream than eager code
        loss = GoalTD3Loss(actor, critic, policy_noise=0.0)
        return GoalConditionedAgent(actor, critic, norm, loss, policy_delay=2, **kwargs)

    eager, compiled = make(), make(compile=True)
    for _ in range(4):  # TD3: critic-only and actor steps, both compiled variants
        data = batch()
        a, b = eager.update(data.clone()), compiled.update(data.clone())
        torch.testing.assert_close(b["loss_critic"], a["loss_critic"], rtol=1e-4, atol=1e-5)
    for (name, p), q in zip(eager.named_parameters(), compiled.parameters(), strict=True):
        torch.testing.assert_close(q, p, rtol=1e-4, atol=1e-5, msg=name)
    assert not any("compiled" in key for key in compiled.state_dict()["modules"])
    assert set(compiled.__dict__["_compiled"]) == {"critic", "actor"}  # one compiled function per loss
    assert compiled.__getstate__()["_compiled"] == {}  # a copy compiles its own, bound to itself


@pytest.mark.parametrize("kind", ["ddpg", "td3"])
def test_deepcopy_trains_on_its_own(kind):
    # a copy's networks, loss and optimisers hold the same (new) tensors: it trains as the original would,
    # its rollout actor follows its training, and the original is left alone
    torch.manual_seed(0)
    agent = make_agent(kind)
    agent.update(batch())
    twin = copy.deepcopy(agent)
    assert next(twin.actor.parameters()) is next(iter(twin.loss.actor_network_params.values(True, True)))

    def tensors(a):
        return {k: v for k, v in a.state_dict()["modules"].items() if isinstance(v, torch.Tensor)}

    before = copy.deepcopy(tensors(agent))
    data = [batch() for _ in range(4)]
    for td in data:
        torch.manual_seed(1)  # TD3's target smoothing noise
        twin.update(td.clone())
    for name, p in tensors(agent).items():
        assert torch.equal(p, before[name]), name  # the original did not move
    for td in data:
        torch.manual_seed(1)
        agent.update(td.clone())
    mine, theirs = tensors(agent), tensors(twin)
    assert mine.keys() == theirs.keys()
    for name, p in mine.items():
        assert torch.equal(p, theirs[name]), name
    with torch.no_grad():
        obs = {"observation": torch.randn(5, 3), "desired_goal": torch.randn(5, 2)}
        moved = twin.actor(TensorDict(obs, [5]))["action"]
        assert torch.equal(moved, agent.actor(TensorDict(obs, [5]))["action"])
