"""The paper's W(c) = sum_k (N-k) S(c) [f_{n-k} = c] on hand-computed cases (N=3, S: red 3, green 2, yellow 1)."""

import pytest

from tls_assist.lights.validation import StateValidator

WEIGHTS = {"red": 3.0, "green": 2.0, "yellow": 1.0, "off": 0.0, "none": 0.0}
PRIORITY = ["red", "yellow", "green", "off"]


def run(sequence, n=3, weights=WEIGHTS):
    validator = StateValidator(n, weights, PRIORITY)
    return [validator.update(s)[0] for s in sequence], validator


@pytest.mark.parametrize(
    "sequence, expected_last, scores",
    [
        # oldest -> newest; scores of the last step, hand-computed
        (["red"], "red", {"red": 9}),  # buffer not full: missing frames count as none
        (["none"], "none", {"none": 0}),
        (["red", "red", "green"], "red", {"green": 6, "red": 9}),  # 3*2 vs 2*3 + 1*3
        (["red", "green", "green"], "green", {"green": 10, "red": 3}),  # 3*2 + 2*2 vs 1*3
        (["green", "red", "none"], "red", {"none": 0, "red": 6, "green": 2}),
        (["green", "none", "none"], "green", {"none": 0, "green": 2}),  # a lost green is held N-1 frames
        (["green", "none", "none", "none"], "none", {"none": 0}),
        (["red", "yellow"], "red", {"yellow": 3, "red": 6}),  # yellow after red stays red
        (["yellow", "yellow", "yellow"], "yellow", {"yellow": 6}),
        (["red", "green"], "red", {"green": 6, "red": 6}),  # exact tie 6 = 6: safety priority picks red
        (["yellow", "yellow", "green"], "green", {"green": 6, "yellow": 3}),
        (["off"], "off", {"off": 0}),
        (["off", "none"], "off", {"none": 0, "off": 0}),  # all-zero tie: off outranks none
        (["red", "red", "red", "green", "green"], "green", {"green": 10, "red": 3}),
    ],
)
def test_weighted_buffer(sequence, expected_last, scores):
    outputs, validator = run(sequence)
    assert outputs[-1] == expected_last
    assert validator.scores() == pytest.approx(scores)


def test_buffer_of_one_is_the_raw_state():
    outputs, _ = run(["red", "green", "none", "yellow"], n=1)
    assert outputs == ["red", "green", "none", "yellow"]


def test_flicker_is_suppressed():
    # a single-frame green inside a run of reds never reaches the output
    outputs, _ = run(["red", "red", "green", "red", "red"])
    assert outputs == ["red"] * 5


def test_reset_forgets_the_route():
    validator = StateValidator(3, WEIGHTS, PRIORITY)
    validator.update("red")
    validator.reset()
    assert validator.update("green")[0] == "green"
    assert validator.history == ("green",)


def test_custom_weights():
    # with S(off) = 1 an off light competes like any other state
    outputs, _ = run(["off", "off", "none"], weights={**WEIGHTS, "off": 1.0})
    assert outputs[-1] == "off"


def test_reason_lists_buffer_and_scores():
    validator = StateValidator(3, WEIGHTS, PRIORITY)
    validator.update("red")
    _, reason = validator.update("green")
    assert "['green', 'red']" in reason and "red=6" in reason and "green=6" in reason
