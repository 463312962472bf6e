"""TlsAssistAgent around leaderboard agents, without a CARLA server: the real ``carla`` package for controls,
recorded CARLA frames as the cameras' BGRA buffers, scripted detectors (or a service) for the decisions."""

from __future__ import annotations

import json
import logging
import time

import pytest

carla = pytest.importorskip("carla", reason="the wrapper tests use the real carla package: pip install carla==0.9.16")

import fake_agents
from integration_helpers import (always, detectors, example_paths, leaderboard_input, light, running_service,
                                 sign, ScriptedDetector)
from tls_assist.config import DEFAULT_MODEL
from tls_assist.integrations.agent import TlsAssistAgent, get_entry_point, make_control
from tls_assist.integrations.settings import SettingsError

RED = (light("red", 100), light("red", 400))


def build(tmp_path, monkeypatch, kind, detector=None, conf=None, instruction=None, **env):
    agent_file = fake_agents.write(tmp_path, kind, instruction or fake_agents.INSTRUCTION)
    monkeypatch.setenv("TLS_ASSIST_AGENT", str(agent_file))
    for key, value in env.items():
        monkeypatch.setenv("TLS_ASSIST_" + key.upper(), str(value))

    class Wrapper(TlsAssistAgent):
        tls_assist_detectors = detectors(detector) if detector is not None else None

    return Wrapper(conf or str(tmp_path / "wrapped_config.py"))


def drive(agent, ticks, ids=None, start=0):
    paths = example_paths()
    controls = []
    for i in range(start, start + ticks):
        controls.append(agent.run_step(leaderboard_input(paths[i % len(paths)], 1000 + i, ids), i * 0.05))
    return controls


def test_entry_point_and_control_type():
    assert get_entry_point() == "TlsAssistAgent"
    control = make_control(throttle=0.3)
    assert isinstance(control, carla.VehicleControl) and control.throttle == pytest.approx(0.3)


def test_generic_agent_gets_cameras_added_and_the_notice_through_both_hooks(tmp_path, monkeypatch):
    detector = always(*RED, sign("stop"))
    agent = build(tmp_path, monkeypatch, "generic", detector)
    wrapped = agent._tls_wrapped
    assert agent._tls_hook == "generic"
    sensors = agent.sensors()
    ids = [s["id"] for s in sensors]
    assert ids[:2] == ["Center", "LIDAR"]  # the agent's own, unchanged and first
    assert ids[2:] == ["tls_assist_front", "tls_assist_left", "tls_assist_right"]
    front = sensors[2]
    assert (front["width"], front["height"], front["fov"], front["yaw"], front["x"], front["z"]) == \
        (1200, 900, 100.0, 0.0, 1.3, 2.3)
    assert [s["yaw"] for s in sensors[3:]] == [-60.0, 60.0]

    plan_ids = {"front": "tls_assist_front", "left": "tls_assist_left", "right": "tls_assist_right"}
    controls = drive(agent, 3, plan_ids)
    assert all(isinstance(c, carla.VehicleControl) and c.throttle == 0.5 for c in controls)
    # the cameras the wrapper added never reach the wrapped agent; the notice key does
    assert wrapped.seen_keys[0] == ["speed", "tls_assist_notice"]
    frame, message = wrapped.notices[0]
    assert frame == 1000
    assert message == "Red light ahead, stop the vehicle! Stop sign ahead, come to a complete stop."
    assert wrapped.hooked[0] == (message, "red", "stop", True)
    assert detector.shapes[0] == (720, 1280, 3)  # three views were stitched
    stats = agent.tls_assist_stats
    assert stats["runs"] == 3 and stats["messages"] == 3 and stats["timeout"] == 0


