import pytest
from factories import at

from tls_assist.signs.priority import prioritise_signs

PRIORITY = ["stop", "yield", "speed_30", "speed_60", "speed_90"]


@pytest.mark.parametrize(
    "classes, expected",
    [
        ([], "none"),
        (["speed_90"], "speed_90"),
        (["speed_90", "speed_60"], "speed_60"),
        (["speed_60", "speed_30"], "speed_30"),
        (["speed_30", "yield"], "yield"),
        (["yield", "stop"], "stop"),
        (["speed_90", "speed_60", "speed_30", "yield", "stop"], "stop"),
    ],
)
def test_priority(classes, expected):
    sign, reason = prioritise_signs([at(c, 40 * i) for i, c in enumerate(classes)], PRIORITY)
    assert sign == expected
    assert expected in reason or expected == "none"
