"""TD-error priorities through TorchRL's own calls, with rfaab relabeling around TorchRL's PrioritizedSampler
and the MEP baseline's sampler."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer

from torchrl_mega.replay import MEPSampler, RFAABSampler, RFAABWriter

T = 10


def reward_fn(achieved, goal):
    return -((achieved - goal).norm(dim=-1, keepdim=True) > 0.05).float()


def episodes(n, seed=0):
    """``n`` envs' T-step episodes, [envs, time] as a collector gives them."""
    g = torch.Generator().manual_seed(seed)
    ag = torch.randn(n, T + 1, 2, generator=g).cumsum(1)
    done = torch.zeros(n, T, 1, dtype=torch.bool)
    done[:, -1] = True
    return TensorDict(
        {
            "observation": torch.randn(n, T, 3, generator=g),
            "achieved_goal": ag[:, :-1],
            "desired_goal": torch.zeros(n, T, 2),
            "next": {"achieved_goal": ag[:, 1:], "done": done, "reward": -torch.ones(n, T, 1)},
        },
        [n, T],
    )


def buffer(inner):
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(1_000),
        writer=RFAABWriter(),
        sampler=RFAABSampler("rfaab_1_4_3_1_1", reward_fn, sampler=inner),
        batch_size=400,
    )


def favour_episode(rb, episode, via):
    """Gives the slots of ``episode`` TD errors 1e4 times the others', as a training loop would."""
    batch = rb[:]
    batch["index"] = torch.arange(len(rb))
    td_error = torch.where(batch["episode"].squeeze(-1) == episode, 1.0, 1e-4)
    if via == "tensordict":
        batch["td_error"] = td_error
        rb.update_tensordict_priority(batch)
    else:
        rb.update_priority(batch["index"], td_error)


def share_of(rb, episodes_):
    drawn = rb.sample()["episode"].squeeze(-1)
    return float(torch.isin(drawn, torch.tensor(episodes_)).float().mean())


@pytest.mark.parametrize("via", ["tensordict", "index"])
def test_update_tensordict_priority_reaches_a_prioritized_sampler_inside(via):
    rb = buffer(PrioritizedSampler(1_000, alpha=1.0, beta=0.4))
    rb.extend(episodes(8))
    assert isinstance(rb.sampler, PrioritizedSampler)  # what TorchRL's buffer checks
    favour_episode(rb, 3, via)
    assert share_of(rb, [3]) > 0.95
    assert rb.sample()["priority_weight"].shape == (400,)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16, torch.float32, torch.float64])
def test_mep_combines_td_priorities_in_any_float_dtype_and_keeps_them_across_writes(dtype):
    mep = MEPSampler(T, fit_every=10**9)  # no fit yet: MEP's own priorities are uniform
    rb = buffer(mep)
    rb.extend(episodes(8))
    batch = rb[:]
    td_error = torch.where(batch["episode"].squeeze(-1) == 3, 1.0, 1e-4).to(dtype)
    rb.update_priority(torch.arange(len(rb)), td_error)
    assert share_of(rb, [3]) > 0.95
    rb.extend(episodes(8, seed=1))  # new episodes (ids 8 to 15) get the largest TD priority so far
    new = list(range(8, 16))
    assert share_of(rb, [3, *new]) > 0.95 and share_of(rb, new) > 0.75
    # and TorchRL's idiom reaches MEP through the relabeling sampler
    favour_episode(rb, 5, "tensordict")
    assert share_of(rb, [5]) > 0.95


def test_mep_priorities_are_trajectory_ranks_times_td_priorities(tmp_path):
    torch.manual_seed(0)
    mep = MEPSampler(T, fit_every=40, min_trajectories=3)
    rb = buffer(mep)
    rb.extend(episodes(12))
    rb.sample()  # fits the mixture: trajectory probabilities p_i
    q, p = mep.priorities()
    assert p is not None
    start, length, episode = mep.trajectories(rb.storage)
    # only two trajectories keep their TD priority: the draws split between them in proportion to p_i
    a, b = [int(i) for i in torch.argsort(p, descending=True)[:2]]
    keep = torch.isin(rb[:]["episode"].squeeze(-1), episode[[a, b]])
    rb.update_priority(torch.arange(len(rb)), keep.double())
    drawn = torch.cat([rb.sample()["episode"].squeeze(-1) for _ in range(20)])
    assert bool(torch.isin(drawn, episode[[a, b]]).all())
    share_a = float((drawn == episode[a]).float().mean())
    assert abs(share_a - float(p[a] / (p[a] + p[b]))) < 0.05
    # the TD priorities are part of the buffer's saved state
    rb.dumps(tmp_path / "rb")
    loaded = buffer(MEPSampler(T, fit_every=40))
    loaded.loads(tmp_path / "rb")
    assert bool(torch.isin(loaded.sample()["episode"].squeeze(-1), episode[[a, b]]).all())