def test_attributes_plans_and_destroy_are_forwarded(tmp_path, monkeypatch):
    agent = build(tmp_path, monkeypatch, "generic", always())
    wrapped = agent._tls_wrapped
    agent.town_id = "Town05"  # what LMDrive's scenario manager sets on the agent
    agent.sampled_scenarios = []
    assert wrapped.town_id == "Town05" and wrapped.sampled_scenarios == []
    assert agent.conf == str(tmp_path / "wrapped_config.py")  # read through to the wrapped agent
    agent.set_global_plan([({"lat": 1.0}, "RoadOption.LANEFOLLOW")], [("transform", "RoadOption.LANEFOLLOW")])
    assert wrapped.plans == 1 and agent._global_plan == wrapped._global_plan
    agent.destroy()
    assert wrapped.destroyed


def test_k_th_tick_and_held_message(tmp_path, monkeypatch):
    detector = always(*RED)
    agent = build(tmp_path, monkeypatch, "generic", detector, every=3)
    agent.sensors()
    drive(agent, 7, {"front": "tls_assist_front", "left": "tls_assist_left", "right": "tls_assist_right"})
    assert detector.calls == 3  # ticks 0, 3, 6
    messages = [m for _, m in agent._tls_wrapped.notices]
    assert messages == ["Red light ahead, stop the vehicle!"] * 7  # handed on between runs
    assert agent.tls_assist_stats["skipped"] == 4


def test_slow_stage_never_stalls_the_agent(tmp_path, monkeypatch, caplog):
    detector = ScriptedDetector(lambda i: RED, delay_s=0.4)
    agent = build(tmp_path, monkeypatch, "generic", detector, budget_ms=50)
    agent.sensors()
    ids = {"front": "tls_assist_front", "left": "tls_assist_left", "right": "tls_assist_right"}
    caplog.set_level(logging.WARNING)
    started = time.monotonic()
    drive(agent, 4, ids)
    assert time.monotonic() - started < 1.2  # 4 ticks, each bounded by the 50 ms budget (+ the stitch)
    messages = [m for _, m in agent._tls_wrapped.notices]
    assert messages == [""] * 4
    stats = agent.tls_assist_stats
    assert stats["timeout"] >= 1 and stats["busy"] >= 1 and stats["timeout"] + stats["busy"] == 4
    timeouts = [r for r in caplog.records if "longer than its budget" in r.getMessage()]
    assert len(timeouts) == 1  # logged once
    assert agent._tls_engine._job.done.wait(10)  # the stuck run ends (in the background); the next tick is normal
    agent._tls_engine.budget_s = 2.0
    drive(agent, 1, ids, start=4)
    assert agent._tls_wrapped.notices[-1][1] == "Red light ahead, stop the vehicle!", (agent._tls_notice,
                                                                                    agent.tls_assist_stats)


def test_failing_stage_and_missing_camera_never_crash(tmp_path, monkeypatch, caplog):
    agent = build(tmp_path, monkeypatch, "generic", ScriptedDetector(fail=True))
    agent.sensors()
    caplog.set_level(logging.WARNING)
    ids = {"front": "tls_assist_front", "left": "tls_assist_left", "right": "tls_assist_right"}
    controls = drive(agent, 2, ids)
    assert all(isinstance(c, carla.VehicleControl) for c in controls)
    # the pipeline answers a failing detector with an error for that frame: no message, counted, logged once
    assert agent.tls_assist_stats["failed"] == 2
    assert sum("gave no usable result" in r.getMessage() for r in caplog.records) == 1
    # no camera at all in input_data: still a control, counted
    control = agent.run_step({"speed": (5, {"speed": 0.0})}, 0.3)
    assert isinstance(control, carla.VehicleControl)
    assert agent.tls_assist_stats["no_front"] == 1
    # a hook that raises is the agent's bug, but still never stops the tick
    agent._tls_wrapped.on_tls_assist_notice = lambda message, notice: 1 / 0
    assert isinstance(drive(agent, 1, ids)[0], carla.VehicleControl)
    assert agent.tls_assist_stats["hook_errors"] == 1


