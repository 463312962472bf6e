"""Metrics on hand-made cases with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tls_assist.evaluation.metrics import (IOU_THRESHOLDS, ImageData, box_iou, check_targets, compute_ap,
                                           evaluate, match_image)
from tls_assist.types import ALL_CLASSES

NAMES = list(ALL_CLASSES)
C = {n: i for i, n in enumerate(NAMES)}
OPERATING = {n: 0.25 for n in NAMES}
GT = (0.0, 0.0, 10.0, 10.0)
ELSEWHERE = (100.0, 100.0, 110.0, 110.0)


def image(gts, preds) -> ImageData:
    """gts: [(cls, box)], preds: [(cls, conf, box)]"""
    return ImageData.make([b for _, b in gts], [C[c] for c, _ in gts], [b for _, _, b in preds],
                          [s for _, s, _ in preds], [C[c] for c, _, _ in preds])


def report(images, method="coco", thresholds=OPERATING):
    return evaluate(images, NAMES, thresholds, method)


# name, images, class, AP50 (coco), AP50-95 (coco), AP50 (ultralytics), AP50-95 (ultralytics), P, R
AP_CASES = [
    ("perfect", [image([("stop", GT), ("stop", ELSEWHERE)], [("stop", 0.9, GT), ("stop", 0.8, ELSEWHERE)])],
     "stop", 1.0, 1.0, 0.995, 0.995, 1.0, 1.0),
    ("one FP above the TP", [image([("stop", GT)], [("stop", 0.9, ELSEWHERE), ("stop", 0.8, GT)])],
     "stop", 0.5, 0.5, 0.4975, 0.4975, 0.5, 1.0),
    ("one FP below the TP", [image([("stop", GT)], [("stop", 0.8, ELSEWHERE), ("stop", 0.9, GT)])],
     "stop", 1.0, 1.0, 0.995, 0.995, 0.5, 1.0),
    ("half recall", [image([("yield", GT), ("yield", ELSEWHERE)], [("yield", 0.9, GT)])],
     "yield", 51 / 101, 51 / 101, 0.495, 0.495, 1.0, 0.5),
    # IoU 0.6: a TP at IoU 0.50, 0.55, 0.60, a FP at the 7 thresholds above -> 3/10 of a perfect AP
    ("IoU 0.6", [image([("red", GT)], [("red", 0.9, (0.0, 0.0, 10.0, 6.0))])],
     "red", 1.0, 0.3, 0.995, 0.2985, 1.0, 1.0),
    # IoU 0.75 (10 x 7.5 inside 10 x 10): TP at 0.50..0.75 = 6 thresholds
    ("IoU 0.75", [image([("red", GT)], [("red", 0.9, (0.0, 0.0, 10.0, 7.5))])],
     "red", 1.0, 0.6, 0.995, 0.597, 1.0, 1.0),
    ("IoU 0.45 misses", [image([("red", GT)], [("red", 0.9, (0.0, 0.0, 10.0, 4.5))])],
     "red", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    ("duplicate after the TP", [image([("green", GT)], [("green", 0.9, GT), ("green", 0.8, GT)])],
     "green", 1.0, 1.0, 0.995, 0.995, 0.5, 1.0),
    ("wrong class", [image([("stop", GT)], [("yield", 0.9, GT)])], "stop", 0.0, 0.0, 0.0, 0.0, None, 0.0),
    ("TP below the operating conf counts for AP only", [image([("stop", GT)], [("stop", 0.2, GT)])],
     "stop", 1.0, 1.0, 0.995, 0.995, None, 0.0),
    ("no prediction", [image([("stop", GT)], [])], "stop", 0.0, 0.0, 0.0, 0.0, None, 0.0),
    ("two images", [image([("stop", GT)], [("stop", 0.9, GT)]), image([("stop", GT)], [("stop", 0.7, ELSEWHERE)])],
     "stop", 51 / 101, 51 / 101, 0.495, 0.495, 0.5, 0.5),
]


@pytest.mark.parametrize("name, images, cls, ap50, ap5095, u50, u5095, p, r", AP_CASES, ids=[c[0] for c in AP_CASES])
def test_ap_and_operating_point(name, images, cls, ap50, ap5095, u50, u5095, p, r):
    row = report(images)["classes"][cls]
    assert row["ap50"] == pytest.approx(ap50, abs=1e-9)
    assert row["ap50_95"] == pytest.approx(ap5095, abs=1e-9)
    urow = report(images, "ultralytics")["classes"][cls]
    assert urow["ap50"] == pytest.approx(u50, abs=1e-9)
    assert urow["ap50_95"] == pytest.approx(u5095, abs=1e-9)
    assert row["precision"] == (None if p is None else pytest.approx(p))
    assert row["recall"] == pytest.approx(r)
    if p is not None and r is not None:
        assert row["f1"] == pytest.approx(0.0 if p + r == 0 else 2 * p * r / (p + r))


@pytest.mark.parametrize("recall, precision, method, expected", [
    ([1.0], [1.0], "coco", 1.0),
    ([0.5, 1.0], [1.0, 0.5], "coco", (51 + 50 * 0.5) / 101),
    ([0.5, 0.5, 1.0], [1.0, 0.5, 2 / 3], "coco", (51 + 50 * 2 / 3) / 101),  # envelope lifts the dip
    ([0.0], [0.0], "coco", 0.0),
    ([1.0], [1.0], "ultralytics", 0.995),
    ([0.5], [1.0], "ultralytics", 0.495),
])
def test_compute_ap(recall, precision, method, expected):
    assert compute_ap(np.array(recall), np.array(precision), method) == pytest.approx(expected)


def test_unknown_ap_method_is_an_error():
    with pytest.raises(ValueError, match="unknown AP method"):
        compute_ap(np.array([1.0]), np.array([1.0]), "voc")


@pytest.mark.parametrize("a, b, expected", [
    (GT, GT, 1.0), (GT, (0, 0, 10, 6), 0.6), (GT, (5, 0, 15, 10), 1 / 3), (GT, ELSEWHERE, 0.0),
    (GT, (0, 0, 0, 0), 0.0),
])
def test_box_iou(a, b, expected):
    assert box_iou(np.array([a]), np.array([b]))[0, 0] == pytest.approx(expected)


def test_matching_is_greedy_by_confidence_and_per_threshold():
    gts = np.array([[0, 0, 10, 10], [2, 0, 12, 10]], float)
    preds = np.array([[0, 0, 10, 10], [0.5, 0, 10.5, 10]], float)  # listed low-confidence first
    scores = np.array([0.8, 0.9])
    pred_gt, gt_pred = match_image(gts, np.zeros(2), preds, scores, np.zeros(2))
    t50, t70 = list(IOU_THRESHOLDS).index(0.5), list(IOU_THRESHOLDS).index(0.7)
    # the 0.9 box takes GT 0 (IoU 0.905 > 0.739); the 0.8 box, identical to GT 0, is left GT 1 (IoU 0.667)
    assert pred_gt[1, t50] == 0 and pred_gt[0, t50] == 1
    assert pred_gt[1, t70] == 0 and pred_gt[0, t70] == -1
    assert gt_pred[:, t50].tolist() == [1, 0] and gt_pred[:, t70].tolist() == [1, -1]


def test_matching_never_crosses_classes():
    pred_gt, _ = match_image(np.array([GT]), np.array([0]), np.array([GT]), np.array([0.9]), np.array([1]))
    assert (pred_gt == -1).all()


def box_of_height(x: float, h: float) -> tuple[float, float, float, float]:
    return (x, 100.0, x + max(h / 2, 2.0), 100.0 + h)


# GT height -> bucket (lower edge inclusive)
@pytest.mark.parametrize("height, bucket", [(5, "<10"), (9.99, "<10"), (10, "10-15"), (14.9, "10-15"),
                                            (15, "15-25"), (24.9, "15-25"), (25, ">=25"), (80, ">=25")])
def test_bucket_edges(height, bucket):
    rep = report([image([("stop", box_of_height(0, height))], [("stop", 0.9, box_of_height(0, height))])])
    b = rep["size_buckets"]["stop"]
    assert b[bucket]["gt"] == 1 and b[bucket]["recall"] == 1.0 and b[bucket]["precision"] == 1.0
    assert sum(v["gt"] for v in b.values()) == 1


def test_buckets_recall_by_gt_height_precision_by_prediction_height():
    gts = [("stop", box_of_height(0, 5)), ("stop", box_of_height(100, 12)), ("stop", box_of_height(200, 20)),
           ("stop", box_of_height(300, 30))]
    preds = [("stop", 0.9, box_of_height(0, 5)), ("stop", 0.9, box_of_height(200, 20)),
             ("stop", 0.9, box_of_height(300, 30)), ("stop", 0.9, box_of_height(400, 8))]  # 12 px missed, 8 px FP
    b = report([image(gts, preds)])["size_buckets"]["stop"]
    assert [b[k]["recall"] for k in ("<10", "10-15", "15-25", ">=25")] == [1.0, 0.0, 1.0, 1.0]
    assert [b[k]["precision"] for k in ("<10", "10-15", "15-25", ">=25")] == [0.5, None, 1.0, 1.0]
    assert [b[k]["gt"] for k in b] == [1, 1, 1, 1] and [b[k]["pred"] for k in b] == [2, 0, 1, 1]
    signs = report([image(gts, preds)])["size_buckets"]["signs"]
    assert signs["<10"] == b["<10"]


def test_light_view_and_state_confusion():
    a, b, c, d = (box_of_height(x, 20) for x in (0, 100, 200, 300))
    gts = [("red", a), ("red", b), ("green", c)]
    preds = [("red", 0.9, a), ("green", 0.8, b), ("yellow", 0.7, d)]  # correct, wrong state, FP; green missed
    rep = report([image(gts, preds)])
    light = rep["light_detection"]
    assert (light["gt"], light["tp"], light["fp"], light["found"]) == (3, 2, 1, 2)
    assert light["recall"] == pytest.approx(2 / 3) and light["precision"] == pytest.approx(2 / 3)
    conf = light["confusion"]
    assert conf["cols"] == ["red", "yellow", "green", "off", "missed"]
    assert conf["matrix"]["red"] == {"red": 1, "yellow": 0, "green": 1, "off": 0, "missed": 0}
    assert conf["matrix"]["green"] == {"red": 0, "yellow": 0, "green": 0, "off": 0, "missed": 1}
    assert conf["matrix"]["(none)"]["yellow"] == 1
    assert conf["state_accuracy"] == 0.5 and conf["matched"] == 2
    # per state (class-aware) the wrong-state box is a FP of green and a miss of red
    assert rep["classes"]["red"]["recall"] == 0.5 and rep["classes"]["green"]["fp"] == 1
    assert rep["groups"]["lights"]["tp"] == 1 and rep["groups"]["lights"]["gt"] == 3


GENERIC_NAMES = [*NAMES, "traffic_light", "traffic_sign"]
G = {n: i for i, n in enumerate(GENERIC_NAMES)}


def generic_image(gts, preds) -> ImageData:
    return ImageData.make([b for _, b in gts], [G[c] for c, _ in gts], [b for _, _, b in preds],
                          [s for _, s, _ in preds], [G[c] for c, _, _ in preds])


def test_generic_labels_are_scored_by_family_only():
    """traffic_light / traffic_sign boxes (no state, no type) are found by a prediction of any class of their
    family; they stay out of the per-class rows, the groups and the state matrix."""
    a, b, c, d, e = (box_of_height(x, 20) for x in (0, 100, 200, 300, 400))
    gts = [("traffic_light", a), ("traffic_light", b), ("red", c), ("traffic_sign", d)]
    preds = [("red", 0.9, a), ("green", 0.8, c), ("speed_60", 0.9, d), ("stop", 0.7, e)]
    rep = evaluate([generic_image(gts, preds)], GENERIC_NAMES, OPERATING)
    light, sign = rep["light_detection"], rep["sign_detection"]
    assert (light["gt"], light["tp"], light["fp"], light["found"]) == (3, 2, 0, 2)  # b missed
    assert (sign["gt"], sign["tp"], sign["fp"], sign["found"]) == (1, 1, 1, 1)  # the stop on nothing: a FP
    assert "traffic_light" not in rep["classes"] and "traffic_sign" not in rep["classes"]
    assert rep["groups"]["all"]["gt"] == 1  # only the red box names a class
    conf = light["confusion"]
    assert conf["matched"] == 1 and conf["matrix"]["red"]["green"] == 1  # the stated box, read as green
    assert conf["without_state"] == {"gt": 2, "found": 1}
    fam = rep["families"]
    assert (fam["gt"], fam["tp"], fam["fp"], fam["found"]) == (4, 3, 1, 3)
    assert rep["generic_gt"] == {"traffic_light": 2, "traffic_sign": 1}
    assert rep["size_buckets"]["sign"][">=25"]["gt"] == 0 and rep["size_buckets"]["sign"]["15-25"]["gt"] == 1
    state = next(t for t in check_targets(rep) if t["key"] == "light_state_accuracy")
    assert state["n"] == 1 and "2 GT lights without a state" in state["note"]


def test_groups_pool_counts_and_average_ap():
    rep = report([image([("stop", GT), ("yield", ELSEWHERE)], [("stop", 0.9, GT)])])
    signs = rep["groups"]["signs"]
    assert (signs["tp"], signs["fp"], signs["gt"]) == (1, 0, 2)
    assert signs["map50"] == pytest.approx(0.5)  # (1 + 0) / 2 classes with GT
    assert signs["classes_with_gt"] == 2
    assert rep["classes"]["speed_90"]["ap50"] is None  # no GT: undefined, not 0


def test_operating_threshold_is_per_class():
    images = [image([("stop", GT)], [("stop", 0.4, GT)])]
    assert report(images, thresholds={**OPERATING, "stop": 0.5})["classes"]["stop"]["recall"] == 0.0
    assert report(images, thresholds={**OPERATING, "stop": 0.3})["classes"]["stop"]["recall"] == 1.0


def targets_by_key(rep, latency=None):
    return {t["key"]: t for t in check_targets(rep, latency)}


def test_targets_pass_fail_and_margin():
    gts = [("red", box_of_height(x, 20)) for x in range(0, 1000, 100)] + [("green", box_of_height(2000, 12))]
    gts += [("stop", box_of_height(3000, 30))]
    preds = [(c, 0.9, b) for c, b in gts[:9]] + [("stop", 0.9, gts[-1][1])]  # 1 of 10 big lights missed, small missed
    t = targets_by_key(report([image(gts, preds)]), latency=70.0)
    assert t["light_ge15_recall"]["value"] == pytest.approx(0.9) and t["light_ge15_recall"]["pass"] is False
    assert t["light_ge15_recall"]["margin"] == pytest.approx(-0.05) and t["light_ge15_recall"]["n"] == 10
    assert t["light_ge15_precision"]["pass"] is True and t["light_ge15_precision"]["margin"] == pytest.approx(0.05)
    assert t["light_10_15_recall"]["value"] == 0.0 and t["light_10_15_recall"]["pass"] is False
    assert t["light_state_accuracy"]["value"] == 1.0 and t["light_state_accuracy"]["pass"] is True
    assert t["sign_f1_icon:stop"]["value"] == 1.0 and t["sign_f1_icon:stop"]["pass"] is True
    assert "sign_f1_icon:yield" not in t  # no GT of that class
    assert t["latency_720x1280"]["pass"] is False and t["latency_720x1280"]["margin"] == pytest.approx(-10.0)


def test_targets_without_data_are_undecided():
    t = targets_by_key(report([image([], [])]))
    assert t["light_ge15_recall"]["pass"] is None and t["latency_720x1280"]["pass"] is None


def test_sign_targets_use_20px_and_origins():
    big, small = box_of_height(0, 30), box_of_height(100, 12)
    icon_sign, real_sign = box_of_height(200, 40), box_of_height(300, 40)
    gts = [("stop", big), ("stop", small), ("stop", icon_sign), ("stop", real_sign)]
    im = ImageData.make([b for _, b in gts], [C["stop"]] * 4, [big, icon_sign], [0.9, 0.9], [C["stop"]] * 2,
                        gt_origin=["icon", "icon", "icon", "gtsrb"])
    rep = report([im])
    assert rep["sign_min20"]["stop"]["recall"] == pytest.approx(2 / 3)  # the 12 px sign is not counted
    t = targets_by_key(rep)
    assert t["sign_f1_icon:stop"]["value"] == 1.0 and t["sign_f1_icon:stop"]["n"] == 2
    assert t["sign_f1_real:stop"]["value"] == 0.0 and t["sign_f1_real:stop"]["pass"] is False
    assert rep["by_origin"]["gtsrb"]["stop"]["recall"] == 0.0


SIGN_TARGETS_BESIDE_LIGHTS = """
from tls_assist.evaluation.metrics import ImageData, check_targets, evaluate
from tls_assist.types import ALL_CLASSES
light, sign = (0, 0, 10, 30), (100, 0, 130, 30)
c = {n: i for i, n in enumerate(ALL_CLASSES)}
im = ImageData.make([light, sign], [c["red"], c["stop"]], [light, sign], [0.9, 0.9], [c["red"], c["stop"]],
                    gt_origin=["carla", "icon"])
