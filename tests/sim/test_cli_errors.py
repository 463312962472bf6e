"""`tls-assist sim` argument mistakes: one line, exit 2, before any episode runs, and no file touched."""

import json
from pathlib import Path

import pytest

from tls_assist.config import DEFAULT_MODEL
from tls_assist.errors import InputError
from tls_assist.sim import bench, cli, probe, runner

RUN = ["run", "--route", "tiny-1", "--agent", "oracle"]
CONFIG = "lights: {relevance: true}\n"


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """A folder with a user's files (config, model, an image, a plain file) and every long step forbidden."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "my.yaml").write_text(CONFIG)
    (tmp_path / "bench.md").write_text(CONFIG)  # a config named like a bench output
    (tmp_path / "model.onnx").write_bytes(b"not really onnx")
    (tmp_path / "frame.jpg").write_bytes(b"\xff\xd8 a photo")
    (tmp_path / "afile").write_text("a plain file")

    def forbidden(*a, **k):
        raise AssertionError("the work started before the arguments were checked")

    monkeypatch.setattr(cli, "_require_sim", forbidden)
    monkeypatch.setattr(runner, "run_episode", forbidden)
    monkeypatch.setattr(bench, "run_bench", forbidden)
    monkeypatch.setattr(probe, "probe", forbidden)
    return tmp_path


def _snapshot(root: Path) -> dict:
    return {p: p.read_bytes() if p.is_file() else None for p in sorted(root.rglob("*"))}


@pytest.mark.parametrize("argv, says", [
    # 1: outputs that are inputs, or that would replace a user's file
    (RUN + ["--config", "my.yaml", "--trace", "my.yaml"], "--trace my.yaml is the --config file my.yaml"),
    (RUN + ["--save-video", "frame.jpg"], "--save-video frame.jpg already exists"),
    (RUN + ["--model", "model.onnx", "--trace", "model.onnx"], "--trace model.onnx is the model file"),
    (RUN + ["--model", "model.onnx", "--save-video", "model.onnx"], "--save-video model.onnx is the model file"),
    (RUN + ["--trace", str(DEFAULT_MODEL)], f"--trace {DEFAULT_MODEL} is the model file"),
    (RUN + ["--trace", "x.mp4", "--save-video", "x.mp4"], "--trace x.mp4 is the --save-video file"),
    (["probe", "--model", "model.onnx", "--out", "model.onnx"], "--out model.onnx is the model file"),
    (["probe", "--out", str(DEFAULT_MODEL)], "is the model file"),
    (["bench", "--config", "bench.md", "--out", "."], "is the --config file bench.md"),
    # 2: output targets that cannot be written, named by their option
    (RUN + ["--trace", "afile/t.jsonl"], "--trace afile/t.jsonl:"),
    (RUN + ["--trace", "."], "--trace . is a folder"),
    (RUN + ["--save-video", "afile/v.mp4"], "--save-video afile/v.mp4:"),
    (["bench", "--out", "afile/x"], "--out afile/x:"),
    (["bench", "--out", "afile"], "--out afile is an existing file"),
    (["probe", "--out", "afile/p.json"], "--out afile/p.json:"),
    (["probe", "--save-frames", "afile"], "--save-frames afile is an existing file"),
    # 3 and 7: names, checked up front, printed without extra quotes
    (["bench", "--agents", "nope,no-notice"], "--agents: unknown agent 'nope'; known: no-notice"),
    (["bench", "--routes", "tiny-1,nope"], "--routes: unknown route or track 'nope'"),
    (["run", "--route", "nope", "--agent", "oracle"], "--route: unknown route 'nope'; known: tiny-1"),
    # 4: --set values and keys, the config, the model
    (RUN + ["--set", "a=[1"], "--set a: value '[1' is not valid YAML"),
    (RUN + ["--set", "novalue"], "--set needs KEY=VALUE"),
    (RUN + ["--set", "detection.bogus=1"], "unknown config key 'detection.bogus'"),
    (["bench", "--agents", "tls-assist", "--set", "detection.imgsz=[1"], "--set detection.imgsz"),
    (RUN + ["--config", "missing.yaml"], "missing.yaml"),
    (RUN + ["--model", "missing.onnx"], "--model missing.onnx: no such file"),
    # 5: ranges
    (RUN + ["--steps", "-7"], "--steps must be a whole number >= 1"),
    (RUN + ["--steps", "0"], "--steps must be a whole number >= 1"),
    (RUN + ["--perceive-every", "-4"], "--perceive-every must be a whole number >= 1"),
    (["bench", "--steps", "-5", "--jobs", "-3", "--perceive-every", "0"], "--steps must be a whole number >= 1"),
    (["bench", "--jobs", "-3"], "--jobs must be a whole number >= 1"),
    (["bench", "--jobs", "0"], "--jobs must be a whole number >= 1"),
    (["bench", "--perceive-every", "0"], "--perceive-every must be a whole number >= 1"),
    (["bench", "--routes", ""], "--routes '' names nothing"),
    (["bench", "--routes", " , "], "--routes ' , ' names nothing"),
    (["bench", "--agents", ""], "--agents '' names nothing"),
    # 6: video suffixes
    (RUN + ["--save-video", "out.txt"], "'.txt' is not written; give a video (.mp4/.avi) or a strip"),
    (RUN + ["--save-video", "out"], "--save-video out: no suffix"),
    # 7: probe distances
    (["probe", "--distances", "a,b"], "--distances takes comma-separated distances in metres"),
    (["probe", "--distances", "10,-1"], "got '-1'"),
    (["probe", "--distances", "10,nan"], "got 'nan'"),
    (["probe", "--distances", ""], "--distances takes"),
])
def test_mistakes_are_one_line_exit_2_before_any_work(workdir, capsys, argv, says):
    before = _snapshot(workdir)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("tls-assist sim: error: ") and says in lines[0], lines[0]
    assert not lines[0].startswith('tls-assist sim: error: "'), lines[0]  # not str(KeyError)
    assert _snapshot(workdir) == before  # nothing overwritten, nothing created


def test_mistake_through_the_main_entry_point(workdir, capsys):
    from tls_assist.cli.main import main

    assert main(["sim", *RUN, "--config", "my.yaml", "--trace", "my.yaml"]) == 2
    assert "--trace my.yaml is the --config file" in capsys.readouterr().err
    assert (workdir / "my.yaml").read_text() == CONFIG


class _Result:
    trace = [{"t": 0.1, "notice": ""}, {"t": 0.2, "notice": "stop"}]

    def summary(self):
        return {"route": "tiny-1", "agent": "oracle", "DS": 1.0, "RC": 1.0, "IS": 1.0, "status": "Failed",
                "infractions": {}, "frames": 0, "fps": 1.0}


def test_good_arguments_reach_the_run_and_folders_are_created(workdir, monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(cli, "_require_sim", lambda: None)
    monkeypatch.setattr(runner, "run_episode", lambda *a, **k: calls.append((a, k)) or _Result())
    argv = RUN + ["--steps", "3", "--trace", "new/dir/t.jsonl", "--save-video", "new/v.mp4", "--set",
                  "detection.imgsz=960", "--json"]
    assert cli.main(argv) == 0
    (args, kw), = calls
    assert args == ("tiny-1", "oracle") and kw["steps"] == 3 and kw["video"] == "new/v.mp4"
    assert kw["pipeline_overrides"] == {"detection.imgsz": 960}
    assert json.loads(capsys.readouterr().out)["DS"] == 1.0
    assert [json.loads(x) for x in (workdir / "new/dir/t.jsonl").read_text().splitlines()] == _Result.trace


def test_bench_and_probe_get_checked_names(workdir, monkeypatch, capsys):
    seen = {}
    monkeypatch.setattr(cli, "_require_sim", lambda: None)
    monkeypatch.setattr(bench, "run_bench", lambda routes, agents, out, **k: seen.update(routes=routes, agents=agents)
                        or {"agents": {}, "targets": {}})
    assert cli.main(["bench", "--routes", "tiny-1, tiny-1,tiny-2", "--agents", "oracle,,oracle", "--out", "b"]) == 0
    assert seen == {"routes": ["tiny-1", "tiny-2"], "agents": ["oracle"]}
    monkeypatch.setattr(probe, "probe", lambda model, dists, **k: {"distances_m": dists})
    assert cli.main(["probe", "--distances", "10, 20.5", "--json", "--out", "p/probe.json"]) == 0
    assert json.loads((workdir / "p/probe.json").read_text()) == {"distances_m": [10.0, 20.5]}


def test_run_bench_checks_names_before_any_episode(tmp_path):
    with pytest.raises(KeyError, match="unknown agent 'nope'"):
        bench.run_bench(["tiny-1"], ["no-notice", "nope"], tmp_path / "out")
    with pytest.raises(KeyError, match="unknown route 'nope'"):
        bench.run_bench(["tiny-1", "nope"], ["no-notice"], tmp_path / "out")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("name", ["clip.txt", "clip", "clip.gif"])
def test_video_sink_refuses_suffixes_it_cannot_write(tmp_path, name):
    from tls_assist.sim.video import VideoSink, check_target

    with pytest.raises(InputError, match=r"\.mp4/\.avi.*\.png/\.jpg"):
        check_target(tmp_path / name)
    with pytest.raises(InputError):
        VideoSink(tmp_path / name)
    assert list(tmp_path.iterdir()) == []


def test_video_sink_raises_when_the_writer_does_not_open(tmp_path, monkeypatch):
    import numpy as np

    from tls_assist.sim import video

    class Closed:
        def __init__(self, *a):
            pass

        def isOpened(self):
            return False

        def release(self):
            pass

    monkeypatch.setattr(video.cv2, "VideoWriter", Closed)
    with pytest.raises(InputError, match="could not open a .mp4 video writer"):
        video.check_target(tmp_path / "clip.mp4")
    sink = video.VideoSink(tmp_path / "clip.mp4")
    with pytest.raises(InputError, match="clip.mp4"):
        sink.add(np.zeros((90, 160, 3), np.uint8), "", "")
    sink.close()
