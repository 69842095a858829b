"""RFAABSampler on top of TorchRL's samplers (uniform, prioritized, slices, MEP's), its state, and the
goal-key layout passed once as ``keys=``."""

import json

import numpy as np
import pytest
import torch
from scipy import stats
from tensordict import TensorDict
from threadpoolctl import threadpool_limits
from torchrl.data import (
    LazyTensorStorage,
    PrioritizedSampler,
    RandomSampler,
    SamplerWithoutReplacement,
    SliceSampler,
    TensorDictReplayBuffer,
)

from tests.replay.test_mep import episode as mep_episode
from tests.replay.test_mep import typical
from tests.replay.test_sampler import EPISODES, T, make_buffer, reward_fn
from torchrl_mega.keys import GoalKeys
from torchrl_mega.replay import GROUP_KEY, MEPSampler, RFAABSampler, RFAABWriter


def assert_relabeled(rb, batch):
    """Rewards recomputed from the relabeled goals; future goals from later in the transition's episode."""
    torch.testing.assert_close(
        batch["next", "reward"], reward_fn(batch["next", "achieved_goal"], batch["desired_goal"])
    )
    assert torch.equal(batch["next", "desired_goal"], batch["desired_goal"])
    data = rb[:]
    rows = (batch[GROUP_KEY] == 1).nonzero().squeeze(-1)
    assert rows.numel()
    for i, goal in zip(batch["index"].reshape(-1)[rows].tolist(), batch["desired_goal"][rows], strict=True):
        later = data["next", "achieved_goal"][i : i + int(data["episode_steps_left"][i]) + 1]
        assert (later == goal).all(-1).any()


def test_default_is_uniform_with_the_random_samplers_draws():
    batches = []
    for sampler in (None, RandomSampler()):
        torch.manual_seed(0)
        rb = make_buffer("rfaab_1_4_3_1_1", sampler=sampler)
        batches.append(rb.sample())
    assert (batches[0] == batches[1]).all()
    assert isinstance(make_buffer("future_4").sampler.sampler, RandomSampler)
    # the buffer's generator reaches the inner sampler and the relabeling
    data, seeded = make_buffer("future_4")[:], []
    for _ in range(2):
        rb = TensorDictReplayBuffer(
            storage=LazyTensorStorage(1000),
            writer=RFAABWriter(),
            sampler=RFAABSampler("rfaab_1_4_3_1_1", reward_fn),
            batch_size=100,
            generator=torch.Generator().manual_seed(3),
        )
        rb.extend(data)
        seeded.append(rb.sample())
    assert rb.sampler.sampler._rng is rb.sampler._rng is not None
    assert (seeded[0] == seeded[1]).all()


def test_prioritized_sampler_priorities_drive_the_draws_and_weights_reach_the_batch():
    sampler = PrioritizedSampler(1000, alpha=1.0, beta=1.0)
    rb = make_buffer("rfaab_1_4_3_1_1", sampler=sampler)
    n = len(rb)
    # the writer marked every written slot through the relabeling sampler: the default priority, not 0
    assert bool((torch.as_tensor(sampler._sum_tree[torch.arange(n)]) > 0).all())
    episode = rb[:]["episode"].squeeze(-1)
    priority = torch.where(episode == 7, 1.0, 1e-4)
    rb.update_priority(torch.arange(n), priority)
    batch = rb.sample()
    assert float((batch["episode"].squeeze(-1) == 7).float().mean()) > 0.95
    assert batch["priority_weight"].shape == (500,)
    hot = batch["episode"].squeeze(-1) == 7
    # importance weights (p_i / p_min) ** -beta: 1e-4 for the favoured slots, 1 for the others
    torch.testing.assert_close(
        batch["priority_weight"][hot], torch.full((int(hot.sum()),), 1e-4), rtol=1e-3, atol=0
    )
    assert_relabeled(rb, batch)
    assert (batch[GROUP_KEY] != 0).any()


