"""The shared per-tick runner (every k-th tick, budget, counters, held notice, record file) and the sensor merge."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from integration_helpers import always, detectors, example_paths, light, rgb, rig_views
from tls_assist.integrations.client import Notice
from tls_assist.integrations.engine import InProcessBackend, NoticeEngine
from tls_assist.integrations.sensors import RGB_CAMERA_LIMIT, camera_spec, merge_sensors, view_array

RED = (light("red", 100), light("red", 400))


class FakeBackend:
    def __init__(self, replies):
        self.replies = list(replies)
        self.calls = 0
        self.resets = 0

    def step(self, front, left=None, right=None, source=""):
        self.calls += 1
        reply = self.replies.pop(0) if self.replies else Notice()
        if isinstance(reply, Exception):
            raise reply
        if callable(reply):
            return reply()
        return reply

    def reset(self):
        self.resets += 1

    def close(self):
        pass

    def failures(self):
        return {}


FRAME = np.zeros((4, 4, 3), np.uint8)


def test_hold_keeps_the_string_while_the_state_stays():
    replies = [Notice("Red one.", "red"), Notice("Red two.", "red"), Notice("Green.", "green"),
               Notice("Green again.", "green"), Notice("", "none"), Notice("Red three.", "red")]
    engine = NoticeEngine(FakeBackend(replies))
    assert [engine.tick(FRAME).message for _ in replies] == ["Red one.", "Red one.", "Green.", "Green.", "",
                                                             "Red three."]
    unheld = NoticeEngine(FakeBackend([Notice("a", "red"), Notice("b", "red")]), hold=False)
    assert [unheld.tick(FRAME).message for _ in range(2)] == ["a", "b"]


def test_random_paraphrases_do_not_flicker_through_the_real_pipeline():
    backend = InProcessBackend("tlr", {"messages.phrases": "lmdrive", "messages.paraphrase": "random"},
                               colour_order="rgb", detectors=detectors(always(*RED)))
    engine = NoticeEngine(backend)
    front = rgb(rig_views(example_paths()[0])["front"])
    messages = {engine.tick(front).message for _ in range(6)}
    assert len(messages) == 1 and "red" in messages.pop()
    raw = {backend.step(front).message for _ in range(12)}  # without the hold the wording varies
    assert len(raw) > 1


def test_every_k_and_exceptions_and_bad_results():
    backend = FakeBackend([Notice("A", "red"), RuntimeError("boom"), Notice(error="front view is blank", ok=False)])
    engine = NoticeEngine(backend, every=2)
    out = [engine.tick(FRAME) for _ in range(6)]
    assert backend.calls == 3
    assert [n.message for n in out] == ["A", "A", "", "", "", ""]
    assert out[1].stale and not out[0].stale
    stats = engine.stats()
    assert (stats["ticks"], stats["runs"], stats["skipped"], stats["exception"], stats["failed"]) == (6, 3, 3, 1, 1)


def test_budget_and_busy():
    backend = FakeBackend([lambda: (time.sleep(0.3), Notice("late", "red"))[1], Notice("B", "green")])
    engine = NoticeEngine(backend, budget_ms=30)
    started = time.monotonic()
    first, second = engine.tick(FRAME), engine.tick(FRAME)
    assert time.monotonic() - started < 0.2
    assert (first.ok, second.ok, first.message, second.message) == (False, False, "", "")
    assert engine.stats()["timeout"] == 1 and engine.stats()["busy"] == 1
    assert engine._job.done.wait(2)
    assert engine.tick(FRAME).message == "B"  # the late result was dropped, the next run is normal
    engine.reset()
    assert backend.resets == 1 and engine.current.message == ""
    engine.close()


def test_record_file(tmp_path):
    path = tmp_path / "ticks.jsonl"
    engine = NoticeEngine(FakeBackend([Notice("A", "red"), Notice("A", "red")]), record=str(path))
    engine.tick(FRAME, source="frame 1")
    engine.tick(FRAME, source="frame 2")
    engine.close()
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert [(r["tick"], r["source"], r["message"], r["light"], r["ok"]) for r in lines] == [
        (0, "frame 1", "A", "red", True), (1, "frame 2", "A", "red", True)]


@pytest.mark.parametrize("budget_ms", [float("inf"), float("nan"), 0, -1, 1e12, True, "fast"])
def test_an_unusable_budget_is_refused_at_construction(budget_ms):
    with pytest.raises(ValueError, match="budget_ms must be a number > 0 and at most 86400000 \\(one day\\)"):
        NoticeEngine(FakeBackend([]), budget_ms=budget_ms)


def test_a_tick_that_fails_inside_the_engine_replaces_the_current_notice():
    engine = NoticeEngine(FakeBackend([Notice("Red.", "red"), Notice("Red.", "red")]))
    assert engine.tick(FRAME).message == "Red." and engine.current.message == "Red."

    def broken(notice):
        raise RuntimeError("engine bug")

    engine._apply_hold = broken  # a bug after the run: the outer guard answers
    failed = engine.tick(FRAME)
    assert (failed.ok, failed.message) == (False, "") and "engine bug" in failed.error
    assert engine.current is failed  # what the BEVDriver injector reads: not the red light of the tick before
    assert engine.stats()["exception"] == 1


def test_a_blind_tick_replaces_the_current_notice_and_is_handed_on_as_nothing():
    engine = NoticeEngine(FakeBackend([Notice("Red.", "red")] * 3), every=2)
    out = [engine.tick(FRAME).message, engine.tick(FRAME).message]  # a run, then a skipped tick
    blind = engine.blind_tick("no front view", "failed")
    out += [blind.message, engine.tick(FRAME).message]  # a skipped tick hands on the blind one
    assert out == ["Red.", "Red.", "", ""]
    assert engine.current.message == "" and engine.tick(FRAME).message == "Red."  # the next run is normal
    stats = engine.stats()
    assert (stats["ticks"], stats["runs"], stats["failed"]) == (5, 2, 1)


class Unarrayable:
    def __array__(self, *args, **kwargs):
        raise RuntimeError("no pixels here")


@pytest.mark.parametrize("bad", [(7, np.zeros((3, 4, 3), np.uint8)), Unarrayable()],
                         ids=["ragged (frame, array) tuple", "__array__ raises"])
@pytest.mark.parametrize("side", ["left", "right"])
def test_a_side_view_that_cannot_be_copied_is_dropped_with_a_note_naming_it(side, bad):
    backend = FakeBackend([Notice("Red.", "red")])
    seen = []
    backend.step = lambda front, left=None, right=None, source="": (seen.append((front, left, right)),
                                                                     Notice("Red.", "red"))[1]
    engine = NoticeEngine(backend)
    views = {"left": FRAME, "right": FRAME}
    views[side] = bad
    notice = engine.tick(FRAME, views["left"], views["right"])
    assert notice.ok and notice.message == "Red."
    (front, left, right), = seen
    assert (left is None) == (side == "left") and (right is None) == (side == "right")
    assert len(notice.notes) == 1 and notice.notes[0].startswith("%s view dropped" % side)
    assert engine.stats()["dropped_view"] == 1


@pytest.mark.parametrize("bad", [(7, np.zeros((3, 4, 3), np.uint8)), Unarrayable()],
                         ids=["ragged (frame, array) tuple", "__array__ raises"])
def test_a_front_view_that_cannot_be_copied_is_an_error_for_that_tick(bad):
    backend = FakeBackend([Notice("Red.", "red")])
    engine = NoticeEngine(backend)
    notice = engine.tick(bad, FRAME, FRAME)
    assert (notice.ok, notice.message) == (False, "") and notice.error.startswith("front view unusable")
    assert backend.calls == 0 and engine.current is notice and engine.stats()["failed"] == 1
    assert engine.tick(FRAME).message == "Red."


# --- sensors -----------------------------------------------------------------------------------------------------

LMDRIVE_SENSORS = [camera_spec("front", sensor_id="rgb_front"), camera_spec("left", sensor_id="rgb_left"),
                   camera_spec("right", sensor_id="rgb_right"),
                   dict(camera_spec("front", sensor_id="rgb_rear"), x=-1.3, yaw=180.0, width=400, height=300),
                   {"type": "sensor.other.gnss", "x": 0.0, "y": 0.0, "z": 0.0, "id": "gps"}]


def test_lmdrive_rig_is_reused_as_is():
    plan = merge_sensors(LMDRIVE_SENSORS)
    assert plan.sensors == LMDRIVE_SENSORS and plan.added == [] and plan.missing == []
    assert plan.ids == {"front": "rgb_front", "left": "rgb_left", "right": "rgb_right"}


def test_a_matching_camera_under_another_name_is_reused_and_the_rest_added():
    own = [dict(camera_spec("front"), id="Center", fov=100), {"type": "sensor.speedometer", "id": "speed"}]
    plan = merge_sensors(own)
    assert plan.ids == {"front": "Center", "left": "tls_assist_left", "right": "tls_assist_right"}
    assert [s["id"] for s in plan.sensors] == ["Center", "speed", "tls_assist_left", "tls_assist_right"]


def test_the_leaderboard_camera_limit_is_respected():
    other = [dict(camera_spec("front"), id="cam%d" % i, yaw=170.0 + i) for i in range(RGB_CAMERA_LIMIT - 1)]
    plan = merge_sensors(other)
    assert plan.added == ["tls_assist_front"] and plan.missing == ["left", "right"]
    full = merge_sensors(other + [dict(other[0], id="cam9", yaw=90.0)])
    assert full.added == [] and full.missing == ["front", "left", "right"] and "limit 4" in full.notes[0]
    clash = merge_sensors([{"type": "sensor.other.imu", "id": "tls_assist_front"}])
    assert clash.ids["front"] == "tls_assist_front_"


def test_view_array_reads_tuples_and_flat_buffers():
    spec = camera_spec("left")
    image = np.arange(300 * 400 * 4, dtype=np.uint32).astype(np.uint8).reshape(300, 400, 4)
    assert view_array({"x": (3, image)}, "x") is image
    flat = view_array({"x": (3, image.tobytes())}, "x", spec)
    assert flat.shape == (300, 400, 4) and np.array_equal(flat, image)
    assert view_array({}, "x") is None and view_array({"x": (1, None)}, "x") is None