def test_lmdrive_hook_replaces_the_ground_truth_notice(tmp_path, monkeypatch):
    script = [RED] * 4 + [(light("green", 100), light("green", 400))] * 6
    agent = build(tmp_path, monkeypatch, "lmdrive", ScriptedDetector(script))
    assert agent._tls_hook == "lmdrive"
    assert [s["id"] for s in agent.sensors()] == [s["id"] for s in agent._tls_wrapped.sensors()]  # nothing added
    agent.town_id, agent.sampled_scenarios, agent.scenario_cofing_name = "Town02", [], "RouteScenario_0"
    drive(agent, 10)
    wrapped = agent._tls_wrapped
    # LMDrive phrase bank; inserted once per validated change, never the simulator's string
    assert [text for _, text in wrapped.insertions] == ["Be mindful of the red light ahead.",
                                                         "Be mindful of the green light ahead."]
    assert wrapped.insertions[0][0] == 0
    assert wrapped._instruction_planner.name == "RouteScenario_0"


@pytest.mark.parametrize("mode, expected", [("off", []), ("gt", ["GROUND TRUTH red light"])])
def test_lmdrive_baseline_and_ground_truth_modes(tmp_path, monkeypatch, mode, expected):
    detector = always(*RED)
    agent = build(tmp_path, monkeypatch, "lmdrive", detector, mode=mode)
    agent.sampled_scenarios, agent.scenario_cofing_name = [], "r"
    assert agent.sensors() == agent._tls_wrapped.sensors()
    drive(agent, 3)
    assert [text for _, text in agent._tls_wrapped.insertions] == expected
    assert detector.calls == 0  # no pipeline in the passive modes


def test_bevdriver_hook_appends_to_text_input_within_budget(tmp_path, monkeypatch):
    agent = build(tmp_path, monkeypatch, "bevdriver", always(*RED, sign("speed_30")))
    assert agent._tls_hook == "bevdriver"
    drive(agent, 2)
    wrapped = agent._tls_wrapped
    instruction = "Turn left at the next intersection."
    assert wrapped.curr_instruction == instruction  # the stored instruction is never touched
    # the whole message (light + sign) is too long for 64 tokens by the byte bound, and so is the light sentence;
    # the phrase bank's shortest wording of the light fits
    assert wrapped.net.calls[0] == [instruction + " Red light ahead."]
    assert len((instruction + " Be mindful of the red light ahead.").encode()) + 3 > 64
    assert wrapped.net.encoded == 2  # other attributes reach the real model
    assert wrapped.notices[0] == "Be mindful of the red light ahead. Limit speed to 30 km/h."  # display only
    assert agent.tls_assist_stats["text_input"]["appended"] == 2


def test_bevdriver_long_instruction_is_never_cut(tmp_path, monkeypatch):
    long = "Please keep driving straight along this road until you reach the second intersection ahead."
    agent = build(tmp_path, monkeypatch, "bevdriver", always(*RED), instruction=long)
    drive(agent, 1)
    assert agent._tls_wrapped.net.calls[0] == [long]
    assert agent.tls_assist_stats["text_input"]["no_room"] == 1


def test_wrapper_config_file_and_environment_precedence(tmp_path, monkeypatch):
    agent_file = fake_agents.write(tmp_path, "generic")
    conf = tmp_path / "tls_assist.json"
    conf.write_text(json.dumps({"agent": agent_file.name, "agent_config": "own.cfg", "mode": "tlr", "every": 2}))
    (tmp_path / "own.cfg").write_text("wrapped agent's own config\n")
    monkeypatch.setenv("TLS_ASSIST_MODE", "tsr")

    class Wrapper(TlsAssistAgent):
        tls_assist_detectors = detectors(always(*RED, sign("stop")))

    agent = Wrapper(str(conf))
    assert agent._tls_settings.mode == "tsr" and agent._tls_settings.every == 2  # environment wins over the file
    assert agent._tls_wrapped.conf == str(tmp_path / "own.cfg")  # relative paths: from the config's folder
    cfg = agent._tls_engine.backend.pipeline.config
    assert cfg.lights.enabled is False and cfg.signs.enabled is True


