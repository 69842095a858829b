import pytest

from torchrl_mega.training import Cadence, OptimizationSchedule


@pytest.mark.parametrize("every,batch", [(1, 4), (4, 3), (10, 4), (2, 7)])
def test_one_step_every_n_env_steps_counted_across_envs(every, batch):
    schedule = OptimizationSchedule(every, min_buffer=0)
    steps = sum(schedule.steps_for(batch, buffer_size=10) for _ in range(1000))
    assert steps == (1000 * batch) // every


def test_nothing_before_min_buffer():
    schedule = OptimizationSchedule(1, min_buffer=2500)
    assert schedule.steps_for(100, buffer_size=2499) == 0
    assert schedule.steps_for(100, buffer_size=2500) == 100


def test_state_round_trip_keeps_credit():
    schedule = OptimizationSchedule(4, min_buffer=0)
    schedule.steps_for(3, 10)
    other = OptimizationSchedule(4, min_buffer=0)
    other.load_state_dict(schedule.state_dict())
    assert other.steps_for(1, 10) == 1


def test_cadence():
    c = Cadence(5000)
    assert [c.due(s) for s in (4999, 5000, 5004, 9999, 12000)] == [False, True, False, False, True]
    assert c.next_at == 15000
    assert not Cadence(0).due(10**9)
