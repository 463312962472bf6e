"""``tls-assist eval`` end to end on 3 example CARLA frames with labels written here.

The labels are the model's own detections above a confidence t, plus one small ``yield`` sign where nothing is,
so the known answers are: every class P = R = 1 at --conf t except yield, whose recall is n / (n + 1).
Uses the shipped model (or the one in $TLS_ASSIST_EVAL_TEST_MODEL); skipped when there is none.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import fields
from pathlib import Path

import cv2
import numpy as np
import pytest

from tls_assist.config import DEFAULT_MODEL, DetectionConfig
from tls_assist.evaluation.cli import CONFIG_FLAGS, build_parser, main
from tls_assist.types import ALL_CLASSES, LIGHT_STATES

MODEL = Path(os.environ.get("TLS_ASSIST_EVAL_TEST_MODEL", DEFAULT_MODEL))
needs_model = pytest.mark.skipif(not MODEL.is_file(), reason=f"no model at {MODEL} (the shipped model is not built "
                                                             "yet; set TLS_ASSIST_EVAL_TEST_MODEL to use another)")
FAKE_YIELD = (3.0, 3.0, 7.0, 11.0)  # 4 x 8 px in the top-left corner: no detection can match it


@pytest.fixture(scope="module")
def labelled(tmp_path_factory, example_frames):
    from tls_assist.detection.onnx_detector import OnnxDetector

    root = tmp_path_factory.mktemp("evalset")
    names = list(reversed(ALL_CLASSES))  # label ids differ from the model's: classes map by name
    det = OnnxDetector(MODEL, {c: 0.001 for c in ALL_CLASSES}, imgsz=640)
    found = []
    for src in (example_frames[0], example_frames[6], example_frames[11]):
        dst = root / "images" / "val" / src.name
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)
        rgb = cv2.cvtColor(cv2.imread(str(dst)), cv2.COLOR_BGR2RGB)
        found.append((dst, rgb.shape[:2], det.detect(rgb)))
    confs = sorted((d.conf for _, _, dets in found for d in dets), reverse=True)
    assert confs, "the model detects nothing at all on the example frames"
    t = 0.5 if confs[0] >= 0.5 else confs[min(4, len(confs) - 1)]
    counts = {c: 0 for c in ALL_CLASSES}
    for k, (dst, (h, w), dets) in enumerate(found):
        rows = []
        for d in dets:
            x1, y1, x2, y2 = d.box
            if d.conf >= t and x2 - x1 > 1 and y2 - y1 > 1:
                rows.append((d.cls, d.box))
        if k == 0:
            rows.append(("yield", FAKE_YIELD))
        lines = []
        for cls, (x1, y1, x2, y2) in rows:
            counts[cls] += 1
            lines.append(f"{names.index(cls)} {(x1 + x2) / 2 / w:.6f} {(y1 + y2) / 2 / h:.6f} "
                         f"{(x2 - x1) / w:.6f} {(y2 - y1) / h:.6f}")
        label = root / "labels" / "val" / (dst.stem + ".txt")
        label.parent.mkdir(parents=True, exist_ok=True)
        label.write_text("\n".join(lines) + "\n")
    names_yaml = "\n".join(f'  {i}: "{n}"' for i, n in enumerate(names))
    (root / "data.yaml").write_text(f"path: {root}\nval: images/val\nnames:\n{names_yaml}\n")
    return root / "data.yaml", t, counts


@needs_model
def test_eval_end_to_end(labelled, tmp_path, capsys):
    data, t, counts = labelled
    out = tmp_path / "eval.json"
    rc = main(["--data", str(data), "--model", str(MODEL), "--imgsz", "640", "--conf", repr(t),
               "--latency-runs", "2", "--latency-warmup", "1", "--json", str(out), "--no-progress",
               "--contact-sheets", str(tmp_path / "sheets"), "--sign-classifier", "none", "--light-classifier", "none",
               "--lamp-look-windows", "0", "--coarse-factor", "0", "--small-light-windows", "0", "--rows", "1"])  # the first pass, whole frame
    assert rc == 0
    text = capsys.readouterr().out
    for heading in ("### Models (Table I)", "#### Per class", "#### By object height", "#### Light state confusion",
                    "#### Latency", "#### Targets"):
        assert heading in text
    assert "* small frames: also seen enlarged toward a longest side of 640 px (at most 2x), for objects under 25 px" \
        in text
    assert "* coarse pass for large objects: off" in text
    assert "* large frames: seen at full resolution" in text
    res = json.loads(out.read_text())
    assert res["dataset"]["images"] == 3 and res["settings"]["classifiers"] == []  # the labels are the detector's
    assert res["settings"]["lamp_look_windows"] == 0
    (m,) = res["models"]
    assert m["info"]["params"] > 0 and m["info"]["file_mb"] > 0
    for cls, n in counts.items():
        row = m["metrics"]["classes"][cls]
        assert row["gt"] == n
        if cls == "yield":
            assert row["recall"] == pytest.approx((n - 1) / n)
        elif n:
            assert row["recall"] == 1.0 and row["precision"] == 1.0 and row["ap50"] == pytest.approx(1.0)
    inputs = {r["input"] for r in m["latency"]["rows"]}
    assert inputs == {"720x1280", "380x640"}
    assert m["panorama_median_ms"] > 0
    assert {t["key"] for t in m["targets"]} >= {"light_ge15_recall", "light_state_accuracy", "latency_720x1280"}
    # what limits the panorama's latency: the first pass's compute floor, on the onnxruntime CPU rows
    (pano,) = [r for r in m["latency"]["rows"] if r["backend"] == "onnxruntime-cpu" and r["input"] == "720x1280"]
    floor = pano["compute_floor"]
    assert floor["input_shape"] == [1, 3, 384, 640] and floor["floor_ms"] > 0  # --imgsz 640, every row
    assert not any("compute_floor" in r for r in m["latency"]["rows"] if r is not pano)
    (latency_target,) = [t for t in m["targets"] if t["key"] == "latency_720x1280"]
    assert latency_target["note"].startswith(f"compute floor of the first pass {floor['floor_ms']:.1f} ms here (")
    assert "| compute floor ms |" in text and "* compute floor (onnxruntime-cpu, threads auto, 720x1280): " in text
    sheets = m["contact_sheets"]["sheets"]
    assert sheets["signs_misses"]["count"] == 1  # the fake yield sign, nothing else
    assert sum(s["count"] for s in sheets.values()) == 1
    assert all(Path(s["file"]).is_file() for s in sheets.values())


@needs_model
def test_eval_of_generic_labels_scores_families(labelled, tmp_path, capsys):
    """The same frames labelled as the CARLA pack labels them (vehicle, traffic_light, traffic_sign: no state,
    no type): every family object found at --conf t, the per-class rows without ground truth."""
    data, t, counts = labelled
    root = tmp_path / "generic"
    shutil.copytree(data.parent / "images", root / "images")
    reversed_names = list(reversed(ALL_CLASSES))
    for label in (data.parent / "labels" / "val").glob("*.txt"):
        rows = [line.split() for line in label.read_text().splitlines() if line.strip()]
        lines = [" ".join(["1" if reversed_names[int(r[0])] in LIGHT_STATES else "2", *r[1:]]) for r in rows]
        (root / "labels" / "val").mkdir(parents=True, exist_ok=True)
        (root / "labels" / "val" / label.name).write_text("\n".join(lines) + "\n")
    (root / "data.yaml").write_text(f"path: {root}\nval: images/val\nnames:\n  0: vehicle\n  1: traffic_light\n"
                                    "  2: traffic_sign\n")
    out = tmp_path / "eval.json"
    rc = main(["--data", str(root / "data.yaml"), "--model", str(MODEL), "--imgsz", "640", "--conf", repr(t),
               "--latency-runs", "0", "--json", str(out), "--no-progress", "--sign-classifier", "none",
               "--light-classifier", "none", "--lamp-look-windows", "0", "--coarse-factor", "0",
               "--small-light-windows", "0", "--rows", "1"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "P / R / F1 / mAP of the families" in text and "traffic_light boxes name no light state" in text
    (m,) = json.loads(out.read_text())["models"]
    met = m["metrics"]
    n_lights = sum(n for c, n in counts.items() if c in LIGHT_STATES)
    n_signs = sum(counts.values()) - n_lights
    assert met["light_detection"]["gt"] == n_lights and met["light_detection"]["recall"] == 1.0
    assert met["sign_detection"]["gt"] == n_signs
    assert met["sign_detection"]["found"] == n_signs - 1  # all but the fake yield
    assert met["families"]["precision"] == 1.0
    assert all(row["gt"] == 0 for row in met["classes"].values())
    assert met["light_detection"]["confusion"]["without_state"] == {"gt": n_lights, "found": n_lights}


@needs_model
@pytest.mark.parametrize("flags, expected", [
    ([], ["sign_classifier.onnx", "light_classifier.onnx"]),  # the config's: shipped
    (["--sign-classifier", "shipped", "--light-classifier", "shipped"],
     ["sign_classifier.onnx", "light_classifier.onnx"]),
    (["--light-classifier", "none"], ["sign_classifier.onnx"]),
])
def test_the_crop_classifier_flags_speak_the_configs_words(labelled, capsys, flags, expected):
    data, _, _ = labelled
    rc = main(["--data", str(data), "--model", str(MODEL), "--imgsz", "640", "--latency-runs", "0", "--json", "-",
               "--no-progress", *flags])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert [Path(c).name for c in res["settings"]["classifiers"]] == expected
    assert res["settings"]["lamp_look_windows"] == 8  # the config's second look
    assert res["settings"]["rows"] == 0.8 and res["settings"]["lamp_look_rows"] == 0.65
    assert res["settings"]["min_imgsz"] == 640  # the config's: small frames are also seen enlarged
    assert res["settings"]["coarse_factor"] == 8  # the config's coarse pass for large objects
    assert res["settings"]["focus_imgsz"] == 0  # the config's: large frames at full resolution


@needs_model
def test_the_focus_flag_sets_the_coarse_to_fine_layer(labelled, capsys):
    data, _, _ = labelled
    rc = main(["--data", str(data), "--model", str(MODEL), "--latency-runs", "0", "--no-progress",
               "--focus-imgsz", "320", "--limit", "1"])
    assert rc == 0
    assert "* large frames: longer than 320 px seen shrunk to it, small proposals at full resolution" in \
        capsys.readouterr().out


@needs_model
@pytest.mark.parametrize("flags, shape, said", [
    ([], [1, 3, 288, 640], "* the latency rows' panorama: seen shrunk to 640 px, small proposals at full resolution, "
                           "as the pipeline sees a stitched one"),
    (["--panorama-focus-imgsz", "0"], [1, 3, 576, 1280], "* the latency rows' panorama: seen at full resolution"),
])
def test_the_latency_panorama_is_seen_as_the_pipeline_sees_a_stitched_one(labelled, capsys, flags, shape, said):
    data, _, _ = labelled
    rc = main(["--data", str(data), "--model", str(MODEL), "--latency-runs", "1", "--latency-warmup", "0",
               "--no-progress", "--limit", "1", "--json", "-", *flags])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert res["settings"]["focus_imgsz"] == 0  # the dataset's own frames stay at full resolution
    rows = {(r["backend"], r["input"]): r for r in res["models"][0]["latency"]["rows"]}
    assert rows[("onnxruntime-cpu", "720x1280")]["compute_floor"]["input_shape"] == shape
    main(["--data", str(data), "--model", str(MODEL), "--latency-runs", "0", "--no-progress", "--limit", "1", *flags])
    assert said in capsys.readouterr().out


@needs_model
def test_the_second_look_adds_lights_only(labelled, capsys):
    data, _, _ = labelled
    rows = {}
    for windows in ("0", "8"):
        rc = main(["--data", str(data), "--model", str(MODEL), "--imgsz", "640", "--latency-runs", "0", "--json",
                   "-", "--no-progress", "--lamp-look-windows", windows])
        assert rc == 0
        rows[windows] = json.loads(capsys.readouterr().out)["models"][0]["metrics"]["classes"]
    for cls in ("stop", "yield", "speed_30", "speed_60", "speed_90"):
        assert rows["8"][cls]["pred"] == rows["0"][cls]["pred"]
    lights = ("red", "yellow", "green", "off")
    assert sum(rows["8"][c]["pred"] for c in lights) >= sum(rows["0"][c]["pred"] for c in lights)


@needs_model
def test_two_models_give_two_rows_and_json_to_stdout(labelled, capsys):
    data, t, _ = labelled
    rc = main(["--data", str(data), "--model", str(MODEL), "--model", str(MODEL), "--imgsz", "640",
               "--latency-runs", "0", "--json", "-", "--no-progress", "--limit", "1"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert len(res["models"]) == 2 and res["models"][0]["latency"]["rows"] == []
    assert res["dataset"]["images"] == 3 and res["models"][0]["metrics"]["images"] == 1


@pytest.mark.parametrize("args, message", [
    (["--data", "/nonexistent/data.yaml"], "expected a data.yaml"),
    (["--data", "{data}", "--model", "/nonexistent/m.onnx"], "model file /nonexistent/m.onnx not found"),
    (["--data", "{data}", "--imgsz", "100", "--model", "{data}"], "multiple of 32"),
    (["--data", "{data}", "--conf", "2", "--model", "{data}"], "--conf must lie in"),
    (["--data", "{data}", "--lamp-look-windows", "-1", "--model", "{data}"],
     "--lamp-look-windows: detection.lamp_look_windows must be >= 0"),
    (["--data", "{data}", "--rows", "0", "--model", "{data}"], "--rows: detection.rows must lie in (0, 1]"),
    (["--data", "{data}", "--min-imgsz", "-1", "--model", "{data}"], "--min-imgsz: detection.min_imgsz must be >= 0"),
    (["--data", "{data}", "--coarse-factor", "-1", "--model", "{data}"],
     "--coarse-factor: detection.coarse_factor must be >= 0"),
    (["--data", "{data}", "--focus-imgsz", "100", "--model", "{data}"],
     "--focus-imgsz: detection.focus_imgsz must be 0 (off) or at least 160"),
    (["--data", "{data}", "--nms-iou", "0", "--model", "{data}"], "--nms-iou must lie in (0, 1]"),
    (["--data", "{data}", "--nms-iou", "1.5", "--model", "{data}"], "--nms-iou must lie in (0, 1]"),
    (["--data", "{data}", "--nms-iou", "nan", "--model", "{data}"], "--nms-iou must lie in (0, 1]"),
    (["--data", "{data}", "--max-det", "-5", "--model", "{data}"], "--max-det must be >= 1"),
    (["--data", "{data}", "--max-det", "0", "--model", "{data}"], "--max-det must be >= 1"),
    (["--data", "{data}", "--min-conf", "5", "--model", "{data}"], "--min-conf must lie in [0, 1]"),
    (["--data", "{data}", "--min-conf", "-0.1", "--model", "{data}"], "--min-conf must lie in [0, 1]"),
    (["--data", "{data}", "--latency-warmup", "-1", "--model", "{data}"], "--latency-warmup must be >= 0"),
    (["--data", "{data}", "--threads", "1", "-2", "--model", "{data}"], "--threads must be >= 0"),
])
def test_usage_errors_exit_2(tmp_path, capsys, args, message):
    data = tmp_path / "data.yaml"
    data.write_text("names: [stop]\nval: images\n")
    (tmp_path / "images").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "a.jpg"), np.zeros((8, 8, 3), np.uint8))
    rc = main([a.format(data=data) for a in args])
    assert rc == 2
    assert message in capsys.readouterr().err


def tiny_dataset(root: Path, label: str = "0 0.5 0.5 0.25 0.25\n") -> Path:
    """root/data.yaml naming one class, one 8 x 8 image with ``label`` as its label file, and root/notes.txt."""
    (root / "images").mkdir(parents=True)
    (root / "labels").mkdir()
    cv2.imwrite(str(root / "images" / "a.jpg"), np.zeros((8, 8, 3), np.uint8))
    (root / "labels" / "a.txt").write_text(label)
    (root / "notes.txt").write_text("not an output\n")
    data = root / "data.yaml"
    data.write_text("names: [stop]\nval: images\n")
    return data


def eval_error(args: list[str], capsys) -> str:
    """The one error line of a run that must fail with a usage error (exit 2), no traceback."""
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("tls-assist eval: error: ") and err.count("\n") == 1 and "Traceback" not in err
    return err


@pytest.mark.parametrize("line, message", [
    ("nan 0.5 0.5 0.1 0.1", "class id nan is not a whole number"),
    ("inf 0.5 0.5 0.1 0.1", "class id inf is not a whole number"),
    ("-inf 0.5 0.5 0.1 0.1", "class id -inf is not a whole number"),
    ("3.7 0.5 0.5 0.1 0.1", "class id 3.7 is not a whole number"),
    ("-1 0.5 0.5 0.1 0.1", "class id -1 is negative"),
    ("0 nan 0.5 0.1 0.1", "coordinate nan is not a finite number"),
    ("0 0.5 0.5 inf 0.1", "coordinate inf is not a finite number"),
    ("0 0.5 1.5 0.1 0.1", "coordinate 1.5 lies outside [0, 1]"),
    ("0 320 240 16 32", "coordinate 320.0 lies outside [0, 1] (is the label in pixels, not normalised?)"),
    ("0 0.5 0.5 0.1 -0.01", "coordinate -0.01 lies outside [0, 1]"),
    ("0 0.1 0.2 0.3 nan 0.3 0.6 0.1 0.6", "coordinate nan is not a finite number"),  # polygon
    ("0 0.1 0.2 1.3 0.2 0.3 0.6 0.1 0.6", "coordinate 1.3 lies outside [0, 1]"),
])
def test_a_bad_label_line_names_file_line_and_the_format(tmp_path, capsys, line, message):
    data = tiny_dataset(tmp_path, f"0 0.5 0.5 0.1 0.1\n{line}\n")
    err = eval_error(["--data", str(data), "--model", str(data)], capsys)
    assert f"{tmp_path / 'labels' / 'a.txt'}:2: {message}" in err
    assert "a YOLO label line is 'cls xc yc w h'" in err and "fix or remove the line" in err


@pytest.mark.parametrize("bad, data, message", [
    ("labels/a.txt", "data.yaml", "label file {tmp}/labels/a.txt is not UTF-8 text"),
    ("data.yaml", "data.yaml", "dataset YAML {tmp}/data.yaml is not UTF-8 text"),
    ("data.yaml", ".", "dataset YAML {tmp}/data.yaml is not UTF-8 text"),  # a folder dataset's names
    ("classes.txt", ".", "class names file {tmp}/classes.txt is not UTF-8 text"),
    ("val.txt", "list.yaml", "image list {tmp}/val.txt is not UTF-8 text"),
])
def test_a_file_that_is_not_utf8_is_named(tmp_path, capsys, bad, data, message):
    tiny_dataset(tmp_path)
    (tmp_path / "list.yaml").write_text("names: [stop]\nval: val.txt\n")
    if bad == "classes.txt":  # a folder's data.yaml comes first
        (tmp_path / "data.yaml").unlink()
    (tmp_path / bad).write_bytes("names: [st\u00f6p]\n".encode("latin-1"))
    err = eval_error(["--data", str(tmp_path / data), "--model", str(tmp_path / "notes.txt")], capsys)
    assert message.format(tmp=tmp_path) in err and "save it as UTF-8" in err


@pytest.mark.parametrize("data", ["data.yaml", "."])
def test_malformed_yaml_is_named_with_its_line(tmp_path, capsys, data):
    tiny_dataset(tmp_path)
    (tmp_path / "data.yaml").write_text("names: [stop\nval: [\n")
    err = eval_error(["--data", str(tmp_path / data), "--model", str(tmp_path / "notes.txt")], capsys)
    assert f"{tmp_path / 'data.yaml'} is not valid YAML (line 2, column 4: " in err and "fix the file" in err


@pytest.mark.parametrize("args, message", [
    # an output that is an input: refused, the input kept
    (["--json", "{data}"], "--json {data} is the --data input {data}: writing there would overwrite it"),
    (["--contact-sheets", "{data}"], "--contact-sheets {data} is the --data input {data}"),
    (["--json", "{model}"], "--json {model} is the model file {model}"),
    (["--json", "{tmp}/labels/a.txt"], "--json {tmp}/labels/a.txt is the dataset's file"),
    (["--json", "{tmp}/images/a.jpg"], "--json {tmp}/images/a.jpg is the dataset's file"),
    (["--data", "{tmp}", "--json", "{tmp}/data.yaml"], "--json {tmp}/data.yaml is the dataset's file"),
    (["--json", "{tmp}/cfg.yaml", "--config", "{tmp}/cfg.yaml"], "--json {tmp}/cfg.yaml is the --config file"),
    (["--json", "{tmp}/s.onnx", "--sign-classifier", "{tmp}/s.onnx"], "--json {tmp}/s.onnx is the crop classifier"),
    # an output that cannot be written: said before any work (the model is not even loaded)
    (["--contact-sheets", "{tmp}/notes.txt"], "--contact-sheets {tmp}/notes.txt is an existing file: give a folder"),
    (["--contact-sheets", "{tmp}/notes.txt/sheets"], "{tmp}/notes.txt is a file, not a folder"),
    (["--json", "{tmp}/notes.txt/x.json"], "--json {tmp}/notes.txt/x.json: {tmp}/notes.txt is a file, not a folder"),
    (["--json", "{tmp}/images"], "--json {tmp}/images is a folder: give a file path"),
])
def test_outputs_are_checked_before_any_work_and_never_overwrite_an_input(tmp_path, capsys, args, message):
    data = tiny_dataset(tmp_path / "d")
    tmp, model = tmp_path / "d", tmp_path / "m.onnx"
    model.write_bytes(b"not an onnx model")  # loading it would be the first work and fail otherwise
    (tmp / "cfg.yaml").write_text("detection:\n  imgsz: 640\n")
    (tmp / "s.onnx").write_bytes(b"classifier")
    before = {p: p.read_bytes() for p in tmp.rglob("*") if p.is_file()}
    given = [a.format(data=data, tmp=tmp, model=model) for a in args]
    err = eval_error(["--data", str(data), "--model", str(model), *given], capsys)
    assert message.format(data=data, tmp=tmp, model=model) in err
    assert {p: p.read_bytes() for p in tmp.rglob("*") if p.is_file()} == before  # nothing lost, nothing written
    assert model.read_bytes() == b"not an onnx model"


@needs_model
def test_json_into_a_missing_folder_creates_it(tmp_path, capsys):
    data = tiny_dataset(tmp_path / "d")
    out = tmp_path / "new" / "sub" / "eval.json"
    assert main(["--data", str(data), "--model", str(MODEL), "--imgsz", "320", "--latency-runs", "0", "--no-progress",
                 "--sign-classifier", "none", "--light-classifier", "none", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["dataset"]["images"] == 1


@needs_model
@pytest.mark.parametrize("damage, message", [
    (lambda im: im.write_bytes(b"not a jpeg"), "cannot read image {im} (not an image OpenCV can decode"),
    (lambda im: im.unlink(), "image {im} of the dataset does not exist: restore it, or remove it from the split's "
                             "image list and its label file {label}"),
])
def test_an_unreadable_image_says_which_and_what_to_do(tmp_path, capsys, damage, message):
    data = tiny_dataset(tmp_path)
    (tmp_path / "val.txt").write_text("images/a.jpg\n")
    data.write_text("names: [stop]\nval: val.txt\n")
    im, label = tmp_path / "images" / "a.jpg", tmp_path / "labels" / "a.txt"
    damage(im)
    err = eval_error(["--data", str(data), "--model", str(MODEL), "--imgsz", "320", "--latency-runs", "0",
                      "--no-progress", "--sign-classifier", "none", "--light-classifier", "none"], capsys)
    assert message.format(im=im, label=label) in err
    assert "replace it with a good copy, or remove it and its label file" in err or "restore it" in err


def test_help_exits_0(capsys):
    assert main(["--help"]) == 0
    assert "--latency-runs" in capsys.readouterr().out


@pytest.mark.parametrize("key", CONFIG_FLAGS)
def test_config_flags_are_typed_and_explained_as_the_config_declares_them(key):
    """A flag setting a detection entry is not a second declaration: its type and help come from the config."""
    declared = {f.name: f for f in fields(DetectionConfig)}[key]
    flag = next(a for a in build_parser()._actions if a.dest == key)
    assert flag.type is type(declared.default)
    assert flag.help.replace("%%", "%").startswith(declared.metadata["meaning"])


@needs_model
def test_int8_as_a_cpu_with_int8_dot_products_computes_it(labelled, capsys):
    from tls_assist.config import INT8_7BIT_MODEL
    from tls_assist.evaluation.tables import render

    data, _, _ = labelled
    runs = {}
    for flags in ([], ["--no-graph-optimisation"]):
        rc = main(["--data", str(data), "--model", str(INT8_7BIT_MODEL), "--imgsz", "640", "--json", "-", "--no-progress",
                   "--latency-runs", "2", "--latency-warmup", "0", *flags])
        assert rc == 0
        runs[bool(flags)] = json.loads(capsys.readouterr().out)
    plain, unfused = runs[False], runs[True]
    assert plain["settings"]["optimise_graph"] is True and unfused["settings"]["optimise_graph"] is False
    assert plain["models"][0]["latency"]["rows"] and not unfused["models"][0]["latency"]["rows"]  # unfused: slow
    # the 7-bit build's sums cannot saturate the fused kernels of any CPU: both runs find the same lights and signs
    assert plain["models"][0]["metrics"]["groups"]["all"]["tp"] == unfused["models"][0]["metrics"]["groups"]["all"]["tp"]
    assert "* onnxruntime's graph optimisations off: an int8 model computes as on a CPU with int8 dot products" \
        in render(unfused)
    assert "graph optimisations off" not in render(plain)


@needs_model
@pytest.mark.parametrize("int8_dot_product, given, panorama", [
    (False, False, "tls_detector_int8_7bit.onnx"),  # the shipped default: its panorama as the pipeline runs it
    (True, False, None),  # one int8 build for both inputs
    (False, True, None),  # a --model row is timed as the file it names
])
def test_the_default_rows_panorama_runs_the_pipelines_build(monkeypatch, labelled, capsys, int8_dot_product, given,
                                                            panorama):
    from tls_assist.config import DEFAULT_MODEL
    from tls_assist.detection import cpu_features

    monkeypatch.setattr(cpu_features, "has_int8_dot_product", lambda flags=None: int8_dot_product)
    data, _, _ = labelled
    model = ["--model", str(DEFAULT_MODEL)] if given else []
    assert main(["--data", str(data), *model, "--imgsz", "320", "--json", "-", "--no-progress", "--limit", "1",
                 "--latency-runs", "1", "--latency-warmup", "0", "--threads", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    row = next(r for r in out["models"][0]["latency"]["rows"]
               if r["backend"] == "onnxruntime-cpu" and r["input"] == "720x1280")
    named = out["settings"]["panorama_model"]
    assert (named and Path(named).name) == panorama
    assert row["model"] == (panorama or Path(out["models"][0]["model"]).name)
