"""`tls-assist run` end to end on real CARLA frames (examples/carla, Town02: held out from training) with the
shipped model."""

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from tls_assist.cli.main import main

LABELS = Path(__file__).resolve().parents[2] / "examples" / "carla" / "labels"


def run(capsys, *argv):
    code = main([*map(str, argv), *(["--no-progress"] if argv[0] == "run" else [])])
    out, err = capsys.readouterr()
    return code, [json.loads(line) for line in out.splitlines()], err


def labelled_lights(stem, size=(380, 640)):
    h, w = size
    boxes = []
    for line in (LABELS / f"{stem}.txt").read_text().splitlines():
        cls, x, y, bw, bh = map(float, line.split())
        if int(cls) == 3:
            boxes.append(((x - bw / 2) * w, (y - bh / 2) * h, (x + bw / 2) * w, (y + bh / 2) * h))
    return boxes


def centre_inside(box, target, margin=4):
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    return target[0] - margin <= cx <= target[2] + margin and target[1] - margin <= cy <= target[3] + margin


@pytest.fixture(scope="module")
def single_view_run(tmp_path_factory):
    """One run over the example folder, shared by the checks below (the model is the slow part)."""
    out = tmp_path_factory.mktemp("run")
    code = main(["run", "examples/carla", "--out", str(out / "r.jsonl"), "--save-vis", str(out / "vis"),
                 "--no-progress"])
    return code, [json.loads(line) for line in (out / "r.jsonl").read_text().splitlines()], out


def test_one_record_per_frame_with_the_schema(single_view_run, example_frames):
    code, records, _ = single_view_run
    assert code == 0
    assert [Path(r["source"]).name for r in records] == [p.name for p in example_frames]
    for record in records:
        assert record["view"] == "single" and record["image_size"] == [380, 640]
        assert record["light"] in {"red", "yellow", "green", "off", "none"}
        assert record["sign"] in {"stop", "yield", "speed_30", "speed_60", "speed_90", "none"}
        assert isinstance(record["message"], str) and "error" not in record
        assert record["timings_ms"]["detection"] > 0
        for d in record["detections"]:
            x1, y1, x2, y2 = d["box"]
            assert 0 <= x1 <= x2 <= 640 and 0 <= y1 <= y2 <= 380 and 0 < d["conf"] <= 1


def test_the_shipped_model_finds_the_labelled_lights(single_view_run, example_frames):
    _, records, _ = single_view_run
    hits = total = 0
    for record, frame in zip(records, example_frames):
        for target in labelled_lights(frame.stem):
            if target[3] - target[1] < 15:
                continue  # the label pack's small heads are often without a visible lamp
            total += 1
            hits += any(centre_inside(d["box"], target) for d in record["detections"] if d["cls"] in
                        {"red", "yellow", "green", "off"})
    assert total >= 4
    assert hits / total >= 0.5, f"only {hits} of {total} labelled lights >= 15 px found"
    assert any(r["message"] for r in records), "no frame produced a message"


def test_save_vis_writes_one_annotated_frame_each(single_view_run, example_frames):
    _, _, out = single_view_run
    written = sorted((out / "vis").glob("*.jpg"))
    assert len(written) == len(example_frames)
    assert cv2.imread(str(written[0])).shape == (380, 640, 3)


def test_replay_of_a_run_reproduces_its_decisions(single_view_run, capsys):
    _, records, out = single_view_run
    code, replayed, _ = run(capsys, "replay", out / "r.jsonl")
    assert code == 0
    assert [(r["light"], r["light_raw"], r["sign"], r["message"]) for r in replayed] == [
        (r["light"], r["light_raw"], r["sign"], r["message"]) for r in records]


def test_corrupt_frames_give_error_records_and_the_run_goes_on(tmp_path, capsys, example_frames):
    shutil.copy(example_frames[0], tmp_path / "a.jpg")
    (tmp_path / "b.jpg").write_bytes(b"\xff\xd8 this is not a jpeg")
    (tmp_path / "c.png").write_bytes(b"")
    shutil.copy(example_frames[1], tmp_path / "d.jpg")
    code, records, err = run(capsys, "run", tmp_path)
    assert code == 1
    assert len(records) == 4
    assert "error" not in records[0] and "error" not in records[3]
    assert "cannot decode image" in records[1]["error"] and "cannot decode image" in records[2]["error"]
    assert "2 frame(s) failed" in err and "Traceback" not in err


def test_video_input(tmp_path, capsys, example_frames):
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 380))
    for frame in example_frames[:3]:
        writer.write(cv2.imread(str(frame)))
    writer.release()
    code, records, _ = run(capsys, "run", video)
    assert code == 0
    assert [r["source"] for r in records] == [f"{video}#{i}" for i in range(3)]


