"""Detection metrics in pure numpy (no torch): matching, AP / mAP, operating-point P/R/F1, size buckets,
class-agnostic light detection, light-state confusion and the issue's targets.

Definitions

* **Matching** (per image, per class, per IoU threshold): predictions in descending confidence each take the
  unclaimed ground-truth box of the same class with the highest IoU; it is a true positive when that IoU is
  >= the threshold (greedy by confidence, as COCO and Ultralytics >= 8.4 do). Thresholds: 0.50:0.05:0.95.
  Because matching is greedy by confidence, the matches of the predictions above any confidence are those
  of the full list restricted to them, so one low-confidence run gives both AP and the operating point.
* **AP**: COCO's 101-point interpolation (pycocotools): the precision envelope of the per-prediction
  precision/recall curve read at recall 0, 0.01, ..., 1 (0 beyond the last recall reached) and averaged, so
  perfect predictions give AP 1. ``ap_method="ultralytics"`` gives Ultralytics 8.4's ``compute_ap`` instead
  (the same envelope sampled at the 101 points and integrated with the trapezoid rule; it tops out at 0.995),
  to compare with the numbers printed during training. mAP50 = mean AP at IoU 0.5 over the classes that
  have ground truth; mAP50-95 = mean over those classes of the mean AP over the 10 thresholds.
* **Operating point**: a prediction counts when its confidence >= the configured threshold of its class;
  P = TP / (TP + FP), R = TP / GT, F1 = 2PR / (P + R) at IoU 0.5. Groups (all, lights, signs) pool the counts
  of their classes (micro P/R/F1); their mAP is the mean over their classes with ground truth.
* **Size buckets** by box height in pixels of the evaluated image: ``<10``, ``10-15``, ``15-25``, ``>=25``
  (lower edge inclusive). Recall of a bucket: its GT boxes (by GT height) matched at the operating point;
  precision of a bucket: its predictions (by prediction height) above the threshold that are TP. Matching is
  done once over all boxes, buckets only select what is counted.
* **Light detection** (class-agnostic): the 4 light states are merged into one class ``light`` and matched
  again, so a red light detected as green is a detected light; the **state confusion matrix** then takes the
  class-agnostic matches at IoU 0.5 at the operating point: rows = GT state, columns = predicted state +
  ``missed``; an extra row ``(none)`` counts light predictions that matched no light. State accuracy =
  diagonal / matched lights.
* **Sign detection** (class-agnostic) likewise merges the 5 sign classes into ``sign``: a stop sign read as
  yield is a detected sign.
* **Generic ground truth** (``types.GENERIC_CLASSES``: ``traffic_light`` / ``traffic_sign`` boxes that name no
  state or type) joins only the class-agnostic views of its family; it is left out of the per-class rows, the
  groups and the state confusion (counted there as ``without_state``). ``families`` pools the two
  class-agnostic views (micro P/R/F1, mAP = mean of the two APs): the headline figures of such a dataset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from tls_assist.types import GENERIC_CLASSES, LIGHT_STATES, SIGN_CLASSES

IOU_THRESHOLDS: np.ndarray = np.round(np.linspace(0.5, 0.95, 10), 2)
IOU_EPS = 1e-9  # IoU 0.6 passes the 0.60 threshold despite float rounding
AP_POINTS: np.ndarray = np.linspace(0.0, 1.0, 101)
#: (name, low inclusive, high exclusive) in pixels of box height
SIZE_BUCKETS: tuple[tuple[str, float, float], ...] = (
    ("<10", 0.0, 10.0),
    ("10-15", 10.0, 15.0),
    ("15-25", 15.0, 25.0),
    (">=25", 25.0, math.inf),
)
LIGHT = "light"
SIGN = "sign"
LIGHT_GE15 = "light >= 15 px"
LIGHT_10_15 = "light 10-15 px"
MISSED = "missed"
NO_GT = "(none)"
GROUPS: dict[str, tuple[str, ...]] = {"lights": LIGHT_STATES, "signs": SIGN_CLASSES}


# --- boxes and matching ---------------------------------------------------------------------------------------


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of (N, 4) and (M, 4) boxes (x1, y1, x2, y2) -> (N, M)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.clip(rb - lt, 0, None).prod(axis=2)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(union > 0, inter / union, 0.0)
    return out


def match_image(gt_boxes: np.ndarray, gt_cls: np.ndarray, pred_boxes: np.ndarray, pred_scores: np.ndarray,
                pred_cls: np.ndarray, thresholds: np.ndarray = IOU_THRESHOLDS) -> tuple[np.ndarray, np.ndarray]:
    """Greedy-by-confidence matching of one image.

    Returns ``pred_gt`` (M, T): index of the GT box each prediction matched at each threshold (-1 = FP) and
    ``gt_pred`` (N, T): index of the prediction that took each GT box (-1 = missed).
    """
    gt_cls = np.asarray(gt_cls).reshape(-1)
    pred_cls = np.asarray(pred_cls).reshape(-1)
    n, m, t = gt_cls.shape[0], pred_cls.shape[0], len(thresholds)
    pred_gt = np.full((m, t), -1, dtype=np.int64)
    gt_pred = np.full((n, t), -1, dtype=np.int64)
    if n == 0 or m == 0:
        return pred_gt, gt_pred
    iou = box_iou(gt_boxes, pred_boxes) * (gt_cls[:, None] == pred_cls[None, :])
    thr = np.asarray(thresholds, dtype=np.float64) - IOU_EPS
    cols = np.arange(t)
    order = np.argsort(-np.asarray(pred_scores, dtype=np.float64), kind="stable")
    for j in order:
        if not (iou[:, j] >= thr.min()).any():
            continue
        available = np.where(gt_pred >= 0, -1.0, iou[:, j, None])  # (N, T)
        k = available.argmax(axis=0)
        ok = available[k, cols] >= thr
        pred_gt[j, ok] = k[ok]
        gt_pred[k[ok], cols[ok]] = j
    return pred_gt, gt_pred


# --- AP ---------------------------------------------------------------------------------------------------------


def compute_ap(recall: np.ndarray, precision: np.ndarray, method: str = "coco") -> float:
    """AP of one precision/recall curve (values per prediction in descending confidence)."""
    recall = np.asarray(recall, dtype=np.float64)
    precision = np.asarray(precision, dtype=np.float64)
    if method == "ultralytics":
        last = recall[-1] if len(recall) else 1.0
        mrec = np.concatenate(([0.0], recall, [last], [1.0]))
        mpre = np.concatenate(([1.0], precision, [0.0], [0.0]))
        mpre = np.flip(np.maximum.accumulate(np.flip(mpre)))
        return float(np.trapezoid(np.interp(AP_POINTS, mrec, mpre), AP_POINTS))
    if method == "coco":
        if not len(recall):
            return 0.0
        envelope = np.flip(np.maximum.accumulate(np.flip(precision)))
        idx = np.searchsorted(recall, AP_POINTS, side="left")
        q = np.where(idx < len(recall), envelope[np.minimum(idx, len(recall) - 1)], 0.0)
        return float(q.mean())
    raise ValueError(f"unknown AP method {method!r}; use 'ultralytics' or 'coco'")


def ap_per_class(tp: np.ndarray, conf: np.ndarray, pred_cls: np.ndarray, gt_cls: np.ndarray, n_classes: int,
                 method: str = "coco") -> np.ndarray:
    """(n_classes, T) AP; NaN for classes without ground truth. ``tp`` is (P, T) bool."""
    tp = np.asarray(tp, dtype=bool)
    if tp.ndim == 1:
        tp = tp[:, None]
    order = np.argsort(-np.asarray(conf, dtype=np.float64), kind="stable")
    tp, pred_cls = tp[order], np.asarray(pred_cls)[order]
    out = np.full((n_classes, tp.shape[1]), np.nan)
    n_gt = np.bincount(np.asarray(gt_cls, dtype=np.int64), minlength=n_classes)
    for c in range(n_classes):
        if n_gt[c] == 0:
            continue
        sel = pred_cls == c
        if not sel.any():
            out[c] = 0.0
            continue
        tpc = tp[sel].cumsum(axis=0)
        fpc = (~tp[sel]).cumsum(axis=0)
        recall = tpc / n_gt[c]
        precision = tpc / (tpc + fpc)
        for j in range(tp.shape[1]):
            out[c, j] = compute_ap(recall[:, j], precision[:, j], method)
    return out


def prf(tp: int, fp: int, fn: int) -> dict[str, Any]:
    """Counts -> precision, recall, F1 (None where undefined)."""
    return _prf(tp, fp, tp, tp + fn)


def _nanmean(values: Iterable[float]) -> float | None:
    vals = [v for v in values if v is not None and not math.isnan(v)]
    return float(np.mean(vals)) if vals else None


# --- accumulation -----------------------------------------------------------------------------------------------


@dataclass
class ImageData:
    """Ground truth and predictions of one image; classes are indices into the evaluation's class list."""

    gt_boxes: np.ndarray
    gt_cls: np.ndarray
    pred_boxes: np.ndarray
    pred_scores: np.ndarray
    pred_cls: np.ndarray
    gt_origin: Sequence[str] | None = None  # optional per GT box, e.g. "icon" / "gtsrb" for sign composites
    name: str = ""

    @classmethod
    def make(cls, gt_boxes=(), gt_cls=(), pred_boxes=(), pred_scores=(), pred_cls=(), gt_origin=None,
             name: str = "") -> "ImageData":
        return cls(np.asarray(gt_boxes, np.float64).reshape(-1, 4), np.asarray(gt_cls, np.int64).reshape(-1),
                   np.asarray(pred_boxes, np.float64).reshape(-1, 4),
                   np.asarray(pred_scores, np.float64).reshape(-1), np.asarray(pred_cls, np.int64).reshape(-1),
                   None if gt_origin is None else list(gt_origin), name)


