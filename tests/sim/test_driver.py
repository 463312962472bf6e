"""The shared driver: notice text -> target speed / stop point (no simulator)."""

import pytest

from tls_assist.messages.phrases import PHRASE_BANKS
from tls_assist.sim.driver import Controller, DriverCommand, DriverInput, NoticeDriver, parse_notice


@pytest.mark.parametrize("bank", list(PHRASE_BANKS))
def test_every_phrase_of_every_bank_parses(bank):
    for table, classes in PHRASE_BANKS[bank].items():
        for cls, phrases in classes.items():
            for phrase in phrases:
                intent = parse_notice(phrase)
                got = intent.light if table == "lights" else intent.sign
                assert got == cls, (bank, phrase, intent)
                assert intent.unparsed == ""


def test_combined_light_and_sign_message():
    intent = parse_notice("Red light ahead, stop the vehicle! Limit speed to 30 km/h.")
    assert (intent.light, intent.sign) == ("red", "speed_30")
    intent = parse_notice("Just a heads up, there's a yellow light ahead. Please halt your vehicle immediately.")
    assert (intent.light, intent.sign) == ("yellow", "stop")


def test_unknown_text_is_ignored():
    intent = parse_notice("Turn left at the next intersection.")
    assert intent.light is None and intent.sign is None and intent.unparsed


def _inp(t, v, notice="", d=None, line=None):
    return DriverInput(t, v, notice, d, line)


def test_cruise_at_default_limit_without_notices():
    d = NoticeDriver(default_limit_kmh=50)
    cmd = d.act(_inp(0, 10, "", 80, 0))
    assert cmd.stop_distance is None
    assert cmd.target_speed == pytest.approx(50 / 3.6 * 0.95)


def test_speed_limit_notice_sets_limit_and_persists():
    d = NoticeDriver()
    d.act(_inp(0, 10, "Limit speed to 30 km/h."))
    assert d.act(_inp(1, 10, "")).target_speed == pytest.approx(30 / 3.6 * 0.95)
    d.act(_inp(2, 10, "Limit speed to 90 km/h."))
    assert d.act(_inp(3, 10, "")).target_speed == pytest.approx(90 / 3.6 * 0.95)


def test_red_light_stops_at_line_and_waits_for_green():
    d = NoticeDriver()
    red = "Red light ahead, stop the vehicle!"
    assert d.act(_inp(0, 12, red, 40, 0)).stop_distance == 40
    # standing at the line, light still red, then no notice for a while: keep waiting
    assert d.act(_inp(5, 0.0, red, 1.0, 0)).stop_distance == 1.0
    assert d.act(_inp(7, 0.0, "", 1.0, 0)).stop_distance == 1.0
    # green: go
    assert d.act(_inp(8, 0.0, "Green light ahead, proceed with caution.", 1.0, 0)).stop_distance is None


def test_red_memory_bridges_flicker_but_expires():
    d = NoticeDriver(light_memory_s=2.0, give_up_s=8.0)
    d.act(_inp(0, 12, "Red light ahead.", 50, 0))
    assert d.act(_inp(1.5, 12, "", 32, 0)).stop_distance == 32  # flicker: still stopping
    assert d.act(_inp(3.0, 12, "", 15, 0)).stop_distance is None  # forgotten while moving


def test_give_up_waiting_at_red_after_silence():
    d = NoticeDriver(give_up_s=8.0)
    d.act(_inp(0, 0.0, "Red light ahead.", 1.0, 0))
    assert d.act(_inp(7.9, 0.0, "", 1.0, 0)).stop_distance == 1.0
    assert d.act(_inp(8.5, 0.0, "", 1.0, 0)).stop_distance is None


def test_yellow_only_stops_when_comfortable():
    y = "Yellow light ahead, slow down and prepare to stop!"
    assert NoticeDriver().act(_inp(0, 12, y, 40, 0)).stop_distance == 40  # 1.8 m/s^2 needed
    assert NoticeDriver().act(_inp(0, 12, y, 10, 0)).stop_distance is None  # 7.2 m/s^2: go on


def test_red_too_close_to_stop_goes_on():
    assert NoticeDriver(max_decel=7.0).act(_inp(0, 14, "Red light ahead.", 5, 0)).stop_distance is None


def test_stop_sign_stop_then_go():
    d = NoticeDriver(stop_hold_s=2.0)
    s = "Stop sign ahead, come to a complete stop."
    assert d.act(_inp(0, 12, s, 30, 3)).stop_distance == 30
    assert d.act(_inp(4, 0.0, s, 1.5, 3)).stop_distance == 1.5  # standing, waiting
    assert d.act(_inp(5, 0.0, s, 1.5, 3)).stop_distance == 1.5
    assert d.act(_inp(6.1, 0.0, s, 1.5, 3)).stop_distance is None  # held 2 s: go
    assert d.act(_inp(6.5, 1.0, s, 1.0, 3)).stop_distance is None  # sign still in view: no second stop
    # the next line is a new one: a new stop sign stops again
    assert d.act(_inp(20, 12, s, 30, 4)).stop_distance == 30


def test_no_notice_driver_never_stops():
    d = NoticeDriver()
    for t in range(10):
        assert d.act(_inp(t, 10, "", 30 - 3 * t, 0)).stop_distance is None


def test_controller_stop_profile_and_pedal():
    c = Controller(stop_margin=1.5, brake_decel=3.0)
    v = c.speed_reference(DriverCommand(13.0, 20.0), 0.0)
    assert v == pytest.approx((2 * 3.0 * 18.5) ** 0.5)
    assert c.speed_reference(DriverCommand(13.0, 1.0), 0.0) == 0.0
    assert c.pedal(0.0, 0.2) == -1.0
    assert 0 < c.pedal(10.0, 8.0) <= 1.0
    assert c.speed_reference(DriverCommand(13.0), 0.1) == pytest.approx(20 ** 0.5)


def test_controller_steers_left_for_target_on_the_left():
    c = Controller()
    assert c.steer(0.0, (0.0, 0.0), (10.0, 2.0)) > 0
    assert c.steer(0.0, (0.0, 0.0), (10.0, -2.0)) < 0
    assert c.steer(0.0, (0.0, 0.0), (10.0, 0.0)) == pytest.approx(0.0)


def test_prompt_driver_interface_with_a_fake_model():
    from tls_assist.sim.llm import PromptDriver

    def fake_model(prompt):
        return "STOP" if "red light" in prompt.lower() else "GO 30"

    d = PromptDriver(fake_model, every=2)
    cmd = d.act(_inp(0, 10, "Red light ahead, stop the vehicle!", 40, 0))
    assert cmd.stop_distance == 40
    assert d.act(_inp(0.1, 9, "", 38, 0)).stop_distance == 38  # held between model calls, line tracked
    cmd = d.act(_inp(0.2, 9, "", 36, 0))  # asked again: no red in the notice
    assert cmd.stop_distance is None and cmd.target_speed == pytest.approx(30 / 3.6)
    assert "Notice" in d.prompts[-1]