def test_configuration_errors_fail_at_setup(tmp_path, monkeypatch):
    with pytest.raises(SettingsError, match="TLS_ASSIST_AGENT"):
        TlsAssistAgent(str(tmp_path / "x.py"))
    monkeypatch.setenv("TLS_ASSIST_AGENT", str(fake_agents.write(tmp_path, "generic")))
    monkeypatch.setenv("TLS_ASSIST_MODE", "fast")
    with pytest.raises(SettingsError, match="TLS_ASSIST_MODE"):
        TlsAssistAgent(str(tmp_path / "x.py"))


def test_wrapper_through_the_service_and_when_it_dies(tmp_path, monkeypatch, caplog):
    detector = always(*RED)
    ids = {"front": "tls_assist_front", "left": "tls_assist_left", "right": "tls_assist_right"}
    with running_service(detector) as (address, state):
        agent = build(tmp_path, monkeypatch, "generic", service=address)
        agent.sensors()
        drive(agent, 2, ids)
        assert [m for _, m in agent._tls_wrapped.notices] == ["Red light ahead, stop the vehicle!"] * 2
        (session,) = state.sessions.values()
        assert session.frames == 2 and session.pipeline.config.preprocessing.colour_order == "rgb"
    # a stopped server still serves its open keep-alive connections in this process; a dead one would not
    agent._tls_engine.backend.client._close_connection()
    caplog.set_level(logging.WARNING)
    started = time.monotonic()
    controls = drive(agent, 3, ids, start=2)  # the service is gone: no message, no crash, logged once
    assert time.monotonic() - started < 2.0
    assert all(isinstance(c, carla.VehicleControl) for c in controls)
    assert [m for _, m in agent._tls_wrapped.notices[2:]] == [""] * 3
    assert agent.tls_assist_stats["service_failures"] == {"down": 1}  # then not asked again for retry_s
    assert sum("tls-assist service at" in r.getMessage() for r in caplog.records) == 1
    agent.destroy()


@pytest.mark.skipif(not DEFAULT_MODEL.is_file(), reason="the shipped model is not built yet")
def test_shipped_model_through_the_wrapper(tmp_path, monkeypatch):
    agent = build(tmp_path, monkeypatch, "lmdrive", budget_ms=60000)
    agent.sampled_scenarios, agent.scenario_cofing_name = [], "RouteScenario_0"
    controls = drive(agent, len(example_paths()))
    assert all(isinstance(c, carla.VehicleControl) for c in controls)
    stats = agent.tls_assist_stats
    assert stats["runs"] == len(example_paths())
    assert stats["exception"] == stats["failed"] == stats["timeout"] == stats["busy"] == 0
    agent.destroy()


def test_input_data_that_is_not_a_dict_never_raises_in_the_wrapper(tmp_path, monkeypatch):
    agent = build(tmp_path, monkeypatch, "generic", always(*RED))
    agent.sensors()
    seen = []
    agent._tls_wrapped.run_step = lambda data, timestamp: (seen.append(data), "control")[1]
    assert agent.run_step(None, 0.1) == "control"  # handed on as it came: the wrapped agent's to judge
    assert seen == [None] and agent._tls_notice.message == "" and agent.tls_assist_stats["no_front"] == 1


def test_a_tick_without_a_front_camera_is_not_followed_by_the_light_before_it(tmp_path, monkeypatch):
    agent = build(tmp_path, monkeypatch, "generic", always(*RED), every=2)
    agent.sensors()
    ids = {"front": "tls_assist_front", "left": "tls_assist_left", "right": "tls_assist_right"}
    drive(agent, 2, ids)  # a run, then a skipped tick handing it on
    agent.run_step({"speed": (1002, {"speed": 3.0})}, 0.1)  # the front camera dropped out
    drive(agent, 1, ids, start=3)  # a skipped tick: hands on the blind one, not the red light
    assert [m for _, m in agent._tls_wrapped.notices] == ["Red light ahead, stop the vehicle!"] * 2 + ["", ""]
    assert agent._tls_engine.current.message == ""