@dataclass
class Matched:
    """All images matched under one class mapping, flattened. ``*_cls`` are evaluation classes (after a remap),
    ``*_orig`` the original classes (thresholds and state confusion use those)."""

    n_classes: int
    pred_cls: np.ndarray
    pred_orig: np.ndarray
    pred_score: np.ndarray
    pred_h: np.ndarray
    pred_tp: np.ndarray  # (P, T) bool
    pred_gt: np.ndarray  # (P,) global GT index at IoU 0.5, -1 = FP
    pred_best_gt: np.ndarray  # (P,) global GT index of highest IoU with any GT (any class), -1 = none
    gt_cls: np.ndarray
    gt_orig: np.ndarray
    gt_h: np.ndarray
    gt_pred: np.ndarray  # (G,) global prediction index at IoU 0.5, -1 = missed
    gt_origin: np.ndarray  # (G,) str, "" where unknown
    pred_conf_thr: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def operating(self) -> np.ndarray:
        """Predictions that pass their class threshold."""
        return self.pred_score >= self.pred_conf_thr

    def gt_found(self) -> np.ndarray:
        """GT boxes matched at IoU 0.5 by a prediction that passes its threshold."""
        ok = self.operating()
        if not len(ok):
            return np.zeros(len(self.gt_pred), bool)
        return (self.gt_pred >= 0) & ok[np.maximum(self.gt_pred, 0)]

    def counts(self, gt_mask: np.ndarray | None = None, pred_mask: np.ndarray | None = None) -> dict[str, Any]:
        gt_mask = np.ones(len(self.gt_cls), bool) if gt_mask is None else gt_mask
        pred_mask = np.ones(len(self.pred_cls), bool) if pred_mask is None else pred_mask
        sel = self.operating() & pred_mask
        tp = int((sel & self.pred_tp[:, 0]).sum()) if len(sel) else 0
        fp = int((sel & ~self.pred_tp[:, 0]).sum()) if len(sel) else 0
        found = int((self.gt_found() & gt_mask).sum()) if len(gt_mask) else 0
        # precision from the predictions selected, recall from the GT boxes selected (the two differ only under
        # size or origin masks, where a prediction's bucket and its GT box's bucket can differ)
        return _prf(tp, fp, found, int(gt_mask.sum()))


