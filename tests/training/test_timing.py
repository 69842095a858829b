"""PhaseTimer: per-phase wall-time shares for train.py's step-time breakdown."""

import time

import pytest
from torchrl.envs import TransformedEnv

from torchrl_mega.envs import BatchedPointMazeEnv, GoalEnvReward
from torchrl_mega.selection import GoalSelectionTransform, GoalSelector
from torchrl_mega.training import PhaseTimer, RunProgress


def test_shares_add_up_and_follow_the_time_spent():
    timer = PhaseTimer()
    for _ in timer.timed(range(2), "env"):
        with timer.phase("optimisation"):
            time.sleep(0.03)
        time.sleep(0.01)  # untimed: "other"
    out = timer.flush(env_steps=2)
    shares = {k[len("time_share_") :]: v for k, v in out.items() if k.startswith("time_share_")}
    assert sum(shares.values()) == pytest.approx(1.0, abs=1e-6)
    assert shares["optimisation"] > 0.5 and shares["other"] > 0.1
    assert out["time_ms_per_env_step"] > 30  # 2 steps of ~40 ms


def test_nested_phase_is_moved_out_of_its_parent():
    spent = {"s": 0.0}

    def env_step():
        time.sleep(0.02)
        t = time.perf_counter()
        time.sleep(0.02)  # the part measured by the nested code itself
        spent["s"] += time.perf_counter() - t
        return 1

    timer = PhaseTimer(nested={"selection": ("env", lambda: spent["s"])})
    for _ in timer.timed((env_step() for _ in range(3)), "env"):
        pass
    out = timer.flush(env_steps=3)
    assert out["time_share_selection"] == pytest.approx(out["time_share_env"], rel=0.5)
    # the next interval only counts what was spent since this flush
    assert timer.flush(env_steps=3)["time_share_selection"] == 0.0


def test_interval_steps_count_from_the_last_flush_or_resume():
    timer = PhaseTimer(env_steps=1000)
    time.sleep(0.01)
    first = timer.flush(env_steps=1010)["time_ms_per_env_step"]
    assert 0.5 < first < 50  # ~10 ms over 10 steps, not over 1010
    time.sleep(0.01)
    assert timer.flush(env_steps=1020)["time_ms_per_env_step"] > 0.5


def test_disabled_timer_is_silent():
    timer = PhaseTimer(enabled=False)
    assert list(timer.timed([1, 2, 3], "env")) == [1, 2, 3]
    with timer.phase("x"):
        pass
    assert timer.flush(env_steps=3) == {}


def test_run_progress_books_tests_and_their_mean():
    progress = RunProgress()
    for success in (0.0, 0.5, 1.0, 0.5):
        progress.record_test(success)
    assert (progress.last_test_success, progress.best_test_success) == (0.5, 1.0)
    assert progress.mean_test_success == pytest.approx(0.5)
    restored = RunProgress()
    restored.load_state_dict(progress.state_dict())
    assert restored.mean_test_success == pytest.approx(0.5) and restored.evaluations == 4


class _SlowSelector(GoalSelector):
    """The env's goals, after 10 ms: the selection time to be found."""

    def select(self, observation, desired_goal, achieved_goal, **_):
        time.sleep(0.01)
        return desired_goal


def test_selection_is_timed_from_outside_the_transform():
    env = TransformedEnv(
        BatchedPointMazeEnv(2, max_episode_steps=2, seed=0),
        GoalSelectionTransform(_SlowSelector(), GoalEnvReward("torchrl_mega/PointMaze-v0")),
    )
    selector = env.transform.selector
    assert not hasattr(env.transform, "select_seconds")  # the component measures nothing itself
    timer = PhaseTimer()
    remove = timer.time_calls(selector, "select", "selection", inside="env")
    with timer.phase("env"):
        env.rollout(6, break_when_any_done=False)  # resets at the start and after steps 2 and 4: 3 selections
    shares = timer.flush(env_steps=12)
    wall = shares["time_ms_per_env_step"] * 12 / 1000
    assert shares["time_share_selection"] * wall == pytest.approx(0.03, abs=0.02)
    assert shares["time_share_env"] + shares["time_share_selection"] + shares["time_share_other"] == (
        pytest.approx(1.0)
    )
    assert timer.flush(env_steps=12)["time_share_selection"] == 0.0  # counted once
    remove()
    assert "select" not in vars(selector)
    # a disabled timer leaves the selector alone and reads no counters
    assert PhaseTimer(enabled=False).time_calls(selector, "select", "selection", inside="env")() is None
    assert "select" not in vars(selector)
    PhaseTimer(enabled=False, nested={"x": ("env", lambda: 1 / 0)})
