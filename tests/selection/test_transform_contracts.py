"""GoalSelectionTransform keeps TorchRL's transform contracts (state specs, out_keys, the parent's reset
keys), refuses the placements where its selector would be a copy (inside sub-envs, sent to another process),
and a density selector without upkeep warns."""

from __future__ import annotations

import pickle
import warnings
from functools import partial
from multiprocessing.context import set_spawning_popen
from multiprocessing.reduction import ForkingPickler

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_mega.density import KDEDensity
from torchrl_mega.envs import BatchedPointMazeEnv, make_torchrl_goal_env
from torchrl_mega.selection import (
    AchievedSelector,
    EnvGoalSelector,
    GoalSelectionTransform,
    GoalSelector,
    GoExploreTransform,
    MEGASelector,
    ReplayDensity,
)

from .conftest import ENV_ID, make_train_env

STATE = ("desired_goal", "env_goal", "goal_reached_count", "intrinsic_success", "goal_reached")
PLACEMENT = "append it to the batched env"


class Offset(GoalSelector):
    """The start's achieved goal shifted by 3 (never the env's goal); records the batch of every call."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[int] = []
        self.ended = 0

    def select(self, observation, desired_goal, achieved_goal, **_):
        self.calls.append(observation.shape[0])
        return achieved_goal + 3.0

    def episode_end(self, intrinsic_success, start_observation=None, behavioural_goal=None):
        self.ended += intrinsic_success.numel()


def batched_env(reward_fn, n: int = 3, selector: GoalSelector | None = None) -> TransformedEnv:
    env = BatchedPointMazeEnv(n, max_episode_steps=4, seed=0)
    return TransformedEnv(env, GoalSelectionTransform(selector or Offset(), reward_fn))


# -- TorchRL's contracts -----------------------------------------------------------------------------------
def test_per_env_state_is_in_the_state_spec_and_every_written_key_in_out_keys(reward_fn):
    env = batched_env(reward_fn)
    assert set(STATE) <= set(env.full_state_spec.keys(True, True))
    assert set(STATE) <= set(env.full_observation_spec.keys(True, True))
    assert set(env.transform.out_keys) == set(STATE)
    assert env.transform.reset_key == env.reset_keys[0] == "_reset"  # the parent's, not a literal


def test_partial_reset_hands_the_previous_state_to_the_transform(reward_fn):
    # TransformedEnv._reset itself (no EnvBase.reset merge afterwards): the rows that are not reset must keep
    # their goal, env goal and counters, which only reach the transform through the state spec
    env = batched_env(reward_fn)
    td = env.reset()
    old = td.clone()
    old["goal_reached_count"] = torch.tensor([[5], [6], [7]])
    old["intrinsic_success"] = torch.ones(3, 1, dtype=torch.bool)
    old["goal_reached"] = torch.ones(3, 1, dtype=torch.bool)
    old["_reset"] = torch.tensor([[True], [False], [True]])
    out = env._reset(old.clone())
    kept, fresh = 1, [0, 2]
    for key in STATE:
        assert torch.equal(out[key][kept], old[key][kept]), key
    assert out["goal_reached_count"][fresh].eq(0).all() and not out["intrinsic_success"][fresh].any()
    assert env.transform.selector.calls == [3, 2]  # first reset: all envs; then only the two reset ones
    env_goal = out["env_goal"][fresh]
    assert torch.allclose(out["desired_goal"][fresh], out["achieved_goal"][fresh] + 3.0)
    assert not torch.allclose(env_goal, old["env_goal"][fresh])  # the reset envs drew new goals


@pytest.mark.parametrize("batched", [False, True], ids=["SerialEnv", "BatchedPointMazeEnv"])
def test_check_env_specs_with_go_explore(reward_fn, batched):
    if batched:
        env = batched_env(reward_fn, n=2)
        env.append_transform(GoExploreTransform(0.1))
    else:  # episodes of 2 and 3 steps: partial resets inside the spec check's rollout
        env = make_train_env(Offset(), reward_fn, (2, 3), transforms=[GoExploreTransform(0.1)])
    check_env_specs(env)
    td = env.rollout(7, break_when_any_done=False)
    assert td["next", "done"].any(-1).any() and td["goal_reached_count"].shape == (2, 7, 1)


# -- ParallelEnv ----------------------------------------------------------------------------------------
def _sub_env() -> TransformedEnv:
    return make_torchrl_goal_env(ENV_ID, max_episode_steps=3)


def _sub_env_with_transform(selector: GoalSelector, reward_fn) -> TransformedEnv:
    return TransformedEnv(_sub_env(), GoalSelectionTransform(selector, reward_fn))


def test_appended_to_a_parallel_env_it_selects_in_the_training_process(reward_fn):
    selector = Offset()
    env = TransformedEnv(ParallelEnv(2, _sub_env), GoalSelectionTransform(selector, reward_fn))
    try:
        td = env.rollout(6, break_when_any_done=False)  # both envs reset after steps 3 (and 6)
    finally:
        env.close()
    assert selector.calls == [2, 2] and selector.ended == 4  # this process's selector saw every episode
    goal, start = td["desired_goal"], td["achieved_goal"]
    assert torch.allclose(goal[:, [0, 3]], start[:, [0, 3]] + 3.0)
    assert torch.equal(goal[:, :3], goal[:, :1].expand(-1, 3, -1))  # fixed for the episode


def _refused(make) -> str:
    with pytest.raises(RuntimeError) as err:
        make()
    return str(err.value)


def test_inside_the_workers_it_is_refused_when_the_batched_env_is_made(reward_fn):
    # An empty buffer would otherwise fail at the first reset with TorchRL's "Cowardly refusing to share a
    # storage" (the selector pickled into each worker); a filled one would silently select from copies.
    selector = AchievedSelector(TensorDictReplayBuffer(storage=LazyTensorStorage(10)))
    makers = {
        "ParallelEnv, partial": lambda: ParallelEnv(2, partial(_sub_env_with_transform, selector, reward_fn)),
        "ParallelEnv, lambda": lambda: ParallelEnv(2, lambda: _sub_env_with_transform(selector, reward_fn)),
        "SerialEnv": lambda: SerialEnv(2, partial(_sub_env_with_transform, selector, reward_fn)),
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TorchRL's advice about lambdas and nested TransformedEnvs
        for name, make in makers.items():
            message = _refused(make)
            assert PLACEMENT in message and "TransformedEnv(ParallelEnv(" in message, name
            assert "\n" not in message


def test_it_refuses_to_be_pickled_into_a_new_process(reward_fn):
    transform = GoalSelectionTransform(EnvGoalSelector(), reward_fn)
    set_spawning_popen(object())  # what multiprocessing does while it pickles a new process's arguments
    try:
        message = _refused(lambda: ForkingPickler.dumps(transform))
    finally:
        set_spawning_popen(None)
    assert "cannot be sent to another process" in message and "TransformedEnv(ParallelEnv(" in message
    # copies within the process (TorchRL's clone, plain pickling) still work
    assert isinstance(transform.clone(), GoalSelectionTransform)
    assert isinstance(pickle.loads(pickle.dumps(transform)), GoalSelectionTransform)


def _mega_rollout(batched: bool, reward_fn) -> tuple[TransformedEnv, TensorDict]:
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1_000))
    selector = MEGASelector(rb, density=ReplayDensity(KDEDensity(), rb), num_candidates=10)
    make = partial(make_torchrl_goal_env, ENV_ID, max_episode_steps=10)
    env = (SerialEnv(1, make) if batched else make()).append_transform(
        GoalSelectionTransform(selector, reward_fn)
    )
    env.set_seed(0)
    torch.manual_seed(0)
    move = lambda td: td.set("action", torch.sin(7 * td["observation"]))  # noqa: E731
    return env, env.rollout(35, move, break_when_any_done=False)


def test_on_an_unbatched_env_it_selects_as_for_a_batch_of_one(reward_fn):
    # One env without a batch dimension (make_torchrl_goal_env(env_id)): every reset selects for it, as a
    # SerialEnv of one would (it used to crash at the second reset with a broadcast error)
    env, td = _mega_rollout(False, reward_fn)
    assert td.batch_size == (35,)
    check_env_specs(env)
    one = _mega_rollout(True, reward_fn)[1].squeeze(0)
    for key in (*STATE, ("next", "reward"), ("next", "goal_reached_count")):
        assert torch.equal(td[key], one[key]), key
    goal = td["desired_goal"]
    assert torch.equal(goal[10:20], goal[10:11].expand(10, -1))  # fixed for the episode
    assert bool((td["next", "achieved_goal"][:10] == goal[10]).all(-1).any())  # MEGA: a goal just achieved
    assert not torch.equal(goal[10], td["env_goal"][10])


def test_swapped_arguments_name_the_order(reward_fn):
    with pytest.raises(TypeError, match=r"selector is a GoalEnvReward.*swapped: pass the GoalSelector first"):
        GoalSelectionTransform(reward_fn, EnvGoalSelector())


# -- upkeep ---------------------------------------------------------------------------------------------
def _goals(n: int) -> TensorDict:
    return TensorDict({("next", "achieved_goal"): torch.randn(n, 2)}, [n])


def _mega(stored: int) -> tuple[MEGASelector, TensorDictReplayBuffer]:
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(20_000))
    rb.extend(_goals(stored))
    density = ReplayDensity(KDEDensity(), rb, fit_samples=200)
    return MEGASelector(rb, density=density, num_candidates=10), rb


def _select(selector: MEGASelector) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        selector.select(torch.zeros(1, 2), torch.zeros(1, 2), torch.zeros(1, 2))
    return [str(w.message) for w in caught]


def test_a_density_never_refitted_while_the_buffer_grows_warns_once():
    selector, rb = _mega(200)
    assert _select(selector) == []  # the forced first fit, on the first 200 goals
    rb.extend(_goals(1_799))
    assert _select(selector) == []  # under ten-fold
    rb.extend(_goals(1))
    (message,) = _select(selector)  # ten-fold: 2,000 goals, not 10,200
    assert "selector.optimization_step(step)" in message and "200 goals" in message
    assert _select(selector) == []  # once
    small, rb = _mega(20)
    _select(small)
    rb.extend(_goals(979))
    assert _select(small) == []  # fifty-fold, but under 1,000 goals
    rb.extend(_goals(1))
    assert len(_select(small)) == 1


def test_a_refit_not_yet_due_does_not_warn():
    selector, rb = _mega(200)
    selector.density.fit_every = 1_000
    _select(selector)
    for step in range(1, 4):  # the loop calls optimization_step; the cadence has not come yet
        rb.extend(_goals(1_000))
        selector.optimization_step(step)
    assert _select(selector) == []


def test_upkeep_or_a_resumed_model_does_not_warn():
    selector, rb = _mega(500)
    _select(selector)
    rb.extend(_goals(9_500))
    selector.optimization_step(1)  # refits on what is stored now
    assert _select(selector) == []
    # a model loaded from a checkpoint counts the buffer's growth from the load
    resumed, _ = _mega(10_000)
    resumed.load_state_dict(selector.state_dict())
    assert resumed.density.fitted and _select(resumed) == []
