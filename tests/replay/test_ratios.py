import pytest

from torchrl_mega.replay import RFAABRatios


def test_parse_rfaab_and_future():
    assert RFAABRatios.parse("rfaab_1_4_3_1_1").probs() == pytest.approx((0.1, 0.4, 0.3, 0.1, 0.1))
    assert RFAABRatios.parse("future_4") == RFAABRatios.parse("rfaab_1_4_0_0_0")
    assert RFAABRatios.parse("real").as_tuple() == (1, 0, 0, 0, 0)
    assert RFAABRatios.parse("rfaab_0_3_1_1_0.5").behavioural == 0.5
    assert RFAABRatios.parse("rfaab_1_5_2_1_1").name == "rfaab_1_5_2_1_1"


@pytest.mark.parametrize(
    "bad",
    [
        "rfaab_1_4_3_1",
        "rfaab_1_4_3_1_1_1",
        "rfaab_a_4_3_1_1",
        "future",
        "her",
        "rfaab_0_0_0_0_0",
        "rfaab-1_4_3_1_1",
    ],
)
def test_malformed_names_give_one_clear_line(bad):
    with pytest.raises(ValueError) as err:
        RFAABRatios.parse(bad)
    message = str(err.value)
    assert "\n" not in message and bad in message and "rfaab_1_4_3_1_1" in message


def test_negative_ratios_rejected():
    with pytest.raises(ValueError):
        RFAABRatios(1, -1, 0, 0, 0)
