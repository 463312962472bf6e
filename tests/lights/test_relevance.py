import pytest
from factories import at

from tls_assist.lights.relevance import predict_relevant_state

PRIORITY = ["red", "yellow", "green", "off"]


@pytest.mark.parametrize(
    "states, expected, reason_part",
    [
        ([], "none", "no traffic light"),
        (["red"], "red", "majority"),
        (["green"], "green", "majority"),
        (["green", "green", "red"], "green", "majority"),  # plurality wins even over red
        (["green", "red"], "red", "no clear majority"),
        (["yellow", "green"], "yellow", "no clear majority"),
        (["green", "off"], "green", "no clear majority"),
        (["green", "green", "yellow", "yellow", "red"], "yellow", "no clear majority"),  # priority among leaders
        (["off", "off", "green"], "off", "majority"),
        (["red", "red", "green", "green", "yellow", "yellow"], "red", "no clear majority"),
    ],
)
def test_majority_with_priority(states, expected, reason_part):
    lights = [at(s, x=30 * i) for i, s in enumerate(states)]
    state, counted, reason = predict_relevant_state(lights, PRIORITY)
    assert state == expected
    assert reason_part in reason
    assert all(d.cls == expected for d in counted)
    assert len(counted) == states.count(expected)


@pytest.mark.parametrize(
    "lights, expected",
    [
        ([("green", 0.9), ("red", 0.5), ("red", 0.6)], "green"),  # detection only: most confident, no vote
        ([("red", 0.3), ("off", 0.31)], "off"),
    ],
)
def test_most_confident_without_relevance(lights, expected):
    detections = [at(c, x=30 * i, conf=p) for i, (c, p) in enumerate(lights)]
    state, counted, _ = predict_relevant_state(detections, PRIORITY, use_majority=False)
    assert state == expected
    assert len(counted) == 1 and counted[0].cls == expected


def test_priority_order_is_configurable():
    lights = [at("green", 0), at("red", 30)]
    state, _, _ = predict_relevant_state(lights, ["green", "red", "yellow", "off"])
    assert state == "green"
