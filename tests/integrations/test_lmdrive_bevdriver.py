"""The LMDrive drop-in (``traffic_notice(tick_data)``) and the BEVDriver text budget, on recorded CARLA frames in
the RGB arrays LMDrive's ``tick()`` makes; plus the shipped model end to end where it exists."""

from __future__ import annotations

import pytest

from integration_helpers import always, detectors, example_paths, light, rgb, rig_views, sign, ScriptedDetector
from tls_assist.config import DEFAULT_MODEL
from tls_assist.integrations import bevdriver
from tls_assist.integrations.bevdriver import TextInputInjector, byte_bound, compose_text, tokenizer_counter
from tls_assist.integrations.client import Notice
from tls_assist.integrations.engine import InProcessBackend, NoticeEngine
from tls_assist.integrations.lmdrive import LMDriveNotice, install, patch_traffic_notice
from tls_assist.integrations.settings import Settings
from tls_assist.messages.phrases import PHRASE_BANKS

RED = (light("red", 100), light("red", 400))
GREEN = (light("green", 100), light("green", 400))


def tick_data(path):
    views = rig_views(path)
    return {"rgb_front": rgb(views["front"]), "rgb_left": rgb(views["left"]), "rgb_right": rgb(views["right"]),
            "speed": 2.0}


def drop_in(detector, **settings):
    return LMDriveNotice(Settings(**settings), detectors=detectors(detector))


def test_drop_in_returns_lmdrive_phrases_with_signs_from_three_views():
    detector = always(*RED, sign("stop"))
    notice = drop_in(detector)
    text = notice.traffic_notice(tick_data(example_paths()[0]))
    assert text == "Be mindful of the red light ahead. Please halt your vehicle immediately."
    assert detector.shapes == [(720, 1280, 3)]  # the three RGB views were stitched
    assert drop_in(always(*RED, sign("stop")), mode="tlr").traffic_notice(tick_data(example_paths()[0])) == \
        "Be mindful of the red light ahead."


def test_string_changes_only_with_the_validated_state_so_lmdrive_inserts_once_per_change():
    script = [RED] * 5 + [()] * 2 + [GREEN] * 5
    notice = drop_in(ScriptedDetector(script), set={"messages.paraphrase": "random"})
    curr, insertions = "", []
    paths = example_paths()
    for i in range(len(script)):
        last = notice.traffic_notice(tick_data(paths[i % len(paths)]))
        if last != "" and last != curr:  # LMDrive's rule in run_step
            curr = last
            insertions.append(last)
    assert len(insertions) == 2
    assert "red" in insertions[0] and "green" in insertions[1]
    assert insertions[0] in PHRASE_BANKS["lmdrive"]["lights"]["red"]


class GroundTruthPlanner:
    """LMDrive's instruction planner, as far as the hooks see it."""

    def traffic_notice(self, tick_data):
        return "ground truth"


def test_passive_modes_and_bad_tick_data():
    gt = LMDriveNotice(Settings(mode="gt"), original=lambda data: "Red light ahead.")
    assert gt.engine is None and gt.traffic_notice({}) == "Red light ahead."
    assert LMDriveNotice(Settings(mode="off")).traffic_notice({}) == ""
    notice = drop_in(always(*RED))
    assert notice.traffic_notice({"speed": 1.0}) == "" and notice.traffic_notice(None) == ""
    assert notice.stats()["failed"] == 2


def test_patch_before_and_after_init():
    class Agent:
        def _init(self):
            self._instruction_planner = GroundTruthPlanner()

    agent = Agent()
    notice = install(agent, drop_in(always(*RED)))
    agent._init()
    assert agent._instruction_planner.traffic_notice(tick_data(example_paths()[0])) == \
        "Be mindful of the red light ahead."
    late = Agent()
    late._init()
    patch_traffic_notice(late, lambda data, original: "ours, not " + original(data))
    patch_traffic_notice(late, lambda data, original: "twice")  # a second patch is ignored
    assert late._instruction_planner.traffic_notice({}) == "ours, not ground truth"
    notice.close()


