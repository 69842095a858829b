"""RFAABSampler: group shares, goal sources, reward recomputation, terminals, warm-up."""

import numpy as np
import pytest
import torch
from scipy import stats
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_mega.envs import GoalEnvReward
from torchrl_mega.replay import GROUP_KEY, RFAABSampler, RFAABWriter

T, EPISODES = 10, 30


def reward_fn(achieved, goal):  # sparse -1 / 0 with a 0.05 threshold, as the Fetch tasks
    return -((achieved - goal).norm(dim=-1, keepdim=True) > 0.05).float()


def make_buffer(ratios, **kwargs):
    """EPISODES episodes whose goals are all distinct, so each relabeled goal names its source."""
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(1000),
        writer=RFAABWriter(),
        sampler=RFAABSampler(ratios, reward_fn, **kwargs),
        batch_size=500,
    )
    for e in range(EPISODES):
        ag = torch.randn(T + 1, 3)
        done = torch.zeros(T, 1, dtype=torch.bool)
        done[-1] = True
        behavioural = torch.full((T, 3), 100.0 + e)
        env_goal = torch.full((T, 3), -100.0 - e)
        td = TensorDict(
            {
                "observation": torch.randn(T, 4),
                "achieved_goal": ag[:-1],
                "desired_goal": behavioural,
                "env_goal": env_goal,
                "next": {
                    "achieved_goal": ag[1:],
                    "desired_goal": behavioural,
                    "env_goal": env_goal,
                    "done": done,
                    "terminated": torch.zeros(T, 1, dtype=torch.bool),
                    "reward": torch.zeros(T, 1),
                },
            },
            [T],
        )
        rb.extend(td)
    return rb


def test_group_shares_follow_one_multinomial_draw():
    rb = make_buffer("rfaab_1_4_3_1_1")
    counts = np.zeros(5)
    per_batch = []
    for _ in range(40):
        group = rb.sample()[GROUP_KEY]
        c = torch.bincount(group, minlength=5).numpy()
        counts += c
        per_batch.append(c)
    expected = counts.sum() * np.array([0.1, 0.4, 0.3, 0.1, 0.1])
    assert stats.chisquare(counts, expected).pvalue > 1e-3
    # the split is random, not fixed: group sizes vary between batches like a multinomial's
    sizes = np.array(per_batch)[:, 1]
    assert sizes.std() > 3 and abs(sizes.std() - np.sqrt(500 * 0.4 * 0.6)) < 6
    # and a wrong ratio is detected by the same test (the test has power)
    wrong = counts.sum() * np.array([0.2, 0.3, 0.3, 0.1, 0.1])
    assert stats.chisquare(counts, wrong).pvalue < 1e-6


def test_future_goals_come_from_later_steps_of_the_same_episode():
    rb = make_buffer("future_4")
    data = rb[:]
    for _ in range(5):
        batch = rb.sample()
        rows = batch[GROUP_KEY] == 1
        assert rows.any()
        for i, goal in zip(batch["index"][rows].tolist(), batch["desired_goal"][rows], strict=True):
            step = int(data["episode_step"][i])
            first = i - step
            later = data["next", "achieved_goal"][i : first + T]  # ag_{t+1} .. ag_T
            assert (later == goal).all(-1).any()
            assert not (data["next", "achieved_goal"][first:i] == goal).all(-1).any()


def test_future_offsets_cover_the_whole_remaining_episode():
    rb = make_buffer("rfaab_0_1_0_0_0")
    data = rb[:]
    offsets = []
    for _ in range(20):
        batch = rb.sample()
        for i, goal in zip(batch["index"].tolist(), batch["desired_goal"], strict=True):
            step = int(data["episode_step"][i])
            later = data["next", "achieved_goal"][i : i - step + T]
            offsets.append(int((later == goal).all(-1).nonzero()[0]))
    offsets = np.array(offsets)
    assert offsets.min() == 0 and offsets.max() == T - 1


@pytest.mark.parametrize(
    "group,ratios,source",
    [
        (2, "rfaab_0_0_1_0_0", "env_goal"),
        (3, "rfaab_0_0_0_1_0", "ag"),
        (4, "rfaab_0_0_0_0_1", "desired_goal"),
    ],
)
def test_actual_achieved_behavioural_come_from_the_right_fields(group, ratios, source):
    rb = make_buffer(ratios)
    data = rb[:]
    pool = data["next", "achieved_goal"] if source == "ag" else data[source]
    batch = rb.sample()
    assert (batch[GROUP_KEY] == group).all()
    match = (batch["desired_goal"][:, None, :] == pool[None]).all(-1)
    assert match.any(-1).all()
    # drawn from the whole buffer, not from the transition's own episode
    own = data["episode"][batch["index"]].squeeze(-1)
    source_episode = data["episode"].squeeze(-1)[match.float().argmax(-1)]
    assert (source_episode != own).float().mean() > 0.8