def _prf(tp: int, fp: int, found: int, n_gt: int) -> dict[str, Any]:
    """P = TP / predictions (None without predictions), R = found / GT (None without GT), F1 = 2PR / (P + R);
    F1 is 0 when there is GT but no prediction (nothing found), None when there is no GT."""
    p = tp / (tp + fp) if tp + fp else None
    r = found / n_gt if n_gt else None
    if r is None:
        f1 = None
    elif p is None or p + r == 0:
        f1 = 0.0
    else:
        f1 = 2 * p * r / (p + r)
    return {"gt": n_gt, "found": found, "fn": n_gt - found, "pred": tp + fp, "tp": tp, "fp": fp,
            "precision": p, "recall": r, "f1": f1}


def match_all(images: Sequence[ImageData], n_classes: int, conf_thr: np.ndarray,
              remap: np.ndarray | None = None, thresholds: np.ndarray = IOU_THRESHOLDS) -> Matched:
    """Match every image; ``remap`` maps original class -> evaluation class (-1 = drop) for merged views."""
    conf_thr = np.asarray(conf_thr, dtype=np.float64)
    keys = ("pred_cls", "pred_orig", "pred_score", "pred_h", "pred_tp", "pred_gt", "pred_best_gt", "gt_cls",
            "gt_orig", "gt_h", "gt_pred", "gt_origin")
    parts: dict[str, list] = {k: [] for k in keys}
    g_off = p_off = 0
    for im in images:
        gk = np.ones(len(im.gt_cls), bool) if remap is None else remap[im.gt_cls] >= 0
        pk = np.ones(len(im.pred_cls), bool) if remap is None else remap[im.pred_cls] >= 0
        g_orig, p_orig = im.gt_cls[gk], im.pred_cls[pk]
        g_cls = g_orig if remap is None else remap[g_orig]
        p_cls = p_orig if remap is None else remap[p_orig]
        g_box, p_box, p_score = im.gt_boxes[gk], im.pred_boxes[pk], im.pred_scores[pk]
        pred_gt, gt_pred = match_image(g_box, g_cls, p_box, p_score, p_cls, thresholds)
        if len(g_box) and len(p_box):
            iou_any = box_iou(p_box, g_box)
            best = np.where(iou_any.max(axis=1) > 0, iou_any.argmax(axis=1) + g_off, -1)
        else:
            best = np.full(len(p_box), -1, np.int64)
        origin = (np.asarray(im.gt_origin, dtype=object)[gk] if im.gt_origin is not None
                  else np.full(len(g_box), "", dtype=object))
        parts["pred_cls"].append(p_cls)
        parts["pred_orig"].append(p_orig)
        parts["pred_score"].append(p_score)
        parts["pred_h"].append(p_box[:, 3] - p_box[:, 1])
        parts["pred_tp"].append(pred_gt >= 0)
        parts["pred_gt"].append(np.where(pred_gt[:, 0] >= 0, pred_gt[:, 0] + g_off, -1))
        parts["pred_best_gt"].append(best)
        parts["gt_cls"].append(g_cls)
        parts["gt_orig"].append(g_orig)
        parts["gt_h"].append(g_box[:, 3] - g_box[:, 1])
        parts["gt_pred"].append(np.where(gt_pred[:, 0] >= 0, gt_pred[:, 0] + p_off, -1))
        parts["gt_origin"].append(origin)
        g_off += len(g_box)
        p_off += len(p_box)
    t = len(thresholds)
    empty = {"pred_tp": np.zeros((0, t), bool), "gt_origin": np.zeros(0, dtype=object)}
    flat = {k: (np.concatenate(v) if v else empty.get(k, np.zeros(0, np.int64))) for k, v in parts.items()}
    if not len(flat["pred_tp"]):
        flat["pred_tp"] = np.zeros((0, t), bool)
    for k in ("pred_cls", "pred_orig", "pred_gt", "pred_best_gt", "gt_cls", "gt_orig", "gt_pred"):
        flat[k] = flat[k].astype(np.int64)
    for k in ("pred_score", "pred_h", "gt_h"):
        flat[k] = flat[k].astype(np.float64)
    n_eval = n_classes if remap is None else int(max(remap.max() + 1, 0))
    matched = Matched(n_classes=n_eval, **flat)
    matched.pred_conf_thr = conf_thr[matched.pred_orig] if len(matched.pred_orig) else np.zeros(0)
    return matched


