"""The switches: one table, environment over agent config file over defaults, each ablation mode a valid config."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from tls_assist.integrations.core_bridge import build_config, message_parts
from tls_assist.types import FrameResult
from tls_assist.integrations.settings import (MODES, PASSIVE_MODES, SWITCHES, Settings, SettingsError,
                                              load_agent_config, parse_overrides)

RUNBOOK = Path(__file__).resolve().parents[2] / "tls_assist" / "integrations" / "RUNBOOK.md"


def test_defaults():
    s = Settings.resolve({}, environ={})
    assert (s.mode, s.every, s.budget_ms, s.service, s.timeout_s, s.hook) == ("tls", 1, 1000.0, "", 1.0, "auto")
    assert s.active and s.pipeline_overrides() == {}
    assert s.pipeline_overrides("lmdrive") == {"messages.phrases": "lmdrive"}  # LMDrive's bank by default


def test_environment_wins_over_the_file():
    env = {"TLS_ASSIST_MODE": "d_sv", "TLS_ASSIST_EVERY": "2", "TLS_ASSIST_SET": "signs.min_height_px=12; "
           'messages.paraphrase="random"', "TLS_ASSIST_PHRASES": "paper", "TLS_ASSIST_BUDGET_MS": ""}
    s = Settings.resolve({"mode": "tlr", "every": 5, "budget_ms": 300, "service": "127.0.0.1:9"}, environ=env)
    assert (s.mode, s.every, s.budget_ms, s.service) == ("d_sv", 2, 300.0, "127.0.0.1:9")
    assert s.pipeline_overrides("lmdrive") == {"signs.enabled": False, "lights.relevance": False,
                                               "messages.phrases": "paper", "signs.min_height_px": 12,
                                               "messages.paraphrase": "random"}


@pytest.mark.parametrize("env, match", [
    ({"TLS_ASSIST_MODE": "fast"}, "TLS_ASSIST_MODE must be one of off, gt, tls"),
    ({"TLS_ASSIST_EVERY": "0"}, "TLS_ASSIST_EVERY must be a whole number >= 1, got '0'"),
    ({"TLS_ASSIST_EVERY": "two"}, "TLS_ASSIST_EVERY must be a whole number"),
    ({"TLS_ASSIST_EVERY": "1.5"}, "TLS_ASSIST_EVERY must be a whole number >= 1, got '1.5'"),  # the rule it applies
    ({"TLS_ASSIST_EVERY": "1e400"}, "TLS_ASSIST_EVERY must be a whole number >= 1"),  # int(inf): OverflowError
    ({"TLS_ASSIST_MAX_TOKENS": "-1"}, "TLS_ASSIST_MAX_TOKENS must be a whole number >= 0"),
    ({"TLS_ASSIST_BUDGET_MS": "-5"}, "TLS_ASSIST_BUDGET_MS must be a number > 0"),
    ({"TLS_ASSIST_BUDGET_MS": "inf"}, r"TLS_ASSIST_BUDGET_MS must be a number > 0 and at most 86400000 \(one day\)"),
    ({"TLS_ASSIST_BUDGET_MS": "1e400"}, "TLS_ASSIST_BUDGET_MS must be a number > 0 and at most"),
    ({"TLS_ASSIST_BUDGET_MS": "nan"}, "TLS_ASSIST_BUDGET_MS must be a number > 0"),
    ({"TLS_ASSIST_TIMEOUT_S": "inf"}, r"TLS_ASSIST_TIMEOUT_S must be a number > 0 and at most 86400 \(one day"),
    ({"TLS_ASSIST_TIMEOUT_S": "1e10"}, "TLS_ASSIST_TIMEOUT_S must be a number > 0 and at most 86400"),
    ({"TLS_ASSIST_TIMEOUT_S": "nan"}, "TLS_ASSIST_TIMEOUT_S must be a number > 0"),
    ({"TLS_ASSIST_SERVICE": "127.0.0.1:port"}, "TLS_ASSIST_SERVICE must be host:port"),
    ({"TLS_ASSIST_SERVICE": "localhost:70000"}, "TLS_ASSIST_SERVICE must be host:port"),
    ({"TLS_ASSIST_HOOK": "carla"}, "TLS_ASSIST_HOOK must be one of"),
    ({"TLS_ASSIST_SET": "lights.relevance"}, "key=value"),
])
def test_bad_values_name_the_variable(env, match):
    with pytest.raises(SettingsError, match=match):
        Settings.resolve({}, environ=env)


def test_unknown_file_key():
    with pytest.raises(SettingsError, match="unknown key"):
        Settings.resolve({"modus": "tls"}, environ={})


def test_parse_overrides():
    assert parse_overrides('a.b=1;c.d=true; e.f = "x" ;g.h=plain;') == {"a.b": 1, "c.d": True, "e.f": "x",
                                                                        "g.h": "plain"}


@pytest.mark.parametrize("mode", [m for m in MODES if m not in PASSIVE_MODES])
def test_every_mode_is_a_valid_pipeline_config(mode):
    config = build_config(mode, {}, None, "bgra")
    flags = (config.lights.enabled, config.lights.relevance, config.lights.validation, config.signs.enabled)
    expected = {"tls": (True, True, True, True), "tlr": (True, True, True, False),
                "tsr": (False, True, True, True), "d": (True, False, False, False),
                "d_rp": (True, True, False, False), "d_sv": (True, False, True, False),
                "d_rp_sv": (True, True, True, False)}[mode]
    assert flags == expected
    assert config.preprocessing.colour_order == "bgra"  # the adapter's order wins over any file


def test_agent_config_files(tmp_path):
    plain = tmp_path / "lmdriver_config.py"
    plain.write_text("class GlobalConfig: pass\n")
    assert load_agent_config(str(plain)) is None  # the wrapped agent's own config: passed on untouched
    js = tmp_path / "w.json"
    js.write_text(json.dumps({"agent": "a.py", "mode": "tsr"}))
    assert load_agent_config(str(js)) == {"agent": "a.py", "mode": "tsr"}
    ya = tmp_path / "w.yaml"
    ya.write_text("tls_assist:\n  agent: a.py\n  every: 2\nother: 1\n")
    assert load_agent_config(str(ya)) == {"agent": "a.py", "every": 2}
    broken = tmp_path / "b.json"
    broken.write_text("{")
    with pytest.raises(SettingsError, match="not valid JSON"):
        load_agent_config(str(broken))
    assert load_agent_config(str(tmp_path / "missing.json")) is None


def _result(light, sign, light_message, sign_message):
    message = " ".join(p for p in (light_message, sign_message) if p)
    return FrameResult(frame=0, light=light, sign=sign, message=message, light_message=light_message,
                       sign_message=sign_message)


def test_message_parts_offer_shorter_wordings():
    config = build_config("tls", {"messages.phrases": "lmdrive"})
    result = _result("red", "stop", "Please watch out for the red light up ahead.",
                     "Please halt your vehicle immediately.")
    assert message_parts(result, config) == [
        "Red light ahead. Please halt your vehicle immediately.", "Please watch out for the red light up ahead.",
        "Red light ahead.", "Please halt your vehicle immediately."]
    assert message_parts(_result("none", "none", "", ""), config) == []
    paper = build_config("tls")
    assert message_parts(_result("none", "speed_30", "", "Limit speed to 30 km/h."), paper) == []


def test_runbook_holds_the_generated_tables_and_says_what_cannot_run():
    from tls_assist.integrations.settings import env_table, modes_table, update_runbook

    text = RUNBOOK.read_text()
    assert update_runbook(text) == text, "run: python -m tls_assist.integrations.settings --runbook"
    assert env_table() in text, "run: python -m tls_assist.integrations.settings and paste into RUNBOOK.md"
    assert modes_table() in text
    assert "cannot be run on a machine without a CARLA server" in text
    for name in ("langauto/benchmark_tiny.xml", "benchmark_short.xml", "benchmark_long.xml",
                 "lmdriver_agent.py", "lmdriver_config.py", "agent_use_notice = True", "tls-assist report",
                 "tls-assist serve", "for rep in 1 2 3"):
        assert name in text, name
    for mode in MODES:
        if mode != "gt":  # one line per ablation, 3 repetitions of the three tracks
            line = r"for rep in 1 2 3; do for track in tiny short long; do run \$track %s\s" % mode
            assert re.search(line, text), mode
    assert (RUNBOOK.parent / "entry" / "tls_assist_agent.py").is_file()
    assert len(SWITCHES) == text.count("| `TLS_ASSIST_") - 1  # every switch once, plus the modes header


@pytest.mark.parametrize("values, match", [
    ({"timeout_s": float("inf")}, "config key 'timeout_s' must be a number > 0 and at most 86400"),
    ({"budget_ms": 1e12}, "config key 'budget_ms' must be a number > 0 and at most 86400000"),
    ({"every": 0}, "config key 'every' must be a whole number >= 1"),
    ({"service": "127.0.0.1:x"}, "config key 'service' must be host:port"),
])
def test_bad_file_values_name_the_key(values, match):
    with pytest.raises(SettingsError, match=match):
        Settings.resolve(values, environ={})


def test_direct_settings_name_key_and_variable():
    with pytest.raises(SettingsError, match=r"every \(TLS_ASSIST_EVERY\) must be a whole number >= 1, got 0"):
        Settings(every=0)
    with pytest.raises(SettingsError, match=r"timeout_s \(TLS_ASSIST_TIMEOUT_S\) must be a number > 0"):
        Settings(timeout_s=float("inf"))
    assert Settings(timeout_s=86400, budget_ms=86400000, max_tokens=0).timeout_s == 86400.0  # the limits themselves


@pytest.mark.parametrize("address, usable", [
    ("127.0.0.1:8765", True), ("http://localhost:9000/", True), (":7000", True), ("localhost", True),
    ("host:", False), ("host:abc", False), ("host:0", False), ("host:65536", False),
])
def test_the_service_address_is_checked_by_the_rules_the_client_reads_it_with(address, usable):
    from tls_assist.integrations.client import parse_address
    from tls_assist.integrations.settings import check_address

    assert check_address(address) is usable
    if usable:
        parse_address(address)
        assert Settings.resolve({}, environ={"TLS_ASSIST_SERVICE": address}).service == address
    else:
        with pytest.raises(ValueError, match="host:port"):
            parse_address(address)
        with pytest.raises(SettingsError, match="TLS_ASSIST_SERVICE must be host:port"):
            Settings.resolve({}, environ={"TLS_ASSIST_SERVICE": address})