def test_slice_sampler_slices_stay_in_episodes_and_are_relabeled():
    slices, length = 100, 5
    rb = make_buffer("rfaab_1_4_3_1_1", sampler=SliceSampler(slice_len=length, end_key=("next", "done")))
    batch = rb.sample()
    assert batch.shape == (slices * length,)
    episode = batch["episode"].reshape(slices, length)
    step = batch["episode_step"].reshape(slices, length)
    assert bool((episode == episode[:, :1]).all()) and bool((step.diff(dim=1) == 1).all())
    assert_relabeled(rb, batch)
    # never terminal (terminate_on_success=False), but done at each slice end, where the slice is truncated
    done = batch["next", "done"].reshape(slices, length)
    assert bool(done[:, -1].all()) and not bool(done[:, :-1].any())
    assert not bool(batch["next", "terminated"].any())


@pytest.mark.filterwarnings("ignore:Got conflicting batch_sizes")
def test_sampler_without_replacement_runs_out_through_the_relabeling_sampler():
    rb = make_buffer("future_4", sampler=SamplerWithoutReplacement())
    seen = torch.cat([rb.sample(100)["index"] for _ in range(EPISODES * T // 100)])
    assert sorted(seen.tolist()) == list(range(EPISODES * T))
    assert rb.sampler.ran_out


@pytest.fixture
def one_blas_thread():
    with threadpool_limits(1):  # scikit-learn's BLAS would otherwise use every core of the shared machine
        yield


def mep_buffer(trajectories, batch_size=64, future_only=False, fit_every=None):
    """Relabeling over MEP, fitted at the first sample (by default)."""
    mep = MEPSampler(5, fit_every=fit_every or 5 * len(trajectories))
    sampler = RFAABSampler("rfaab_1_4_3_1_1", reward_fn, sampler=mep, future_only=future_only)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(1000), writer=RFAABWriter(), sampler=sampler, batch_size=batch_size
    )
    for ag in trajectories:
        td = mep_episode(ag)
        td["desired_goal"] = td["next", "desired_goal"] = torch.zeros(5, 2)
        rb.extend(td)
    return rb, mep


def test_relabeling_over_mep_follows_its_trajectory_priorities(one_blas_thread):
    g = torch.Generator().manual_seed(1)
    n = 20_000
    trajectories = typical(12, g) + [torch.full((6, 2), 4.0) + torch.randn(6, 2, generator=g)]
    rb, mep = mep_buffer(trajectories, batch_size=n)
    batch = rb.sample()
    assert mep.fits == 1 and "priority_weight" not in batch.keys()  # beta 0: no importance weights
    p = mep.priorities()[1].numpy()
    counts = np.bincount(batch["episode"].squeeze(-1).numpy(), minlength=13)
    assert counts[p == 0].sum() == 0 and stats.chisquare(counts[p > 0], p[p > 0] * n).pvalue > 1e-3
    assert_relabeled(rb, batch[:500])
    assert (batch[GROUP_KEY] == 2).any()  # actual goals: the stored desired goal (no env_goal entry)


def test_relabeling_over_mep_round_trips_through_buffer_dumps(tmp_path, one_blas_thread):
    rb, mep = mep_buffer(typical(15, torch.Generator().manual_seed(3)), future_only=True)
    rb.sample()
    rb.dumps(tmp_path / "rb")
    fresh, fresh_mep = mep_buffer([], fit_every=75)
    fresh.loads(tmp_path / "rb")
    assert fresh.sampler.future_only and fresh_mep.fits == 1 and fresh_mep.env_steps == 75
    for b in (rb, fresh):
        b.sample()
    assert fresh_mep.fits == 1 and torch.equal(fresh_mep.priorities()[1], mep.priorities()[1])
    state = rb.sampler.state_dict()
    assert state["future_only"] and state["sampler"]["fits"] == 1
    fresh.sampler.load_state_dict({"future_only": False})  # a state dict from before relabeling composed
    assert not fresh.sampler.future_only and fresh_mep.fits == 1


def test_dumps_from_before_relabeling_composed_still_load(tmp_path, one_blas_thread):
    # the uniform RFAABSampler saved only sampler_metadata.json
    old = tmp_path / "uniform"
    old.mkdir()
    (old / "sampler_metadata.json").write_text(json.dumps({"future_only": True}))
    sampler = RFAABSampler("future_4", reward_fn)
    sampler.loads(old)
    assert sampler.future_only
    # a bare MEPSampler saved mep_sampler.pt where the buffer put the sampler
    rb, mep = mep_buffer(typical(15, torch.Generator().manual_seed(4)))
    rb.sample()
    mep.dumps(tmp_path / "mep")
    composed = RFAABSampler("future_4", reward_fn, sampler=MEPSampler(5))
    composed.loads(tmp_path / "mep")
    assert composed.sampler.fits == 1 and composed.fits == 1  # attributes of the inner sampler forward


def renamed_episodes(ag_key, goal_key, env_goal_key, reward_key, done_key, terminated_key):
    """The episodes of test_sampler.make_buffer under other names."""
    g = torch.Generator().manual_seed(0)
    out = []
    for e in range(EPISODES):
        ag = torch.randn(T + 1, 3, generator=g)
        done = torch.zeros(T, 1, dtype=torch.bool)
        done[-1] = True
        td = TensorDict({}, [T])
        td[ag_key], td[("next", ag_key)] = ag[:-1], ag[1:]
        td[goal_key] = td[("next", goal_key)] = torch.full((T, 3), 100.0 + e)
        td[env_goal_key] = td[("next", env_goal_key)] = torch.full((T, 3), -100.0 - e)
        td[("next", reward_key)] = torch.zeros(T, 1)
        td[("next", done_key)] = done
        td[("next", terminated_key)] = torch.zeros(T, 1, dtype=torch.bool)
        out.append(td)
    return out


def test_a_renamed_layout_passed_once_as_keys_relabels_as_the_per_key_arguments():
    names = dict(ag_key=("agent", "ag"), goal_key="goal", env_goal_key="eg", reward_key="r", done_key="end")
    layout = GoalKeys(
        achieved_goal=("agent", "ag"),
        desired_goal="goal",
        env_goal="eg",
        reward="r",
        done="end",
        terminated="t",
    )
    per_key = dict(
        goal_key="goal",
        achieved_goal_key=("agent", "ag"),
        actual_goal_key="eg",
        reward_key="r",
        done_key="end",
        terminated_key="t",
    )
    batches = []
    for writer, sampler in (
        (RFAABWriter(("next", "end")), RFAABSampler("rfaab_1_4_3_1_1", reward_fn, **per_key)),
        (RFAABWriter(keys=layout), RFAABSampler("rfaab_1_4_3_1_1", reward_fn, keys=layout)),
    ):
        rb = TensorDictReplayBuffer(
            storage=LazyTensorStorage(1000), writer=writer, sampler=sampler, batch_size=500
        )
        for td in renamed_episodes(**names, terminated_key="t"):
            rb.extend(td)
        torch.manual_seed(0)
        batches.append(rb.sample())
    assert (batches[0] == batches[1]).all()
    batch = batches[1]
    assert len(rb) == EPISODES * T and int(batch["episode_steps_left"].max()) == T - 1
    torch.testing.assert_close(batch["next", "r"], reward_fn(batch["next", "agent", "ag"], batch["goal"]))
    assert (batch["goal"] < -50).any()  # actual goals come from "eg"
    # an explicit argument wins over the layout
    explicit = RFAABSampler("future_4", reward_fn, keys=layout, goal_key="desired_goal")
    assert explicit.goal_key == "desired_goal" and explicit.reward_key == ("next", "r")
    assert RFAABWriter(("next", "done"), keys=layout).done_key == ("next", "done")
    assert MEPSampler(5, keys=layout).next_achieved_key == ("next", "agent", "ag")
    assert MEPSampler(5, keys=layout, achieved_goal_key="x").next_achieved_key == ("next", "x")
