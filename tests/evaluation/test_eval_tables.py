"""The Markdown tables, from a hand-made result (no model needed)."""

from __future__ import annotations

from tls_assist.evaluation.cli import _clean
from tls_assist.evaluation.metrics import ImageData, check_targets, evaluate, json_ready
from tls_assist.evaluation.tables import render
from tls_assist.types import ALL_CLASSES

RED, STOP = ALL_CLASSES.index("red"), ALL_CLASSES.index("stop")


def results(latency_ms=42.0):
    boxes = [(0, 0, 8, 20), (50, 50, 80, 80)]
    im = ImageData.make(boxes, [RED, STOP], boxes, [0.9, 0.8], [RED, STOP])
    rep = evaluate([im], ALL_CLASSES, {c: 0.25 for c in ALL_CLASSES})
    row = {"backend": "onnxruntime-cpu", "threads": 0, "input": "720x1280", "median_ms": latency_ms,
           "p95_ms": latency_ms + 3, "runs": 5}
    model = {"model": "m.onnx", "name": "YOLO11n", "info": {"params": 2_583_880, "file_mb": 10.67},
             "class_notes": ["a note"], "metrics": json_ready(rep), "latency": {"rows": [row], "notes": ["skipped x"]},
             "targets": check_targets(rep, latency_ms)}
    return _clean({"dataset": {"root": "/d", "split": "val", "images": 1, "boxes": 2, "notes": []},
                   "settings": {"imgsz": 640, "nms_iou": 0.5, "ap_method": "coco"}, "models": [model, model]})


def test_render_has_every_table_and_one_row_per_model():
    text = render(results())
    assert text.count("| YOLO11n (`m.onnx`) | 2.584 | 10.670 | 640 |") == 2
    assert "42.0 (45.0)" in text
    for heading in ("Per class", "By object height", "Light state confusion", "Latency", "Targets"):
        assert text.count(f"#### {heading}") == 2
    assert "| red | 1 | 1 | 1 | 0 | 1.000 | 1.000 | 1.000 | 1.000 | 1.000 |" in text
    assert "| GT red | 1 | 0 | 0 | 0 | 0 |" in text
    assert "| detector 720x1280 median ms (onnxruntime CPU) | 42.000 | - | <= 60 | PASS | 18.000 |" in text
    assert "* skipped x" in text and "* a note" in text


def test_failed_target_reads_fail():
    assert "| FAIL | -40.000 |" in render(results(latency_ms=100.0))


def test_origins_get_their_own_table():
    boxes = [(0, 0, 8, 20), (50, 50, 80, 90)]
    im = ImageData.make(boxes, [RED, RED], boxes[:1], [0.9], [RED], gt_origin=["carla", "tl_real"])
    model = {"model": "m.onnx", "name": "YOLO11n", "info": {"params": 1, "file_mb": 1.0}, "class_notes": [],
             "metrics": json_ready(evaluate([im], ALL_CLASSES, {c: 0.25 for c in ALL_CLASSES})),
             "latency": {"rows": [], "notes": []}, "targets": []}
    text = render(_clean({"dataset": {"root": "/d", "split": "val", "images": 1, "boxes": 2, "notes": []},
                          "settings": {"imgsz": 640, "nms_iou": 0.5, "ap_method": "coco"}, "models": [model]}))
    assert "#### By origin of the ground truth" in text
    assert "| carla | light (any state) | 1 | 1 | 0 | 1.000 | 1.000 | 1.000 |" in text
    assert "| tl_real | light (any state) >= 15 px | 1 | 0 | 0 | - | 0.000 | 0.000 |" in text
    assert "By origin" not in render(results())  # no origins recorded, no table


def test_a_dataset_of_generic_labels_is_headlined_by_family():
    """On a set labelled traffic_light / traffic_sign (the CARLA pack's) Table I gives the families' figures and
    the per-class rows carry the class-agnostic sign view."""
    names = [*ALL_CLASSES, "traffic_light", "traffic_sign"]
    boxes = [(0, 0, 8, 20), (50, 50, 80, 80)]
    im = ImageData.make(boxes, [len(ALL_CLASSES), len(ALL_CLASSES) + 1], boxes, [0.9, 0.8], [RED, STOP])
    rep = evaluate([im], names, {c: 0.25 for c in ALL_CLASSES})
    model = {"model": "m.onnx", "name": "YOLO11n", "info": {"params": 1, "file_mb": 1.0}, "class_notes": [],
             "metrics": json_ready(rep), "latency": {"rows": [], "notes": []}, "targets": check_targets(rep)}
    text = render(_clean({"dataset": {"root": "/d", "split": "val", "images": 1, "boxes": 2, "notes": []},
                          "settings": {"imgsz": 640, "nms_iou": 0.5, "ap_method": "coco"}, "models": [model]}))
    assert "P / R / F1 / mAP of the families" in text
    assert "| lights (any state) AP50 | signs (any type) AP50 |" in text
    # P, R, F1 of the families: both boxes found by a class of their family
    assert "| YOLO11n (`m.onnx`) | 0.000 | 1.000 | 640 | 1.000 | 1.000 | 1.000 |" in text
    assert "| **sign (any type)** | 1 | 1 | 1 | 0 | 1.000 | 1.000 | 1.000 |" in text
    assert "2 GT lights name no state" not in text and "1 GT lights name no state (generic labels): 1 of them found" in text
    assert "P / R / F1 / mAP of the families" not in render(results())