def bucket_masks(heights: np.ndarray) -> dict[str, np.ndarray]:
    return {name: (heights >= lo) & (heights < hi) for name, lo, hi in SIZE_BUCKETS}


def best_f1(m: Matched, c: int) -> tuple[float | None, float | None]:
    """Highest F1 over all confidence cut-offs for class ``c`` (IoU 0.5) and the cut-off that gives it."""
    sel = m.pred_cls == c
    n_gt = int((m.gt_cls == c).sum())
    if not sel.any() or not n_gt:
        return None, None
    order = np.argsort(-m.pred_score[sel], kind="stable")
    tp = m.pred_tp[sel][order, 0]
    scores = m.pred_score[sel][order]
    tpc, fpc = np.cumsum(tp), np.cumsum(~tp)
    p, r = tpc / (tpc + fpc), tpc / n_gt
    f1 = np.where(p + r > 0, 2 * p * r / np.maximum(p + r, 1e-12), 0.0)
    k = int(f1.argmax())
    return float(f1[k]), float(scores[k])


# --- the report -------------------------------------------------------------------------------------------------


def evaluate(images: Sequence[ImageData], class_names: Sequence[str], conf_thr: Mapping[str, float] | Sequence[float],
             ap_method: str = "coco") -> dict[str, Any]:
    """Every metric of the evaluation as a JSON-ready dict (see the module docstring for definitions)."""
    names = list(class_names)
    nc = len(names)
    if isinstance(conf_thr, Mapping):
        thr = np.array([float(conf_thr.get(n, math.inf)) for n in names])
    else:
        thr = np.asarray(conf_thr, dtype=np.float64)
    m = match_all(images, nc, thr)
    ap = ap_per_class(m.pred_tp, m.pred_score, m.pred_cls, m.gt_cls, nc, ap_method)
    generic = {n: int((m.gt_cls == names.index(n)).sum()) for n in names if n in GENERIC_CLASSES}
    model_names = [n for n in names if n not in generic]

    classes: dict[str, Any] = {}
    for c, name in enumerate(names):
        if name in generic:
            continue
        row = m.counts(m.gt_cls == c, m.pred_cls == c)
        has_gt = not math.isnan(ap[c, 0])
        row["ap50"] = float(ap[c, 0]) if has_gt else None
        row["ap50_95"] = float(ap[c].mean()) if has_gt else None
        row["ap"] = [round(float(v), 6) for v in ap[c]] if has_gt else None
        row["conf"] = float(thr[c])
        row["f1_max"], row["conf_at_f1_max"] = best_f1(m, c)
        classes[name] = row

    groups: dict[str, Any] = {}
    for gname, members in (("all", tuple(model_names)), *GROUPS.items()):
        idx = [names.index(n) for n in members if n in names]
        if not idx:
            continue
        row = m.counts(np.isin(m.gt_cls, idx), np.isin(m.pred_cls, idx))
        row["map50"] = _nanmean(ap[i, 0] for i in idx)
        row["map50_95"] = _nanmean(float(np.mean(ap[i])) for i in idx)
        row["classes_with_gt"] = int(sum(not math.isnan(ap[i, 0]) for i in idx))
        groups[gname] = row

    buckets: dict[str, Any] = {}

    def bucket_rows(mm: Matched, gsel: np.ndarray, psel: np.ndarray) -> dict[str, Any]:
        gbm, pbm = bucket_masks(mm.gt_h), bucket_masks(mm.pred_h)
        out = {}
        for b, _, _ in SIZE_BUCKETS:
            cr = mm.counts(gsel & gbm[b], psel & pbm[b])
            out[b] = {"gt": cr["gt"], "recall": cr["recall"], "pred": cr["pred"], "precision": cr["precision"]}
        return out

    def agnostic(members: Sequence[str]) -> tuple[Matched, dict[str, Any]] | tuple[None, None]:
        """The family's classes (and its generic label) merged into one class and matched again."""
        if not any(n in names for n in members):
            return None, None
        labels = [*members, *(g for g, family in GENERIC_CLASSES.items() if family == tuple(members))]
        idx = [names.index(n) for n in labels if n in names]
        remap = np.full(nc, -1, np.int64)
        remap[idx] = 0
        fm = match_all(images, nc, thr, remap)
        fap = ap_per_class(fm.pred_tp, fm.pred_score, fm.pred_cls, fm.gt_cls, 1, ap_method)
        view = fm.counts()
        view["ap50"] = None if math.isnan(fap[0, 0]) else float(fap[0, 0])
        view["ap50_95"] = None if math.isnan(fap[0, 0]) else float(fap[0].mean())
        view["f1_max"], view["conf_at_f1_max"] = best_f1(fm, 0)
        return fm, view

    lm, light_view = agnostic(LIGHT_STATES)
    if light_view is not None:
        buckets[LIGHT] = bucket_rows(lm, np.ones(len(lm.gt_cls), bool), np.ones(len(lm.pred_cls), bool))
        light_view["confusion"] = state_confusion(lm, names)
    sm, sign_view = agnostic(SIGN_CLASSES)
    sign_idx = [names.index(s) for s in SIGN_CLASSES if s in names]
    if sign_idx:
        buckets["signs"] = bucket_rows(m, np.isin(m.gt_cls, sign_idx), np.isin(m.pred_cls, sign_idx))
    if sign_view is not None:
        buckets[SIGN] = bucket_rows(sm, np.ones(len(sm.gt_cls), bool), np.ones(len(sm.pred_cls), bool))
    for c, name in enumerate(names):
        if name not in generic:
            buckets[name] = bucket_rows(m, m.gt_cls == c, m.pred_cls == c)
    views = [v for v in (light_view, sign_view) if v is not None]
    families = _prf(*(sum(v[k] for v in views) for k in ("tp", "fp", "found", "gt")))
    families["map50"] = _nanmean(v["ap50"] for v in views)
    families["map50_95"] = _nanmean(v["ap50_95"] for v in views)

    origins = sorted({o for o in m.gt_origin.tolist() if o})
    by_origin: dict[str, Any] = {}
    for origin in origins:
        by_origin[origin] = {name: origin_counts(m, c, origin, min_height=0.0) for c, name in enumerate(names)
                             if name not in generic and ((m.gt_cls == c) & (m.gt_origin == origin)).any()}
        if light_view is not None and (lm.gt_origin == origin).any():  # e.g. pasted real heads vs CARLA's own
            by_origin[origin][LIGHT] = origin_counts(lm, 0, origin, min_height=0.0)
            by_origin[origin][LIGHT_GE15] = origin_counts(lm, 0, origin, min_height=15.0)
            by_origin[origin][LIGHT_10_15] = origin_counts(lm, 0, origin, min_height=10.0, max_height=15.0)

    return {
        "definitions": {"iou_thresholds": IOU_THRESHOLDS.tolist(), "ap_method": ap_method,
                        "size_buckets_px": [[b, lo, None if math.isinf(hi) else hi] for b, lo, hi in SIZE_BUCKETS]},
        "images": len(images),
        "classes": classes,
        "groups": groups,
        "light_detection": light_view,
        "sign_detection": sign_view,
        "families": families,
        "generic_gt": generic,
        "size_buckets": buckets,
        "sign_min20": sign_min_height(m, names, 20.0),
        "by_origin": by_origin,
        "_matched": m,  # dropped before JSON; targets need it
    }


