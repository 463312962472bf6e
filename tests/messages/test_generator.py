import pytest

from tls_assist.config import MessagesConfig
from tls_assist.messages import PHRASE_BANKS, MessageGenerator
from tls_assist.types import LIGHT_STATES, SIGN_CLASSES


@pytest.mark.parametrize(
    "bank, light, sign, expected",
    [
        ("paper", "red", "none", "Red light ahead, stop the vehicle!"),
        ("paper", "none", "speed_30", "Limit speed to 30 km/h."),
        ("paper", "none", "speed_90", "Limit speed to 90 km/h."),
        ("paper", "red", "speed_60", "Red light ahead, stop the vehicle! Limit speed to 60 km/h."),
        ("paper", "none", "none", ""),
        ("paper", "green", "stop", "Green light ahead, proceed with caution. Stop sign ahead, come to a complete stop."),
        ("lmdrive", "red", "none", "Be mindful of the red light ahead."),
        ("lmdrive", "green", "none", "Be mindful of the green light ahead."),
        ("lmdrive", "yellow", "none", "Be mindful of the yellow light ahead."),
        ("lmdrive", "off", "none", ""),  # LMDrive gives no notice for an off light
        ("lmdrive", "none", "stop", "Please halt your vehicle immediately."),
    ],
)
def test_compose(bank, light, sign, expected):
    assert MessageGenerator(MessagesConfig(phrases=bank)).compose(light, sign) == expected


@pytest.mark.parametrize("bank", sorted(PHRASE_BANKS))
def test_every_class_has_an_entry(bank):
    tables = PHRASE_BANKS[bank]
    assert set(tables["lights"]) == {*LIGHT_STATES, "none"}
    assert set(tables["signs"]) == {*SIGN_CLASSES, "none"}
    assert tables["lights"]["none"] == [] and tables["signs"]["none"] == []


def test_lmdrive_bank_has_lmdrive_eight_paraphrases():
    red = PHRASE_BANKS["lmdrive"]["lights"]["red"]
    assert len(red) == 8 and "Red light ahead." in red


def test_random_paraphrase_is_seeded():
    config = MessagesConfig(phrases="lmdrive", paraphrase="random", seed=7)
    first = [MessageGenerator(config).compose("red", "none") for _ in range(3)]
    assert len(set(first)) == 1  # same seed, same choice
    generator = MessageGenerator(config)
    seen = {generator.compose("red", "none") for _ in range(50)}
    assert len(seen) > 1 and seen <= set(PHRASE_BANKS["lmdrive"]["lights"]["red"])


def test_separator():
    config = MessagesConfig(separator=" | ")
    assert MessageGenerator(config).compose("red", "stop").count(" | ") == 1
