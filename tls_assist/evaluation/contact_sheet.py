"""Contact sheets of a detector's errors at its operating thresholds: the missed objects and the false alarms,
each crop with some context and a caption, so failure cases can be seen instead of described.

A false alarm that overlaps a labelled object of another class (IoU >= 0.3) is a *confusion* and its caption
names both classes; the rest are background false alarms.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from tls_assist.evaluation.dataset import Sample
from tls_assist.evaluation.metrics import ImageData, box_iou, match_image
from tls_assist.types import family

CONFUSION_IOU = 0.3
CELL = 112  # px per crop on the sheet
CAPTION_H = 26
OUTLINE = {"miss": (0, 220, 255), "false_alarm": (40, 40, 255), "label": (80, 220, 80)}  # BGR, by case kind


@dataclass(frozen=True)
class ErrorCase:
    kind: str  # "miss" or "false_alarm"
    image: str
    box: tuple[float, float, float, float]
    cls: str  # the GT class of a miss, the predicted class of a false alarm
    height_px: float
    conf: float | None = None  # false alarms: the prediction's confidence
    overlaps: str | None = None  # false alarms: the GT class it overlaps (a confusion), None = background

    def caption(self) -> tuple[str, str]:
        if self.kind == "miss":
            return f"{self.cls}", f"h {self.height_px:.0f}px"
        what = f"{self.cls} {self.conf:.2f}"
        return what, (f"on {self.overlaps}" if self.overlaps else "background") + f" {self.height_px:.0f}px"


def family_classes(class_names: Sequence[str]) -> np.ndarray:
    """Each class's family index (0 lights, 1 signs, the generic labels with theirs), for matching by family."""
    return np.array([0 if family(n) == "lights" else 1 for n in class_names], np.int64)


def find_errors(images: Sequence[ImageData], class_names: Sequence[str], thresholds: Sequence[float],
                min_height: float = 0.0, by_family: bool = False) -> list[ErrorCase]:
    """Misses and false alarms at IoU 0.5 of predictions above their class threshold, objects of at least
    ``min_height`` px (GT height for misses, box height for false alarms). ``by_family``: a prediction matches
    any object of its family (for generic labels without states or types); captions keep the classes."""
    thr = np.asarray(thresholds, dtype=np.float64)
    match_as = family_classes(class_names) if by_family else np.arange(len(class_names))
    cases: list[ErrorCase] = []
    for im in images:
        keep = im.pred_scores >= thr[im.pred_cls] if len(im.pred_cls) else np.zeros(0, bool)
        boxes, scores, cls = im.pred_boxes[keep], im.pred_scores[keep], im.pred_cls[keep]
        pred_gt, gt_pred = match_image(im.gt_boxes, match_as[im.gt_cls], boxes, scores, match_as[cls],
                                       np.array([0.5]))
        for g in np.where(gt_pred[:, 0] < 0)[0]:
            box = im.gt_boxes[g]
            if box[3] - box[1] >= min_height:
                cases.append(ErrorCase("miss", im.name, tuple(map(float, box)), class_names[im.gt_cls[g]],
                                       float(box[3] - box[1])))
        overlap = box_iou(boxes, im.gt_boxes) if len(im.gt_boxes) else np.zeros((len(boxes), 0))
        for j in np.where(pred_gt[:, 0] < 0)[0]:
            box = boxes[j]
            if box[3] - box[1] < min_height:
                continue
            other = None
            if overlap.shape[1] and overlap[j].max() >= CONFUSION_IOU:
                other = class_names[im.gt_cls[int(overlap[j].argmax())]]
            cases.append(ErrorCase("false_alarm", im.name, tuple(map(float, box)), class_names[cls[j]],
                                   float(box[3] - box[1]), float(scores[j]), other))
    return cases