@pytest.mark.skipif(not DEFAULT_MODEL.is_file(), reason="the shipped model is not built yet")
def test_shipped_model_on_recorded_frames():
    notice = LMDriveNotice(Settings(budget_ms=60000))
    texts = [notice.traffic_notice(tick_data(p)) for p in example_paths()]
    assert all(isinstance(t, str) for t in texts)
    stats = notice.stats()
    assert stats["runs"] == len(texts) and stats["exception"] == stats["failed"] == stats["timeout"] == 0
    allowed = {p for table in PHRASE_BANKS["lmdrive"].values() for ps in table.values() for p in ps}
    for text in texts:
        rest = text
        for phrase in sorted(allowed, key=len, reverse=True):
            rest = rest.replace(phrase, "")
        assert rest.strip() == "", text  # only LMDrive-bank sentences


# --- BEVDriver ---------------------------------------------------------------------------------------------------

INSTRUCTIONS = ["Drive safely.", "Turn left at the next intersection.", "Go straight at the next intersection.",
                "Please change to the left lane.", "Keep following the road until the next crossing."]


def test_byte_bound_never_undercounts_simple_tokenizers():
    for text in INSTRUCTIONS + ["Über 30 km/h — 🚦"]:
        assert byte_bound(text) >= len(text.split()) + 2
        assert byte_bound(text) >= len(text) + 1  # one token per character at worst, plus specials


@pytest.mark.parametrize("bank", ["paper", "lmdrive"])
def test_compose_stays_within_budget_and_keeps_the_instruction(bank):
    for instruction in INSTRUCTIONS:
        for table in PHRASE_BANKS[bank].values():
            for phrases in table.values():
                for phrase in phrases:
                    text, appended = compose_text(instruction, [phrase], 64)
                    assert text.startswith(instruction)
                    assert byte_bound(text) <= 64 or text == instruction
                    assert appended in ("", phrase)


def test_compose_falls_back_to_shorter_parts_then_nothing():
    instruction = "Turn left at the next intersection."
    message = "Be mindful of the red light ahead. Please halt your vehicle immediately."
    parts = ["Red light ahead. Please halt your vehicle immediately.", "Be mindful of the red light ahead.",
             "Red light ahead."]
    assert compose_text(instruction, [message] + parts, 64) == (instruction + " Red light ahead.", "Red light ahead.")
    assert compose_text(instruction, [message] + parts, 200)[1] == message
    assert compose_text(instruction, [message], 40) == (instruction, "")
    assert compose_text(instruction, [], 64) == (instruction, "")
    words = tokenizer_counter(lambda text: {"input_ids": [1] + text.split()})
    assert compose_text(instruction, [message], 20, words)[1] == message  # 1 + 6 + 11 words = 18 <= 20


class FakeNet:
    max_txt_len = 64

    def __init__(self):
        self.calls = []
        self.mode = "train"

    def eval(self):
        self.mode = "eval"
        return self

    def __call__(self, input_data, inference_mode=False):
        self.calls.append((list(input_data["text_input"]), inference_mode))
        return "out"


def test_injector_passes_everything_through():
    net = FakeNet()
    current = {"notice": Notice("Red light ahead.", "red")}
    injector = TextInputInjector(net, lambda: current["notice"], 64)
    assert injector.eval() is net and net.mode == "eval" and injector.max_txt_len == 64
    injector.extra = 5
    assert net.extra == 5
    data = {"text_input": ["Drive safely."]}
    assert injector(data, inference_mode=True) == "out"
    assert net.calls[-1] == (["Drive safely. Red light ahead."], True)
    current["notice"] = Notice()  # nothing to say: the text is untouched
    injector({"text_input": ["Drive safely."]})
    assert net.calls[-1][0] == ["Drive safely."]

    def broken():
        raise RuntimeError("provider bug")

    injector = TextInputInjector(net, broken, 64)
    injector({"text_input": ["Drive safely."]})  # the model call still happens
    assert net.calls[-1][0] == ["Drive safely."] and injector.tls_assist_stats["errors"] == 1


def test_install_uses_the_models_tokenizer_when_it_has_one():
    class Agent:
        def __init__(self, tokenizer=None):
            self.net = FakeNet()
            if tokenizer:
                self.net.llm_tokenizer = tokenizer

    plain = Agent()
    injector = bevdriver.install(plain, lambda: None)
    assert injector._tls_counter_name == "byte bound" and injector._tls_max_tokens == 64
    assert bevdriver.install(plain, lambda: None) is injector  # idempotent
    tokenized = Agent(lambda text: {"input_ids": text.split()})
    injector = bevdriver.install(tokenized, lambda: None, max_tokens=32)
    assert injector._tls_counter_name == "the model's tokenizer" and injector._tls_max_tokens == 32


