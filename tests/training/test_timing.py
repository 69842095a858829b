"""PhaseTimer: per-phase wall-time shares for train.py's step-time breakdown."""

import time

import pytest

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