def state_confusion(lm: Matched, names: Sequence[str]) -> dict[str, Any]:
    """Light-state confusion of class-agnostic matches at IoU 0.5 (operating point); GT boxes without a state
    (generic ``traffic_light`` labels) are counted apart, as ``without_state``."""
    states = [s for s in LIGHT_STATES if s in names]
    cols = states + [MISSED]
    matrix = {s: {c: 0 for c in cols} for s in states + [NO_GT]}
    found = lm.gt_found()
    stated = np.array([names[o] in states for o in lm.gt_orig], bool)
    for g in np.flatnonzero(stated):
        gs = names[lm.gt_orig[g]]
        if found[g]:
            matrix[gs][names[lm.pred_orig[lm.gt_pred[g]]]] += 1
        else:
            matrix[gs][MISSED] += 1
    ok = lm.operating()
    for p in np.flatnonzero(ok & ~lm.pred_tp[:, 0] if len(ok) else np.zeros(0, bool)):
        matrix[NO_GT][names[lm.pred_orig[p]]] += 1
    matched = sum(matrix[s][c] for s in states for c in states)
    correct = sum(matrix[s][s] for s in states)
    return {"rows": states + [NO_GT], "cols": cols, "matrix": matrix, "matched": matched, "correct": correct,
            "state_accuracy": correct / matched if matched else None,
            "matched_by_height": _confusion_by_height(lm, names, found & stated),
            "without_state": {"gt": int((~stated).sum()), "found": int((found & ~stated).sum())}}


