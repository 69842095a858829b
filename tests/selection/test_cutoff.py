"""The Q cutoff rule as the reference runs it: a sliding window checked every SELECT round, cleared only
when the cutoff moves; bounds, validity, the all-invalid rules and state."""

import pytest
import torch

from torchrl_mega.selection.cutoff import QCutoff, cutoff_floor, pick_with_validity

FLOOR = cutoff_floor(0.98, 50)


def flags(successes: int, failures: int = 0) -> torch.Tensor:
    return torch.tensor([True] * successes + [False] * failures)


def select_round(cutoff: QCutoff, lowest_q: float, ended: torch.Tensor | None = None) -> float:
    """One step of training: episodes end (recorded), then the SELECT round with its candidates' Q."""
    if ended is not None:
        cutoff.record(ended)
    cutoff.update(torch.tensor([lowest_q, lowest_q + 1.0]))
    return float(cutoff.value)


def test_floor_formula():
    # -(1 - r^(0.8 T)) / (1 - r), r = min(gamma, 0.99)
    assert cutoff_floor(0.98, 50) == pytest.approx(-(1 - 0.98**40) / 0.02)
    assert cutoff_floor(0.999, 500) == pytest.approx(-(1 - 0.99**400) / 0.01)  # gamma capped at 0.99


def test_hand_computed_sequence():
    cutoff = QCutoff(0.98, 50)
    # 10 episodes end; this round's check sees an empty window, then they enter it
    assert select_round(cutoff, -10.0, flags(10)) == -3.0
    # the next round sees a full window, 100%: floor max(F, min(-10, -3)) = -10, lower, clear
    assert select_round(cutoff, -10.0) == -4.0 and cutoff.floor == -10.0 and cutoff.successes == []
    assert select_round(cutoff, -10.0, flags(7, 3)) == -4.0  # enters the window
    assert select_round(cutoff, -10.0) == -5.0  # 70% is ">= 70%": lower, clear
    assert select_round(cutoff, -10.0, flags(5, 5)) == -5.0
    assert select_round(cutoff, -10.0) == -5.0  # 50%: no change, the window is KEPT
    assert cutoff.successes == [True] * 5 + [False] * 5
    # three more failures slide the window: the three oldest successes drop out -> 2 of 10
    assert select_round(cutoff, -10.0, flags(0, 3)) == -5.0  # this round still checked the 50% window
    assert cutoff.successes == [True] * 2 + [False] * 8
    # 20% raises by 1; this round's lowest Q (-2) does not lift the floor (a running minimum)
    assert select_round(cutoff, -2.0) == -4.0 and cutoff.floor == -10.0 and cutoff.successes == []
    assert int(cutoff.updates) == 3


def test_window_slides_every_round_once_full():
    # today's earlier rule cleared the window every 10 episodes; the reference keeps sliding it, so one
    # episode can tip the rate in the very next round
    cutoff = QCutoff(0.98, 50)
    select_round(cutoff, -10.0, flags(6, 4))  # 60%: inside the band
    assert select_round(cutoff, -10.0) == -3.0
    assert select_round(cutoff, -10.0, flags(0, 1)) == -3.0  # checked at 60%, then slides: F,F,F,F,F + 5T
    select_round(cutoff, -10.0, flags(0, 1))
    select_round(cutoff, -10.0, flags(0, 1))  # window now T,T,T,F,F,F,F,F,F,F: 30%
    assert select_round(cutoff, -10.0) == -3.0  # raising stops at -3, but the window is cleared
    assert cutoff.successes == []


@pytest.mark.parametrize(("successes", "change"), [(10, -1), (7, -1), (6, 0), (5, 0), (4, 0), (3, 1), (0, 1)])
def test_thresholds_are_inclusive(successes, change):
    cutoff = QCutoff(0.98, 50)
    for _ in range(2):
        select_round(cutoff, -20.0, flags(10))
        select_round(cutoff, -20.0)  # lower by 1 each time: -5, room to move both ways
    select_round(cutoff, -20.0, flags(successes, 10 - successes))
    assert select_round(cutoff, -20.0) == -5.0 + change


def test_never_above_start():
    cutoff = QCutoff(0.98, 50)
    for _ in range(5):
        select_round(cutoff, -20.0, flags(0, 10))
        select_round(cutoff, -20.0)
    assert float(cutoff.value) == -3.0


def test_never_below_absolute_floor():
    cutoff = QCutoff(0.98, 50)
    for _ in range(60):
        select_round(cutoff, -1000.0, flags(10))  # lowest Q far below the return floor
        select_round(cutoff, -1000.0)
    assert float(cutoff.value) == pytest.approx(FLOOR) and cutoff.floor == pytest.approx(FLOOR)


def test_never_below_lowest_candidate_q_of_full_window_rounds():
    cutoff = QCutoff(0.98, 50)
    select_round(cutoff, -30.0, flags(10))  # the window is not full in this round: its Q is not looked at
    for _ in range(5):
        select_round(cutoff, -4.5)
        select_round(cutoff, -4.5, flags(10))
    assert float(cutoff.value) == -4.5
    select_round(cutoff, -7.25)
    select_round(cutoff, -7.25, flags(10))
    select_round(cutoff, -7.25)
    select_round(cutoff, -7.25, flags(10))
    select_round(cutoff, -7.25)
    assert float(cutoff.value) == -7.25


def test_floor_never_above_start():
    cutoff = QCutoff(0.98, 50)
    select_round(cutoff, -0.5, flags(10))  # an untrained critic: every Q above -3
    assert select_round(cutoff, -0.5) == -3.0 and cutoff.floor == -3.0  # lowering never moves it up


def test_validity_and_all_invalid_rules():
    cutoff = QCutoff(0.98, 50)
    q = torch.tensor([[-5.0, -3.0, -2.0], [-9.0, -8.0, -4.0]])
    valid = cutoff.valid(q)
    assert valid.tolist() == [[False, True, True], [False, False, False]]
    index, none_valid = pick_with_validity(torch.tensor([1, 0]), valid, q)
    assert index.tolist() == [1, 2] and none_valid.tolist() == [False, True]
    # sampling selectors: in proportion to |Q| (the hardest favoured): counts ~ 9 : 8 : 4
    torch.manual_seed(0)
    q_all = q[1:].expand(30_000, 3)
    picks, _ = pick_with_validity(
        torch.zeros(30_000, dtype=torch.long), valid[1:].expand(30_000, 3), q_all, "sample_abs_q"
    )
    share = torch.bincount(picks, minlength=3).double() / 30_000
    assert torch.allclose(share, torch.tensor([9.0, 8.0, 4.0], dtype=torch.float64) / 21, atol=0.01)
    with pytest.raises(ValueError, match="rule"):
        pick_with_validity(index, valid, q, "lowest")


def test_state_dict_round_trip_with_window_and_pending_episodes():
    cutoff = QCutoff(0.98, 50)
    select_round(cutoff, -12.0, flags(10))
    select_round(cutoff, -12.0)  # -4, floor -12
    select_round(cutoff, -12.0, flags(4))  # 4 in the window
    cutoff.record(flags(3))  # 3 waiting for the next round
    fresh = QCutoff(0.98, 50)
    fresh.load_state_dict(cutoff.state_dict())
    assert float(fresh.value) == -4.0 and fresh.floor == -12.0
    assert fresh.successes == cutoff.successes == [True] * 4
    for c in (cutoff, fresh):
        select_round(c, -12.0, flags(3))  # 4 + 3 + 3 = 10 successes
        select_round(c, -12.0)
    assert float(fresh.value) == float(cutoff.value) == -5.0