def test_real_keeps_goal_and_every_reward_is_recomputed():
    rb = make_buffer("rfaab_1_1_1_1_1")
    batch = rb.sample()
    real = batch[GROUP_KEY] == 0
    data = rb[:]
    assert torch.equal(batch["desired_goal"][real], data["desired_goal"][batch["index"][real]])
    expected = reward_fn(batch["next", "achieved_goal"], batch["desired_goal"])
    assert torch.equal(batch["next", "reward"], expected)
    assert torch.equal(batch["next", "desired_goal"], batch["desired_goal"])
    assert (batch["next", "reward"][batch[GROUP_KEY] == 1] == 0).any()  # future k=0 is always a success


def test_terminal_handling():
    first_visit = make_buffer("future_4", terminate_on_success=True).sample()
    success = first_visit["next", "reward"] == 0
    assert success.any() and torch.equal(first_visit["next", "terminated"], success)
    assert torch.equal(first_visit["next", "done"], success)
    never = make_buffer("future_4").sample()
    assert not never["next", "terminated"].any() and not never["next", "done"].any()


def test_future_only_warmup():
    rb = make_buffer("rfaab_1_4_3_1_1", future_only=True)
    assert (rb.sample()[GROUP_KEY] == 1).all()
    rb.sampler.future_only = False
    assert (rb.sample()[GROUP_KEY] != 1).any()


def test_env_compute_reward_is_used_through_goal_env_reward():
    reward = GoalEnvReward("FetchReach-v4")
    ag, g = torch.randn(64, 3) * 0.05, torch.randn(64, 3) * 0.05
    env = reward._env
    expected = env.compute_reward(ag.numpy(), g.numpy(), None)
    assert np.array_equal(reward(ag, g).squeeze(-1).numpy(), expected.astype(np.float32))


def test_dumps_and_loads_keep_future_only(tmp_path):
    from torchrl_mega.envs import GoalEnvReward
    from torchrl_mega.replay import RFAABSampler

    reward = GoalEnvReward("torchrl_mega/PointMaze-v0")
    sampler = RFAABSampler("rfaab_1_4_3_1_1", reward, future_only=True)
    sampler.dumps(tmp_path / "s")
    fresh = RFAABSampler("rfaab_1_4_3_1_1", reward)
    fresh.loads(tmp_path / "s")
    assert fresh.future_only


# -- mistakes a new user makes: each a one-line error naming what was expected --------------------------
def _maze_buffer(reward, steps=20):
    """Two PointMaze envs (2-D goals, 20-step episodes) rolled out for ``steps`` steps."""
    from torchrl_mega.envs import make_torchrl_goal_env

    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(1_000),
        writer=RFAABWriter(),
        sampler=RFAABSampler("rfaab_1_4_3_1_1", reward),
        batch_size=64,
    )
    env = make_torchrl_goal_env("torchrl_mega/PointMaze-v0", num_envs=2, max_episode_steps=20)
    env.set_seed(0)
    rb.extend(env.rollout(steps, break_when_any_done=False))
    return rb


def test_another_envs_goal_env_reward_is_an_error_at_the_first_sample():
    # FetchReach's compute_reward is a norm over the last dimension: on 2-D maze goals it would give rewards,
    # a quarter of them wrong
    rb = _maze_buffer(GoalEnvReward("FetchReach-v4"))
    with pytest.raises(ValueError, match=r"GoalEnvReward\('FetchReach-v4'\) rewards 3-D goals, got 2-D"):
        rb.sample()


def test_a_reward_fn_of_three_arguments_is_refused_when_built():
    def compute_reward(achieved_goal, goal, info):  # gymnasium's signature
        return reward_fn(achieved_goal, goal)

    with pytest.raises(TypeError, match=r"reward_fn\(achieved_goal, goal, info\) cannot be called as"):
        RFAABSampler("future_4", compute_reward)
    RFAABSampler("future_4", lambda ag, g, info=None: reward_fn(ag, g))  # a defaulted third one is fine


def test_a_reward_fn_returning_numpy_is_an_error_naming_torch():
    rb = _maze_buffer(lambda ag, g: reward_fn(ag, g).numpy())
    with pytest.raises(TypeError, match=r"reward_fn returned a numpy.ndarray, not a torch.Tensor"):
        rb.sample()


def test_the_ratios_left_out_name_the_argument_order():
    with pytest.raises(TypeError, match=r"got a function as its ratios.*RFAABSampler\(\"rfaab_1_4_3_1_1\""):
        RFAABSampler(reward_fn)
    assert RFAABSampler(reward_fn=reward_fn).ratios.name == "rfaab_1_4_3_1_1"


def test_sampling_before_any_episode_ended_says_transitions_wait_for_their_episode():
    rb = _maze_buffer(reward_fn, steps=10)  # 20-step episodes: none has ended
    assert len(rb) == 0 and rb.writer.pending_transitions == 20
    with pytest.raises(RuntimeError, match=r"when the episode ends.*pending_transitions"):
        rb.sample()