def _confusion_by_height(lm: Matched, names: Sequence[str], found: np.ndarray) -> dict[str, Any]:
    out = {}
    for b, mask in bucket_masks(lm.gt_h).items():
        sel = np.flatnonzero(found & mask)
        correct = int(sum(lm.gt_orig[g] == lm.pred_orig[lm.gt_pred[g]] for g in sel))
        out[b] = {"matched": int(len(sel)), "correct": correct,
                  "state_accuracy": correct / len(sel) if len(sel) else None}
    return out


def sign_min_height(m: Matched, names: Sequence[str], min_height: float) -> dict[str, Any]:
    """Per sign class P/R/F1 on GT boxes >= ``min_height`` px (recall) and predictions >= it (precision)."""
    out = {}
    for s in SIGN_CLASSES:
        if s not in names:
            continue
        c = names.index(s)
        out[s] = m.counts((m.gt_cls == c) & (m.gt_h >= min_height), (m.pred_cls == c) & (m.pred_h >= min_height))
    return out


def origin_counts(m: Matched, c: int, origin: str, min_height: float,
                  max_height: float = np.inf) -> dict[str, Any]:
    """P/R/F1 of class ``c`` on the GT boxes of one origin that are ``min_height`` to under ``max_height`` tall
    (predictions by their own height, as in the size buckets). False positives are attributed to the origin of
    the GT box they overlap most (any class, e.g. a misread GTSRB sign); FPs on background count for every
    origin."""
    gt_mask = (m.gt_cls == c) & (m.gt_origin == origin) & (m.gt_h >= min_height) & (m.gt_h < max_height)
    pred_mask = (m.pred_cls == c) & (m.pred_h >= min_height) & (m.pred_h < max_height)
    ok = m.operating() & pred_mask
    tp_idx = ok & m.pred_tp[:, 0]
    tp = int(sum(m.gt_origin[m.pred_gt[p]] == origin for p in np.flatnonzero(tp_idx)))
    fp = 0
    for p in np.flatnonzero(ok & ~m.pred_tp[:, 0]):
        b = m.pred_best_gt[p]
        if b < 0 or m.gt_origin[b] in ("", origin):
            fp += 1
    return _prf(tp, fp, int((m.gt_found() & gt_mask).sum()), int(gt_mask.sum()))


