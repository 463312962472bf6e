"""Error contact sheets: which boxes are misses, false alarms and confusions, and the sheets drawn from them."""

import cv2
import numpy as np
import pytest

from tls_assist.evaluation.contact_sheet import CELL, find_errors, render_sheet, write_contact_sheets
from tls_assist.evaluation.dataset import Sample
from tls_assist.evaluation.metrics import ImageData

NAMES = ["red", "green", "stop"]
THRESHOLDS = [0.5, 0.5, 0.5]


def _image(**kw) -> ImageData:
    return ImageData.make(name="a.jpg", **kw)


@pytest.mark.parametrize("gt, preds, expected", [
    # (gt boxes+cls), (pred boxes, scores, cls), [(kind, cls, overlaps)]
    ([((10, 10, 20, 40), 0)], [((10, 10, 20, 40), 0.9, 0)], []),                      # found
    ([((10, 10, 20, 40), 0)], [], [("miss", "red", None)]),                            # missed
    ([((10, 10, 20, 40), 0)], [((10, 10, 20, 40), 0.3, 0)], [("miss", "red", None)]),  # below its threshold
    ([], [((50, 50, 60, 70), 0.8, 1)], [("false_alarm", "green", None)]),              # background
    ([((10, 10, 20, 40), 0)], [((10, 10, 20, 40), 0.8, 1)],                            # wrong state: both
     [("miss", "red", None), ("false_alarm", "green", "red")]),
])
def test_errors_are_classified(gt, preds, expected):
    im = _image(gt_boxes=[b for b, _ in gt], gt_cls=[c for _, c in gt], pred_boxes=[p[0] for p in preds],
                pred_scores=[p[1] for p in preds], pred_cls=[p[2] for p in preds])
    cases = find_errors([im], NAMES, THRESHOLDS)
    assert [(c.kind, c.cls, c.overlaps) for c in cases] == expected


GENERIC = ["red", "green", "stop", "traffic_light", "traffic_sign"]


@pytest.mark.parametrize("gt_cls, pred_cls, by_family, expected", [
    (3, 0, True, []),                                          # a red box on a generic light: found
    (3, 0, False, [("miss", "traffic_light", None), ("false_alarm", "red", "traffic_light")]),
    (4, 2, True, []),                                          # a stop box on a generic sign
    (4, 0, True, [("miss", "traffic_sign", None), ("false_alarm", "red", "traffic_sign")]),  # another family
])
def test_generic_labels_match_by_family(gt_cls, pred_cls, by_family, expected):
    im = _image(gt_boxes=[(10, 10, 20, 40)], gt_cls=[gt_cls], pred_boxes=[(10, 10, 20, 40)], pred_scores=[0.9],
                pred_cls=[pred_cls])
    cases = find_errors([im], GENERIC, [0.5, 0.5, 0.5, np.inf, np.inf], by_family=by_family)
    assert [(c.kind, c.cls, c.overlaps) for c in cases] == expected


def test_min_height_drops_small_objects():
    im = _image(gt_boxes=[(0, 0, 5, 8), (0, 0, 10, 30)], gt_cls=[0, 0])
    assert [c.height_px for c in find_errors([im], NAMES, THRESHOLDS, min_height=15)] == [30.0]


def test_sheet_has_one_cell_per_case_and_handles_boxes_at_the_border():
    image = np.full((100, 200, 3), 80, np.uint8)
    im = _image(gt_boxes=[(0, 0, 6, 12), (190, 90, 200, 100)], gt_cls=[0, 2],
                pred_boxes=[(100, 40, 110, 60)], pred_scores=[0.9], pred_cls=[1])
    cases = find_errors([im], NAMES, THRESHOLDS)
    sheet = render_sheet(cases, {"a.jpg": image}, "test", columns=2)
    assert sheet.shape[1] == 2 * CELL and sheet.shape[0] > 2 * CELL  # 3 cases -> 2 rows
    assert render_sheet([], {}, "empty").shape[0] > 0


def test_write_contact_sheets_per_group(tmp_path, example_frames):
    frame = example_frames[0]
    h, w = cv2.imread(str(frame)).shape[:2]
    sample = Sample(frame, None, np.zeros(0, np.int64), np.zeros((0, 4)))
    im = ImageData.make(gt_boxes=[(100, 50, 110, 75)], gt_cls=[0], pred_boxes=[(300, 100, 330, 130)],
                        pred_scores=[0.7], pred_cls=[2], name=frame.name)
    summary = write_contact_sheets(tmp_path, "m", [sample], [im], NAMES, THRESHOLDS,
                                   {"lights": {"red", "green"}, "signs": {"stop"}})
    sheets = summary["sheets"]
    assert sheets["lights_misses"]["count"] == 1 and sheets["signs_false_alarms"]["count"] == 1
    assert sheets["lights_false_alarms"]["count"] == 0 and sheets["signs_misses"]["count"] == 0
    for entry in sheets.values():
        assert cv2.imread(entry["file"]) is not None
    assert w > 330 and h > 130
