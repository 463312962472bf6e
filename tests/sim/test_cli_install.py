"""CLI wiring, set-up checks and the bench table without the simulator."""

import json

import pytest

from tls_assist.sim import install
from tls_assist.sim.cli import _route_list, main


def test_routes_lists_all_named_routes(capsys):
    assert main(["routes", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    names = [r["name"] for r in rows]
    assert names[:2] == ["tiny-1", "tiny-2"] and "short-1" in names and "long-1" in names
    assert main(["routes"]) == 0
    assert "tiny-1" in capsys.readouterr().out


def test_usage_errors_exit_2(capsys):
    assert main(["run", "--route", "tiny-1"]) == 2  # no agent
    assert main(["run", "--route", "tiny-1", "--agent", "nobody"]) == 2
    assert main([]) == 2


def test_route_list_tracks():
    assert _route_list("tiny") == [n for n in _route_list("all") if n.startswith("tiny-")]
    assert _route_list("tiny-1,short-2") == ["tiny-1", "short-2"]
    with pytest.raises(KeyError):
        _route_list("tiny-99")


def test_assets_ready_checks_what_metadrive_checks(tmp_path):
    root = tmp_path / "metadrive"
    assert not install.assets_ready(root)
    assets = root / "assets"
    (assets / "textures" / "grass1").mkdir(parents=True)
    (assets / "textures" / "terrain").mkdir(parents=True)
    (assets / "models" / "lada").mkdir(parents=True)
    (assets / "models" / "traffic_light").mkdir(parents=True)
    (assets / "version.txt").write_text("0.4.3\n")
    assert not install.assets_ready(root)  # grass texture missing
    (assets / "textures" / install.NEW_TEXTURES[0][0]).write_bytes(b"x")
    (assets / "textures" / install.HEIGHTFIELD).write_bytes(b"x")
    assert install.assets_ready(root)
    (assets / "version.txt").write_text("0.3.0.1\n")
    assert not install.assets_ready(root)


def test_placeholder_textures_have_the_right_shapes():
    for _, kind in install.NEW_TEXTURES:
        img = install._texture(kind, 16)
        assert img.shape == (16, 16, 3) and img.dtype.name == "uint8"


def test_setup_is_noop_when_ready(monkeypatch, tmp_path):
    monkeypatch.setattr(install, "installed_metadrive_version", lambda: install.METADRIVE_VERSION)
    monkeypatch.setattr(install, "assets_ready", lambda root=None: True)
    monkeypatch.setattr(install, "egl_missing", lambda: [])
    monkeypatch.setattr(install, "metadrive_dir", lambda: tmp_path)
    monkeypatch.setattr(install.importlib.util, "find_spec", lambda name: object())
    calls = []
    monkeypatch.setattr(install.subprocess, "run", lambda *a, **k: calls.append(a))
    lines = []
    assert install.run_setup(lines.append) == 0
    assert calls == []
    assert any("already installed" in line for line in lines)
    assert any("already in place" in line for line in lines)


def test_bench_table_and_targets():
    from tls_assist.sim.bench import render_markdown, targets

    agents = {
        "no-notice": {"routes": ["tiny-1@11"], "RC": 100, "IS": 0.7, "DS": 70,
                      "infractions": dict(red_light=4, stop_sign=1, speeding=2, collisions=0, route_dev=0, timeout=0),
                      "per_route": [{"DS": 70, "RC": 100, "IS": 0.7}]},
        "tls-assist": {"routes": ["tiny-1@11"], "RC": 100, "IS": 0.97, "DS": 96,
                       "infractions": dict(red_light=1, stop_sign=0, speeding=0, collisions=0, route_dev=0, timeout=0),
                       "per_route": [{"DS": 96, "RC": 100, "IS": 0.97}]},
        "oracle": {"routes": ["tiny-1@11"], "RC": 100, "IS": 1.0, "DS": 100,
                   "infractions": dict(red_light=0, stop_sign=0, speeding=0, collisions=0, route_dev=0, timeout=0),
                   "per_route": [{"DS": 100, "RC": 100, "IS": 1.0}]},
    }
    t = targets(agents)
    assert t["violation_reduction_pct"] == pytest.approx(80.0) and t["violation_target_met"]
    assert t["ds_gap_to_oracle_pct"] == pytest.approx(4.0) and t["ds_target_met"]
    md = render_markdown({"agents": agents, "targets": t})
    assert "| tls-assist | 96.00 | 100.00 | 0.970 | 1 (-75%) | 0 (-100%)" in md


def test_sign_and_light_textures_exist():
    from tls_assist.sim import textures

    for state in textures.LIGHT_STATES:
        img = textures.load_light_texture(state)
        assert img.ndim == 3 and img.shape[0] > img.shape[1]
    for sign in textures.SIGN_FILES:
        assert textures.load_sign_texture(sign).shape[2] == 4
    assert textures.draw_light_head("red").shape == (132, 60, 3)


@pytest.mark.parametrize("name", ["strip.png", "clip.avi", "clip.mp4"])
def test_video_sink_writes(tmp_path, name):
    import numpy as np

    from tls_assist.sim.video import VideoSink

    sink = VideoSink(tmp_path / name)
    for i in range(12):
        frame = np.full((90, 160, 3), i * 10, np.uint8)
        sink.add(frame, "Red light ahead, stop the vehicle!" if i % 2 else "", "cruise")
    sink.close()
    assert (tmp_path / name).stat().st_size > 0