def _three_views(example_frames, folder, count=3, drop_right_after=None):
    for name in ("left", "front", "right"):
        (folder / name).mkdir()
    for i, frame in enumerate(example_frames[:count]):
        image = cv2.imread(str(frame))
        cv2.imwrite(str(folder / "front" / f"{i:03d}.png"), cv2.resize(image, (1200, 900)))
        cv2.imwrite(str(folder / "left" / f"{i:03d}.png"), cv2.resize(image[:, :320], (400, 300)))
        if drop_right_after is None or i < drop_right_after:
            cv2.imwrite(str(folder / "right" / f"{i:03d}.png"), cv2.resize(image[:, 320:], (400, 300)))


def test_multi_view_is_stitched_and_falls_back_when_a_view_runs_out(tmp_path, capsys, example_frames):
    _three_views(example_frames, tmp_path, count=3, drop_right_after=2)
    code, records, err = run(capsys, "run", "--left", tmp_path / "left", "--front", tmp_path / "front",
                             "--right", tmp_path / "right")
    assert code == 0
    assert [r["view"] for r in records] == ["stitched", "stitched", "fallback"]
    assert "1 frame(s) were not stitched and fell back to the front view (the first: preprocessing: right" in err
    assert records[0]["image_size"] == [720, 1280]
    assert records[2]["image_size"] == [900, 1200]  # the front view itself
    assert any("right" in reason for reason in records[2]["reasons"])


@pytest.mark.parametrize(
    "argv, message_part",
    [
        (["run", "/nonexistent/frames"], "does not exist"),
        (["run", "README.md"], "neither an image"),
        (["run", "examples/carla", "--set", "detection.light_model=/nonexistent/model.onnx"], "not found"),
        (["run", "examples/carla", "--set", "detection.light_model=BROKEN"], "cannot be loaded by onnxruntime"),
        (["run", "--front", "examples/carla"], "needs all of --left, --front and --right"),
        (["run"], "no input"),
        (["run", "examples/carla", "--out", "/nonexistent/dir/r.jsonl"], "No such file or directory; create its folder"),
        (["run", "examples/carla", "--set", "detection.light_model=examples"], "examples is a folder, not an ONNX file"),
    ],
)
def test_usage_errors(tmp_path, capsys, argv, message_part):
    broken = tmp_path / "broken.onnx"
    broken.write_bytes(b"not a model at all")
    argv = [a.replace("BROKEN", str(broken)) for a in argv]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2
    assert message_part in err
    assert "Traceback" not in err


@pytest.mark.parametrize("option, target", [
    ("--out", "frames/a.jpg"),
    ("--out", "a.jpg"),
    ("--save-vis", "frames"),
])
def test_an_output_that_is_an_input_is_refused_and_the_input_kept(tmp_path, capsys, example_frames, option,
                                                                   target):
    (tmp_path / "frames").mkdir()
    for folder in (tmp_path, tmp_path / "frames"):
        shutil.copy(example_frames[0], folder / "a.jpg")
    before = (tmp_path / "a.jpg").read_bytes()
    source = tmp_path / ("a.jpg" if target == "a.jpg" else "frames")
    code = main(["run", str(source), option, str(tmp_path / target), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "writing there would overwrite it" in err
    assert (tmp_path / "a.jpg").read_bytes() == before == (tmp_path / "frames" / "a.jpg").read_bytes()


def test_a_subfolder_named_like_an_image_is_no_frame(tmp_path, capsys, example_frames):
    shutil.copy(example_frames[0], tmp_path / "a.jpg")
    (tmp_path / "b.jpg").mkdir()
    code, records, err = run(capsys, "run", tmp_path)
    assert code == 0 and [Path(r["source"]).name for r in records] == ["a.jpg"]


def test_a_failed_write_is_one_line_and_keeps_what_was_written(capsys, example_frames):
    code = main(["run", str(example_frames[0]), "--out", "/dev/full", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 1
    assert "cannot write the output: No space left on device" in err and "Traceback" not in err


def test_a_closed_pipe_stops_the_run_quietly(example_frames):
    import subprocess
    import sys

    head = subprocess.run(f"{sys.executable} -m tls_assist.cli.main run examples/carla --no-progress | head -1",
                          shell=True, capture_output=True, text=True, timeout=300,
                          cwd=Path(__file__).resolve().parents[2])
    assert json.loads(head.stdout)["frame"] == 0
    assert "Traceback" not in head.stderr and "BrokenPipeError" not in head.stderr


def test_bgra_and_rgb_frames_give_the_same_result(example_frames):
    """The API accepts CARLA's BGRA buffers with an explicit colour order."""
    from tls_assist import Pipeline

    bgr = cv2.imread(str(example_frames[6]))
    results = {}
    for order, image in (("bgr", bgr), ("bgra", cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA)),
                         ("rgb", cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))):
        result = Pipeline.from_config(**{"preprocessing.colour_order": order}).step(np.ascontiguousarray(image))
        results[order] = [(d.cls, round(d.conf, 3)) for d in result.detections]
    assert results["bgr"] == results["bgra"] == results["rgb"]