def test_attach_runs_the_pipeline_from_the_planner_call():
    class Agent:
        def __init__(self):
            self.net = FakeNet()
            self.curr_instruction = "Drive safely."

        def _init(self):
            self._instruction_planner = GroundTruthPlanner()

        def run_step(self, tick):
            self._instruction_planner.traffic_notice(tick)
            self.net({"text_input": [self.curr_instruction]})

    agent = Agent()
    engine = NoticeEngine(InProcessBackend("tlr", {"messages.phrases": "lmdrive"},
                                           detectors=detectors(always(*RED))))
    notice, injector = bevdriver.attach(agent, Settings(), engine=engine)
    agent._init()
    agent.run_step(tick_data(example_paths()[0]))
    assert agent.net is injector and agent.curr_instruction == "Drive safely."
    assert injector._tls_net.calls[-1][0] == ["Drive safely. Be mindful of the red light ahead."]


def red_then_raise(i):
    if i:
        raise RuntimeError("detector exploded")
    return RED


def _tick_without(key):
    data = tick_data(example_paths()[0])
    data.pop(key)
    return data


BLIND_TICKS = [
    ("no front view", lambda: _tick_without("rgb_front"), RED),
    ("front view None", lambda: dict(tick_data(example_paths()[0]), rgb_front=None), RED),
    ("front view a (frame, array) tuple", lambda: dict(tick_data(example_paths()[0]),
                                                       rgb_front=(7, tick_data(example_paths()[0])["rgb_front"])),
     RED),
    ("the detector raises", lambda: tick_data(example_paths()[0]), red_then_raise),
]


@pytest.mark.parametrize("second, script", [(t, s) for _, t, s in BLIND_TICKS], ids=[n for n, _, _ in BLIND_TICKS])
def test_bevdriver_attach_stops_injecting_a_light_after_a_tick_that_could_not_see(second, script):
    class Agent:
        def __init__(self):
            self.net = FakeNet()
            self._instruction_planner = GroundTruthPlanner()

        def run_step(self, tick):
            self._instruction_planner.traffic_notice(tick)
            self.net({"text_input": ["Drive safely."]})
            return self.net.calls[-1][0][0]

    agent = Agent()
    detector = ScriptedDetector(script if callable(script) else (lambda i: script))
    notice, injector = bevdriver.attach(agent, Settings(mode="tlr"), detectors=detectors(detector))
    assert agent.run_step(tick_data(example_paths()[0])) == "Drive safely. Be mindful of the red light ahead."
    assert agent.run_step(second()) == "Drive safely."  # not told about the light it saw a tick ago
    assert notice.engine.current.message == "" and not notice.engine.current.ok


def test_lmdrive_blind_tick_is_not_handed_on_to_the_next_ticks():
    notice = drop_in(always(*RED), every=2)
    good = tick_data(example_paths()[0])
    texts = [notice.traffic_notice(good), notice.traffic_notice(good), notice.traffic_notice({"speed": 1.0}),
             notice.traffic_notice(good)]
    assert texts == ["Be mindful of the red light ahead.", "Be mindful of the red light ahead.", "", ""]
    assert notice.engine.current.message == ""
    assert notice.traffic_notice(good) == "Be mindful of the red light ahead."  # the next run sees again


class Unarrayable:
    def __array__(self, *args, **kwargs):
        raise RuntimeError("no pixels here")


@pytest.mark.parametrize("side", ["rgb_left", "rgb_right"])
@pytest.mark.parametrize("bad", ["ragged", "unarrayable"])
def test_lmdrive_unusable_side_view_falls_back_to_the_front_view_as_the_core_does(side, bad):
    data = tick_data(example_paths()[0])
    data[side] = (7, data[side]) if bad == "ragged" else Unarrayable()
    detector = always(*RED)
    notice = drop_in(detector)
    assert notice.traffic_notice(data) == "Be mindful of the red light ahead."
    current = notice.engine.current
    assert current.ok and current.view == "fallback" and detector.shapes == [(900, 1200, 3)]  # the front view
    assert len(current.notes) == 1 and current.notes[0].startswith(side[4:] + " view dropped")
    assert notice.stats()["dropped_view"] == 1
    # the core itself, given a side view it cannot use, gives the same message from the front view
    same = drop_in(always(*RED))
    assert same.traffic_notice(dict(data, **{side: data["rgb_front"][:, :, 0]})) == \
        "Be mindful of the red light ahead."
    assert same.engine.current.view == "fallback"
