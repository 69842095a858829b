"""The Q cutoff rule: start, window, lowering and raising, bounds, validity, state."""

import pytest
import torch

from torchrl_mega.selection.cutoff import QCutoff, cutoff_floor, pick_with_validity


def window(successes: int, size: int = 10) -> torch.Tensor:
    return torch.tensor([True] * successes + [False] * (size - successes))


def test_floor_formula():
    # -(1 - r^(0.8 T)) / (1 - r), r = min(gamma, 0.99)
    assert cutoff_floor(0.98, 50) == pytest.approx(-(1 - 0.98**40) / 0.02)
    assert cutoff_floor(0.999, 500) == pytest.approx(-(1 - 0.99**400) / 0.01)  # gamma capped at 0.99


def test_starts_at_minus_three_and_updates_only_on_full_windows():
    cutoff = QCutoff(0.98, 50)
    cutoff.observe(torch.tensor([-20.0]))
    assert float(cutoff.value) == -3.0
    cutoff.record(window(9, 9))  # 9 successes: window not full yet
    assert float(cutoff.value) == -3.0
    cutoff.record(torch.tensor([True]))  # 10th: 100% -> lower
    assert float(cutoff.value) == -4.0 and int(cutoff.updates) == 1
    # the window was cleared: 9 failures alone do not raise it
    cutoff.record(window(0, 9))
    assert float(cutoff.value) == -4.0
    cutoff.record(torch.tensor([False]))
    assert float(cutoff.value) == -3.0


@pytest.mark.parametrize(("successes", "change"), [(10, -1), (7, -1), (6, 0), (5, 0), (4, 0), (3, 1), (0, 1)])
def test_thresholds_are_inclusive(successes, change):
    cutoff = QCutoff(0.98, 50)
    cutoff.observe(torch.tensor([-20.0]))
    cutoff.record(window(10))
    cutoff.record(window(10))  # now at -5, room to move both ways
    cutoff.record(window(successes))
    assert float(cutoff.value) == -5.0 + change


def test_never_above_start():
    cutoff = QCutoff(0.98, 50)
    for _ in range(5):
        cutoff.record(window(0))
    assert float(cutoff.value) == -3.0


def test_never_below_absolute_floor():
    cutoff = QCutoff(0.98, 50)
    cutoff.observe(torch.tensor([-1000.0]))  # lowest Q far below the return floor
    for _ in range(100):
        cutoff.record(window(10))
    assert float(cutoff.value) == pytest.approx(cutoff_floor(0.98, 50))


def test_never_below_lowest_candidate_q_seen():
    cutoff = QCutoff(0.98, 50)
    cutoff.observe(torch.tensor([[-4.5, -1.0], [-2.0, -3.5]]))
    cutoff.observe(torch.tensor([-4.0]))  # the running minimum stays -4.5
    for _ in range(5):
        cutoff.record(window(10))
    assert float(cutoff.value) == -4.5
    # a lower Q later lets it go further
    cutoff.observe(torch.tensor([-7.25]))
    cutoff.record(window(10))
    cutoff.record(window(10))
    cutoff.record(window(10))
    assert float(cutoff.value) == -7.25


def test_floor_is_capped_at_start():
    cutoff = QCutoff(0.98, 50)
    cutoff.observe(torch.tensor([-0.5, -1.0]))  # an untrained critic: every Q above -3
    assert cutoff.floor == -3.0
    cutoff.record(window(10))
    assert float(cutoff.value) == -3.0  # lowering never moves the cutoff up


def test_validity_and_all_invalid_rule():
    cutoff = QCutoff(0.98, 50)
    q = torch.tensor([[-5.0, -3.0, -2.0], [-9.0, -8.0, -4.0]])
    valid = cutoff.valid(q)
    assert valid.tolist() == [[False, True, True], [False, False, False]]
    index, none_valid = pick_with_validity(torch.tensor([1, 0]), valid, q)
    assert index.tolist() == [1, 2] and none_valid.tolist() == [False, True]


def test_state_dict_round_trip_with_partial_window():
    cutoff = QCutoff(0.98, 50)
    cutoff.observe(torch.tensor([-12.0]))
    for _ in range(3):
        cutoff.record(window(10))
    cutoff.record(window(4, 4))  # 4 of the next window
    fresh = QCutoff(0.98, 50)
    fresh.load_state_dict(cutoff.state_dict())
    assert float(fresh.value) == -6.0 and fresh.floor == -12.0
    # both finish the same window identically: 4 + 6 successes -> lower
    for c in (cutoff, fresh):
        c.record(window(6, 6))
    assert float(fresh.value) == float(cutoff.value) == -7.0
