"""GoalSelectionTransform in a SerialEnv of PointMaze envs with different episode lengths (partial resets)."""

import torch
from torchrl.envs.utils import check_env_specs

from torchrl_mega.selection import GoalSelector, GoExploreTransform

from .conftest import make_train_env

LENGTHS = (3, 4, 5)
STEPS = 20


class ScriptedSelector(GoalSelector):
    """Row ``i`` of call ``k`` gets its start position (reached by standing still) if ``i + k`` is even, else
    the start shifted by 3 (never reached by standing still). Records every call and every episode end."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[int] = []
        self.ended: list[tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]] = []

    def select(self, observation, desired_goal, achieved_goal):
        k = len(self.calls)
        self.calls.append(observation.shape[0])
        offset = 3.0 * ((torch.arange(observation.shape[0]) + k) % 2).unsqueeze(-1)
        return achieved_goal + offset

    def episode_end(self, intrinsic_success, start_observation=None, behavioural_goal=None):
        self.ended.append((intrinsic_success.clone(), start_observation.clone(), behavioural_goal.clone()))


def stand_still(td):
    return td.set("action", torch.zeros(*td.batch_size, 2))


def rollout(reward_fn, go_explore=True):
    selector = ScriptedSelector()
    env = make_train_env(
        selector, reward_fn, LENGTHS, transforms=[GoExploreTransform(0.1)] if go_explore else []
    )
    env.set_seed(0)
    return env, selector, env.rollout(STEPS, stand_still, break_when_any_done=False)


def segments(done_row):
    ends = done_row.nonzero().squeeze(-1).tolist()
    starts = [0] + [e + 1 for e in ends[:-1]]
    return list(zip(starts, ends, strict=True))


def test_specs(reward_fn):
    env, _, _ = rollout(reward_fn)
    check_env_specs(env)


def test_only_resetting_envs_get_new_goals(reward_fn):
    _, selector, td = rollout(reward_fn)
    done = td["next", "done"].squeeze(-1)  # [3, STEPS]
    # rollout does not reset after its last step
    per_step = [int(done[:, t].sum()) for t in range(STEPS - 1) if done[:, t].any()]
    # the first reset selects for all three envs, then each reset only for the envs whose episode ended
    assert selector.calls == [3, *per_step]
    assert 2 in per_step  # envs 0 and 1 end together at step 12: one call with both rows
    assert max(per_step) < 3


def test_goals_stick_and_tracking_follows_them(reward_fn):
    _, selector, td = rollout(reward_fn)
    done = td["next", "done"].squeeze(-1)
    seen = {0: 0, 3: 0}
    for env in range(3):
        for s, e in segments(done[env]):
            goal = td["desired_goal"][env, s : e + 1]
            assert bool((goal == goal[0]).all()), "the behavioural goal changed inside an episode"
            assert bool((td["next", "desired_goal"][env, s : e + 1] == goal[0]).all())
            env_goal = td["env_goal"][env, s : e + 1]
            assert bool((env_goal == env_goal[0]).all()) and bool(
                (td["next", "env_goal"][env, s : e + 1] == env_goal).all()
            )
            assert bool(((env_goal[0] > 8.4) & (env_goal[0] < 9.6)).all()), "env_goal is not PointMaze's goal"
            offset = round(float((goal[0] - td["achieved_goal"][env, s]).abs().max()), 4)
            assert offset in seen
            seen[offset] += 1
            reached = offset == 0
            length = e - s + 1
            count = td["next", "goal_reached_count"][env, s : e + 1].squeeze(-1)
            # the reference counts no achievement on the step that ends the episode
            expected = torch.arange(1, length + 1).clamp_max(length - 1) if reached else torch.zeros(length)
            assert count.tolist() == expected.long().tolist()
            assert td["goal_reached_count"][env, s].item() == 0  # reset at episode start
            assert bool((td["next", "goal_reached"][env, s : e + 1] == reached).all())
            assert td["next", "intrinsic_success"][env, e].item() == reached
            # go-explore: bonus = 0.1 * count, 0 at the first step of each episode
            bonus = td["epsilon_bonus"][env, s : e + 1].squeeze(-1)
            root_count = td["goal_reached_count"][env, s : e + 1].squeeze(-1).float()
            assert torch.allclose(bonus, 0.1 * root_count) and bonus[0].item() == 0.0
            assert torch.allclose(
                td["next", "epsilon_bonus"][env, s : e + 1].squeeze(-1), 0.1 * count.float()
            )
    assert seen[0] > 0 and seen[3] > 0  # both kinds of goals occurred


def test_episode_end_gets_success_start_and_goal(reward_fn):
    _, selector, td = rollout(reward_fn, go_explore=False)
    done = td["next", "done"].squeeze(-1)
    expected = []
    for t in range(STEPS):
        for env in done[:, t].nonzero().squeeze(-1).tolist():
            s = max(s for s, e in segments(done[env]) if e == t)
            expected.append(
                (
                    td["next", "intrinsic_success"][env, t].item(),
                    td["observation"][env, s],
                    td["desired_goal"][env, t],
                )
            )
    got = [
        (bool(f), o, g)
        for flags, obs, goals in selector.ended
        for f, o, g in zip(flags, obs, goals, strict=True)
    ]
    assert len(got) == len(expected) == int(done.sum())
    for (f1, o1, g1), (f2, o2, g2) in zip(got, expected, strict=True):
        assert f1 == f2 and torch.equal(o1, o2) and torch.equal(g1, g2)


class RecordingSelector(ScriptedSelector):
    """ScriptedSelector that also records the just-ended episodes it is handed."""

    def __init__(self) -> None:
        super().__init__()
        self.recent: list[tuple[torch.Tensor | None, torch.Tensor | None]] = []

    def select(self, observation, desired_goal, achieved_goal, *, recent=None, recent_lengths=None):
        self.recent.append((recent, recent_lengths))
        return super().select(observation, desired_goal, achieved_goal)


def test_reset_hands_every_episode_that_just_ended_to_the_selector(reward_fn):
    # One pool shared by the resetting envs: every episode that ended on this step, in any env, in env order.
    selector = RecordingSelector()
    env = make_train_env(selector, reward_fn, LENGTHS)
    env.set_seed(0)
    td = env.rollout(STEPS, stand_still, break_when_any_done=False)
    done = td["next", "done"].squeeze(-1)
    assert selector.recent[0] == (None, None)  # the first reset: no episode has ended yet
    call = 1
    for t in range(STEPS - 1):
        ended = done[:, t].nonzero().squeeze(-1).tolist()
        if not ended:
            continue
        recent, lengths = selector.recent[call]
        call += 1
        episodes = []
        for env_index in ended:
            s = max(s for s, e in segments(done[env_index]) if e == t)
            episodes.append(td["next", "achieved_goal"][env_index, s : t + 1])
        pool = torch.cat(episodes)
        assert recent.shape[0] == 1 and lengths.tolist() == [pool.shape[0]]
        assert torch.equal(recent[0, : pool.shape[0]], pool)
    assert call == len(selector.recent)


def test_every_env_draws_candidates_from_all_episodes_that_ended_together(reward_fn):
    # Fixed-length episodes end together in every env: each env's candidates must come from all of them
    # (the reference stores every ended episode before selecting any env's next goal), not only its own.
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from torchrl_mega.selection import AchievedSelector

    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100))  # empty: the pool is the ended episodes
    selector = AchievedSelector(rb, num_candidates=300)
    env = make_train_env(selector, reward_fn, (4, 4, 4))
    env.set_seed(0)
    direction = torch.tensor([[0.5, 0.0], [0.0, 0.5], [-0.5, -0.5]])  # each env walks its own way
    td = env.rollout(8, lambda td: td.set("action", direction), break_when_any_done=False)
    assert bool(td["next", "done"][:, 3].all())  # all three episodes ended at step 4, then the envs reset
    episodes = td["next", "achieved_goal"][:, :4]  # [3 envs, 4 steps, 2]
    candidates = selector.last.goals  # [3 envs, 300, 2], drawn at that reset
    for row in range(3):
        owner = (candidates[row, :, None, None] == episodes[None]).all(-1).any(-1)  # [300, 3 episodes]
        assert bool(owner.any(-1).all())  # every candidate is an achieved goal of one of the episodes
        assert owner.any(0).tolist() == [True, True, True]  # and every env's episode is in every pool


def test_three_argument_selectors_still_work(reward_fn):
    _, selector, td = rollout(reward_fn)  # ScriptedSelector.select takes no recent goals
    assert len(selector.calls) > 1


def test_mega_through_the_transform_picks_from_the_episodes_that_just_ended(reward_fn):
    # The buffer only holds goals far from the start; the first 5-step episodes stay near the start and are
    # not stored yet when the envs reset. MEGA must pick the next goals from those episodes.
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from torchrl_mega.density import KDEDensity
    from torchrl_mega.selection import MEGASelector, ReplayDensity

    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    rb.extend(TensorDict({("next", "achieved_goal"): 6.0 + 0.1 * torch.rand(20, 2)}, [20]))
    selector = MEGASelector(rb, density=ReplayDensity(KDEDensity(), rb, fit_samples=500))
    env = make_train_env(selector, reward_fn, (5, 5))
    env.set_seed(0)
    td = env.rollout(6, break_when_any_done=False)  # random actions; both envs reset after step 5
    episodes = td["next", "achieved_goal"][:, :5].reshape(-1, 2)  # both envs' ended episodes: one frontier
    new_goals = td["desired_goal"][:, 5]
    for i in range(2):
        assert bool((episodes == new_goals[i]).all(-1).any()), "MEGA did not pick from the frontier"


def test_achievement_on_the_last_step_does_not_count(reward_fn):
    # goal = the start shifted by (0.5, 0): standing still never reaches it; one step of +0.5 on the last
    # step reaches it just as the episode ends -> no intrinsic success, no go-explore count
    class Shifted(GoalSelector):
        def __init__(self):
            super().__init__()
            self.ends = []

        def select(self, observation, desired_goal, achieved_goal, **_):
            return achieved_goal + torch.tensor([0.5, 0.0])

        def episode_end(
            self, intrinsic_success, start_observation=None, behavioural_goal=None, achieved=None
        ):
            self.ends.append((intrinsic_success.tolist(), achieved.tolist()))

    selector = Shifted()
    env = make_train_env(selector, reward_fn, (3, 3))
    env.set_seed(0)
    td = env.reset()
    actions = [torch.zeros(2, 2), torch.zeros(2, 2), torch.tensor([[0.5, 0.0], [0.0, 0.0]])]
    out = []
    for a in actions:
        td = env.step(td.set("action", a))
        out.append(td["next"].clone())
        td = env.step_mdp(td)
    last = out[-1]
    assert bool(last["goal_reached"][0]) and bool(last["done"][0])  # reached, on the episode's last step
    assert not bool(last["intrinsic_success"][0]) and int(last["goal_reached_count"][0]) == 0
    # a selector that asks for it (GoalDisc's target) still learns that the goal was reached at some step
    assert selector.ends == [([False, False], [True, False])]
