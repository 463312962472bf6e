import pytest
from factories import det

from tls_assist.signs.filtering import filter_signs


@pytest.mark.parametrize(
    "signs, min_height, kept_classes, dropped_words",
    [
        ([], 10, [], []),
        ([det("stop", box=(0, 0, 10, 20))], 10, ["stop"], []),
        ([det("stop", box=(0, 0, 5, 9))], 10, [], ["9 px < 10 px"]),
        ([det("stop", box=(0, 0, 5, 10))], 10, ["stop"], []),  # exactly the minimum is kept
        # one physical sign detected twice: keep the more confident
        ([det("yield", 0.6, (0, 0, 20, 20)), det("yield", 0.9, (2, 1, 21, 21))], 10, ["yield"], ["duplicate"]),
        # overlapping boxes of different classes are not duplicates
        ([det("stop", 0.6, (0, 0, 20, 20)), det("speed_30", 0.9, (2, 1, 21, 21))], 10, ["speed_30", "stop"], []),
        # two signs of one class far apart are both kept
        ([det("speed_60", 0.8, (0, 0, 20, 20)), det("speed_60", 0.7, (300, 0, 320, 20))], 10,
         ["speed_60", "speed_60"], []),
    ],
)
def test_filter(signs, min_height, kept_classes, dropped_words):
    kept, reasons = filter_signs(signs, min_height, duplicate_iou=0.3)
    assert sorted(d.cls for d in kept) == sorted(kept_classes)
    assert len(reasons) == len(dropped_words)
    for word, reason in zip(dropped_words, reasons):
        assert word in reason


def test_kept_signs_are_most_confident_first():
    kept, _ = filter_signs([det("stop", 0.4, (0, 0, 10, 20)), det("yield", 0.8, (50, 0, 60, 20))], 10, 0.3)
    assert [d.conf for d in kept] == [0.8, 0.4]