def _crop(image: np.ndarray, box: Sequence[float], colour: tuple[int, int, int]) -> np.ndarray:
    """A square crop around ``box`` (3x its size, at least 48 px) scaled to CELL, the box outlined."""
    x1, y1, x2, y2 = box
    side = max(48.0, 3.0 * max(x2 - x1, y2 - y1))
    cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
    h, w = image.shape[:2]
    left, top = int(round(cx - side / 2)), int(round(cy - side / 2))
    size = int(round(side))
    canvas = np.zeros((size, size, 3), np.uint8)
    sx1, sy1, sx2, sy2 = max(0, left), max(0, top), min(w, left + size), min(h, top + size)
    if sx2 > sx1 and sy2 > sy1:
        canvas[sy1 - top:sy2 - top, sx1 - left:sx2 - left] = image[sy1:sy2, sx1:sx2]
    scale = CELL / size
    cell = cv2.resize(canvas, (CELL, CELL), interpolation=cv2.INTER_NEAREST if scale > 2 else cv2.INTER_AREA)
    p1 = (int((x1 - left) * scale) - 1, int((y1 - top) * scale) - 1)
    p2 = (int((x2 - left) * scale) + 1, int((y2 - top) * scale) + 1)
    cv2.rectangle(cell, p1, p2, colour, 1)
    return cell


def render_sheet(cases: Sequence[ErrorCase], images: dict[str, np.ndarray], title: str, columns: int = 10,
                 limit: int = 120) -> np.ndarray:
    """One BGR image: a title bar, then a grid of captioned crops (misses outlined yellow, false alarms red,
    labels under review green). A case is anything with ``kind``, ``image``, ``box`` and ``caption()``."""
    shown = list(cases)[:limit]
    rows = max(1, -(-len(shown) // columns))
    sheet = np.full((30 + rows * (CELL + CAPTION_H), columns * CELL, 3), 32, np.uint8)
    more = f" (first {limit} of {len(cases)})" if len(cases) > limit else f" ({len(cases)})"
    cv2.putText(sheet, title + more, (6, 21), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
    for i, case in enumerate(shown):
        r, c = divmod(i, columns)
        y, x = 30 + r * (CELL + CAPTION_H), c * CELL
        colour = OUTLINE.get(case.kind, OUTLINE["false_alarm"])
        sheet[y:y + CELL, x:x + CELL] = _crop(images[case.image], case.box, colour)
        for k, line in enumerate(case.caption()):
            cv2.putText(sheet, line, (x + 3, y + CELL + 11 + 12 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.36,
                        (230, 230, 230), 1, cv2.LINE_AA)
    return sheet


def write_contact_sheets(out_dir: Path, stem: str, samples: Sequence[Sample], images: Sequence[ImageData],
                         class_names: Sequence[str], thresholds: Sequence[float], groups: dict[str, set[str]],
                         min_height: float = 0.0, by_family: bool = False) -> dict[str, Any]:
    """``<stem>_<group>_misses.png`` and ``<stem>_<group>_false_alarms.png`` per class group (e.g. lights,
    signs), largest objects first (those are the errors that matter most); returns the counts and files.
    ``by_family``: see :func:`find_errors`."""
    cases = find_errors(images, class_names, thresholds, min_height, by_family)
    needed = {c.image for c in cases}
    pixels = {s.image_path.name: cv2.cvtColor(s.load()[0], cv2.COLOR_RGB2BGR)
              for s in samples if s.image_path.name in needed}
    out_dir.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {"min_height_px": min_height, "sheets": {}}
    for group, members in groups.items():
        for kind, label in (("miss", "misses"), ("false_alarm", "false_alarms")):
            chosen = sorted((c for c in cases if c.kind == kind and c.cls in members), key=lambda c: -c.height_px)
            path = out_dir / f"{stem}_{group}_{label}.png"
            title = f"{stem}: {group} {label.replace('_', ' ')}"
            cv2.imwrite(str(path), render_sheet(chosen, pixels, title))
            entry: dict[str, Any] = {"file": str(path), "count": len(chosen)}
            if kind == "false_alarm":
                entry["confusions"] = sum(c.overlaps is not None for c in chosen)
            summary["sheets"][f"{group}_{label}"] = entry
    return summary