# --- targets ----------------------------------------------------------------------------------------------------

#: The issue's targets for the shipped default on the held-out town / tracks.
TARGETS_TEXT = {
    "light_ge15_recall": "lights >= 15 px: recall >= 0.95 (class-agnostic)",
    "light_ge15_precision": "lights >= 15 px: precision >= 0.95 (class-agnostic, by prediction height)",
    "light_10_15_recall": "lights 10-15 px: recall >= 0.80 (class-agnostic)",
    "light_state_accuracy": "state accuracy of matched lights >= 0.97",
    "sign_f1_icon": "signs >= 20 px, each class: F1 >= 0.95 on composites of CARLA sign icons",
    "sign_f1_real": "signs >= 20 px, each class: F1 >= 0.90 on composites of held-out real (GTSRB) crops",
    "latency_720x1280": "detector on one 720x1280 panorama, onnxruntime CPU: median <= 60 ms",
}
ICON_ORIGINS = ("icon", "carla")
REAL_ORIGINS = ("gtsrb", "real")
#: classes that real crops exist for (GTSRB has no 90 km/h sign of the German type; see training.compose)
REAL_SIGN_CLASSES = ("stop", "yield", "speed_30", "speed_60")


def wilson_interval(value: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval (95 % for ``z`` 1.96) of a proportion ``value`` seen in ``n`` trials: how far a
    recall or precision measured on ``n`` objects could lie from the detector's true rate. Unlike the normal
    approximation it stays inside [0, 1] and is not empty at 0 or 1."""
    z2n = z * z / n
    centre = (value + z2n / 2) / (1 + z2n)
    half = z * math.sqrt(value * (1 - value) / n + z2n / (4 * n)) / (1 + z2n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _target(key: str, name: str, value: float | None, target: float, op: str, n: int | None,
            note: str = "", proportion: bool = False) -> dict[str, Any]:
    """One target's verdict; a ``proportion`` (a recall, precision or accuracy of ``n`` trials) also gets its 95 %
    Wilson interval, so that a pass or a miss by less than the sample can resolve reads as such."""
    if value is None:
        passed, margin = None, None
    else:
        margin = value - target if op == ">=" else target - value
        margin = 0.0 if abs(margin) < 1e-9 else margin  # F1 = 0.9 computed as 0.8999999999 passes 0.9
        passed = margin >= 0
    interval = list(wilson_interval(value, n)) if proportion and value is not None and n else None
    return {"key": key, "name": name, "value": value, "target": target, "op": op, "pass": passed,
            "margin": margin, "n": n, "interval_95": interval, "note": note}


def check_targets(report: Mapping[str, Any], latency_median_ms: float | None = None,
                  latency_note: str = "") -> list[dict[str, Any]]:
    """Pass / fail and margin (value - target for >=, target - value for <=) of each target; ``pass`` is None
    where the data to decide is missing. ``latency_note``: what limits the latency (the compute floor)."""
    m: Matched | None = report.get("_matched")
    out: list[dict[str, Any]] = []
    lb = (report.get("size_buckets") or {}).get(LIGHT)
    if lb is not None and report.get("light_detection") is not None:
        ge15_gt = lb["15-25"]["gt"] + lb[">=25"]["gt"]
        ge15_pred = lb["15-25"]["pred"] + lb[">=25"]["pred"]

        def merged(key: str, n_key: str) -> float | None:
            num = sum((lb[b][key] or 0.0) * lb[b][n_key] for b in ("15-25", ">=25"))
            den = sum(lb[b][n_key] for b in ("15-25", ">=25"))
            return num / den if den else None

        out.append(_target("light_ge15_recall", "lights >= 15 px recall", merged("recall", "gt"), 0.95, ">=", ge15_gt,
                           proportion=True))
        out.append(_target("light_ge15_precision", "lights >= 15 px precision", merged("precision", "pred"), 0.95,
                           ">=", ge15_pred, proportion=True))
        out.append(_target("light_10_15_recall", "lights 10-15 px recall", lb["10-15"]["recall"], 0.80, ">=",
                           lb["10-15"]["gt"], proportion=True))
        conf = report["light_detection"]["confusion"]
        unstated = conf["without_state"]["gt"]
        note = (f"{unstated} GT lights without a state left out" if unstated
                else "all GT lights have a readable lamp (the dataset masks the rest)")
        out.append(_target("light_state_accuracy", "light state accuracy (matched)", conf["state_accuracy"], 0.97,
                           ">=", conf["matched"], note, proportion=True))
    if m is not None:
        names = list(report["classes"])
        origins = set(m.gt_origin.tolist()) - {""}
        for key, label, target, subset in (("sign_f1_icon", "icon composites", 0.95, ICON_ORIGINS),
                                           ("sign_f1_real", "real-crop composites", 0.90, REAL_ORIGINS)):
            for s in SIGN_CLASSES:
                if s not in names or (key == "sign_f1_real" and not origins and s not in REAL_SIGN_CLASSES):
                    continue
                c = names.index(s)
                if origins:
                    # the first origin, in the tuple's order, with GT of this class: a set's order changes
                    # with the interpreter's string hashing, and lights share the "carla" origin
                    origin = next((o for o in subset if ((m.gt_cls == c) & (m.gt_origin == o)).any()), None)
                    if origin is None:
                        continue
                    r = origin_counts(m, c, origin, 20.0)
                    note = f"origin {origin}"
                else:
                    r = report["sign_min20"][s]
                    note = "sign origin not recorded in the labels: all composites of this class"
                if r["gt"] == 0:
                    continue  # e.g. speed_90 has no real crops
                out.append(_target(f"{key}:{s}", f"{s} >= 20 px F1 ({label})", r["f1"], target, ">=", r["gt"], note))
    if latency_median_ms is not None or lb is not None:
        out.append(_target("latency_720x1280", "detector 720x1280 median ms (onnxruntime CPU)", latency_median_ms,
                           60.0, "<=", None, latency_note if latency_median_ms is not None else "latency not measured"))
    return out


def json_ready(report: Mapping[str, Any]) -> dict[str, Any]:
    """The report without internal arrays."""
    return {k: v for k, v in report.items() if not k.startswith("_")}
