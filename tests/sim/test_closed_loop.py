"""The loop in MetaDrive: one short route per agent, scores checked against the simulator's own signals.

Skipped unless ``tls-assist sim setup`` has been run. The camera agents also need headless EGL rendering and a
detector: the shipped model, or ``TLS_ASSIST_SIM_MODEL=/path/model.onnx``.
"""

import json
import os
from pathlib import Path

import pytest

from tls_assist.sim.install import egl_missing, is_ready

READY, WHY = is_ready()
pytestmark = pytest.mark.skipif(not READY, reason=f"MetaDrive not set up ({WHY}); run `tls-assist sim setup`")


def _model():
    from tls_assist.config import DEFAULT_MODEL

    path = os.environ.get("TLS_ASSIST_SIM_MODEL") or str(DEFAULT_MODEL)
    return path if Path(path).exists() else None


def _run(route, agent, **kw):
    from tls_assist.sim.runner import run_episode

    ticks = []
    result = run_episode(route, agent, on_step=lambda tick, sig: ticks.append((tick, sig)), **kw)
    return result, ticks


def _rising(flags):
    return sum(1 for a, b in zip([False] + flags, flags) if b and not a)


def _check_scores(result, ticks):
    s = result.score
    assert s.ds == pytest.approx(s.rc * s.is_)
    factor = 0.7 ** s.counts["red_light"] * 0.8 ** s.counts["stop_sign"]
    coll = [e.type for e in s.events if e.type.startswith("collision_")]
    for kind in coll:
        factor *= {"collision_vehicle": 0.6, "collision_layout": 0.65, "collision_pedestrian": 0.5}[kind]
    assert s.is_ == pytest.approx(factor)
    arrived = any(sig.arrive_dest for _, sig in ticks) or s.status == "Completed"
    assert (s.rc == 100.0) == arrived
    # red-light events: the simulator's red_light flag (wall contact while red), once per light
    assert s.counts["red_light"] == _rising([sig.red_light for _, sig in ticks])


def test_no_notice_runs_the_red_light_oracle_stops():
    base, ticks = _run("tiny-1", "no-notice")
    _check_scores(base, ticks)
    assert base.score.counts["red_light"] == 1 == _rising([sig.red_light for _, sig in ticks])
    assert base.score.rc == 100.0 and base.score.is_ == pytest.approx(0.7)
    oracle, ticks = _run("tiny-1", "oracle")
    _check_scores(oracle, ticks)
    assert not any(sig.red_light for _, sig in ticks)
    assert oracle.score.ds == 100.0
    assert oracle.sim_s > base.sim_s  # it waited


def test_stop_sign_and_speed_limit():
    base, ticks = _run("tiny-2", "no-notice")
    _check_scores(base, ticks)
    assert base.score.counts["stop_sign"] == 1 and base.score.counts["speeding"] >= 1
    oracle, ticks = _run("tiny-2", "oracle")
    _check_scores(oracle, ticks)
    assert oracle.score.counts["stop_sign"] == 0 and oracle.score.counts["speeding"] == 0
    assert min(t.speed for t, _ in ticks) < 0.1  # it really stood


def test_cli_run_json(capsys):
    from tls_assist.sim.cli import main

    assert main(["run", "--route", "tiny-3", "--agent", "oracle", "--steps", "50", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(out) >= {"RC", "IS", "DS", "infractions", "frames", "fps"}
    assert set(out["infractions"]) == {"red_light", "stop_sign", "speeding", "collisions", "route_dev", "timeout"}


camera = pytest.mark.skipif(bool(egl_missing()) or _model() is None,
                            reason="needs Mesa EGL and a detector (shipped model or TLS_ASSIST_SIM_MODEL)")


@camera
def test_tls_assist_agent_sees_the_light(tmp_path):
    result, ticks = _run("tiny-1", "tls-assist", model=_model(), video=str(tmp_path / "strip.png"), keep_trace=True)
    _check_scores(result, ticks)
    assert result.frames == (len(ticks) + 1) // 2 and result.fps > 0  # perceives every 2nd tick
    assert (tmp_path / "strip.png").stat().st_size > 0
    assert any("red light" in r["notice"].lower() for r in result.trace), "the pipeline never reported the red light"


@camera
@pytest.mark.parametrize("agent", ["D", "D+RP", "D+SV", "TLR-only", "TSR-only"])
def test_ablations_run(agent):
    result, ticks = _run("tiny-1", agent, model=_model(), steps=int(os.environ.get("TLS_ASSIST_SIM_CI_STEPS", "15")))
    _check_scores(result, ticks)
    assert result.frames == (len(ticks) + 1) // 2