rep = evaluate([im], list(ALL_CLASSES), {n: 0.25 for n in ALL_CLASSES})
print(sorted(t["key"] for t in check_targets(rep, None) if t["key"].startswith("sign_f1_icon")))
"""


@pytest.mark.parametrize("hash_seed", ["0", "1", "2", "3"])
def test_icon_sign_targets_do_not_depend_on_string_hashing(hash_seed):
    # lights and icon signs share ICON_ORIGINS; the origin a class is scored on once came from a set, so the
    # icon targets vanished under some interpreters' hash seeds
    import os
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", SIGN_TARGETS_BESIDE_LIGHTS], capture_output=True, text=True,
                         env={**os.environ, "PYTHONHASHSEED": hash_seed}, check=True).stdout
    assert out.strip() == "['sign_f1_icon:stop']"


def test_empty_input_gives_undefined_not_errors():
    rep = report([])
    assert rep["groups"]["all"]["recall"] is None and rep["classes"]["red"]["ap50"] is None
    assert all(v is None or not (isinstance(v, float) and math.isnan(v))
               for row in rep["classes"].values() for v in row.values() if not isinstance(v, list))


def test_speed_90_has_no_real_crop_target_without_origins():
    b = box_of_height(0, 30)
    t = targets_by_key(report([image([("speed_90", b)], [("speed_90", 0.9, b)])]))
    assert t["sign_f1_icon:speed_90"]["pass"] is True and "sign_f1_real:speed_90" not in t


@pytest.mark.parametrize("value, op, target, passed, margin", [
    (0.9 - 1e-12, ">=", 0.9, True, 0.0), (0.89, ">=", 0.9, False, -0.01), (61.0, "<=", 60.0, False, -1.0),
    (59.0, "<=", 60.0, True, 1.0), (None, ">=", 0.9, None, None),
])
def test_target_rounding(value, op, target, passed, margin):
    from tls_assist.evaluation.metrics import _target

    t = _target("k", "k", value, target, op, 1)
    assert t["pass"] is passed and (margin is None and t["margin"] is None or t["margin"] == pytest.approx(margin))


@pytest.mark.parametrize("value, n, lo, hi", [
    (0.5, 10, 0.2366, 0.7634),  # symmetric about a half
    (1.0, 106, 0.9650, 1.0),  # every one of 106 found: n / (n + z^2) below, not a point at 1
    (0.0, 10, 0.0, 0.2775),
    (106 / 116, 116, 0.8486, 0.9525),  # the panorama's light precision: the 0.95 target inside the interval
])
def test_wilson_interval(value, n, lo, hi):
    from tls_assist.evaluation.metrics import wilson_interval

    assert wilson_interval(value, n) == pytest.approx((lo, hi), abs=1e-4)


def test_proportion_targets_carry_their_interval_and_f1_and_latency_do_not():
    from tls_assist.evaluation.tables import targets_table

    gts = [("red", box_of_height(x, 20)) for x in range(0, 1000, 100)] + [("stop", box_of_height(3000, 30))]
    preds = [(c, 0.9, b) for c, b in gts[:9]] + [("stop", 0.9, gts[-1][1])]
    targets = check_targets(report([image(gts, preds)]), 70.0)
    t = {x["key"]: x for x in targets}
    lo, hi = t["light_ge15_recall"]["interval_95"]
    assert lo < 0.9 < hi and (lo, hi) == pytest.approx((0.5958, 0.9821), abs=1e-4)  # 9 of 10
    assert t["light_state_accuracy"]["interval_95"][1] == pytest.approx(1.0)
    assert t["sign_f1_icon:stop"]["interval_95"] is None and t["latency_720x1280"]["interval_95"] is None
    rendered = targets_table({"targets": targets})
    assert "95 % interval" in rendered.splitlines()[0] and "0.596-0.982" in rendered


def test_lights_of_each_origin_are_scored_apart_in_any_state():
    carla, real_big, real_small = box_of_height(0, 30), box_of_height(100, 40), box_of_height(200, 12)
    im = ImageData.make([carla, real_big, real_small], [C["red"], C["green"], C["yellow"]],
                        [carla, real_big], [0.9, 0.9], [C["red"], C["red"]],  # the real green read as red
                        gt_origin=["carla", "tl_real", "tl_real"])
    by_origin = report([im])["by_origin"]
    assert by_origin["carla"]["light"]["recall"] == 1.0
    assert by_origin["tl_real"]["light"]["recall"] == 0.5  # found in any state; the 12 px head missed
    assert by_origin["tl_real"]["light >= 15 px"]["recall"] == 1.0 and by_origin["tl_real"]["light >= 15 px"]["gt"] == 1
    assert by_origin["tl_real"]["green"]["recall"] == 0.0  # per state, the misread head is a miss
    small = by_origin["tl_real"]["light 10-15 px"]  # the small-light target's bucket, per origin
    assert small["gt"] == 1 and small["recall"] == 0.0 and by_origin["carla"]["light 10-15 px"]["gt"] == 0
