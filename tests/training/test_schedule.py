import pytest

from torchrl_mega.selection.selectors import on_cadence
from torchrl_mega.training import Cadence, OptimizationSchedule


@pytest.mark.parametrize("every,batch", [(1, 4), (4, 3), (10, 4), (2, 7)])
def test_one_call_every_n_env_steps_counted_across_envs(every, batch):
    schedule = OptimizationSchedule(every, min_buffer=0)
    calls = sum(schedule.calls_for(batch) for _ in range(1000))
    assert calls == (1000 * batch) // every == schedule.calls


def test_calls_from_the_first_env_step_updates_only_after_min_buffer():
    # The reference calls its optimisation hook from env step 1 (density refits, OMEGA's KL, GoalDisc run
    # during the warm-up); only the agent's update waits for min_buffer stored transitions.
    schedule = OptimizationSchedule(2, min_buffer=2500)
    assert schedule.calls_for(4) == 2 and schedule.calls == 2
    assert not schedule.updates(buffer_size=2499) and schedule.updates(buffer_size=2500)


def test_a_cadence_fires_at_multiples_of_its_period():
    # call k, 2k, ...: the reference's `step % k == 0` with its calls counted from 1
    assert [s for s in range(1, 12) if on_cadence(s, 5)] == [5, 10]
    assert [s for s in range(1, 4) if on_cadence(s, 1)] == [1, 2, 3]


def test_state_round_trip_keeps_credit_and_calls():
    schedule = OptimizationSchedule(4, min_buffer=0)
    schedule.calls_for(7)
    other = OptimizationSchedule(4, min_buffer=0)
    other.load_state_dict(schedule.state_dict())
    assert other.calls == 1 and other.calls_for(1) == 1 and other.calls == 2
    old = OptimizationSchedule(4)
    old.load_state_dict({"credit": 3})  # a checkpoint from before calls were counted
    assert old.calls == 0 and old.calls_for(1) == 1


def test_cadence():
    c = Cadence(5000)
    assert [c.due(s) for s in (4999, 5000, 5004, 9999, 12000)] == [False, True, False, False, True]
    assert c.next_at == 15000
    assert not Cadence(0).due(10**9)
