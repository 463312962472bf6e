"""Infraction monitor on hand-made ticks, light timings and the route table (no simulator)."""

import pytest

from tls_assist.sim.monitor import BLOCKED_S, FRONT_M, Monitor, Tick
from tls_assist.sim.routes import ROUTES, LightSpec, SignSpec, get_route, light_state


def _tick(t, s, v, **kw):
    return Tick(t=t, s=s, lateral=kw.pop("lateral", 0.0), speed=v, limit_kmh=kw.pop("limit", 50.0), **kw)


def test_red_light_rising_edge_counted_once_per_light():
    m = Monitor([], timeout_s=100)
    flags = [False, True, True, False, True, False]
    for i, f in enumerate(flags):
        m.update(_tick(i * 0.1, i, 10, red_light=f, light_id=0))
    assert [e.type for e in m.events] == ["red_light"]
    m.update(_tick(1.0, 50, 10, red_light=True, light_id=1))
    assert [e.type for e in m.events] == ["red_light", "red_light"]


def test_stop_sign_requires_standing_in_the_zone():
    line = 100.0
    m = Monitor([line], timeout_s=100)
    for i, s in enumerate(range(80, 110)):
        m.update(_tick(i * 0.1, s - FRONT_M, 8.0))
    assert [e.type for e in m.events] == ["stop_sign"]
    m = Monitor([line], timeout_s=100)
    speeds = {96: 0.05}
    for i, s in enumerate(range(80, 110)):
        m.update(_tick(i * 0.1, s - FRONT_M, speeds.get(s, 8.0)))
    assert m.events == []


def test_speeding_one_event_per_stretch_after_min_duration():
    m = Monitor([], timeout_s=100)
    t = 0.0
    for v_kmh in [40] * 3 + [40] * 20:
        m.update(_tick(t, t, v_kmh / 3.6, limit=30))
        t += 0.1
    assert [e.type for e in m.events] == ["speeding"]
    m = Monitor([], timeout_s=100)
    for i in range(5):  # 0.5 s over: not counted
        m.update(_tick(i * 0.1, i, 40 / 3.6, limit=30))
    assert m.events == []


def test_collisions_debounced():
    m = Monitor([], timeout_s=100)
    for i in range(10):
        m.update(_tick(i * 0.1, i, 5, crash_vehicle=(i % 2 == 0)))
    assert [e.type for e in m.events] == ["collision_vehicle"]
    m.update(_tick(5.0, 20, 5, crash_vehicle=True))
    assert len(m.events) == 2


def test_terminal_events():
    m = Monitor([], timeout_s=10)
    m.update(_tick(1, 1, 5, out_of_road=True))
    assert m.ended == "route_dev"
    m = Monitor([], timeout_s=10)
    m.update(_tick(10.5, 1, 5))
    assert m.ended == "timeout"
    m = Monitor([], timeout_s=1e9)
    t = 0.0
    while not m.ended and t < BLOCKED_S + 5:
        m.update(_tick(t, 1, 0.0))
        t += 0.5
    assert m.ended == "blocked"


def test_light_cycle_and_offset():
    spec = LightSpec(0, (("red", 10.0), ("green", 5.0), ("yellow", 2.0)))
    mem = {}
    assert [light_state(spec, t, mem) for t in (0, 9.9, 10, 14.9, 15, 16.9, 17)] == \
        ["red", "red", "green", "green", "yellow", "yellow", "red"]
    shifted = LightSpec(0, (("red", 10.0), ("green", 5.0), ("yellow", 2.0)), offset=12.0)
    assert light_state(shifted, 0, {}) == "green"


def test_light_turns_red_on_approach():
    spec = LightSpec(0, turn_red_at=40.0, yellow_s=3.0, red_s=5.0)
    mem = {"distance": 80.0}
    assert light_state(spec, 0.0, mem) == "green"
    mem["distance"] = 39.0
    assert light_state(spec, 4.0, mem) == "yellow"
    assert light_state(spec, 6.5, mem) == "yellow"
    assert light_state(spec, 7.5, mem) == "red"
    assert light_state(spec, 12.5, mem) == "green"


def test_route_table():
    tracks = {r.track for r in ROUTES.values()}
    assert tracks == {"tiny", "short", "long"}
    for name in ("tiny-1", "tiny-2", "short-1", "long-1"):
        assert get_route(name).name == name
    assert len({r.seed for r in ROUTES.values()}) == len(ROUTES)
    assert any(r.traffic_density > 0 for r in ROUTES.values())
    kinds = {s.kind for r in ROUTES.values() for s in r.signs}
    assert {"stop", "speed_30", "speed_60", "speed_90"} <= kinds
    assert any(l.turn_red_at for r in ROUTES.values() for l in r.lights)
    assert any(l.cycle[0][0] == "red" and l.turn_red_at is None for r in ROUTES.values() for l in r.lights)
    with pytest.raises(KeyError):
        get_route("nope-1")


def test_bad_specs_rejected():
    with pytest.raises(ValueError):
        LightSpec(0, (("blue", 3.0),))
    with pytest.raises(ValueError):
        SignSpec("stop")
    with pytest.raises(ValueError):
        SignSpec("speed_30")
